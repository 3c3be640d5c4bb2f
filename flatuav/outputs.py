"""The one output discipline of every command that writes: temp file beside the target, rename on success."""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from .errors import InputError

__all__ = ["atomic_output", "check_output_dir", "check_output_file", "kept_outputs", "keep_output",
           "written_outputs"]

_written: list[Path] = []
_kept: dict[Path, str] = {}


def written_outputs() -> tuple[Path, ...]:
    """Outputs completed (renamed into place) by this process so far, oldest first."""
    return tuple(_written)


def keep_output(path: Path, note: str = "") -> None:
    """Record an output a command keeps even when it is interrupted (a streamed, flushed log).

    ``note`` says in what state it is kept, e.g. ``"incomplete: recording stopped at t=12.3 s"``.
    Calling it again for the same path replaces the note.
    """
    _kept[Path(path)] = note


def kept_outputs() -> list[str]:
    """What this process has kept so far, one phrase per output (for the interrupt message)."""
    phrases = {Path(p): "" for p in _written}
    phrases.update(_kept)
    return [f"{_describe(p)}{f' ({note})' if note else ''}" for p, note in phrases.items()]


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them does not exist (yet): compare the names the OS would resolve
        return os.path.realpath(a) == os.path.realpath(b)


def _describe(path: Path) -> str:
    return os.fsdecode(path).encode("utf-8", "backslashreplace").decode("utf-8")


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

    Raises
    ------
    InputError
        ``target`` is an existing file, one of the inputs, or cannot be created.
    """
    target = Path(target)
    for source in inputs:
        if source is not None and _same_file(target, Path(source)):
            raise InputError(f"{what} {_describe(target)} is the input {_describe(Path(source))}")
    if target.exists() and not target.is_dir():
        raise InputError(f"{what} {_describe(target)} is a file, expected a folder")
    if create:
        try:
            target.mkdir(parents=True, exist_ok=True)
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
    tmp = target.with_name(f".{target.stem}.partial-{os.getpid()}{target.suffix}")
    try:
        yield tmp
        if not tmp.exists():
            raise FileNotFoundError(f"the writer produced no {_describe(target)}")
        os.replace(tmp, target)
    except BaseException:
        if tmp.is_dir():
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            tmp.unlink(missing_ok=True)
        raise
    _written.append(target)
