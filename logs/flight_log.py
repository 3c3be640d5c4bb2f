"""The log-facing contract: :class:`FlightLog`, one interface over ULog, MCAP, tlog and DataFlash files.
Frames are PX4's: NED world, FRD body, quaternions w, x, y, z; ``time_s`` = µs since PX4 boot / 1e6.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple, TypeVar

from flatuav.errors import InputError

if TYPE_CHECKING:  # numpy and pandas load when data is asked for: opening the package stays light
    import numpy as np
    import pandas as pd

__all__ = ["FlightLog", "LogMessage", "MavlinkSource", "ParameterChange", "TopicColumns", "TopicInfo",
           "fields_with_timestamp", "rate_hz"]


@dataclass(frozen=True)
class TopicInfo:
    """A topic instance in a log: uORB name, instance, message count and mean rate (Hz)."""

    name: str
    instance: int
    count: int
    rate_hz: float
    schema: str = ""
    source_topic: str = ""


@dataclass(frozen=True)
class TopicColumns:
    """One topic instance as numpy arrays, without pandas (see :meth:`FlightLog.columns`).

    Attributes
    ----------
    time_s:
        Seconds since boot of each row (``timestamp`` µs / 1e6; the row number when the topic
        has no ``timestamp``), float64.
    fields:
        ``{pyulog-flat field name: array}`` in the topic's field order, ``timestamp`` included.

    ``name in columns``, ``columns[name]``, ``len(columns)`` and :attr:`names` work as on the
    DataFrame :meth:`FlightLog.frame` returns.
    """

    time_s: np.ndarray
    fields: dict[str, np.ndarray]

    def __contains__(self, name: object) -> bool:
        return name in self.fields

    def __getitem__(self, name: str) -> np.ndarray:
        return self.fields[name]

    def __len__(self) -> int:
        return len(self.time_s)

    @property
    def names(self) -> list[str]:
        """The field names, in order."""
        return list(self.fields)

    def stack(self, names: list[str]) -> np.ndarray:
        """Fields ``names`` side by side as an (N, len(names)) float64 array."""
        import numpy as np

        return np.column_stack([np.asarray(self.fields[n], dtype=np.float64) for n in names]
                               ) if names else np.zeros((len(self), 0))


def fields_with_timestamp(columns: dict[str, np.ndarray], fields: list[str]) -> dict[str, np.ndarray]:
    """``columns`` cut to ``timestamp`` (when it has one) and ``fields``, in that order: what
    :meth:`FlightLog.frame` and :meth:`FlightLog.columns` keep of a topic for their ``fields``
    (each of which the caller has checked is there)."""
    keep = ["timestamp", *[f for f in fields if f != "timestamp"]]
    return {k: columns[k] for k in keep if k in columns}


class LogMessage(NamedTuple):
    """A logged text message: time (s since boot), level name (``WARNING``), tag (-1: untagged)."""

    time_s: float
    level: str
    tag: int
    text: str


class ParameterChange(NamedTuple):
    """A parameter changed during the log: time (s since boot), name, new value."""

    time_s: float
    name: str
    value: float | int


#: MAV_TYPEs that are never the vehicle (MAVLink common.xml MAV_TYPE): antenna tracker, ground
#: station, companion computer, gimbal, ADS-B, camera, charging station, FLARM, servo, Open Drone ID,
#: battery, parachute, log, OSD, IMU, GPS, winch, illuminator, gripper.
NOT_VEHICLE_TYPES = frozenset({5, 6, 18, 26, 27, 30, 31, 32, 33, 34, 36, 37, 38, 39, 40, 41, 42, 44, 48})


@dataclass(frozen=True)
class MavlinkSource:
    """One MAVLink sender (system id, component id) in a log, and what its HEARTBEAT says it is.

    ``mav_autopilot`` / ``mav_type`` are the HEARTBEAT's ``autopilot`` and ``type`` (its most frequent
    pair), None when the source sent no HEARTBEAT. A DataFlash log has one source: the vehicle that
    wrote it (its ``SYSID_THISMAV``, component 1).
    """

    system: int
    component: int
    messages: int
    heartbeats: int = 0
    mav_autopilot: int | None = None
    mav_type: int | None = None

    @property
    def is_vehicle(self) -> bool:
        """Its HEARTBEAT names a real autopilot (not MAV_AUTOPILOT_INVALID) and a vehicle type."""
        return (self.mav_autopilot is not None and self.mav_autopilot != 8
                and self.mav_type not in NOT_VEHICLE_TYPES)

    @property
    def label(self) -> str:
        """``system.component``, e.g. ``255.190``."""
        return f"{self.system}.{self.component}"

    @property
    def what(self) -> str:
        """``ArduPilot quadrotor``, ``ground station (gcs)``, ``telemetry radio (no HEARTBEAT)``."""
        from .flight_modes import autopilot_name, enum_name, vehicle_type_name

        if self.mav_type is None:
            return f"{enum_name('MAV_COMPONENT', self.component, 'MAV_COMP_ID_')} (no HEARTBEAT)"
        kind = vehicle_type_name(self.mav_type)
        if self.is_vehicle:
            return f"{autopilot_name(self.mav_autopilot)} {kind}"
        return kind if self.mav_autopilot == 8 else f"{kind} ({autopilot_name(self.mav_autopilot)})"


@dataclass
class FlightLog:
    """Common interface of every log format (see :func:`flatuav.logs.open_log`).

    Reading is lazy: opening indexes the file; :meth:`frame` decodes only that topic.

    Attributes
    ----------
    path:
        The file.
    format:
        ``"ulog"``, ``"mcap"``, ``"tlog"`` or ``"dataflash"``.
    topics:
        Topic instances, sorted by (name, instance).
    parameters:
        Parameter values at the start of the log (name -> int or float).
    changed_parameters:
        Parameter changes during the log, in time order (see :attr:`parameter_changes`).
    logged_messages:
        Logged text messages, in time order (see :attr:`messages`).
    info:
        Vehicle/system info (``sys_name``, ``ver_hw``, ``ver_sw_release`` ...).
    problems:
        What was skipped while reading, as text (empty for a clean log).
    duration_s:
        First to last message time over all topics (s), from the index.
    sources:
        MAVLink senders in a tlog (and the one vehicle of a DataFlash log), by (system, component).
    vehicle:
        The source read as the vehicle (its messages feed the uORB topics), None for a ULog.
    vehicle_choice:
        One sentence: which vehicle was read and why (``--system``, the lowest of several, ...).
    recording:
        State of a log a streaming recorder wrote (``flatuav sim`` / ``hil``; see
        :data:`flatuav.logs.conventions.META_RECORDING`): ``""`` for other logs,
        ``"complete (<stop reason>)"``, or ``"incomplete recording (...)"`` when the recorder
        died before closing the file (its flushed messages are all there).

    Notes
    -----
    Topics are uORB name + instance, read as DataFrames indexed by ``time_s`` (µs since PX4 boot / 1e6).
    """

    path: Path
    format: str
    topics: list[TopicInfo] = field(default_factory=list)
    parameters: dict[str, float | int] = field(default_factory=dict)
    changed_parameters: list[ParameterChange] = field(default_factory=list)
    logged_messages: list[LogMessage] = field(default_factory=list)
    info: dict[str, object] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)
    duration_s: float = 0.0
    recording: str = ""
    sources: list[MavlinkSource] = field(default_factory=list)
    vehicle: MavlinkSource | None = None
    vehicle_choice: str = ""

    @property
    def incomplete(self) -> bool:
        """True for a streamed recording whose writer never closed it (see :attr:`recording`)."""
        return self.recording.startswith("incomplete")

    @property
    def parameter_changes(self) -> pd.DataFrame:
        """DataFrame ``time_s, name, value`` of :attr:`changed_parameters`."""
        import numpy as np
        import pandas as pd

        rows = self.changed_parameters
        if not rows:
            return pd.DataFrame({"time_s": pd.Series(dtype=float), "name": pd.Series(dtype=object),
                                 "value": pd.Series(dtype=float)})
        return pd.DataFrame({"time_s": np.array([r.time_s for r in rows], dtype=float),
                             "name": [r.name for r in rows], "value": [r.value for r in rows]})

    @property
    def messages(self) -> pd.DataFrame:
        """DataFrame ``time_s, level, tag, text`` of :attr:`logged_messages`."""
        import numpy as np
        import pandas as pd

        rows = self.logged_messages
        if not rows:
            return pd.DataFrame({"time_s": pd.Series(dtype=float), "level": pd.Series(dtype=object),
                                 "tag": pd.Series(dtype=int), "text": pd.Series(dtype=object)})
        return pd.DataFrame({"time_s": np.array([r.time_s for r in rows], dtype=float),
                             "level": [r.level for r in rows],
                             "tag": np.array([r.tag for r in rows], dtype=int),
                             "text": [r.text for r in rows]})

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
        import numpy as np
        import pandas as pd

        columns = self._checked_columns(topic, instance, fields)
        frame = pd.DataFrame(columns, copy=False)
        if "timestamp" in columns:
            frame.index = pd.Index(np.asarray(columns["timestamp"], dtype=np.float64) / 1e6,
                                   name="time_s")
        return frame

    def columns(self, topic: str, instance: int = 0,
                fields: list[str] | None = None) -> TopicColumns:
        """One topic instance as numpy arrays (what :meth:`frame` holds, without pandas).

        Parameters
        ----------
        topic:
            uORB name, e.g. ``vehicle_attitude``.
        instance:
            Multi-instance index.
        fields:
            Fields to keep (pyulog-flat names); default all. ``timestamp`` is always kept.

        Returns
        -------
        TopicColumns
            ``time_s`` (s since boot) and the fields.

        Raises
        ------
        InputError
            If the log has no such topic instance or field.
        """
        import numpy as np

        columns = self._checked_columns(topic, instance, fields)
        if "timestamp" in columns:
            time_s = np.asarray(columns["timestamp"], dtype=np.float64) / 1e6
        else:
            rows = len(next(iter(columns.values()))) if columns else 0
            time_s = np.arange(rows, dtype=np.float64)
        return TopicColumns(time_s, columns)

    def _checked_columns(self, topic: str, instance: int,
                         fields: list[str] | None) -> dict[str, np.ndarray]:
        """:meth:`_columns` of a topic instance the log has, cut to ``fields`` (InputError)."""
        if not self.has(topic, instance):
            have = sorted({t.name for t in self.topics})
            raise InputError(f"{self.path}: no topic {topic!r} instance {instance} "
                             f"(topics: {', '.join(have[:12])}{' ...' if len(have) > 12 else ''})")
        columns = self._columns(topic, instance)
        if fields is not None:
            missing = [f for f in fields if f not in columns]
            if missing:
                raise InputError(f"{self.path}: topic {topic!r} has no field(s) {missing}")
            columns = fields_with_timestamp(columns, fields)
        return columns

    def _columns(self, topic: str, instance: int) -> dict[str, np.ndarray]:
        """``{pyulog-flat field: array}`` of one topic instance (each format implements it)."""
        raise NotImplementedError


Parsed = TypeVar("Parsed")


def cached_parse(cache: dict[tuple[str, int, int], Parsed], path: str | Path,
                 parse: Callable[[Path], Parsed], keep: int) -> Parsed:
    """``parse(path)``, kept in ``cache`` per path, size and mtime (at most ``keep`` files: the
    report, the replay and ``frame`` calls of one command open one log several times)."""
    path = Path(path)
    stat = path.stat()
    key = (str(path.resolve()), stat.st_size, stat.st_mtime_ns)
    if key not in cache:
        if len(cache) >= keep:
            cache.clear()
        cache[key] = parse(path)
    return cache[key]


def rate_hz(count: int, first_us: float, last_us: float) -> float:
    """Mean rate of ``count`` messages between two timestamps (µs); 0 when undefined."""
    span = (last_us - first_us) / 1e6
    return float((count - 1) / span) if count > 1 and span > 0 else 0.0


def bounded_text(text: str, limit: int = 160) -> str:
    """``text`` fit for one report line: non-printable characters as ``?``, cut at ``limit``
    characters with the full length said (damaged bytes are never dumped)."""
    printable = "".join(ch if ch.isprintable() else "?" for ch in str(text)[:limit + 1])
    return printable if len(text) <= limit else printable[:limit] + f"... ({len(text)} chars)"
