"""MAVLink telemetry logs (``.tlog``): parse with pymavlink, convert to MCAP, read as a FlightLog.

Frames NED / FRD as MAVLink's ``LOCAL_POSITION_NED`` and ``ATTITUDE_QUATERNION`` (q1..q4 = w, x, y, z).
"""

from __future__ import annotations

import math
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path

import numpy as np
from mcap_ros2._dynamic import serialize_dynamic
from pymavlink import mavutil

from flatuav.errors import InputError

from . import conventions as cv
from .flight_log import FlightLog, LogMessage, TopicInfo, rate_hz
from .mcap_writer import LogWriter
from .px4_topics import camel_case
from .ulog_file import Problem
from .ulog_to_mcap import ConversionReport

MAVLINK_PACKAGE = "mavlink_msgs"


def _ros_type(mav_type: str) -> str:
    return {"uint8_t_mavlink_version": "uint8_t", "array": "uint8_t"}.get(mav_type, mav_type)


class TlogData:
    """All messages of a tlog grouped by type: ``{name: (tlog_time_us list, message list)}``."""

    def __init__(self, path: Path) -> None:
        self.path = path
        size = path.stat().st_size
        if size == 0:
            raise InputError(f"{path}: empty file, expected a MAVLink .tlog")
        self.by_type: dict[str, tuple[list[int], list]] = defaultdict(lambda: ([], []))
        self.raw: list[tuple[int, bytes]] = []
        self.bad = 0
        self.first_bad_time = None
        consumed = 0  # bytes of whole records: 8-byte timestamp + the packet
        try:
            connection = mavutil.mavlink_connection(str(path), dialect="development",
                                                    robust_parsing=True)
        except Exception as exc:  # noqa: BLE001 - pymavlink raises many types
            raise InputError(f"{path}: cannot open as a MAVLink tlog ({exc})") from None
        try:
            while True:
                message = connection.recv_msg()
                if message is None:
                    break
                stamp = int(round(message._timestamp * 1e6))
                kind = message.get_type()
                buffer = bytes(message.get_msgbuf() or b"")
                consumed += 8 + len(buffer)
                if kind == "BAD_DATA":
                    self.bad += 1
                    self.first_bad_time = self.first_bad_time or stamp
                    continue
                self.raw.append((stamp, buffer))
                if kind.startswith("UNKNOWN_"):
                    continue
                times, messages = self.by_type[kind]
                times.append(stamp)
                messages.append(message)
        finally:
            connection.close()
        if not self.raw:
            raise InputError(f"{path}: no MAVLink messages found (not a .tlog?)")
        #: bytes after the last whole record (a tlog cut short: its writer died mid-packet)
        self.trailing = size - consumed if size > consumed and not self.bad else 0
        self.trailing_at = consumed
        self.boot_offset_us = self._boot_offset()

    def _boot_offset(self) -> int:
        offsets = []
        for times, messages in self.by_type.values():
            first = messages[0]
            if hasattr(first, "time_boot_ms"):
                offsets += [t - m.time_boot_ms * 1000 for t, m in zip(times, messages, strict=True)]
        return int(np.median(offsets)) if offsets else int(self.raw[0][0])

    def boot_timestamps(self, kind: str) -> np.ndarray:
        """µs since boot of every message of a type (see module docstring)."""
        times, messages = self.by_type[kind]
        first = messages[0]
        if hasattr(first, "time_boot_ms"):
            return np.array([m.time_boot_ms for m in messages], dtype=np.uint64) * np.uint64(1000)
        if hasattr(first, "time_usec") and 0 < first.time_usec < 10**12:
            return np.array([m.time_usec for m in messages], dtype=np.uint64)
        return np.maximum(np.array(times, dtype=np.int64) - self.boot_offset_us, 0).astype(
            np.uint64)

    def fields(self, kind: str) -> list[tuple[str, int, str]]:
        """ULog-style field list of a MAVLink type (char arrays as ``string``)."""
        cls = type(self.by_type[kind][1][0])
        out = [("uint64_t", 0, "timestamp")]
        # pymavlink: fieldtypes follow fieldnames, array_lengths follow ordered_fieldnames
        lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
        for name, mav_type in zip(cls.fieldnames, cls.fieldtypes, strict=True):
            length = lengths[name]
            if name == "timestamp":
                name = "timestamp_mavlink"
            if mav_type == "char":
                out.append(("string", 0, name))
            else:
                out.append((_ros_type(mav_type), int(length), name))
        return out

    def columns(self, kind: str) -> dict[str, np.ndarray]:
        """pyulog-flat columns of one message type (char arrays as object strings)."""
        messages = self.by_type[kind][1]
        out: dict[str, np.ndarray] = {"timestamp": self.boot_timestamps(kind)}
        for ulog_type, length, name in self.fields(kind)[1:]:
            source = "timestamp" if name == "timestamp_mavlink" else name
            values = [getattr(m, source) for m in messages]
            if ulog_type == "string":
                out[name] = np.array([v if isinstance(v, str) else str(v) for v in values],
                                     dtype=object)
            elif length:
                rows = [(list(v) + [0] * length)[:length] if isinstance(
                    v, (list, tuple, bytes, bytearray)) else [v] + [0] * (length - 1)
                    for v in values]
                array = np.array(rows, dtype=_NUMPY[ulog_type]).reshape(len(values), length)
                for index in range(length):
                    out[f"{name}[{index}]"] = array[:, index]
            else:
                out[name] = np.array(values, dtype=_NUMPY[ulog_type])
        return out


