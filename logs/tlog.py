"""MAVLink telemetry logs (``.tlog``) of any autopilot as a FlightLog, and to MCAP: the vehicle's
messages, other senders' as ``sys<S>_comp<C>/<NAME>``, uORB topics made from the vehicle's.
Frames NED / FRD as MAVLink's; ``timestamp`` µs since the vehicle's boot.
"""

from __future__ import annotations

import json
import math
import time
from collections import Counter, defaultdict
from collections.abc import Callable
from pathlib import Path

import numpy as np
from mcap_ros2._dynamic import serialize_dynamic

from . import conventions as cv
from .derived import Derivation, add_derived
from .flight_log import FlightLog, LogMessage, MavlinkSource, TopicInfo, cached_parse, rate_hz
from .mavlink_topics import mavlink_derivations
from .mcap_writer import LogWriter
from .px4_topics import camel_case
from .tlog_packets import TlogPackets, damage, read_packets
from .ulog_to_mcap import ConversionReport
from .vehicles import choose_vehicle

MAVLINK_PACKAGE = "mavlink_msgs"
#: A jump of (tlog time - time since boot) larger than this is a reboot of the sender, µs.
REBOOT_JUMP_US = 2_000_000
DIALECT = "all"
Key = tuple[int, int]


def on_vehicle_clock(tlog_us: np.ndarray, own_us: np.ndarray | None, boot_starts: np.ndarray,
                     boot_offsets: np.ndarray) -> np.ndarray:
    """Timestamps (µs, uint64) on the vehicle's first-boot clock (:meth:`TlogData.boot_timestamps`).

    Parameters
    ----------
    tlog_us:
        The records' tlog times (µs since the Unix epoch).
    own_us:
        The vehicle's own time since boot of each message, or None (another sender, or a message
        without one): then tlog time - the first boot's offset.
    boot_starts, boot_offsets:
        :meth:`TlogData.boots` of the vehicle.
    """
    tlog_us = np.asarray(tlog_us, dtype=np.int64)
    if own_us is None:
        return np.maximum(tlog_us - boot_offsets[0], 0).astype(np.uint64)
    boot = np.maximum(np.searchsorted(boot_starts, tlog_us, side="right") - 1, 0)
    return np.maximum(np.asarray(own_us, dtype=np.int64) + (boot_offsets[boot] - boot_offsets[0]),
                      0).astype(np.uint64)


def _ros_type(mav_type: str) -> str:
    return {"uint8_t_mavlink_version": "uint8_t", "array": "uint8_t"}.get(mav_type, mav_type)


def source_prefix(system: int, component: int) -> str:
    """Name prefix of a sender that is not the vehicle: ``sys255_comp190/``."""
    return f"sys{system}_comp{component}/"


