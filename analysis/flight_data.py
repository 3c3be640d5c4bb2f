"""The frames a report needs, taken from one :class:`flatuav.logs.FlightLog` (any source format).

Frames: PX4 local NED (m, m/s), attitude body FRD -> NED (q w-first, Euler ZYX rad), time s since boot.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from flatuav.frames import quaternion_to_euler

from .attitude import tilt_angle
from .phases import Phase, phases_from_status

if TYPE_CHECKING:
    from flatuav.logs import FlightLog

#: At most this many of the reader's "skipped bytes" problems become notes.
MAX_PROBLEM_NOTES = 8

_ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")

#: Log level names by syslog number (PX4 ``ulog_message_logging``: '0'..'7').
LEVEL_NAMES = {0: "EMERGENCY", 1: "ALERT", 2: "CRITICAL", 3: "ERROR", 4: "WARNING", 5: "NOTICE",
               6: "INFO", 7: "DEBUG"}  # fmt: skip


@dataclass
class LogMessage:
    """One PX4 logged (console) message."""

    t_s: float
    level: int
    text: str

    @property
    def level_name(self) -> str:
        """Syslog level name (ERROR, WARNING, INFO, ...)."""
        return LEVEL_NAMES.get(self.level, str(self.level))


@dataclass
class GroundTruth:
    """The plant's true state in a simulator's log (frames as :class:`FlightData`'s).

    Attributes
    ----------
    position:
        x y z [vx vy vz], local NED about ``local_origin``, m (m/s), indexed by s since boot.
    attitude:
        roll pitch yaw (rad, ZYX, body FRD -> NED), or None (then the log's attitude estimate).
    attitude_source:
        Which topic ``attitude`` is.
    arm_angle:
        arm_state.alpha_rad (rad), or None.
    local_origin:
        (lat deg, lon deg, alt m AMSL) of the truth's NED origin, if logged.
    source:
        The topics and the file, as the pages name them.
    """

    position: pd.DataFrame
    attitude: pd.DataFrame | None
    attitude_source: str
    arm_angle: pd.Series | None
    local_origin: tuple[float, float, float] | None
    source: str


@dataclass
class FlightData:
    """What the analysis reads from a log, in fixed column names (see the module docstring)."""

    source: str
    start_s: float = 0.0
    end_s: float = 0.0
    position: pd.DataFrame | None = None  # x y z vx vy vz (NED, m, m/s)
    attitude: pd.DataFrame | None = None  # roll pitch yaw tilt (rad)
    attitude_sp: pd.DataFrame | None = None  # roll pitch yaw (rad), from q_d or *_body
    position_sp: pd.DataFrame | None = None  # x y z (NED m) from trajectory_setpoint
    status: pd.DataFrame | None = None  # nav_state arming_state [flight_mode: autopilot's names]
    landed: pd.Series | None = None  # bool, vehicle_land_detected.landed
    altitude_amsl: pd.Series | None = None  # vehicle_global_position.alt, m
    local_origin: tuple[float, float, float] | None = None  # ref_lat deg, ref_lon deg, ref_alt m
    mission_reached: pd.Series | None = None  # mission_result.seq_reached (item index, -1 none)
    arm_angle: pd.Series | None = None  # arm_state.alpha_rad (rad, from body z towards body x)
    phases: list[Phase] = field(default_factory=list)
    info: dict[str, Any] = field(default_factory=dict)
    parameters: dict[str, Any] = field(default_factory=dict)
    default_parameters: dict[str, Any] | None = None
    changed_parameters: list[tuple[float, str, Any]] = field(default_factory=list)
    messages: list[LogMessage] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    #: The plant's ground truth, where the log is a simulator's (:func:`ground_truth`); its
    #: ``position`` *is* ``position`` when the log has no separate estimate.
    truth: GroundTruth | None = None
    vehicle_choice: str = ""  # a MAVLink log: which sender is the vehicle, and why

    @property
    def duration_s(self) -> float:
        """Span of the log, s."""
        return max(0.0, self.end_s - self.start_s)


def topic_names(log: FlightLog) -> set[str]:
    """Names of the topics the log lists."""
    return {topic.name for topic in log.topics}


def _frame(log: FlightLog, topic: str, fields: list[str] | None, names: set[str]) -> pd.DataFrame | None:
    """``log.frame(topic, 0, fields)``; the fields present if some are missing; None if absent."""
    if names and topic not in names:
        return None
    try:
        df = log.frame(topic, 0, fields=fields)
    except Exception:  # noqa: BLE001 - a reader error for one topic degrades, never aborts
        try:
            df = log.frame(topic, 0)
        except Exception:  # noqa: BLE001
            return None
    if df is None or len(df) == 0:
        return None
    df = df[~df.index.duplicated(keep="last")] if not df.index.is_monotonic_increasing else df
    return df.sort_index() if not df.index.is_monotonic_increasing else df


def _quaternion(df: pd.DataFrame, prefix: str) -> np.ndarray | None:
    cols = [f"{prefix}[{i}]" for i in range(4)]
    if not all(c in df for c in cols):
        return None
    return df[cols].to_numpy(dtype=float)


def extract_flight_data(log: FlightLog, source: str = "") -> FlightData:
    """Collect the analysis frames from a flight log (``flatuav.logs.open_log(path)``).

    Asks the reader for the few uORB topics the analysis uses and turns
    them into small pandas frames with fixed column names. A topic or field the log lacks leaves the
    corresponding attribute ``None`` and adds a line to :attr:`FlightData.notes`; nothing here raises
    for a missing topic.

    Frames: positions and velocities in PX4 local NED (m, m/s) relative to the estimator's origin;
    attitude quaternions w-first, body FRD → NED; Euler angles ZYX in rad. Every frame is indexed by
    time in seconds since boot, as the reader gives it.

    Parameters
    ----------
    log:
        Any format's :class:`flatuav.logs.FlightLog`.
    source:
        File name, used in notes.
    """
    names = topic_names(log)
    fd = FlightData(source=source)
    spans: list[tuple[float, float]] = []

    lpos = _frame(log, "vehicle_local_position", ["x", "y", "z", "vx", "vy", "vz", "ref_lat",
                                                   "ref_lon", "ref_alt", "xy_global"], names)
    if lpos is not None and all(c in lpos for c in ("x", "y", "z")):
        cols = [c for c in ("x", "y", "z", "vx", "vy", "vz") if c in lpos]
        fd.position = lpos[cols].astype(float)
        spans.append((float(lpos.index[0]), float(lpos.index[-1])))
        if all(c in lpos for c in ("ref_lat", "ref_lon", "ref_alt")):
            ref = lpos[["ref_lat", "ref_lon", "ref_alt"]].iloc[-1].to_numpy(dtype=float)
            if np.all(np.isfinite(ref)) and (ref[0] != 0 or ref[1] != 0):
                fd.local_origin = (float(ref[0]), float(ref[1]), float(ref[2]))
    else:
        fd.notes.append("no vehicle_local_position (x, y, z): position, speed and tracking unavailable")

    att = _frame(log, "vehicle_attitude", [f"q[{i}]" for i in range(4)], names)
    q = _quaternion(att, "q") if att is not None else None
    if q is not None:
        rpy = quaternion_to_euler(q)
        fd.attitude = pd.DataFrame({"roll": rpy[:, 0], "pitch": rpy[:, 1], "yaw": rpy[:, 2],
                                    "tilt": tilt_angle(q)}, index=att.index)
        spans.append((float(att.index[0]), float(att.index[-1])))
    else:
        fd.notes.append("no vehicle_attitude (q): attitude figure and verdicts unavailable"
                        + _why_no_attitude(log))

    sp = _frame(log, "vehicle_attitude_setpoint",
                [f"q_d[{i}]" for i in range(4)] + ["roll_body", "pitch_body", "yaw_body"], names)
    if sp is not None:
        qd = _quaternion(sp, "q_d")
        if qd is not None and np.any(np.abs(qd).sum(axis=1) > 0):
            rpy = quaternion_to_euler(qd)
            fd.attitude_sp = pd.DataFrame(rpy, index=sp.index, columns=["roll", "pitch", "yaw"])
        elif all(c in sp for c in ("roll_body", "pitch_body", "yaw_body")):
            fd.attitude_sp = sp[["roll_body", "pitch_body", "yaw_body"]].astype(float)
            fd.attitude_sp.columns = ["roll", "pitch", "yaw"]
    if fd.attitude_sp is None:
        fd.notes.append("no vehicle_attitude_setpoint: attitude setpoints not drawn")

    tsp = _frame(log, "trajectory_setpoint", [f"position[{i}]" for i in range(3)], names)
    if tsp is not None and all(f"position[{i}]" in tsp for i in range(3)):
        fd.position_sp = tsp[[f"position[{i}]" for i in range(3)]].astype(float)
        fd.position_sp.columns = ["x", "y", "z"]
    else:
        lsp = _frame(log, "vehicle_local_position_setpoint", ["x", "y", "z"], names)
        if lsp is not None and all(c in lsp for c in ("x", "y", "z")):
            fd.position_sp = lsp[["x", "y", "z"]].astype(float)

    status = _frame(log, "vehicle_status", ["nav_state", "arming_state", "flight_mode"], names)
    if status is not None and "nav_state" in status:
        fd.status = status[[c for c in ("nav_state", "arming_state", "flight_mode") if c in status]]
        spans.append((float(status.index[0]), float(status.index[-1])))
    else:
        fd.notes.append("no vehicle_status: flight phases not shaded, manoeuvre start not detected")

    land = _frame(log, "vehicle_land_detected", ["landed"], names)
    if land is not None and "landed" in land:
        fd.landed = land["landed"].astype(bool)
    mres = _frame(log, "mission_result", ["seq_reached"], names)
    if mres is not None and "seq_reached" in mres:
        fd.mission_reached = mres["seq_reached"].astype(int)
    arm = _frame(log, "arm_state", ["alpha_rad"], names)
    if arm is not None and "alpha_rad" in arm:
        fd.arm_angle = arm["alpha_rad"].astype(float)
    gpos = _frame(log, "vehicle_global_position", ["alt"], names)
    if gpos is not None and "alt" in gpos:
        fd.altitude_amsl = gpos["alt"].astype(float)

    fd.info = dict(getattr(log, "info", {}) or {})
    fd.truth = ground_truth(log, names, fd, source)
    if fd.truth is not None and fd.position is None:  # a simulator's log of the plant alone
        truth = fd.truth
        fd.position, fd.local_origin = truth.position, truth.local_origin
        fd.notes = [n for n in fd.notes if not n.startswith("no vehicle_local_position")]
        fd.notes.append(f"no vehicle_local_position: positions are the plant's ground truth "
                        f"({truth.source})")
        spans.append((float(truth.position.index[0]), float(truth.position.index[-1])))
        if fd.attitude is None and truth.attitude is not None:
            fd.attitude = truth.attitude
            fd.notes = [n for n in fd.notes if not n.startswith("no vehicle_attitude (q)")]
    if spans:
        fd.start_s = min(s for s, _ in spans)
        fd.end_s = max(e for _, e in spans)
    fd.phases = phases_from_status(fd.status, fd.end_s if spans else None)
    fd.parameters = _as_dict(getattr(log, "parameters", {}))
    defaults = default_parameters(log)
    fd.default_parameters = _as_dict(defaults) if defaults else None
    fd.changed_parameters = parameter_changes(log)
    fd.messages = normalise_messages(getattr(log, "messages", []))
    fd.vehicle_choice = getattr(log, "vehicle_choice", "")  # which MAVLink sender, and why
    if getattr(log, "incomplete", False):  # a recorder killed or interrupted: say so first
        fd.notes.insert(0, f"reader: {log.recording}")
    problems = [str(p) for p in getattr(log, "problems", []) or []]
    for text in problems[:MAX_PROBLEM_NOTES]:
        fd.notes.append(f"reader: {text}")
    if len(problems) > MAX_PROBLEM_NOTES:
        fd.notes.append(f"reader: ... and {len(problems) - MAX_PROBLEM_NOTES} more problems")
    return fd


#: ``info`` of the built-in vehicle's MCAP (:mod:`flatuav.hil.vehicle.recorder`): it flies on its
#: plant's true state (no estimator), so its vehicle_local_position is the ground truth.
BUILTIN_VEHICLE_INFO = {"sys_name": "flatuav", "sys_autostart": "builtin"}


def is_builtin_vehicle_log(info: dict[str, Any]) -> bool:
    """True for a recording of the built-in vehicle (``flatuav sim``, ``flatuav demo``)."""
    return all(str(info.get(k)) == v for k, v in BUILTIN_VEHICLE_INFO.items())


def ground_truth(log: FlightLog, names: set[str], fd: FlightData, source: str = ""
                 ) -> GroundTruth | None:
    """The plant's ground truth in ``log``, or None when the log has only an estimate.

    Two kinds of log carry it: one with ``vehicle_local_position_groundtruth`` (PX4 SITL's ULog,
    where v1.14 logs it at 50 Hz and the attitude's at 125 Hz, from ``flatuav hil``'s
    HIL_STATE_QUATERNION; ``flatuav hil``'s own MCAP, at every lockstep step, with the plant's
    ``arm_state``), with ``vehicle_attitude_groundtruth`` and ``arm_state`` where logged; and
    the built-in vehicle's own recording, whose ``vehicle_local_position``/``vehicle_attitude``
    are its plant's state (``fd`` must already hold them).
    """
    where = f" in {source}" if source else ""
    gt = _frame(log, "vehicle_local_position_groundtruth",
                ["x", "y", "z", "vx", "vy", "vz", "ref_lat", "ref_lon", "ref_alt"], names)
    if gt is not None and all(c in gt for c in ("x", "y", "z")):
        cols = [c for c in ("x", "y", "z", "vx", "vy", "vz") if c in gt]
        position = gt[cols].astype(float)
        origin = None
        if all(c in gt for c in ("ref_lat", "ref_lon", "ref_alt")):
            ref = gt[["ref_lat", "ref_lon", "ref_alt"]].iloc[-1].to_numpy(dtype=float)
            if np.all(np.isfinite(ref)) and (ref[0] != 0 or ref[1] != 0):
                origin = (float(ref[0]), float(ref[1]), float(ref[2]))
        att = _frame(log, "vehicle_attitude_groundtruth", [f"q[{i}]" for i in range(4)], names)
        q = _quaternion(att, "q") if att is not None else None
        attitude, att_source = None, "vehicle_attitude (the estimate: no attitude ground truth)"
        if q is not None:
            rpy = quaternion_to_euler(q)
            attitude = pd.DataFrame({"roll": rpy[:, 0], "pitch": rpy[:, 1], "yaw": rpy[:, 2],
                                     "tilt": tilt_angle(q)}, index=att.index)
            att_source = "vehicle_attitude_groundtruth"
        elif fd.attitude is not None:
            attitude = fd.attitude
        topics = ["vehicle_local_position_groundtruth"] + (
            ["vehicle_attitude_groundtruth"] if q is not None else []) + (
            ["arm_state"] if fd.arm_angle is not None else [])
        return GroundTruth(position, attitude, att_source, fd.arm_angle, origin,
                           ", ".join(topics) + where)
    if is_builtin_vehicle_log(fd.info) and fd.position is not None:
        topics = ["vehicle_local_position", "vehicle_attitude"] + (
            ["arm_state"] if fd.arm_angle is not None else [])
        return GroundTruth(fd.position, fd.attitude, "vehicle_attitude (the plant's state)",
                           fd.arm_angle, fd.local_origin,
                           ", ".join(topics) + where + " (the built-in vehicle logs its plant's "
                           "state: it flies without an estimator)")
    return None


def _why_no_attitude(log: FlightLog) -> str:
    """``"; <reason>"`` when the reader knows why the log has no attitude (ArduPilot's LOG_BITMASK)."""
    if (getattr(log, "info", {}) or {}).get("sys_name") != "ArduPilot":
        return ""
    from flatuav.logs.dataflash_topics import attitude_not_logged

    reason = attitude_not_logged(getattr(log, "parameters", {}) or {})
    return f"; {reason}" if reason else ""


def default_parameters(log: FlightLog) -> dict[str, Any] | None:
    """Firmware default values logged in the file (ULog 'Q' messages, system defaults), if any.

    ``log.default_parameters`` when the reader has it; for a ULog the pyulog object the reader
    keeps (``log.ulog_file.ulog``). PX4 logs defaults only for parameters whose default differs
    from the value in use, so every entry is a changed parameter.
    """
    defaults = getattr(log, "default_parameters", None)
    if defaults:
        return dict(defaults)
    ulog = getattr(getattr(log, "ulog_file", None), "ulog", None)
    if ulog is not None and hasattr(ulog, "get_default_parameters"):
        return dict(ulog.get_default_parameters(0)) or None
    return None


def parameter_changes(log: FlightLog) -> list[tuple[float, str, Any]]:
    """(time s since boot, name, new value) of parameter changes during the log."""
    changes = getattr(log, "parameter_changes", None)
    if isinstance(changes, pd.DataFrame) and {"time_s", "name", "value"} <= set(changes.columns):
        return [(float(t), str(n), v) for t, n, v in
                zip(changes["time_s"], changes["name"], changes["value"], strict=True)]
    return [(float(t) / 1e6, str(n), v) for t, n, v in getattr(log, "changed_parameters", []) or []]


def _as_dict(params: Any) -> dict[str, Any]:
    if params is None:
        return {}
    if isinstance(params, dict):
        return dict(params)
    if isinstance(params, pd.DataFrame) and {"name", "value"} <= set(params.columns):
        return dict(zip(params["name"], params["value"], strict=True))
    try:
        return dict(params)
    except (TypeError, ValueError):
        return {}


def _level_number(level: Any) -> int:
    if isinstance(level, int | np.integer):
        return int(level) & 0x7 if int(level) >= ord("0") else int(level)
    text = str(level).strip().upper()
    if len(text) == 1 and text.isdigit():
        return int(text)
    for number, name in LEVEL_NAMES.items():
        if text.startswith(name[:4]):
            return number
    return 6


def normalise_messages(raw: Any) -> list[LogMessage]:
    """Turn the reader's logged messages into :class:`LogMessage` (ANSI colour codes removed).

    Accepts the reader's DataFrame (``time_s`` in s, ``level`` name, ``text``), or a list of
    objects, dicts or (t, level, text) tuples with t in µs (pyulog's ``timestamp``).
    """
    out: list[LogMessage] = []
    if raw is None:
        return out
    rows: list[tuple[Any, Any, Any]] = []
    if isinstance(raw, pd.DataFrame):
        text_col = next((c for c in ("message", "text", "msg") if c in raw), None)
        level_col = next((c for c in ("level", "log_level", "severity") if c in raw), None)
        if text_col is None:
            return out
        if "time_s" in raw or "t_s" in raw:
            times = raw["time_s" if "time_s" in raw else "t_s"].to_numpy(float)
        elif "timestamp" in raw:
            times = raw["timestamp"].to_numpy(float) / 1e6
        else:
            times = raw.index.to_numpy(float)
        levels = raw[level_col] if level_col else [6] * len(raw)
        for t, level, text in zip(times, levels, raw[text_col], strict=True):
            out.append(LogMessage(float(t), _level_number(level), _ANSI.sub("", str(text)).strip()))
        return out
    else:
        for m in raw:
            if isinstance(m, dict):
                rows.append((m.get("t_s", m.get("timestamp", 0)), m.get("level", 6),
                             m.get("message", m.get("text", ""))))
            elif isinstance(m, tuple | list) and len(m) >= 3:
                rows.append((m[0], m[1], m[2]))
            else:
                t = getattr(m, "t_s", getattr(m, "timestamp", 0))
                level = getattr(m, "level", getattr(m, "log_level", 6))
                text = getattr(m, "message", getattr(m, "text", str(m)))
                rows.append((t, level, text))
    for t, level, text in rows:
        t = float(t) if t is not None else 0.0
        out.append(LogMessage(t / 1e6, _level_number(level),
                              _ANSI.sub("", str(text)).strip()))
    return out
