"""FlightLog of an MCAP file: converted ULog, ``ros2 bag record`` of PX4 topics, flatuav sims.

Lazy: chunk and message indexes locate a topic's messages; frames are PX4's (NED, FRD).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Metadata, Schema
from mcap_ros2._dynamic import generate_dynamic

from flatuav.errors import InputError

from . import conventions as cv
from .cdr import ParsedSchema, parse_schema
from .derived import add_derived
from .flight_log import FlightLog, LogMessage, MavlinkSource, ParameterChange, TopicInfo, rate_hz
from .mcap_salvage import SalvageReport, salvage_records
from .px4_topics import snake_case
from .ulog_scan import gather_rows, gather_u64

try:
    import zstandard
except ImportError:  # pragma: no cover
    zstandard = None
try:
    import lz4.frame as lz4_frame
except ImportError:  # pragma: no cover
    lz4_frame = None

_TOPIC_RE = re.compile(r"^(?:/[^/]+)*?/fmu/(?:out|in)/(?P<base>[A-Za-z0-9_]+)$")
_EXTRA_TOPICS = {cv.PARAMETER_CHANGES_TOPIC, cv.LOGGED_MESSAGES_TOPIC, cv.DROPOUTS_TOPIC}


@dataclass
class _ChannelData:
    """Where a channel's messages are: (chunk offset, message offsets) pairs, or in memory."""

    channel: Channel
    schema: Schema | None
    name: str
    instance: int
    count: int = 0
    first_ns: int = 0
    last_ns: int = 0
    chunks: list[tuple[int, np.ndarray]] = field(default_factory=list)
    payloads: list[bytes] | None = None
    log_times: list[int] | None = None


def uorb_name_instance(topic: str, schema_name: str, metadata: dict[str, str]) -> tuple[str, int]:
    """uORB name and instance of an MCAP channel (see module docstring)."""
    if "px4.uorb_name" in metadata:
        return metadata["px4.uorb_name"], int(metadata.get("px4.instance", "0") or 0)
    match = _TOPIC_RE.match(topic)
    if not match:
        return topic, 0
    base = re.sub(r"_v\d+$", "", match.group("base"))
    type_snake = snake_case(schema_name.split("/")[-1]) if schema_name else ""
    if type_snake and base != type_snake and base.startswith(type_snake):
        rest = base[len(type_snake):]
        if rest.isdigit():
            return type_snake, int(rest)
    return base, 0


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd" and zstandard is not None:
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4" and lz4_frame is not None:
        return lz4_frame.decompress(data)
    raise McapError(f"unsupported chunk compression {compression!r}")