_NUMPY = {"int8_t": np.int8, "uint8_t": np.uint8, "int16_t": np.int16, "uint16_t": np.uint16,
          "int32_t": np.int32, "uint32_t": np.uint32, "int64_t": np.int64, "uint64_t": np.uint64,
          "float": np.float32, "double": np.float64, "bool": np.uint8}


_CACHE: dict[tuple[str, int, int], TlogData] = {}


def read_tlog(path: str | Path) -> TlogData:
    """Parse a tlog (cached per path, size and mtime: pymavlink takes ~0.1 ms per message)."""
    path = Path(path)
    stat = path.stat()
    key = (str(path.resolve()), stat.st_size, stat.st_mtime_ns)
    if key not in _CACHE:
        if len(_CACHE) > 4:
            _CACHE.clear()
        _CACHE[key] = TlogData(path)
    return _CACHE[key]


def convert_tlog(source: str | Path, output: str | Path,
                 progress: Callable[[int, int], None] | None = None) -> ConversionReport:
    """Convert a MAVLink tlog to MCAP (one channel per message type + raw packets).

    A tlog is the GCS byte stream with an 8-byte big-endian µs UTC timestamp before each packet;
    pymavlink's ``mavlogfile`` (``mavutil.mavlink_connection``) reads it. Each message type becomes an
    MCAP channel ``/mavlink/<NAME>`` with a ros2msg schema ``mavlink_msgs/msg/<Name>`` generated from
    pymavlink's field definitions (char arrays as ``string``), CDR-encoded, plus a field ``timestamp``:
    µs since the vehicle's boot, from the message's ``time_boot_ms``/``time_usec`` when it has one, else
    the tlog time minus the median (tlog time - boot time) offset of the messages that do. Every raw
    packet (including ones pymavlink cannot decode) is kept byte for byte on ``/mavlink/raw``
    (message encoding ``mavlink``, no schema). log_time = tlog UTC time (ns).

    The FlightLog lists the MAVLink message names as topics and derives uORB-named topics from them
    (:data:`UORB_FROM_MAVLINK`): frames NED / FRD as in MAVLink ``LOCAL_POSITION_NED`` and
    ``ATTITUDE_QUATERNION`` (q1..q4 = w, x, y, z).
    """
    started = time.perf_counter()
    source, output = Path(source), Path(output)
    data = read_tlog(source)
    report = ConversionReport(source, output)
    if data.bad:
        report.problems.append(Problem(0, "undecodable MAVLink bytes skipped by pymavlink",
                                       f"first at tlog time {data.first_bad_time} us", "",
                                       data.bad))
    kinds = sorted(data.by_type)
    with LogWriter(output, metadata={cv.META_TLOG: {
            "source": str(source), "boot_offset_us": str(data.boot_offset_us),
            "dialect": "development", "messages": str(len(data.raw))}}) as writer:
        for done, kind in enumerate(kinds):
            fields = data.fields(kind)
            schema = f"{MAVLINK_PACKAGE}/msg/{camel_case(kind.lower())}"
            handle = writer.topic(kind.lower(), fields, schema_name=schema, formats={},
                                  mcap_topic=f"{cv.MAVLINK_PREFIX}{kind}",
                                  channel_metadata={"mavlink.message": kind,
                                                    "px4.uorb_name": kind})
            columns = data.columns(kind)
            log_times = np.array(data.by_type[kind][0], dtype=np.uint64) * np.uint64(1000)
            if handle.dtype is not None:
                writer.write_batch(handle, columns, log_times)
            else:
                encode = _encoder(schema, writer, handle)
                rows = [dict(zip(columns, values, strict=True)) for values in zip(
                    *[_python(v) for v in columns.values()], strict=True)]
                writer.write_encoded(handle, [encode(_nest(r, fields)) for r in rows], log_times)
            report.messages += len(log_times)
            if progress:
                progress(done + 1, len(kinds))
        raw = writer.raw_topic(f"{cv.MAVLINK_PREFIX}raw", "mavlink")
        writer.write_encoded(raw, [b for _t, b in data.raw],
                             np.array([t for t, _b in data.raw], dtype=np.uint64) * np.uint64(1000))
        report.extra_messages = len(data.raw)
        report.topics = len(kinds)
    report.seconds = time.perf_counter() - started
    return report


