"""``flatuav convert LOG -o OUT.mcap``: ULog, MAVLink tlog or ArduPilot DataFlash log to MCAP, with a
report of damage."""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path

from flatuav.commandline import App, Argument, Option
from flatuav.errors import InputError


def convert(
    log: Path = Argument(..., help="Input log: .ulg (PX4 ULog), .tlog (MAVLink), .bin or "
                         ".log (ArduPilot DataFlash)."),
    output: Path = Option(..., "-o", "--output", help="Output .mcap file."),
    utc: bool = Option(False, "--utc", help="ULog: shift MCAP log_time to UTC via GPS time."),
    system: int | None = Option(
        None, "--system", help="tlog: the MAVLink system id read as the vehicle (default: the "
        "lowest system id whose HEARTBEAT names an autopilot)."),
    quiet: bool = Option(False, "--quiet", "-q", help="No progress bar."),
) -> None:
    """Convert a flight log to MCAP (ros2msg schemas, CDR) losing nothing."""
    from flatuav.outputs import atomic_output, printable

    from .reader import log_kind

    if system is not None:
        from flatuav import validate

        validate.integer(system, "--system", 1, 255, "MAVLink system id")
    if not log.exists():
        raise InputError(f"{printable(log)}: file not found")
    if log.is_dir():
        raise InputError(f"{printable(log)}: is a directory, expected a log file")
    kind = log_kind(log)
    if system is not None and kind != "tlog":
        from .reader import open_log

        open_log(log, system)  # one vehicle's own log: --system must be its own id
    # the MCAP is written under a temporary name and renamed onto -o only when complete: an
    # error or an interrupt leaves no partial MCAP (and an earlier file of that name intact)
    with atomic_output(output, inputs=[log], what="-o") as tmp, \
            _progress(log, shown=not quiet) as progress:
        if kind == "tlog":
            from .tlog import convert_tlog

            report = convert_tlog(log, tmp, progress=progress, system=system)
        elif kind == "dataflash":
            from .dataflash import convert_dataflash

            report = convert_dataflash(log, tmp, progress=progress)
        else:
            from .ulog_to_mcap import convert_ulog

            report = convert_ulog(log, tmp, utc=utc, progress=progress)
    report.source, report.output = Path(printable(log)), Path(printable(output))
    for line in report.lines():
        print(line)
    print(f"wrote {printable(output)} ({output.stat().st_size / 1e6:.2f} MB) in "
          f"{report.seconds:.2f} s")


#: Logs smaller than this convert in about a second: no progress bar (and no rich to import).
BAR_FROM_BYTES = 16 << 20


@contextlib.contextmanager
def _progress(log: Path, shown: bool):
    """``progress(done, total)`` for the conversion: a bar on a terminal's stderr for a log of
    :data:`BAR_FROM_BYTES` or more, else nothing (rich's import is a quarter of a small log's
    whole conversion)."""
    if not (shown and sys.stderr.isatty() and log.stat().st_size >= BAR_FROM_BYTES):
        yield lambda _done, _total: None
        return
    from rich.progress import BarColumn, TextColumn, TimeElapsedColumn

    from flatuav.console import progress_bar, stderr_console
    from flatuav.outputs import printable

    with progress_bar(TextColumn("[bold]converting[/] {task.description}"), BarColumn(),
                      TimeElapsedColumn(), console=stderr_console(), transient=True) as bar:
        task = bar.add_task(printable(log.name), total=1)

        def progress(done: int, total: int) -> None:
            bar.update(task, completed=done, total=max(total, 1))

        yield progress


def register(app: App) -> None:
    """Add ``convert`` to the ``flatuav`` app."""
    app.command("convert")(convert)
