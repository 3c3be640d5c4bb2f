"""``flatuav convert LOG -o OUT.mcap``: ULog or MAVLink tlog to MCAP, with a report of damage."""

from __future__ import annotations

from pathlib import Path

import typer

from flatuav.errors import InputError


def convert(
    log: Path = typer.Argument(..., help="Input log: .ulg (PX4 ULog) or .tlog (MAVLink)."),
    output: Path = typer.Option(..., "-o", "--output", help="Output .mcap file."),
    utc: bool = typer.Option(False, "--utc", help="ULog: shift MCAP log_time to UTC via GPS time."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
) -> None:
    """Convert a flight log to MCAP (px4_msgs ros2msg schemas, CDR) losing nothing."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    if not log.exists():
        raise InputError(f"{log}: file not found")
    if log.is_dir():
        raise InputError(f"{log}: is a directory, expected a log file")
    if output.resolve() == log.resolve():
        raise InputError(f"{output}: output would overwrite the input log")
    with log.open("rb") as handle:
        head = handle.read(8)
    console = Console(stderr=True, highlight=False)
    with Progress(TextColumn("[bold]converting[/] {task.description}"), BarColumn(),
                  TimeElapsedColumn(), console=console, disable=quiet, transient=True) as bar:
        task = bar.add_task(log.name, total=1)

        def progress(done: int, total: int) -> None:
            bar.update(task, completed=done, total=max(total, 1))

        if log.suffix.lower() == ".tlog" and not head.startswith(b"ULog"):
            from .tlog import convert_tlog

            report = convert_tlog(log, output, progress=progress)
        else:
            from .ulog_to_mcap import convert_ulog

            report = convert_ulog(log, output, utc=utc, progress=progress)
    out = Console(highlight=False, soft_wrap=True)
    for line in report.lines():
        out.print(line, markup=False)
    out.print(f"wrote {output} ({output.stat().st_size / 1e6:.2f} MB) in {report.seconds:.2f} s",
              markup=False)


def register(app: typer.Typer) -> None:
    """Add ``convert`` to the ``flatuav`` app."""
    app.command("convert")(convert)