class TlogData:
    """A tlog's messages grouped by sender and type: ``by_source[(sys, comp)][NAME] = (tlog times
    µs, messages)``, in file order, plus the framed packets (:class:`TlogPackets`)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.packets: TlogPackets = read_packets(path)
        groups: dict[Key, dict[str, tuple[list[int], list]]] = defaultdict(
            lambda: defaultdict(lambda: ([], [])))
        for stamp, message in zip(self.packets.times_us.tolist(), self.packets.messages,
                                  strict=True):
            if message is None:
                continue
            times, messages = groups[(message.get_srcSystem(), message.get_srcComponent())][
                message.get_type()]
            times.append(stamp)
            messages.append(message)
        self.by_source = {key: dict(kinds) for key, kinds in groups.items()}
        self.sources = [self._source(key) for key in sorted(self.by_source)]
        self._boots: dict[Key, tuple[np.ndarray, np.ndarray]] = {}

    def _source(self, key: Key) -> MavlinkSource:
        kinds = self.by_source[key]
        beats = kinds.get("HEARTBEAT", ([], []))[1]
        count = sum(len(t) for t, _m in kinds.values())
        if not beats:
            return MavlinkSource(key[0], key[1], count)
        (autopilot, mav_type), _n = Counter((b.autopilot, b.type) for b in beats).most_common(1)[0]
        return MavlinkSource(key[0], key[1], count, len(beats), int(autopilot), int(mav_type))

    def boots(self, key: Key) -> tuple[np.ndarray, np.ndarray]:
        """A sender's boots on the recorder's clock: (tlog time µs each boot was first seen,
        offset µs = tlog time - time since boot, median over that boot's messages).

        From the messages with ``time_boot_ms``: a new boot starts where the offset jumps by more
        than :data:`REBOOT_JUMP_US` (the time since boot restarted). One boot (offset of the first
        record) when the sender has no such message.
        """
        if key not in self._boots:
            pairs = [(np.array(times, dtype=np.int64), np.array(
                [m.time_boot_ms for m in messages], dtype=np.int64) * 1000)
                for times, messages in self.by_source.get(key, {}).values()
                if hasattr(messages[0], "time_boot_ms")]
            if not pairs:
                first = int(self.packets.times_us[0])
                self._boots[key] = (np.array([first]), np.array([first]))
                return self._boots[key]
            tlog = np.concatenate([t for t, _b in pairs])
            offset = tlog - np.concatenate([b for _t, b in pairs])
            order = np.argsort(tlog, kind="stable")
            tlog, offset = tlog[order], offset[order]
            cuts = np.flatnonzero(np.abs(np.diff(offset)) > REBOOT_JUMP_US) + 1
            starts, offsets = [], []
            for part_t, part_o in zip(np.split(tlog, cuts), np.split(offset, cuts), strict=True):
                median = int(np.median(part_o))
                if offsets and abs(median - offsets[-1]) <= REBOOT_JUMP_US:
                    continue  # one late or early packet, not a reboot
                starts.append(int(part_t[0]))
                offsets.append(median)
            self._boots[key] = (np.array(starts, dtype=np.int64), np.array(offsets, np.int64))
        return self._boots[key]

    def boot_offset_us(self, key: Key) -> int:
        """The sender's first boot on the recorder's clock (tlog time - time since boot, µs)."""
        return int(self.boots(key)[1][0])

    def boot_timestamps(self, key: Key, kind: str, vehicle: Key | None) -> np.ndarray:
        """µs since the vehicle's (first) boot of every message of one sender and type.

        The vehicle's own ``time_boot_ms`` / ``time_usec`` (when < 10^12 µs, i.e. since boot, not
        Unix time) where the message has one; else (and for every other sender, whose clock is its
        own) the tlog time minus the vehicle's boot offset (:meth:`boots`). A log spanning vehicle
        reboots stays on one clock: times after a reboot continue the first boot's (each boot's
        time since boot + how much later it booted).
        """
        times, messages = self.by_source[key][kind]
        tlog = np.array(times, dtype=np.int64)
        if vehicle is None:
            return np.maximum(tlog - tlog[0], 0).astype(np.uint64)
        first = messages[0]
        own = None
        if key == vehicle and hasattr(first, "time_boot_ms"):
            own = np.array([m.time_boot_ms for m in messages], dtype=np.int64) * 1000
        elif key == vehicle and hasattr(first, "time_usec") and 0 < first.time_usec < 10**12:
            own = np.array([m.time_usec for m in messages], dtype=np.int64)
        return on_vehicle_clock(tlog, own, *self.boots(vehicle))

    def fields(self, key: Key, kind: str) -> list[tuple[str, int, str]]:
        """ULog-style field list of a MAVLink type (char arrays as ``string``)."""
        cls = type(self.by_source[key][kind][1][0])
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

    def columns(self, key: Key, kind: str, vehicle: Key | None) -> dict[str, np.ndarray]:
        """pyulog-flat columns of one sender's messages of one type (char arrays as strings)."""
        messages = self.by_source[key][kind][1]
        out: dict[str, np.ndarray] = {"timestamp": self.boot_timestamps(key, kind, vehicle)}
        for ulog_type, length, name in self.fields(key, kind)[1:]:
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
    """Parse a tlog (cached per path, size and mtime: pymavlink takes ~30 µs per message)."""
    return cached_parse(_CACHE, path, TlogData, keep=5)


def topic_of(key: Key, kind: str, vehicle: Key | None) -> str:
    """FlightLog topic name of one sender's message type (see the module docstring)."""
    return kind if key == vehicle else f"{source_prefix(*key)}{kind}"


def sources_json(sources: list[MavlinkSource]) -> str:
    """The senders as JSON (MCAP metadata ``mavlink.tlog`` ``sources``)."""
    return json.dumps([[s.system, s.component, s.messages, s.heartbeats, s.mav_autopilot,
                        s.mav_type] for s in sources])


def sources_from_json(text: str) -> list[MavlinkSource]:
    """Inverse of :func:`sources_json`."""
    return [MavlinkSource(*row) for row in json.loads(text)]


