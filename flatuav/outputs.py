"""The one output discipline of every command that writes: temp file beside the target, rename on success."""

from __future__ import annotations

import glob
import os
import sys
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from .errors import InputError, Interrupted

__all__ = ["OutputSet", "StagedOutput", "atomic_output", "begin_command", "check_output_dir", "check_output_file",
           "kept_outputs", "keep_interrupted_recording", "keep_output", "output_set", "printable", "staged_folder", "staged_output", "stop_reason",
           "written_outputs"]

_written: list[Path] = []
_kept: dict[Path, str] = {}


def begin_command() -> None:
    """Forget what earlier commands of this process wrote or kept (``flatuav.cli.main`` calls
    it first, so the interrupt line of one command never names another command's files)."""
    _written.clear()
    _kept.clear()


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
    outputs inside a kept folder are named by the folder alone."""
    phrases = {Path(p): "" for p in _written}
    phrases.update(_kept)
    folders = [p for p in _kept if p.is_dir()]  # a kept folder stands for what it holds
    return [f"{_describe(p)}{f' ({note})' if note else ''}" for p, note in phrases.items()
            if not any(folder in p.parents for folder in folders)]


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
    try:  # the probe creates the temporary: inside, so an interrupt right after it removes it
        _probe(tmp, target, what)
        yield tmp
        if not tmp.exists():
            raise FileNotFoundError(f"the writer produced no {_describe(target)}")
        os.replace(tmp, target)
    except BaseException as exc:
        _remove(tmp)
        _reraise_write_error(exc, {tmp: target}, what)
        raise
    _written.append(target)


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
        raise InputError(f"{what} {_describe(target)}: cannot write it "
                         f"({exc.strerror or exc}); nothing written") from None


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        import shutil

        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def _reraise_write_error(exc: BaseException, temporaries: dict[Path, Path], what: str) -> None:
    """An OSError while writing a temporary becomes one InputError naming the real output."""
    if not isinstance(exc, OSError) or exc.filename is None:
        return
    failed = Path(os.fsdecode(exc.filename))
    for tmp, target in temporaries.items():
        if failed == tmp or tmp in failed.parents:
            raise InputError(f"{what} {_describe(target)}: cannot write it "
                             f"({exc.strerror or exc}); nothing written") from None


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
        try:
            tmp.mkdir()
        except FileExistsError:
            _remove(tmp)
            tmp.mkdir()
        except OSError as exc:
            raise InputError(f"{what} {_describe(target)}: cannot write it ({exc.strerror})") from None
        self._folders.append((tmp, target, what))
        return tmp

    def temporaries(self) -> dict[Path, Path]:
        return {tmp: target for tmp, target, _ in (*self._files, *self._folders)}

    def discard(self) -> None:
        """Remove every temporary (targets stay as they were)."""
        for tmp in self.temporaries():
            _remove(tmp)

    def commit(self) -> list[Path]:
        """Rename every temporary into place; returns the targets (files first, then folders)."""
        done = []
        for tmp, target, what in self._files:
            if not tmp.exists():
                raise FileNotFoundError(f"the writer produced no {what} {_describe(target)}")
        for tmp, target, _ in self._files:
            os.replace(tmp, target)
            done.append(target)
        for tmp, target, _ in self._folders:
            files = sum(1 for item in tmp.rglob("*") if item.is_file())
            _merge(tmp, target)
            done.append(target)
            keep_output(target, f"folder: {files} file{'s' if files != 1 else ''} written into it")
        _written.extend(done)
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
        _reraise_write_error(exc, outs.temporaries(), "output")
        raise


class StagedOutput:
    """A streamed recording written under a temporary name until :meth:`publish` (see
    :func:`staged_output`)."""

    def __init__(self, target: Path) -> None:
        self.target = target
        self.path = _temporary(target)
        self.published = False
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
    staged = StagedOutput(check_output_file(Path(target), inputs, what))
    try:
        yield staged
    except BaseException:
        staged.discard()
        raise
    if not staged.published and staged.path.exists():
        staged.publish()


def stop_reason(exc: BaseException | None) -> str:
    """Why a run stopped, in a few words for a log's metadata (``None``: it ended normally)."""
    if exc is None:
        return "end of run"
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted by SIGINT"
    if isinstance(exc, Interrupted):
        return f"interrupted by {exc}"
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
        _reraise_write_error(exc, {staged.path: target}, what)
        raise
