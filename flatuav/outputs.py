"""The one output discipline of every command that writes: temp file beside the target, rename on success."""

from __future__ import annotations

import errno
import glob
import os
import sys
import threading
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from .errors import InputError, Interrupted, OutputError

__all__ = ["OutputSet", "StagedOutput", "atomic_output", "begin_command", "check_output_dir", "check_output_file",
           "kept_outputs", "keep_interrupted_recording", "keep_output", "native_write_error", "output_set", "printable",
           "recording_failed", "staged_folder", "staged_output", "stop_reason", "through_pipe", "write_failure",
           "written_outputs"]

_written: list[Path] = []
_kept: dict[Path, str] = {}

#: errno values that mean the file system could not take what was written (as opposed to a wrong
#: path): full, over quota, an I/O error, a file too large, a file system that went read-only
#: (ext4's errors=remount-ro after an I/O error), a server that lost the file (NFS).
_WRITE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EIO, errno.EFBIG, errno.EROFS,
                           errno.ESTALE, errno.ENXIO})

#: Every temporary of this command (absolute path text) -> (target, what, is_folder); kept after
#: a rename, so an error a writer raises with its temporary's name names the output.
_temporaries: dict[str, tuple[Path, str, bool]] = {}
#: The last file opened for writing at or inside a temporary (absolute path text), seen by the
#: audit hook: most write errors (``f.write``, ``f.close``) carry no file name, this names it.
_last_opened: list[str] = []
_audit_installed = threading.Lock()
_audit_state = {"installed": False}


def begin_command() -> None:
    """Forget what earlier commands of this process wrote or kept (``flatuav.cli.main`` calls
    it first, so the interrupt line of one command never names another command's files)."""
    _written.clear()
    _kept.clear()
    _temporaries.clear()
    _last_opened.clear()


def written_outputs() -> tuple[Path, ...]:
    """Outputs completed (renamed into place) by this process so far, oldest first."""
    return tuple(_written)


def keep_output(path: Path, note: str = "") -> None:
    """Record an output a command keeps even when it is interrupted (a streamed, flushed log).

    ``note`` says in what state it is kept, e.g. ``"incomplete: recording stopped at t=12.3 s"``.
    Calling it again for the same path replaces the note.
    """
    _kept[Path(path)] = note


def keep_interrupted_recording(path: Path, at: str) -> None:
    """Keep a streamed log that an interrupt ended, for the interrupt line; ``at`` says when,
    in the recording's own clock, e.g. ``"t=12.4 s simulated"``."""
    keep_output(path, f"closed, readable; stopped by the interrupt at {at}")


def kept_outputs() -> list[str]:
    """What this process has kept so far, one phrase per output (for the interrupt message); the
    plain outputs inside a kept folder are named by the folder alone, but one kept with a note of
    its own (a streamed recording closed by the interrupt) is always named."""
    phrases = {Path(p): "" for p in _written}
    phrases.update(_kept)
    folders = [p for p in _kept if p.is_dir()]  # a kept folder stands for what it holds
    return [f"{_describe(p)}{f' ({note})' if note else ''}" for p, note in phrases.items()
            if (note and p not in folders) or not any(folder in p.parents for folder in folders)]


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them does not exist (yet): compare the names the OS would resolve
        return os.path.realpath(a) == os.path.realpath(b)


def printable(path: Path | str) -> str:
    """``path`` (or any text holding one) as text that can always be printed or encoded as
    UTF-8: bytes that are not UTF-8 appear as ``\\xff``.

    File names on Linux are bytes; Python decodes undecodable ones with lone surrogates, which
    cannot be written to a UTF-8 terminal. Use this for every file name in a message.
    """
    return os.fsdecode(path).encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")


_describe = printable


def _register(tmp: Path, target: Path, what: str, folder: bool = False) -> None:
    """Remember ``tmp`` as the temporary of ``target`` (see :func:`write_failure`)."""
    _install_audit_hook()
    for name in {os.path.abspath(tmp), os.path.realpath(tmp)}:  # a writer may resolve links
        _temporaries[name] = (Path(target), what, folder)


