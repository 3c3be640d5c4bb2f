"""``flatuav info LOG``: summary of any flight log (topics, rates, vehicle, messages, damage)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

from flatuav.commandline import App, Argument, Option
from flatuav.text_table import render_table

if TYPE_CHECKING:
    from .flight_log import FlightLog

_INFO_KEYS = ("sys_name", "ver_hw", "ver_sw", "ver_sw_release", "sys_uuid", "sys_os_name",
              "sys_mcu", "time_ref_utc", "vehicle", "mav_sys_id", "firmware", "mav_type",
              "mav_autopilot",
              "mavlink_versions", "undecoded_mavlink_ids", "vehicle_boots")


def summary_text(log: FlightLog, max_topics: int = 500, max_problems: int = 50) -> str:
    """The summary as plain-text tables: overview, topics, last logged messages, problems.

    Cell texts are printed verbatim (a ``[topic]`` from the log is not markup). Times are seconds
    since the log's start; rates are messages per second over each topic's own span.
    """
    from flatuav.outputs import printable

    from .flight_log import bounded_text

    overview = [
        *((("recording", log.recording),) if log.recording else ()),
        ("duration", f"{log.duration_s:.2f} s"),
        ("topics", f"{len({t.name for t in log.topics})} "
                   f"({len(log.topics)} instances, {sum(t.count for t in log.topics)} messages)"),
        ("parameters", f"{len(log.parameters)} initial, {len(log.changed_parameters)} changes"),
        ("logged messages", str(len(log.logged_messages))),
        *((key, str(log.info[key])) for key in _INFO_KEYS if key in log.info
          and not (key in ("vehicle", "mav_sys_id") and log.vehicle_choice)),
        *((("vehicle", log.vehicle_choice.removeprefix("vehicle: ")),)
          if log.vehicle_choice else ()),
    ]
    parts = [render_table(overview, title=f"{printable(log.path.name)} ({log.format})")]
    if log.sources and log.format != "dataflash":
        parts.append(render_table([(str(s.system), str(s.component), s.what, str(s.messages),
                                    str(s.heartbeats), _role(log, s)) for s in log.sources],
                                  ("system", "component", "what (HEARTBEAT)", "messages",
                                   "heartbeats", "read as"),
                                  title="MAVLink senders", right_aligned=(0, 1, 3, 4)))
    topic_rows = [(t.name, str(t.instance), str(t.count), f"{t.rate_hz:.1f}", t.schema)
                  for t in log.topics[:max_topics]]
    if len(log.topics) > max_topics:
        topic_rows.append((f"... {len(log.topics) - max_topics} more", "", "", "", ""))
    parts.append(render_table(topic_rows, ("topic", "instance", "messages", "rate Hz", "schema"),
                              title="topics", right_aligned=(2, 3)))
    if log.logged_messages:
        parts.append(render_table([(f"{row.time_s:.3f}", bounded_text(str(row.level), 16),
                                    bounded_text(str(row.text)))
                                   for row in log.logged_messages[-10:]],
                                  ("time s", "level", "text"), title="logged messages (last 10)"))
    if log.problems:
        problem_rows = [(bounded_text(text, 300),) for text in log.problems[:max_problems]]
        if len(log.problems) > max_problems:
            problem_rows.append((f"... {len(log.problems) - max_problems} more",))
        parts.append(render_table(problem_rows, ("what (@offset [topic])",),
                                  title="skipped / damaged"))
    return "\n".join(parts)


def _role(log: FlightLog, source) -> str:
    if source == log.vehicle:
        return "the vehicle"
    prefix = f"sys{source.system}_comp{source.component}/<NAME> topics"
    if source.is_vehicle:
        return f"another vehicle (--system {source.system}): {prefix}"
    return prefix


def info(log: Path = Argument(..., help="Flight log: .ulg, .mcap, .tlog, DataFlash .bin or "
                              ".log."),
         system: Annotated[int | None, Option(
             "--system", help="tlog: the MAVLink system id read as the vehicle (default: the "
             "lowest system id whose HEARTBEAT names an autopilot).")] = None) -> None:
    """Print a summary of a flight log: vehicle, topics with rates, messages, damage."""
    from flatuav import validate

    from .reader import open_log

    if system is not None:
        validate.integer(system, "--system", 1, 255, "MAVLink system id")
    print(summary_text(open_log(log, system)), flush=True)


def register(app: App) -> None:
    """Add ``info`` to the ``flatuav`` app."""
    app.command("info")(info)