def vehicle_info(vehicle: MavlinkSource | None, logged: list[LogMessage]) -> dict[str, object]:
    """:attr:`FlightLog.info` of a MAVLink vehicle: autopilot, type, system id, and the firmware
    version an ArduPilot vehicle states in its first messages (``ArduCopter V4.1.1 (01d1aa1e)``)."""
    from .flight_modes import autopilot_name

    if vehicle is None:
        return {}
    info: dict[str, object] = {"vehicle": vehicle.what, "mav_sys_id": vehicle.system}
    if vehicle.mav_autopilot is not None:
        info.update(sys_name=autopilot_name(vehicle.mav_autopilot),
                    mav_autopilot=vehicle.mav_autopilot, mav_type=vehicle.mav_type)
    firmware = next((m.text for m in logged if _is_version_text(m.text)), None)
    if firmware:
        info["firmware"] = firmware
    return info


def _is_version_text(text: str) -> bool:
    words = text.split()
    return len(words) >= 2 and words[0].startswith(("Ardu", "APM:", "PX4")) and \
        words[1][:1] in "Vv" and words[1][1:2].isdigit()


class TlogFlightLog(FlightLog):
    """A tlog as a FlightLog: the vehicle's MAVLink messages, other senders', derived uORB topics."""

    data: TlogData
    _vehicle_key: Key | None
    _derived: dict[tuple[str, int], Derivation]
    _where: dict[str, tuple[Key, str]]

    @classmethod
    def open(cls, path: Path, system: int | None = None) -> TlogFlightLog:
        """Parse the tlog (whole file) and choose the vehicle (``system``: ``--system``)."""
        data = read_tlog(path)
        log = cls(path=Path(path), format="tlog")
        log.data = data
        log.sources = list(data.sources)
        log.vehicle, log.vehicle_choice = choose_vehicle(log.sources, system, Path(path).name)
        vehicle = log._vehicle_key = ((log.vehicle.system, log.vehicle.component)
                                      if log.vehicle else None)
        topics, spans, log._where = [], [], {}
        for key in sorted(data.by_source):
            for kind in sorted(data.by_source[key]):
                stamps = data.boot_timestamps(key, kind, vehicle)
                name = topic_of(key, kind, vehicle)
                log._where[name] = (key, kind)
                lo, hi = float(stamps.min()), float(stamps.max())
                if key == vehicle:
                    spans += [lo, hi]
                topics.append(TopicInfo(name, 0, len(stamps), rate_hz(len(stamps), lo, hi),
                                        f"{MAVLINK_PACKAGE}/msg/{camel_case(kind.lower())}",
                                        f"{cv.MAVLINK_PREFIX}{name}"))
        have = {(t.name, 0) for t in topics}
        log.topics, log._derived = add_derived(topics, mavlink_derivations(have))
        log.duration_s = (max(spans) - min(spans)) / 1e6 if spans else 0.0
        log._read_vehicle_messages()
        log.info = {**vehicle_info(log.vehicle, log.logged_messages),
                    "boot_offset_us": data.boot_offset_us(vehicle) if vehicle else 0,
                    **({"vehicle_boots": len(data.boots(vehicle)[0])}
                       if vehicle and len(data.boots(vehicle)[0]) > 1 else {}),
                    "mavlink_versions": ", ".join(f"MAVLink {v}: {n} packets" for v, n in
                                                  sorted(data.packets.versions.items()))}
        if data.packets.unknown_ids:
            log.info["undecoded_mavlink_ids"] = ", ".join(
                f"{i} ({n})" for i, n in sorted(data.packets.unknown_ids.items()))
        log.problems = [str(p) for p in damage(data.packets)]
        return log

    def _read_vehicle_messages(self) -> None:
        """STATUSTEXT of the vehicle's system (every component), PARAM_VALUE of the vehicle."""
        if self.vehicle is None:
            return
        texts: list[LogMessage] = []
        for key, kinds in self.data.by_source.items():
            if key[0] != self.vehicle.system or "STATUSTEXT" not in kinds:
                continue
            columns = self.data.columns(key, "STATUSTEXT", self._vehicle_key)
            texts += [LogMessage(float(stamp) / 1e6, cv.LOG_LEVELS.get(48 + int(severity),
                                                                        "UNKNOWN"), -1, text)
                      for stamp, severity, text in zip(columns["timestamp"], columns["severity"],
                                                       columns["text"], strict=True)]
        self.logged_messages = sorted(texts, key=lambda m: m.time_s)
        for message in self.data.by_source[self._vehicle_key].get("PARAM_VALUE", ([], []))[1]:
            value = message.param_value
            self.parameters[message.param_id] = (int(value) if message.param_type in range(1, 9)
                                                 and math.isfinite(value) else value)

    def _columns(self, topic: str, instance: int) -> dict[str, np.ndarray]:
        if (topic, instance) in self._derived:
            return self._derived[(topic, instance)].build(self._get)
        key, kind = self._where[topic]
        return self.data.columns(key, kind, self._vehicle_key)

    def _get(self, topic: str, instance: int = 0) -> dict[str, np.ndarray] | None:
        return self._columns(topic, instance) if self.has(topic, instance) else None