def _install_audit_hook() -> None:
    """Watch ``open`` for files opened for writing under a temporary (once per process).

    Python's ``f.write`` / ``f.flush`` / ``f.close`` raise ``OSError(ENOSPC)`` without a file
    name; matplotlib, json and csv writers open their file with ``open``, which raises the
    ``open`` audit event (PEP 578) with its path, so the last one opened for writing is the file
    that failed. The hook returns at once for every other event.
    """
    with _audit_installed:
        if _audit_state["installed"]:
            return
        _audit_state["installed"] = True
    sys.addaudithook(_on_audit)


_WRITE_FLAGS = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_APPEND | os.O_TRUNC


def _on_audit(event: str, args: tuple) -> None:
    if event != "open" or not _temporaries:
        return
    path, mode, flags = (tuple(args) + (None, None, None))[:3]
    if not isinstance(path, str | bytes | os.PathLike):
        return  # an fd
    if isinstance(mode, str):
        writing = any(c in mode for c in "wax+")
    else:
        writing = isinstance(flags, int) and bool(flags & _WRITE_FLAGS)
    if not writing:
        return
    try:
        full = os.path.abspath(os.fsdecode(path))
    except (TypeError, ValueError):
        return
    if _output_of(full) is not None:
        _last_opened[:] = [full]


def _output_of(path: str | bytes | os.PathLike | None) -> tuple[Path, str, str] | None:
    """(target, what, the file's name as the user sees it) when ``path`` is a temporary of this
    command or a file inside a temporary folder; None for any other path."""
    if path is None:
        return None
    try:
        full = os.path.abspath(os.fsdecode(path))
    except (TypeError, ValueError):
        return None
    found = _temporaries.get(full)
    if found is not None:
        return found[0], found[1], printable(found[0])
    # a copy: the audit hook runs on whatever thread opens a file (a Dask event handler, say)
    # while the command's thread registers and drops temporaries
    for tmp, (target, what, folder) in list(_temporaries.items()):
        if folder and full.startswith(tmp + os.sep):
            return target, what, printable(target / os.path.relpath(full, tmp))
    return None


def _left_behind() -> str:
    """The end of a write-failure line: what this command has kept so far, or nothing.

    Several kept outputs in one folder are named once by that folder (``kept in out/: plan.json,
    servo.csv, ...``): a demo's list of full paths ran past 600 characters."""
    phrases = {Path(p): "" for p in _written}
    phrases.update(_kept)
    if not phrases:
        return "nothing written"
    if len(phrases) == 1:
        return f"kept {kept_outputs()[0]}; no partial output left"
    folder = Path(os.path.commonpath([os.path.abspath(p.parent) for p in phrases]))
    names = [f"{printable(os.path.relpath(os.path.abspath(p), folder))}{f' ({note})' if note else ''}"
             for p, note in phrases.items()]
    where = os.path.relpath(folder) if folder == Path.cwd() or Path.cwd() in folder.parents else folder
    return f"kept in {printable(where)}: {', '.join(names)}; no partial output left"


def write_failure(exc: BaseException | None, at: str = "") -> OutputError | None:
    """The :class:`~flatuav.errors.OutputError` (exit 4) that ``exc`` means, or None.

    ``exc`` is a write failure when it is an ``OSError`` about a temporary of this command (its
    file name is one, or a file inside a temporary folder), or one without a file name whose
    ``errno`` says the file system could not take the bytes (ENOSPC, EDQUOT, EIO, ...) while an
    output was open: the last output opened for writing is named (see
    :func:`_install_audit_hook`). An ``ENOENT`` whose output folder is gone says so. The message
    is one line: the output, the system's reason (``at`` a moment, when given), what was kept.
    """
    if isinstance(exc, OutputError):
        return exc
    if not isinstance(exc, OSError):
        return None
    place = _output_of(exc.filename)
    if place is None and exc.filename is None and exc.errno in _WRITE_ERRNOS and _last_opened:
        place = _output_of(_last_opened[0])
    if place is None and exc.filename is None and exc.errno in _WRITE_ERRNOS and len(_temporaries) == 1:
        place = _output_of(next(iter(list(_temporaries)), None))
    if place is None:
        return None
    target, what, name = place
    reason = exc.strerror or str(exc)
    if exc.errno == errno.ENOENT:
        reason = _removed_reason(target, reason)
    when = f" at {at}" if at else ""
    return OutputError(f"{what} {name}: cannot write it ({reason}){when}; {_left_behind()}", exc.errno)


