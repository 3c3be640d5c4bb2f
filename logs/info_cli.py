"""``flatuav info LOG``: summary of any flight log (topics, rates, vehicle, messages, damage)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import typer

from .flight_log import FlightLog
from .reader import open_log

if TYPE_CHECKING:
    from rich.table import Table

_INFO_KEYS = ("sys_name", "ver_hw", "ver_sw", "ver_sw_release", "sys_uuid", "sys_os_name",
              "sys_mcu", "time_ref_utc", "mav_type", "mav_autopilot")


def summary_tables(log: FlightLog, max_topics: int = 500) -> list[Table]:
    """Rich tables: overview, topics, last logged messages, problems."""
    from rich.table import Table
    from rich.text import Text

    from flatuav.outputs import printable

    overview = Table(title=f"{printable(log.path.name)} ({log.format})", show_header=False)
    if log.recording:
        overview.add_row("recording", Text(log.recording))
    overview.add_row("duration", f"{log.duration_s:.2f} s")
    overview.add_row("topics", f"{len({t.name for t in log.topics})} "
                     f"({len(log.topics)} instances, {sum(t.count for t in log.topics)} messages)")
    overview.add_row("parameters", f"{len(log.parameters)} initial, "
                     f"{len(log.changed_parameters)} changes")
    overview.add_row("logged messages", str(len(log.logged_messages)))
    for key in _INFO_KEYS:
        if key in log.info:
            overview.add_row(key, str(log.info[key]))
    topics = Table(title="topics")
    for column in ("topic", "instance", "messages", "rate Hz", "schema"):
        topics.add_column(column, justify="right" if column in ("messages", "rate Hz") else "left")
    for topic in log.topics[:max_topics]:
        topics.add_row(topic.name, str(topic.instance), str(topic.count), f"{topic.rate_hz:.1f}",
                       topic.schema)
    tables = [overview, topics]
    if log.logged_messages:
        messages = Table(title="logged messages (last 10)")
        for column in ("time s", "level", "text"):
            messages.add_column(column)
        for row in log.logged_messages[-10:]:
            messages.add_row(f"{row.time_s:.3f}", Text(str(row.level)), Text(str(row.text)))
        tables.append(messages)
    if log.problems:
        problems = Table(title="skipped / damaged")
        problems.add_column(Text("what (@offset [topic])"))
        for text in log.problems[:50]:  # plain Text: "[topic]" is not Rich markup
            problems.add_row(Text(text))
        if len(log.problems) > 50:
            problems.add_row(f"... {len(log.problems) - 50} more")
        tables.append(problems)
    return tables


def info(log: Path = typer.Argument(..., help="Flight log: .ulg, .mcap or .tlog.")) -> None:
    """Print a summary of a flight log: vehicle, topics with rates, messages, damage."""
    from rich.console import Console

    flight = open_log(log)
    console = Console(highlight=False, soft_wrap=True)
    for table in summary_tables(flight):
        console.print(table)


def register(app: typer.Typer) -> None:
    """Add ``info`` to the ``flatuav`` app."""
    app.command("info")(info)
