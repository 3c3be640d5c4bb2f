"""One reader for every flight log: ``open_log(path) -> FlightLog``.

Whatever the source (PX4 ULog, MCAP converted by flatuav or recorded by ``ros2 bag record`` of
PX4's uXRCE-DDS topics, MCAP written by flatuav's simulators, MAVLink ``.tlog``), a
:class:`FlightLog` lists topics by their uORB name and instance and returns a topic as a pandas
DataFrame with pyulog-flat column names (``q[0]``, ``current.lat``), indexed by ``time_s``: the
message's ``timestamp`` field (µs since PX4 boot) / 1e6. Frames are PX4's: NED world, FRD body,
quaternions w, x, y, z.

Reading is lazy: opening indexes the file; :meth:`FlightLog.frame` decodes only that topic.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from flatuav.errors import InputError


@dataclass(frozen=True)
class TopicInfo:
    """A topic instance in a log: uORB name, instance, message count and mean rate (Hz)."""

    name: str
    instance: int
    count: int
    rate_hz: float
    schema: str = ""
    source_topic: str = ""


@dataclass
class FlightLog:
    """Common interface of every log format (see :func:`open_log`).

    Attributes
    ----------
    path:
        The file.
    format:
        ``"ulog"``, ``"mcap"`` or ``"tlog"``.
    topics:
        Topic instances, sorted by (name, instance).
    parameters:
        Parameter values at the start of the log (name -> int or float).
    parameter_changes:
        DataFrame ``time_s, name, value`` of parameter changes during the log.
    messages:
        DataFrame ``time_s, level, tag, text`` of logged text messages (level as a name such as
        ``WARNING``; ``tag`` -1 for untagged).
    info:
        Vehicle/system info (``sys_name``, ``ver_hw``, ``ver_sw_release`` ...).
    problems:
        What was skipped while reading, as text (empty for a clean log).
    duration_s:
        First to last message time over all topics (s), from the index.
    """

    path: Path
    format: str
    topics: list[TopicInfo] = field(default_factory=list)
    parameters: dict[str, float | int] = field(default_factory=dict)
    parameter_changes: pd.DataFrame = field(default_factory=lambda: _empty_changes())
    messages: pd.DataFrame = field(default_factory=lambda: _empty_messages())
    info: dict[str, object] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)
    duration_s: float = 0.0

    def has(self, topic: str, instance: int = 0) -> bool:
        """Whether the log has this topic instance."""
        return any(t.name == topic and t.instance == instance for t in self.topics)

    def instances(self, topic: str) -> list[int]:
        """Instances present of a topic."""
        return sorted(t.instance for t in self.topics if t.name == topic)

    def frame(self, topic: str, instance: int = 0, fields: list[str] | None = None) -> pd.DataFrame:
        """One topic instance as a DataFrame indexed by ``time_s`` (s since boot).

        Parameters
        ----------
        topic:
            uORB name, e.g. ``vehicle_attitude``.
        instance:
            Multi-instance index.
        fields:
            Columns to keep (pyulog-flat names); default all. ``timestamp`` is always kept.

        Raises
        ------
        InputError
            If the log has no such topic instance or field.
        """
        if not self.has(topic, instance):
            have = sorted({t.name for t in self.topics})
            raise InputError(f"{self.path}: no topic {topic!r} instance {instance} "
                             f"(topics: {', '.join(have[:12])}{' ...' if len(have) > 12 else ''})")
        columns = self._columns(topic, instance)
        if fields is not None:
            missing = [f for f in fields if f not in columns]
            if missing:
                raise InputError(f"{self.path}: topic {topic!r} has no field(s) {missing}")
            keep = ["timestamp", *[f for f in fields if f != "timestamp"]]
            columns = {k: columns[k] for k in keep if k in columns}
        return _to_frame(columns)

    def _columns(self, topic: str, instance: int) -> dict[str, np.ndarray]:
        raise NotImplementedError



def _empty_changes() -> pd.DataFrame:
    return pd.DataFrame({"time_s": pd.Series(dtype=float), "name": pd.Series(dtype=object),
                         "value": pd.Series(dtype=float)})


def _empty_messages() -> pd.DataFrame:
    return pd.DataFrame({"time_s": pd.Series(dtype=float), "level": pd.Series(dtype=object),
                         "tag": pd.Series(dtype=int), "text": pd.Series(dtype=object)})


def _to_frame(columns: dict[str, np.ndarray]) -> pd.DataFrame:
    frame = pd.DataFrame(columns, copy=False)
    if "timestamp" in columns:
        frame.index = pd.Index(np.asarray(columns["timestamp"], dtype=np.float64) / 1e6,
                               name="time_s")
    return frame


def rate_hz(count: int, first_us: float, last_us: float) -> float:
    """Mean rate of ``count`` messages between two timestamps (µs); 0 when undefined."""
    span = (last_us - first_us) / 1e6
    return float((count - 1) / span) if count > 1 and span > 0 else 0.0


def open_log(path: str | Path) -> FlightLog:
    """Open a ``.ulg``, ``.mcap`` or ``.tlog`` flight log (by content, then by suffix).

    Raises
    ------
    InputError
        Missing, empty or unrecognised file.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: file not found")
    if path.is_dir():
        raise InputError(f"{path}: is a directory, expected a log file")
    with path.open("rb") as handle:
        head = handle.read(8)
    if not head:
        raise InputError(f"{path}: empty file")
    if head.startswith(b"ULog"):
        from .ulog_log import UlogFlightLog

        return UlogFlightLog.open(path)
    if head.startswith(b"\x89MCAP"):
        from .mcap_log import McapFlightLog

        return McapFlightLog.open(path)
    suffix = path.suffix.lower()
    if suffix == ".tlog":
        from .tlog import TlogFlightLog

        return TlogFlightLog.open(path)
    if suffix in (".ulg", ".ulog"):
        raise InputError(f"{path}: not a ULog file (no 'ULog' magic in the 16-byte header)")
    if suffix == ".mcap":
        raise InputError(f"{path}: not an MCAP file (no MCAP magic)")
    raise InputError(f"{path}: unrecognised log format (expected .ulg, .mcap or .tlog)")