def native_write_error(exc: BaseException, path: Path | str) -> OSError | None:
    """The ``OSError`` a native library reported only as text while writing ``path``, or None.

    Rust's ``std::io::Error`` ends its text with ``(os error N)``: the Rerun viewer answers a
    screenshot it could not save with ``ConnectionError("Failed to save screenshot to ...: No
    space left on device (os error 28) (Internal)")``, an ``OSError`` without an errno. That
    errno with ``path`` gives :func:`write_failure` what it needs to name the output.
    """
    import re

    found = re.search(r"\(os error (\d+)\)", str(exc))
    if found is None:
        return None
    number = int(found.group(1))
    return OSError(number, os.strerror(number), os.fspath(path))


class _PipePath(str):
    """``/proc/self/fd/N`` of a pipe's write end, with ``fd`` = N."""

    fd: int

    def __new__(cls, fd: int) -> _PipePath:
        path = super().__new__(cls, f"/proc/self/fd/{fd}")
        path.fd = fd
        return path


@contextmanager
def through_pipe(tmp: Path, timeout_s: float = 60.0) -> Iterator[str]:
    """A path for a native library to write the output file ``tmp`` through a pipe.

    Yields ``/proc/self/fd/N``, the write end of a pipe (as a ``str`` whose ``fd`` attribute is
    N: a child process given ``pass_fds=(path.fd,)`` opens the same pipe by that name, as
    Chromium's ``--print-to-pdf`` does); a thread of this process copies what
    arrives into ``tmp`` with Python writes. A full disk or an I/O error then is an ``OSError``
    naming ``tmp`` (raised as the block ends, so :func:`write_failure` names the output) instead
    of what the library does with it: Rerun's file sink logs ``ERROR`` lines on stderr and its
    blueprint writer never returned (rerun-sdk 0.41.0 on a full tmpfs). After a failure the
    thread keeps draining the pipe, so the library never blocks. The library must have closed
    the file when the block ends (Rerun: ``flush`` and ``disconnect``; ``Blueprint.save``
    returns closed).
    """
    read_end, write_end = os.pipe()
    try:  # 1 MiB (Linux's default pipe-max-size) instead of 64 KiB: 16x fewer reads and writes
        import fcntl  # (and GIL hand-overs) for a 100 MB .rrd

        fcntl.fcntl(write_end, fcntl.F_SETPIPE_SZ, 1 << 20)
    except (ImportError, AttributeError, OSError):
        pass
    failure: list[OSError] = []

    def pump() -> None:
        out = None
        try:
            out = open(tmp, "wb")  # noqa: SIM115 - closed below, after the pipe's end
        except OSError as exc:  # (its folder removed meanwhile): drain all the same
            failure.append(exc)
        while True:
            data = os.read(read_end, 1 << 20)
            if not data:
                break
            if not failure:
                try:
                    out.write(data)
                except OSError as exc:
                    failure.append(exc)
        if out is not None:
            try:
                out.close()
            except OSError as exc:
                failure.append(exc)

    copier = threading.Thread(target=pump, name="flatuav-output-pipe", daemon=True)
    copier.start()
    try:
        yield _PipePath(write_end)
    except BaseException:
        os.close(write_end)
        copier.join(1.0)
        raise
    os.close(write_end)
    copier.join(timeout_s)
    os.close(read_end)
    if copier.is_alive():
        raise RuntimeError(f"the writer of {printable(tmp)} kept it open")
    if failure:
        exc = failure[0]
        raise OSError(exc.errno, exc.strerror, os.fspath(tmp))


def _removed_reason(target: Path, reason: str) -> str:
    """Why a temporary vanished: its folder (or a folder above it) was removed meanwhile."""
    folder = Path(os.path.abspath(target)).parent
    while not folder.exists() and folder.parent != folder:
        gone, folder = folder, folder.parent
        if folder.exists():
            return f"its folder {printable(gone)} was removed while the command ran"
    return f"{reason}: the file was removed while the command ran"