def convert_tlog(source: str | Path, output: str | Path,
                 progress: Callable[[int, int], None] | None = None,
                 system: int | None = None) -> ConversionReport:
    """Convert a MAVLink tlog to MCAP: one channel per sender and message type, plus raw packets.

    Each message type of the vehicle becomes ``/mavlink/<NAME>``, every other sender's
    ``/mavlink/sys<S>_comp<C>/<NAME>``, with a ros2msg schema ``mavlink_msgs/msg/<Name>`` generated
    from pymavlink's field definitions (char arrays as ``string``), CDR-encoded, plus a field
    ``timestamp``: µs since the vehicle's boot (:meth:`TlogData.boot_timestamps`). Channel metadata
    ``mavlink.message``, ``mavlink.system``, ``mavlink.component``. Every packet, including ones no
    dialect defines, is kept byte for byte on ``/mavlink/raw`` (message encoding ``mavlink``, no
    schema). log_time = the tlog's UTC time (ns). Metadata ``mavlink.tlog``: the senders, the vehicle
    chosen (``system``: ``--system``, else the lowest system id that is a vehicle) and why.
    """
    started = time.perf_counter()
    source, output = Path(source), Path(output)
    log = TlogFlightLog.open(source, system)
    data, vehicle = log.data, log._vehicle_key
    report = ConversionReport(source, output)
    report.notes = [log.vehicle_choice]
    report.problems = damage(data.packets)
    names = [(key, kind) for key in sorted(data.by_source) for kind in sorted(data.by_source[key])]
    meta = {"source": str(source), "dialect": DIALECT, "messages": str(len(data.packets.packets)),
            "sources": sources_json(log.sources), "vehicle_choice": log.vehicle_choice,
            "boot_offset_us": str(log.info.get("boot_offset_us", 0)),
            "boots": json.dumps({f"{k[0]}.{k[1]}": np.stack(data.boots(k), axis=1).tolist()
                                 for k in sorted(data.by_source)}),
            "info": json.dumps({k: log.info[k] for k in ("mavlink_versions", "vehicle_boots",
                                                         "undecoded_mavlink_ids")
                                if k in log.info})}
    if vehicle is not None:
        meta.update(vehicle_system=str(vehicle[0]), vehicle_component=str(vehicle[1]))
    with LogWriter(output, metadata={cv.META_TLOG: meta}) as writer:
        for done, (key, kind) in enumerate(names):
            fields = data.fields(key, kind)
            schema = f"{MAVLINK_PACKAGE}/msg/{camel_case(kind.lower())}"
            name = topic_of(key, kind, vehicle)
            handle = writer.topic(kind.lower(), fields, schema_name=schema, formats={},
                                  mcap_topic=f"{cv.MAVLINK_PREFIX}{name}",
                                  channel_metadata={"mavlink.message": kind, "px4.uorb_name": name,
                                                    "mavlink.system": str(key[0]),
                                                    "mavlink.component": str(key[1])})
            columns = data.columns(key, kind, vehicle)
            log_times = np.array(data.by_source[key][kind][0], dtype=np.uint64) * np.uint64(1000)
            if handle.dtype is not None:
                writer.write_batch(handle, columns, log_times)
            else:
                encode = _encoder(schema, writer.schema_text(schema))
                rows = [dict(zip(columns, values, strict=True)) for values in zip(
                    *[_python(v) for v in columns.values()], strict=True)]
                writer.write_encoded(handle, [encode(_nest(r, fields)) for r in rows], log_times)
            report.messages += len(log_times)
            if progress:
                progress(done + 1, len(names))
        raw = writer.raw_topic(f"{cv.MAVLINK_PREFIX}raw", "mavlink")
        writer.write_encoded(raw, data.packets.packets,
                             data.packets.times_us * np.uint64(1000))
        report.extra_messages = len(data.packets.packets)
        report.topics = len(names)
        writer.metadata(cv.META_CONVERSION, {
            "source": str(source), "source_size": str(data.packets.size), "tool": "flatuav convert",
            "topics": str(report.topics), "messages": str(report.messages),
            "problems": json.dumps([str(p) for p in report.problems]),
            "notes": json.dumps(report.notes)})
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


def _encoder(schema: str, text: str) -> Callable[[dict], bytes]:
    encoders = serialize_dynamic(schema, text)
    return encoders.get(schema) or encoders[schema.replace("/msg/", "/")]