def _python(values: np.ndarray) -> list:
    return values.tolist() if values.dtype != object else list(values)


def _nest(row: dict, fields: list[tuple[str, int, str]]) -> dict:
    out = {}
    for _type, length, name in fields:
        if length:
            out[name] = [row[f"{name}[{i}]"] for i in range(length)]
        else:
            out[name] = row[name]
    return out


def _encoder(schema: str, writer: LogWriter, handle) -> Callable[[dict], bytes]:
    text = next(s.data.decode() for s in writer._schemas.values() if s.name == schema)
    encoders = serialize_dynamic(schema, text)
    return encoders.get(schema) or encoders[schema.replace("/msg/", "/")]


# -- uORB-named views of MAVLink messages ------------------------------------------------------
def _attitude(c: dict) -> dict:
    return {"timestamp": c["timestamp"], **{f"q[{i}]": c[f"q{i + 1}"] for i in range(4)}}


def _local_position(c: dict) -> dict:
    return {"timestamp": c["timestamp"], **{k: c[k] for k in ("x", "y", "z", "vx", "vy", "vz")}}


def _attitude_setpoint(c: dict) -> dict:
    out = {"timestamp": c["timestamp"], **{f"q_d[{i}]": c[f"q[{i}]"] for i in range(4)}}
    out["thrust_body[2]"] = -c["thrust"]  # MAVLink thrust = |thrust_body|, up is -z in FRD
    return out


def _trajectory_setpoint(c: dict) -> dict:
    out = {"timestamp": c["timestamp"]}
    for target, source in (("position", ("x", "y", "z")), ("velocity", ("vx", "vy", "vz")),
                           ("acceleration", ("afx", "afy", "afz"))):
        for i, name in enumerate(source):
            out[f"{target}[{i}]"] = c[name]
    out["yaw"], out["yawspeed"] = c["yaw"], c["yaw_rate"]
    return out


def _global_position(c: dict) -> dict:
    return {"timestamp": c["timestamp"], "lat": c["lat"] / 1e7, "lon": c["lon"] / 1e7,
            "alt": c["alt"] / 1000.0}


def _outputs(c: dict) -> dict:
    out = {"timestamp": c["timestamp"]}
    for i in range(16):
        name = f"servo{i + 1}_raw"
        if name in c:
            out[f"output[{i}]"] = c[name].astype(np.float32)
    return out


def _angular_velocity(c: dict) -> dict:
    return {"timestamp": c["timestamp"], "xyz[0]": c["rollspeed"], "xyz[1]": c["pitchspeed"],
            "xyz[2]": c["yawspeed"]}