def _cannot_create(what: str, target: Path, exc: OSError) -> Exception:
    """A temporary that cannot even be created: a wrong place is bad input (exit 2), a full or
    failing file system is an output that could not be written (exit 4)."""
    reason = exc.strerror or str(exc)
    if exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EIO):
        return OutputError(f"{what} {_describe(target)}: cannot write it ({reason}); {_left_behind()}",
                           exc.errno)
    return InputError(f"{what} {_describe(target)}: cannot write it ({reason}); nothing written")


def _sync(path: Path) -> None:
    """fsync ``path`` (a file, or every file in a folder) before it is renamed into place.

    A file system that accepts ``write`` and fails later (delayed allocation over a full
    device, NFS over quota, a failing disk) reports it only here; without it a rename would
    publish a file whose end is missing. The error names ``path``.
    """
    files = [path] if not path.is_dir() else sorted(p for p in path.rglob("*") if p.is_file())
    for file in files:
        try:
            fd = os.open(file, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        except OSError as exc:
            raise OSError(exc.errno, exc.strerror, str(file)) from None


def check_output_file(target: Path, inputs: Iterable[Path | None] = (), what: str = "output") -> Path:
    """Check that ``target`` can be written as a file without harming an input.

    Parameters
    ----------
    target:
        The output file.
    inputs:
        Files the command reads; ``None`` entries are ignored.
    what:
        How the message names the output (e.g. ``"--mission"``).

    Returns
    -------
    Path
        ``target``.

    Raises
    ------
    InputError
        The output is an input, is a folder, or its folder is missing / not a folder.
    """
    target = Path(target)
    for source in inputs:
        if source is not None and _same_file(target, Path(source)):
            raise InputError(f"{what} {_describe(target)} is the input {_describe(Path(source))}: "
                             "it would be overwritten; choose another name")
    if target.is_dir():
        raise InputError(f"{what} {_describe(target)} is a folder, expected a file name")
    parent = target.parent if str(target.parent) else Path(".")
    if not parent.exists():
        raise InputError(f"{what} {_describe(target)}: folder {_describe(parent)} does not exist")
    if not parent.is_dir():
        raise InputError(f"{what} {_describe(target)}: {_describe(parent)} is a file, not a folder")
    if not os.access(parent, os.W_OK):
        raise InputError(f"{what} {_describe(target)}: folder {_describe(parent)} is not writable")
    return target


def check_output_dir(target: Path, inputs: Iterable[Path | None] = (), what: str = "output folder",
                     create: bool = True) -> Path:
    """Check (and by default create) an output folder; refuse a file or an input in its place.

    Only the folder itself is created: its parent must exist, as for an output file (a typo in a
    path is an error, not a new tree of folders).

    Raises
    ------
    InputError
        ``target`` is an existing file, one of the inputs, its parent is missing, or it cannot be
        created.
    """
    target = Path(target)
    for source in inputs:
        if source is not None and _same_file(target, Path(source)):
            raise InputError(f"{what} {_describe(target)} is the input {_describe(Path(source))}")
    if target.exists() and not target.is_dir():
        raise InputError(f"{what} {_describe(target)} is a file, expected a folder")
    if create and not target.is_dir():
        check_output_file(target, (), what)  # its folder must exist and be writable
        try:
            target.mkdir()
        except OSError as exc:
            if exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EIO):
                raise _cannot_create(what, target, exc) from None
            raise InputError(f"{what} {_describe(target)}: cannot create it ({exc.strerror})") from None
    return target


@contextmanager
def atomic_output(target: Path, inputs: Iterable[Path | None] = (),
                  what: str = "output") -> Iterator[Path]:
    """Yield a temporary path beside ``target``; rename it onto ``target`` when the block succeeds.

    The temporary file keeps the target's suffix (writers that pick a format from it still work)
    and starts with a dot. Any exception or interrupt (``KeyboardInterrupt``, ``SystemExit``)
    inside the block removes it and re-raises: the target is then unchanged (an earlier file of
    that name stays as it was).

    Notes
    -----
    An output is refused when it is one of the inputs (same file by inode, not only by name), when its
    folder is missing or when it names a folder where a file is wanted (or the reverse). On an error or
    an interrupt the temporary file is removed, so no half-written output is ever left behind.

    Examples
    --------
    >>> with atomic_output(Path("plan.json"), inputs=[spec_path]) as tmp:   # doctest: +SKIP
    ...     tmp.write_text(text)
    """
    target = check_output_file(Path(target), inputs, what)
    tmp = _temporary(target)
    _register(tmp, target, what)
    try:  # the probe creates the temporary: inside, so an interrupt right after it removes it
        _probe(tmp, target, what)
        yield tmp
        _publish(tmp, target, what)
    except BaseException as exc:
        _remove(tmp)
        _reraise_write_error(exc)
        raise
    _written.append(target)