class McapFlightLog(FlightLog):
    """An MCAP log opened for reading (lazy, index-driven).

    One code path for all: a channel is a uORB topic instance when its schema is ros2msg/CDR. The uORB
    name and instance come from the channel metadata ``px4.uorb_name`` / ``px4.instance`` when present
    (flatuav files), else from the topic name as PX4's uXRCE-DDS bridge builds it
    (``[/<namespace>]/fmu/out/<name>[<instance>][_v<version>]``, ``generate_dds_topics.py``), the
    instance being the digits after the snake_case of the schema type.

    Lazy decoding: the summary's chunk indexes and each chunk's message index locate the channel's
    messages, so :meth:`McapFlightLog.frame` decompresses only chunks holding that channel and gathers
    the payloads with numpy into the schema's fixed CDR dtype (:mod:`flatuav.logs.cdr`). Variable-size schemas
    fall back to the mcap_ros2 per-message decoder. A file without summary (writer killed) is recovered
    by a linear scan up to the first unreadable record; that is reported in ``problems``.
    """

    _channels: dict[tuple[str, int], _ChannelData]
    _parsed: dict[int, ParsedSchema]

    @classmethod
    def open(cls, path: Path, system: int | None = None) -> McapFlightLog:
        """Read the summary and message indexes (no chunk is decompressed).

        ``system`` (``--system``) picks the vehicle of an MCAP converted from a tlog (see
        :mod:`flatuav.logs.tlog`); for any other MCAP it must be the logging vehicle's own id.
        """
        log = cls(path=Path(path), format="mcap")
        log._system = system
        log._parsed = {}
        log._channels = {}
        log._metadata = {}
        try:
            log._open_indexed()
        except (McapError, ValueError, EOFError, OSError, StopIteration, KeyError) as exc:
            log._channels = {}
            log._recover(f"{type(exc).__name__}: {exc}")
        log._finish()
        return log

    # -- opening -----------------------------------------------------------------------------
    def _register(self, channel: Channel, schema: Schema | None) -> _ChannelData:
        name, instance = uorb_name_instance(channel.topic, schema.name if schema else "",
                                            channel.metadata)
        key = (name, instance)
        if key in self._channels and self._channels[key].channel.id != channel.id:
            key = (channel.topic, 0)
            name, instance = key
        data = self._channels.get(key)
        if data is None:
            data = _ChannelData(channel, schema, name, instance)
            self._channels[key] = data
        return data

    def _open_indexed(self) -> None:
        with self.path.open("rb") as handle:
            reader = make_reader(handle)
            summary = reader.get_summary()
            if summary is None:
                raise McapError("no summary section")
            by_id = {}
            for channel in summary.channels.values():
                by_id[channel.id] = self._register(channel, summary.schemas.get(channel.schema_id))
            for meta in reader.iter_metadata():
                self._metadata[meta.name] = meta.metadata
            counts = summary.statistics.channel_message_counts if summary.statistics else {}
            for index in summary.chunk_indexes:
                for channel_id, offset in index.message_index_offsets.items():
                    handle.seek(offset)
                    head = handle.read(15)
                    body_len = int.from_bytes(head[11:15], "little")
                    pairs = np.frombuffer(handle.read(body_len), dtype="<u8").reshape(-1, 2)
                    data = by_id[channel_id]
                    if len(pairs) == 0:
                        continue
                    data.chunks.append((index.chunk_start_offset, pairs[:, 1].astype(np.int64)))
                    times = pairs[:, 0]
                    first, last = int(times.min()), int(times.max())
                    data.first_ns = first if data.count == 0 else min(data.first_ns, first)
                    data.last_ns = max(data.last_ns, last)
                    data.count += len(pairs)
            for data in by_id.values():
                expected = counts.get(data.channel.id, data.count)
                if data.count != expected:
                    raise McapError(f"message index incomplete for {data.channel.topic}")

    def _recover(self, reason: str) -> None:
        """Linear scan of a file without (valid) summary, keeping every readable message."""
        reason = reason[:200]  # a reader error may quote raw bytes: keep the report one short line
        schemas: dict[int, Schema] = {}
        by_id: dict[int, _ChannelData] = {}
        recovered = 0
        #: channel id -> (data, log_time) of messages seen before (or without) their Channel record:
        #: the summary section repeats every Channel, so one damaged in the data section is rebuilt
        orphans: dict[int, list[tuple[bytes, int]]] = {}
        rebuilt: list[str] = []
        failure = ""
        salvage = SalvageReport()
        try:
            for _offset, item in salvage_records(self.path, salvage):
                if isinstance(item, Schema):
                    schemas[item.id] = item
                elif isinstance(item, Channel) and item.id not in by_id:
                    data = by_id[item.id] = self._register(item, schemas.get(item.schema_id))
                    early = orphans.pop(item.id, [])
                    data.payloads = [payload for payload, _ in early]
                    data.log_times = [log_time for _, log_time in early]
                    recovered += len(early)
                    if early:
                        rebuilt.append(item.topic)
                elif isinstance(item, Message) and item.channel_id in by_id:
                    data = by_id[item.channel_id]
                    data.payloads.append(item.data)
                    data.log_times.append(item.log_time)
                    recovered += 1
                elif isinstance(item, Message):  # its Channel record is damaged or still to come
                    orphans.setdefault(item.channel_id, []).append((item.data, item.log_time))
                elif isinstance(item, Metadata):
                    self._metadata[item.name] = item.metadata
        except OSError as exc:
            failure = f"; scan stopped: {exc.strerror}"
        if salvage.skipped_ranges:
            failure += f"; {salvage.summary()}"
        if rebuilt:
            failure += (f"; {len(rebuilt)} damaged Channel record(s) rebuilt from a later copy (the "
                        f"summary repeats them): {', '.join(rebuilt[:3])}{' ...' if len(rebuilt) > 3 else ''}")
        if orphans:
            ids = sorted(orphans)
            failure += (f"; {sum(len(m) for m in orphans.values())} messages of {len(ids)} channel(s) "
                        f"whose Channel record was lost not readable (channel ids {ids[:5]}"
                        f"{' ...' if len(ids) > 5 else ''})")
        lost_schema = sorted(d.channel.topic for d in by_id.values()
                             if d.channel.schema_id and d.channel.schema_id not in schemas)
        if lost_schema:
            failure += (f"; {len(lost_schema)} channel(s) whose Schema record was lost (messages "
                        f"counted, not decodable): {', '.join(lost_schema[:3])}"
                        f"{' ...' if len(lost_schema) > 3 else ''}")
        if not by_id and not self._metadata:
            raise InputError(f"{self.path}: unreadable MCAP file ({reason}{failure})")
        for data in by_id.values():
            data.count = len(data.payloads)
            if data.count:
                data.first_ns, data.last_ns = min(data.log_times), max(data.log_times)
        self.problems.append(f"no usable summary/index ({reason}); recovered {recovered} messages "
                             f"by a linear scan{failure}")

    def _finish(self) -> None:
        topics = []
        spans = []
        for (name, instance), data in sorted(self._channels.items()):
            if data.channel.topic in _EXTRA_TOPICS or data.count == 0:
                continue
            topics.append(TopicInfo(name, instance, data.count,
                                    rate_hz(data.count, data.first_ns / 1e3, data.last_ns / 1e3),
                                    data.schema.name if data.schema else "", data.channel.topic))
            spans += [data.first_ns, data.last_ns]
        self._derived = {}
        self._mavlink = _MavlinkView.of(self)
        if self._mavlink is not None:
            topics = self._mavlink.rename(self, topics)
        derivations = self._derivations({(t.name, t.instance) for t in topics})
        if derivations:
            topics, self._derived = add_derived(topics, derivations)
        self.topics = topics
        meta = self._metadata
        self.info = {k: _typed(v, meta.get(cv.META_INFO_TYPES, {}).get(k, ""))
                     for k, v in meta.get(cv.META_INFO, {}).items()}
        self.duration_s = (max(spans) - min(spans)) / 1e9 if spans else 0.0
        types = meta.get(cv.META_PARAMETER_TYPES, {})
        self.parameters = {k: _typed(v, types.get(k, "float"))
                           for k, v in meta.get(cv.META_PARAMETERS, {}).items()}
        self.recording = recording_state(meta.get(cv.META_RECORDING), self.duration_s,
                                         sum(t.count for t in topics))
        problems = meta.get(cv.META_CONVERSION, {}).get("problems")
        if problems:
            self.problems = [*json.loads(problems), *self.problems]
        self._load_extras()
        if self._mavlink is not None:
            self._mavlink.fill(self)
        elif cv.META_DATAFLASH in meta:
            from .dataflash import fill_dataflash_log, formats_from_json

            formats = formats_from_json(meta[cv.META_DATAFLASH].get("formats", "{}"))
            self.context = fill_dataflash_log(self, formats,
                                              int(meta[cv.META_DATAFLASH].get("records", "0")))
        if self._mavlink is None:
            from .vehicles import check_own_system

            check_own_system(self, self._system)

    def _load_extras(self) -> None:
        changes = self._decoded_objects(cv.PARAMETER_CHANGES_TOPIC)
        self.changed_parameters = [
            ParameterChange(float(m.timestamp) / 1e6, m.name,
                            int(m.value) if m.type == "int32_t" else m.value) for m in changes]
        logged = self._decoded_objects(cv.LOGGED_MESSAGES_TOPIC)
        logged.sort(key=lambda m: m.timestamp)
        self.logged_messages = [
            LogMessage(float(m.timestamp) / 1e6, cv.LOG_LEVELS.get(m.level, "UNKNOWN"),
                       int(m.tag) if m.tagged else -1, m.text) for m in logged]

    # -- decoding ----------------------------------------------------------------------------
    def _find(self, topic: str) -> _ChannelData | None:
        for data in self._channels.values():
            if data.channel.topic == topic:
                return data
        return None

    def _payloads(self, data: _ChannelData) -> tuple[list[bytes] | np.ndarray, np.ndarray, int]:
        """Payloads of a channel: (array (n, size) if all one size else list, log times, size)."""
        if data.payloads is not None:
            sizes = {len(p) for p in data.payloads}
            times = np.array(data.log_times, dtype=np.uint64)
            if len(sizes) == 1:
                size = sizes.pop()
                rows = np.frombuffer(b"".join(data.payloads), dtype=np.uint8).reshape(-1, size)
                return rows, times, size
            return data.payloads, times, -1
        blocks, time_blocks, lists = [], [], []
        size_seen: set[int] = set()
        with self.path.open("rb") as handle:
            for chunk_offset, offsets in data.chunks:
                handle.seek(chunk_offset)
                head = handle.read(9)
                length = int.from_bytes(head[1:9], "little")
                body = handle.read(length)
                compression_len = int.from_bytes(body[28:32], "little")
                compression = body[32:32 + compression_len].decode()
                records_len = int.from_bytes(body[32 + compression_len:40 + compression_len],
                                             "little")
                raw = body[40 + compression_len:40 + compression_len + records_len]
                try:
                    unpacked = _decompress(compression, raw, int.from_bytes(body[16:24], "little"))
                except Exception as exc:  # zstd/lz4 errors of a damaged chunk: one line
                    raise InputError(f"{self.path}: damaged chunk at byte {chunk_offset} does not "
                                     f"decompress ({compression}: {str(exc)[:80]})") from None
                records = np.frombuffer(unpacked, dtype=np.uint8)
                if len(offsets) and (offsets.min() < 0 or offsets.max() + 31 > len(records)):
                    raise InputError(f"{self.path}: damaged message index of chunk at byte "
                                     f"{chunk_offset}")
                lengths = gather_u64(records, offsets + 1).astype(np.int64) - 22
                if len(offsets) and (lengths.min() < 0 or (offsets + 31 + lengths).max()
                                     > len(records)):
                    raise InputError(f"{self.path}: damaged message in chunk at byte "
                                     f"{chunk_offset}")
                times = gather_u64(records, offsets + 15)
                size_seen.update(np.unique(lengths).tolist())
                if len(size_seen) == 1:
                    blocks.append(gather_rows(records, offsets + 31, int(lengths[0])))
                else:
                    lists.append([records[o + 31:o + 31 + n].tobytes()
                                  for o, n in zip(offsets.tolist(), lengths.tolist(), strict=True)])
                time_blocks.append(times)
        times = np.concatenate(time_blocks) if time_blocks else np.zeros(0, dtype=np.uint64)
        if len(size_seen) <= 1 and not lists:
            size = size_seen.pop() if size_seen else 0
            rows = np.concatenate(blocks) if blocks else np.zeros((0, size), dtype=np.uint8)
            return rows, times, size
        payloads = [bytes(r) for block in blocks for r in block]
        for items in lists:
            payloads.extend(items)
        return payloads, times, -1

    def _parsed_schema(self, data: _ChannelData) -> ParsedSchema | None:
        schema = data.schema
        if schema is None or schema.encoding != "ros2msg" or data.channel.message_encoding != "cdr":
            return None
        parsed = self._parsed.get(schema.id)
        if parsed is None:
            parsed = parse_schema(schema.name, schema.data.decode(errors="replace"))
            self._parsed[schema.id] = parsed
        return parsed

    def _decoded_objects(self, topic: str) -> list:
        data = self._find(topic)
        if data is None or data.count == 0 or data.schema is None:
            return []
        payloads, _times, size = self._payloads(data)
        decode = generate_dynamic(data.schema.name, data.schema.data.decode())[data.schema.name]
        items = [bytes(p) for p in payloads] if size >= 0 else payloads
        return [decode(p) for p in items]

    def _derivations(self, have: set[tuple[str, int]]) -> list:
        """uORB topics made from a converted tlog's or DataFlash log's own messages."""
        if self._mavlink is not None:
            from .mavlink_topics import mavlink_derivations

            return mavlink_derivations(have)
        return []

    def _get(self, topic: str, instance: int = 0) -> dict[str, np.ndarray] | None:
        return self._columns(topic, instance) if self.has(topic, instance) else None

    def _columns(self, topic: str, instance: int) -> dict[str, np.ndarray]:
        if (topic, instance) in self._derived:
            return self._derived[(topic, instance)].build(self._get)
        columns, log_times = self._channel_columns(topic, instance)
        if self._mavlink is not None:
            self._mavlink.retime(self._channels[(topic, instance)], columns, log_times)
        return columns

    def _channel_columns(self, topic: str,
                         instance: int) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """A channel's columns and its messages' log times (ns), in file order."""
        data = self._channels[(topic, instance)]
        parsed = self._parsed_schema(data)
        payloads, times, size = self._payloads(data)
        order = np.arange(len(times))  # file (record) order, as the ULog reader keeps it
        renames = json.loads(data.channel.metadata.get("px4.renamed_fields", "{}"))
        if parsed is not None and parsed.dtype is not None and size == parsed.dtype.itemsize:
            array = np.ascontiguousarray(payloads).view(parsed.dtype).reshape(-1)
            columns = {}
            for name in parsed.flat_names:
                values = array[name]
                if values.dtype.kind == "b":  # raw bytes (ULog bools may be e.g. 0x99)
                    values = values.view(np.uint8) != 0
                columns[renames.get(name, name)] = values
        elif parsed is not None:
            objects = self._decoded_objects(data.channel.topic)
            columns = {renames.get(n, n): v[order] for n, v in flatten_messages(objects).items()}
        else:
            columns = {"log_time_ns": times[order]}
            if size >= 0:
                columns["data"] = np.array([bytes(r) for r in payloads[order]], dtype=object)
            else:
                columns["data"] = np.array([payloads[i] for i in order], dtype=object)
        if "timestamp" not in columns:
            columns = {"timestamp": (times[order] // np.uint64(1000)), **columns}
        return columns, times[order]


@dataclass
class _MavlinkView:
    """The vehicle of an MCAP converted from a tlog, and its channels named as the tlog reader
    names them (:func:`flatuav.logs.tlog.topic_of`): ``--system`` may pick another vehicle than the
    one chosen at conversion (whose timestamps the file holds)."""

    sources: list[MavlinkSource]
    converted: tuple[int, int] | None
    boots: dict[str, list[list[int]]]
    vehicle: MavlinkSource | None = None
    choice: str = ""
    extra_info: dict = field(default_factory=dict)

    @property
    def key(self) -> tuple[int, int] | None:
        return (self.vehicle.system, self.vehicle.component) if self.vehicle else None

    @classmethod
    def of(cls, log: McapFlightLog) -> _MavlinkView | None:
        from .tlog import sources_from_json
        from .vehicles import choose_vehicle

        meta = log._metadata.get(cv.META_TLOG)
        if meta is None and not any("mavlink.message" in d.channel.metadata
                                    for d in log._channels.values()):
            return None
        meta = meta or {}
        converted = ((int(meta["vehicle_system"]), int(meta["vehicle_component"]))
                     if "vehicle_system" in meta else None)
        view = cls(sources_from_json(meta.get("sources", "[]")), converted,
                   json.loads(meta.get("boots", "{}")))
        view.extra_info = json.loads(meta.get("info", "{}"))
        kept = next((s for s in view.sources if (s.system, s.component) == converted), None)
        if log._system is None and kept is not None:  # as chosen when it was converted
            view.vehicle, view.choice = kept, meta.get("vehicle_choice", "")
        elif view.sources:
            view.vehicle, view.choice = choose_vehicle(view.sources, log._system, log.path.name)
        elif log._system is not None:
            raise InputError(f"{log.path}: --system {log._system}: this MCAP (converted from a tlog "
                             "by an older flatuav) does not say which system sent which message")
        return view

    def rename(self, log: McapFlightLog, topics: list[TopicInfo]) -> list[TopicInfo]:
        """Re-key the MAVLink channels for the chosen vehicle; the topic list to match."""
        from .tlog import topic_of

        if not self.sources or self.key == self.converted:
            return topics
        renamed: dict[str, str] = {}
        for (name, _instance), data in list(log._channels.items()):
            meta = data.channel.metadata
            if "mavlink.system" not in meta:
                continue
            key = (int(meta["mavlink.system"]), int(meta["mavlink.component"]))
            new = topic_of(key, meta["mavlink.message"], self.key)
            if new != name:
                renamed[name] = new
        channels = {}
        for (name, instance), data in log._channels.items():
            data.name = renamed.get(name, name)
            channels[(data.name, instance)] = data
        log._channels = channels
        return sorted((TopicInfo(renamed.get(t.name, t.name), t.instance, t.count, t.rate_hz,
                                 t.schema, t.source_topic) for t in topics),
                      key=lambda t: (t.name, t.instance))

    def retime(self, data: _ChannelData, columns: dict[str, np.ndarray],
               log_times: np.ndarray) -> None:
        """``timestamp`` on the chosen vehicle's boot clock when it is not the converted one
        (the rule of :meth:`flatuav.logs.tlog.TlogData.boot_timestamps`)."""
        from .tlog import on_vehicle_clock

        meta = data.channel.metadata
        boots = self.boots.get(f"{self.key[0]}.{self.key[1]}") if self.key else None
        if self.key == self.converted or not boots or "mavlink.system" not in meta:
            return
        key = (int(meta["mavlink.system"]), int(meta["mavlink.component"]))
        own = None
        if key == self.key and "time_boot_ms" in columns:
            own = columns["time_boot_ms"].astype(np.int64) * 1000
        elif key == self.key and "time_usec" in columns and len(columns["time_usec"]) and \
                0 < int(columns["time_usec"][0]) < 10**12:
            own = columns["time_usec"].astype(np.int64)
        starts, offsets = np.array(boots, dtype=np.int64).T
        columns["timestamp"] = on_vehicle_clock((log_times // np.uint64(1000)).astype(np.int64),
                                                own, starts, offsets)

    def fill(self, log: McapFlightLog) -> None:
        """Vehicle, STATUSTEXT as logged messages, PARAM_VALUE as parameters, info (as a tlog)."""
        from .tlog import vehicle_info

        log.sources, log.vehicle, log.vehicle_choice = self.sources, self.vehicle, self.choice
        if self.vehicle is None:
            return
        texts = []
        for (name, _instance), data in log._channels.items():
            meta = data.channel.metadata
            if meta.get("mavlink.message") == "STATUSTEXT" and \
                    meta.get("mavlink.system") == str(self.vehicle.system):
                c = log._columns(name, 0)
                texts += [LogMessage(float(t) / 1e6, cv.LOG_LEVELS.get(48 + int(v), "UNKNOWN"), -1,
                                     str(x)) for t, v, x in zip(c["timestamp"], c["severity"],
                                                                c["text"], strict=True)]
        log.logged_messages = sorted(texts, key=lambda m: m.time_s)
        if log.has("PARAM_VALUE"):
            c = log._columns("PARAM_VALUE", 0)
            for name, value, kind in zip(c["param_id"], c["param_value"], c["param_type"],
                                         strict=True):
                value = float(value)
                log.parameters[str(name)] = (int(value) if int(kind) in range(1, 9)
                                             and np.isfinite(value) else value)
        log.info = {**vehicle_info(self.vehicle, log.logged_messages), **self.extra_info,
                    **log.info}


def recording_state(record: dict[str, str] | None, duration_s: float, messages: int) -> str:
    """The :attr:`FlightLog.recording` text of the last ``flatuav.recording`` metadata record."""
    if not record:
        return ""
    if record.get("complete") == "true":
        reason = record.get("stop_reason") or "end of run"
        if reason.startswith("interrupted"):  # closed and readable, but the run did not finish
            return (f"incomplete recording ({reason}; closed by the recorder, all "
                    f"{messages} messages over {duration_s:.1f} s readable)")
        return f"complete ({reason})"
    if record.get("stop_reason"):  # closed by its recorder after its file stopped taking bytes
        return (f"incomplete recording ({record['stop_reason']}; cut back to a whole flush and closed "
                f"by the recorder, all {messages} messages over {duration_s:.1f} s readable)")
    return (f"incomplete recording ({record.get('recorder', 'the recorder')} started "
            f"{record.get('started_utc', '?')} never closed it: killed or crashed; "
            f"{messages} flushed messages over {duration_s:.1f} s kept)")


def flatten_messages(messages: list, prefix: str = "") -> dict[str, np.ndarray]:
    """Decoded ROS 2 message objects -> pyulog-flat columns (``q[0]``, ``sp.x``)."""
    out: dict[str, np.ndarray] = {}
    if not messages:
        return out
    for name in messages[0].__slots__:
        values = [getattr(m, name) for m in messages]
        first = values[0]
        if hasattr(first, "__slots__"):
            out.update(flatten_messages(values, f"{prefix}{name}."))
        elif isinstance(first, (list, tuple)) and first and hasattr(first[0], "__slots__"):
            for index in range(min(len(v) for v in values)):
                out.update(flatten_messages([v[index] for v in values],
                                            f"{prefix}{name}[{index}]."))
        elif isinstance(first, (list, tuple, bytes)):
            width = min(len(v) for v in values)
            for index in range(width):
                out[f"{prefix}{name}[{index}]"] = np.array([v[index] for v in values])
        else:
            out[prefix + name] = np.array(values)
    return out


def _typed(text: str, type_name: str) -> object:
    """Metadata string back to a value of its ULog type."""
    try:
        if type_name.startswith(("int", "uint")) and not type_name.endswith("]"):
            return int(text)
        if type_name in ("float", "double"):
            return float(text)
    except ValueError:
        return text
    return text