def _status(c: dict) -> dict:
    armed = (c["base_mode"].astype(np.int64) & 128) != 0
    return {"timestamp": c["timestamp"], "arming_state": np.where(armed, 2, 1).astype(np.uint8),
            "base_mode": c["base_mode"], "custom_mode": c["custom_mode"],
            "system_status": c["system_status"]}


#: uORB topic -> (MAVLink message, mapping of columns).
UORB_FROM_MAVLINK: dict[str, tuple[str, Callable[[dict], dict]]] = {
    "vehicle_attitude": ("ATTITUDE_QUATERNION", _attitude),
    "vehicle_local_position": ("LOCAL_POSITION_NED", _local_position),
    "vehicle_attitude_setpoint": ("ATTITUDE_TARGET", _attitude_setpoint),
    "trajectory_setpoint": ("POSITION_TARGET_LOCAL_NED", _trajectory_setpoint),
    "vehicle_global_position": ("GLOBAL_POSITION_INT", _global_position),
    "actuator_outputs": ("SERVO_OUTPUT_RAW", _outputs),
    "vehicle_angular_velocity": ("ATTITUDE", _angular_velocity),
    "vehicle_status": ("HEARTBEAT", _status),
}


class TlogFlightLog(FlightLog):
    """A tlog as a FlightLog: MAVLink message names and derived uORB topics (instance 0)."""

    data: TlogData

    @classmethod
    def open(cls, path: Path) -> TlogFlightLog:
        """Parse the tlog with pymavlink (whole file; tlogs are small)."""
        data = read_tlog(path)
        log = cls(path=Path(path), format="tlog")
        log.data = data
        topics, spans = [], []
        for kind in sorted(data.by_type):
            stamps = data.boot_timestamps(kind)
            lo, hi = float(stamps.min()), float(stamps.max())
            spans += [lo, hi]
            topics.append(TopicInfo(kind, 0, len(stamps), rate_hz(len(stamps), lo, hi),
                                    f"{MAVLINK_PACKAGE}/msg/{camel_case(kind.lower())}", kind))
        for uorb, (kind, _mapping) in UORB_FROM_MAVLINK.items():
            source = next((t for t in topics if t.name == kind), None)
            if source is not None:
                topics.append(TopicInfo(uorb, 0, source.count, source.rate_hz, source.schema,
                                        kind))
        log.topics = sorted(topics, key=lambda t: (t.name, t.instance))
        log.duration_s = (max(spans) - min(spans)) / 1e6 if spans else 0.0
        log.info = {"boot_offset_us": data.boot_offset_us}
        if "HEARTBEAT" in data.by_type:
            beat = data.by_type["HEARTBEAT"][1][0]
            log.info.update(mav_type=beat.type, mav_autopilot=beat.autopilot)
        if "STATUSTEXT" in data.by_type:
            columns = data.columns("STATUSTEXT")
            log.logged_messages = [
                LogMessage(float(stamp) / 1e6, cv.LOG_LEVELS.get(48 + int(severity), "UNKNOWN"),
                           -1, text) for stamp, severity, text in
                zip(columns["timestamp"], columns["severity"], columns["text"], strict=True)]
        if "PARAM_VALUE" in data.by_type:
            for message in data.by_type["PARAM_VALUE"][1]:
                value = message.param_value
                log.parameters[message.param_id] = (int(value) if message.param_type in range(1, 9)
                                                    and math.isfinite(value) else value)
        if data.bad:
            log.problems.append(f"{data.bad} undecodable MAVLink byte runs skipped")
        if data.trailing:
            log.problems.append(f"@{data.trailing_at} truncated: the last {data.trailing} bytes are "
                                "not a whole tlog record (timestamp + MAVLink packet); skipped")
        return log

    def _columns(self, topic: str, instance: int) -> dict[str, np.ndarray]:
        if topic in UORB_FROM_MAVLINK and topic not in self.data.by_type:
            kind, mapping = UORB_FROM_MAVLINK[topic]
            return mapping(self.data.columns(kind))
        return self.data.columns(topic)