def _publish(tmp: Path, target: Path, what: str) -> None:
    """fsync the finished temporary and rename it onto ``target``."""
    if not tmp.exists():
        if not tmp.parent.is_dir():
            raise FileNotFoundError(errno.ENOENT, os.strerror(errno.ENOENT), str(tmp))
        raise FileNotFoundError(f"the writer produced no {what} {_describe(target)}")
    _sync(tmp)
    os.replace(tmp, target)


def _temporary(target: Path) -> Path:
    """The hidden temporary name beside ``target`` (same folder, so the rename is atomic).

    It keeps the target's suffix (writers pick a format from it) and is valid UTF-8 even when
    the target's name is not, so writers that need a text path (Rerun, Chromium) accept it.
    """
    stem, suffix = (printable(part).replace("\\", "_") for part in (target.stem, target.suffix))
    return target.with_name(f".{stem}.partial-{os.getpid()}{suffix}")


def _running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def _sweep_stale(tmp: Path) -> None:
    """Remove the temporaries of the same target that runs no longer alive left behind.

    A run killed with SIGKILL (or by a power cut) runs no handler, so its hidden temporary stays.
    Ours are named ``.NAME.partial-PID[.SUFFIX]``: the same name with the id of a process that no
    longer exists is such a leftover (a reused id keeps it, the safe side). Each removal is a
    ``warning:`` line.
    """
    head, marker, tail = tmp.name.partition(f".partial-{os.getpid()}")
    if not marker:
        return
    prefix = head + ".partial-"
    try:
        entries = list(tmp.parent.glob(glob.escape(prefix) + "*" + glob.escape(tail)))
    except OSError:
        return
    for entry in entries:
        pid = entry.name[len(prefix):len(entry.name) - len(tail)]
        if pid.isdigit() and int(pid) != os.getpid() and not _running(int(pid)):
            _remove(entry)
            sys.stderr.write(f"warning: removed {printable(entry)}, the unfinished output of an earlier "
                             f"run (process {pid}) that was killed\n")


def _probe(tmp: Path, target: Path, what: str) -> None:
    """Create the (empty) temporary now: an unwritable place (``/proc``, a read-only mount, a
    full disk) is one line naming the output, before any work is done. Leftovers of killed
    runs for the same target go first (:func:`_sweep_stale`)."""
    _sweep_stale(tmp)
    try:
        with open(tmp, "wb"):
            pass
    except OSError as exc:
        raise _cannot_create(what, target, exc) from None


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        import shutil

        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def _reraise_write_error(exc: BaseException) -> None:
    """An OSError while writing an output becomes one OutputError naming it (exit 4)."""
    failure = write_failure(exc)
    if failure is not None and failure is not exc:
        raise failure from None


def _merge(staging: Path, target: Path) -> None:
    """Move everything in ``staging`` into ``target`` (renames; sub-folders merged), then remove
    ``staging``. Files of other names already in ``target`` stay."""
    if not target.exists():
        os.replace(staging, target)
        return
    for item in sorted(staging.iterdir()):
        dest = target / item.name
        if item.is_dir() and dest.is_dir():
            _merge(item, dest)
        elif dest.is_dir():
            raise InputError(f"{_describe(dest)} is a folder, expected a file name")
        else:
            os.replace(item, dest)
    staging.rmdir()


class OutputSet:
    """Several outputs of one command, published together when the command succeeds.

    Each :meth:`file` / :meth:`folder` call checks the output against the inputs and the outputs
    already in the set and returns where to write instead; :func:`output_set` renames everything
    into place at the end, or removes every temporary on an error or an interrupt.
    """

    def __init__(self, inputs: Iterable[Path | None] = ()) -> None:
        self.inputs = [Path(p) for p in inputs if p is not None]
        self._files: list[tuple[Path, Path, str]] = []    # (temporary, target, what)
        self._folders: list[tuple[Path, Path, str]] = []

    def _check_distinct(self, target: Path, what: str) -> None:
        for _, other, other_what in (*self._files, *self._folders):
            if _same_file(target, other):
                raise InputError(f"{what} {_describe(target)} is also {other_what}: "
                                 "give each output its own name")

    def file(self, target: Path, what: str = "output") -> Path:
        """Check ``target`` as an output file; return the temporary path to write."""
        target = check_output_file(Path(target), self.inputs, what)
        self._check_distinct(target, what)
        tmp = _temporary(target)
        _register(tmp, target, what)
        self._files.append((tmp, target, what))  # before the probe creates it: an interrupt
        try:  # right after the creation finds it registered, and the set's discard removes it
            _probe(tmp, target, what)
        except InputError:
            self.discard()
            raise
        return tmp

    def folder(self, target: Path, what: str = "output folder") -> Path:
        """Check ``target`` as an output folder; return an empty staging folder to fill.

        The staging folder sits beside ``target``; at the end its files move into ``target``
        (created if missing; files of other names already there are kept).
        """
        target = check_output_dir(Path(target), self.inputs, what, create=False)
        self._check_distinct(target, what)
        parent = target.parent if str(target.parent) else Path(".")
        if not target.exists():
            check_output_file(target, (), what)  # its folder must exist and be writable
        elif not os.access(target, os.W_OK):
            raise InputError(f"{what} {_describe(target)}: folder is not writable")
        tmp = parent / f".{printable(target.name).replace(chr(92), '_')}.partial-{os.getpid()}"
        _sweep_stale(tmp)
        _register(tmp, target, what, folder=True)
        try:
            tmp.mkdir()
        except FileExistsError:
            _remove(tmp)
            tmp.mkdir()
        except OSError as exc:
            raise _cannot_create(what, target, exc) from None
        self._folders.append((tmp, target, what))
        return tmp

    def temporaries(self) -> dict[Path, Path]:
        return {tmp: target for tmp, target, _ in (*self._files, *self._folders)}

    def discard(self) -> None:
        """Remove every temporary (targets stay as they were)."""
        for tmp in self.temporaries():
            _remove(tmp)

    def commit(self) -> list[Path]:
        """fsync and rename every temporary into place; returns the targets (files first, then
        folders). Every temporary is synced before the first rename, so a file system that fails
        late (full, I/O error) fails the whole set with nothing renamed."""
        done = []
        for tmp, target, what in self._files:
            if not tmp.exists():
                if not tmp.parent.is_dir():
                    raise FileNotFoundError(errno.ENOENT, os.strerror(errno.ENOENT), str(tmp))
                raise FileNotFoundError(f"the writer produced no {what} {_describe(target)}")
        for tmp, _, _ in (*self._files, *self._folders):
            _sync(tmp)
        for tmp, target, _ in self._files:
            os.replace(tmp, target)
            done.append(target)
            _written.append(target)
        for tmp, target, _ in self._folders:
            files = sum(1 for item in tmp.rglob("*") if item.is_file())
            _merge(tmp, target)
            done.append(target)
            _written.append(target)
            keep_output(target, f"folder: {files} file{'s' if files != 1 else ''} written into it")
        return done


@contextmanager
def output_set(inputs: Iterable[Path | None] = ()) -> Iterator[OutputSet]:
    """An :class:`OutputSet`: everything is renamed into place when the block succeeds.

    Examples
    --------
    >>> with output_set(inputs=[plan_path]) as outs:                      # doctest: +SKIP
    ...     write_csv(outs.file(Path("a.csv"), "--offboard"))
    ...     fig.savefig(outs.folder(Path("figs"), "--plot") / "path.png")
    """
    outs = OutputSet(inputs)
    try:
        yield outs
        outs.commit()
    except BaseException as exc:
        outs.discard()
        _reraise_write_error(exc)
        raise


class StagedOutput:
    """A streamed recording written under a temporary name until :meth:`publish` (see
    :func:`staged_output`)."""

    def __init__(self, target: Path, what: str = "-o") -> None:
        self.target = target
        self.path = _temporary(target)
        self.published = False
        _register(self.path, target, what)
        _sweep_stale(self.path)

    def discard(self) -> None:
        """Remove the temporary recording (before :meth:`publish`: the target stays as it was)."""
        if not self.published:
            _remove(self.path)

    def publish(self) -> Path:
        """Rename the (open, growing) recording onto its target; idempotent."""
        if not self.published:
            os.replace(self.path, self.target)
            self.published = True
        return self.target


@contextmanager
def staged_output(target: Path, inputs: Iterable[Path | None] = (),
                  what: str = "-o") -> Iterator[StagedOutput]:
    """A recording that replaces ``target`` only once the run has really started.

    The recorder writes to ``staged.path`` (beside the target); the command calls
    ``staged.publish()`` at the run's first step (PX4 connected, sockets bound). An error or an
    interrupt before that removes the temporary and leaves an earlier ``target`` untouched;
    after it, the recording stays (the recorder closes it, or a crash leaves it flushed and
    marked incomplete). A block that ends normally publishes.
    """
    staged = StagedOutput(check_output_file(Path(target), inputs, what), what)
    try:
        yield staged
    except BaseException as exc:
        staged.discard()
        _reraise_write_error(exc)
        raise
    if not staged.published and staged.path.exists():
        staged.publish()


def recording_failed(staged: StagedOutput, exc: BaseException, at: str) -> BaseException:
    """What to raise when ``exc`` stopped a streamed recording (``sim``, ``hil``) ``at`` a moment
    of its own clock (e.g. ``"t=12.4 s simulated"``), once its recorder has closed the log.

    A write failure of any output (:func:`write_failure`) becomes its one-line
    :class:`~flatuav.errors.OutputError` (exit 4). A log already published is kept, closed by its
    recorder with the records it could write and marked incomplete, and the line says so; one
    not published yet is removed (an earlier file of that name stays). Anything else is
    returned as it is.
    """
    if write_failure(exc) is None:
        return exc
    if staged.published and staged.target.exists():
        keep_output(staged.target, "closed at a whole flush, marked incomplete")
    else:
        staged.discard()
    return write_failure(exc, at)


def stop_reason(exc: BaseException | None) -> str:
    """Why a run stopped, in a few words for a log's metadata (``None``: it ended normally)."""
    if exc is None:
        return "end of run"
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted by SIGINT"
    if isinstance(exc, Interrupted):
        return f"interrupted by {exc}"
    if isinstance(exc, OSError) and exc.errno in _WRITE_ERRNOS:
        return f"stopped by a write error ({exc.strerror or exc})"
    return f"stopped by an error: {str(exc) or type(exc).__name__}"[:200]


class StagedFolder:
    """A folder filled under a temporary name beside its target (see :func:`staged_folder`)."""

    def __init__(self, target: Path) -> None:
        self.target = target
        parent = target.parent if str(target.parent) else Path(".")
        self.path = parent / f".{printable(target.name).replace(chr(92), '_')}.partial-{os.getpid()}"
        self.committed = False


@contextmanager
def staged_folder(target: Path, what: str = "output folder") -> Iterator[StagedFolder]:
    """A folder published once, whole: fill ``staged.path``; when the block ends it is renamed
    onto ``target`` in one step, unless ``target`` already exists (another process published it
    first), in which case the new one is removed and ``staged.committed`` stays False. (It is
    not listed among the command's outputs: a command publishing many says what it kept itself,
    with :func:`keep_output` on their folder.)

    An error or an interrupt in the block removes the temporary folder (an OSError while writing
    becomes one line naming the output); leftovers of killed processes are swept first.
    """
    target = Path(target)
    staged = StagedFolder(target)
    _sweep_stale(staged.path)
    _remove(staged.path)
    _register(staged.path, target, what, folder=True)
    try:
        staged.path.mkdir()
        yield staged
        if not target.exists():
            try:
                os.rename(staged.path, target)  # fails if another process put the folder there
                staged.committed = True
            except OSError:
                if not target.exists():
                    raise
        if not staged.committed:
            _remove(staged.path)
    except BaseException as exc:
        _remove(staged.path)
        _reraise_write_error(exc)
        raise
