"""Streaming MCAP writer with px4_msgs ``ros2msg`` schemas and numpy-vectorised CDR encoding.
Times: ``log_time`` = ``publish_time`` = the ``timestamp`` field (µs since PX4 boot) x 1000 (ns).
"""

from __future__ import annotations

import io
import json
import os
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO

import numpy as np

try:
    import zstandard
except ImportError:  # pragma: no cover - mcap depends on it
    zstandard = None

from .cdr import CDR_HEADER, ParsedSchema, encode_fixed, fixed_layout, ros2msg_text
from .conventions import META_RECORDING
from .mcap_records import (
    Opcode,
    PendingRecords,
    channel_record,
    chunk_index_record,
    chunk_record,
    data_end_record,
    encoded_records,
    fixed_records,
    footer_record,
    header_record,
    join_pending,
    message_index_record,
    metadata_index_record,
    metadata_record,
    schema_record,
    statistics_record,
    summary_offset_record,
)
from .px4_topics import PX4_FORMATS, Field, flat_field_names, schema_name, topic_name
from .ulog_scan import gather_segments

#: The MCAP magic (``mcap.writer.MCAP0_MAGIC``; importing mcap.writer for it costs 30-90 ms of
#: start-up: it reads its package metadata).
MCAP0_MAGIC = b"\x89MCAP0\r\n"
LIBRARY = "flatuav.logs.mcap_writer"
PROFILE = "ros2"


class RecordStream:
    """The output byte stream and the offset of the next byte written to it.

    A write or flush that fails raises ``OSError`` naming the file (``f.write`` raises ENOSPC
    without a name) and is kept in :attr:`failed`; ``on_flushed`` (if set) runs after each
    flush that reached the operating system.
    """

    def __init__(self, stream: IO[bytes]) -> None:
        self.stream = stream
        self.offset = 0
        self.failed: OSError | None = None
        self.on_flushed = None

    def write(self, data: bytes | memoryview) -> None:
        """Write ``data`` and advance :attr:`offset` by its length."""
        if self.failed is not None:  # what follows a failed write would land after a torn record
            raise self.failed
        try:
            self.stream.write(data)
        except OSError as exc:
            raise self._failure(exc) from None
        self.offset += len(data)

    def flush(self) -> None:
        """Flush the stream to the operating system."""
        if self.failed is not None:
            raise self.failed
        try:
            self.stream.flush()
            if self.on_flushed is not None:  # a recording: what it keeps must be on the device
                os.fsync(self.stream.fileno())  # (a full device may fail only here)
        except OSError as exc:
            raise self._failure(exc) from None
        if self.on_flushed is not None:
            self.on_flushed()

    def _failure(self, exc: OSError) -> OSError:
        name = getattr(self.stream, "name", None)
        if exc.filename is None and isinstance(name, str | bytes):
            exc = OSError(exc.errno, exc.strerror, name)
        self.failed = self.failed or exc
        return exc


@dataclass
class _Checkpoint:
    """What a streamed recording had written when its stream last reached the OS whole."""

    offset: int
    stats: ChunkStats
    chunk_indexes: int
    metadata_indexes: int
    metadata_count: int
    schemas: int
    channels: int


@dataclass
class ChunkStats:
    """Message statistics of the chunks written so far (times in ns)."""

    message_count: int = 0
    start: int | None = None
    end: int = 0
    per_channel: dict[int, int] = field(default_factory=dict)


class ChunkQueue:
    """Queue of message records written out as chunks, each followed at once by its MessageIndex
    records; the stream is flushed after every flush window, so a file whose writer died before
    ``close`` still holds every flushed chunk whole (:func:`flatuav.logs.open_log` recovers it).

    Parameters
    ----------
    out:
        Where chunks go (shared with the writer's other records, for the offsets).
    chunk_size:
        Uncompressed bytes per chunk.
    buffer_size:
        Pending message bytes that trigger a flush.
    compression:
        ``"zstd"`` or ``""``; anything else raises ``ValueError``.
    """

    def __init__(self, out: RecordStream, chunk_size: int, buffer_size: int,
                 compression: str) -> None:
        self._out = out
        self._chunk_size = int(chunk_size)
        self._buffer_size = int(buffer_size)
        self._compressor = None
        self.compression = compression
        if compression == "zstd":
            if zstandard is None:
                raise RuntimeError("zstandard is not installed")
            self._compressor = zstandard.ZstdCompressor(level=1)
        elif compression:
            raise ValueError(f"unsupported compression {compression!r}")
        self.chunk_indexes: list[bytes] = []  # a ChunkIndex record per chunk
        self.stats = ChunkStats()
        self._pending: list[PendingRecords] = []
        self._pending_bytes = 0

    def push(self, pending: PendingRecords) -> None:
        """Queue one batch of records; flush when the queue holds ``buffer_size`` bytes."""
        self._pending.append(pending)
        self._pending_bytes += len(pending.records)
        if self._pending_bytes >= self._buffer_size:
            self.flush()

    def flush(self) -> None:
        """Write every queued message as chunks and flush the stream.

        One channel per chunk (channels with less than ``chunk_size / 4`` bytes queued share
        one), messages in the order they were written (a ULog's file order, which is
        information too), so a reader of one topic decompresses only its chunks; chunks of a
        flush window cover the same time span. Chunk data are slices of the queued records: no
        copy beyond joining a channel's batches.
        """
        if not self._pending:
            self._out.flush()
            return
        pending, self._pending, self._pending_bytes = self._pending, [], 0
        by_channel: dict[int, list[PendingRecords]] = {}
        for part in pending:
            by_channel.setdefault(part.channel_id, []).append(part)
        del pending
        small: list[tuple[np.ndarray, np.ndarray, np.ndarray, int]] = []
        small_bytes = 0
        for channel_id in list(by_channel):
            records, starts, times = join_pending(by_channel.pop(channel_id))
            sizes = np.diff(np.append(starts, len(records)))
            if len(records) < self._chunk_size // 4:
                small.append((records, starts, times, channel_id))
                small_bytes += len(records)
                if small_bytes >= self._chunk_size:
                    self._write_shared(small)
                    small, small_bytes = [], 0
                continue
            cumulative = np.cumsum(sizes)
            chunk_end = 0
            while chunk_end < len(sizes):
                chunk_start = chunk_end
                limit = (cumulative[chunk_start - 1] if chunk_start else 0) + self._chunk_size
                chunk_end = int(np.searchsorted(cumulative, limit, side="right"))
                chunk_end = min(max(chunk_end, chunk_start + 1), len(sizes))
                count = chunk_end - chunk_start
                self._write_chunk(records, starts[chunk_start:chunk_end],
                                  sizes[chunk_start:chunk_end], times[chunk_start:chunk_end],
                                  np.full(count, channel_id, dtype=np.uint16))
        if small:
            self._write_shared(small)
        self._out.flush()

    def _write_shared(self, small: list[tuple[np.ndarray, np.ndarray, np.ndarray, int]]) -> None:
        """One chunk holding several small channels, each channel's records kept together."""
        bases = np.cumsum([0] + [len(r) for r, _s, _t, _c in small[:-1]])
        records = np.concatenate([r for r, _s, _t, _c in small])
        starts = np.concatenate([s + base for (_r, s, _t, _c), base in zip(small, bases,
                                                                           strict=True)])
        times = np.concatenate([t for _r, _s, t, _c in small])
        channels = np.concatenate([np.full(len(s), c, dtype=np.uint16) for _r, s, _t, c in small])
        sizes = np.diff(np.append(starts, len(records)))
        self._write_chunk(records, starts, sizes, times, channels)

    def _write_chunk(self, flat: np.ndarray, starts: np.ndarray, sizes: np.ndarray,
                     times: np.ndarray, channels: np.ndarray) -> None:
        out_offsets = np.zeros(len(sizes), dtype=np.int64)
        np.cumsum(sizes[:-1], out=out_offsets[1:])
        total = int(out_offsets[-1] + sizes[-1])
        if len(starts) > 1 and np.all(starts[1:] == starts[:-1] + sizes[:-1]):
            data = flat[starts[0]:starts[0] + total].tobytes()
        else:
            data = gather_segments(flat, starts.astype(np.int64), sizes.astype(np.int64),
                                   total).tobytes()
        compressed = self._compressor.compress(data) if self._compressor else data
        start_time, end_time = int(times.min()), int(times.max())
        chunk_bytes = chunk_record(start_time, end_time, len(data), zlib.crc32(data),
                                   self.compression, compressed)
        chunk_offset = self._out.offset
        self._out.write(chunk_bytes)
        index_start = self._out.offset
        index_offsets: dict[int, int] = {}
        index_buffer = io.BytesIO()
        order = np.argsort(channels, kind="stable")
        sorted_channels = channels[order]
        bounds = np.flatnonzero(np.diff(sorted_channels)) + 1
        for group in np.split(order, bounds):
            channel_id = int(channels[group[0]])
            index_offsets[channel_id] = index_start + index_buffer.tell()
            index_buffer.write(message_index_record(channel_id, times[group], out_offsets[group]))
            self.stats.per_channel[channel_id] = (self.stats.per_channel.get(channel_id, 0)
                                                  + len(group))
        index_bytes = index_buffer.getvalue()
        self._out.write(index_bytes)
        self.chunk_indexes.append(chunk_index_record(
            start_time, end_time, chunk_offset, len(chunk_bytes), index_offsets,
            len(index_bytes), self.compression, len(compressed), len(data)))
        self.stats.message_count += len(sizes)
        self.stats.start = start_time if self.stats.start is None else min(self.stats.start,
                                                                           start_time)
        self.stats.end = max(self.stats.end, end_time)


@dataclass
class TopicHandle:
    """A registered channel: returned by :meth:`LogWriter.topic`, passed to ``write_batch``."""

    channel_id: int
    topic: str
    schema_name: str
    dtype: np.dtype | None
    flat_names: list[str]
    sequence: int = 0
    #: pyulog-flat ULog name -> flat field name in the schema (differs only for renamed fields)
    renames: dict[str, str] = field(default_factory=dict)
    #: ``flat_names`` as a set (the columns a batch may have)
    field_names: frozenset[str] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self.field_names = frozenset(self.flat_names)


class LogWriter:
    """Write an MCAP file of px4_msgs-style topics.

    Parameters
    ----------
    path:
        Output file (or a binary stream).
    metadata:
        Optional ``{name: {key: value}}`` MCAP metadata records written at once.
    chunk_size:
        Uncompressed bytes per chunk (default 1 MiB).
    compression:
        ``"zstd"`` (default) or ``""``.
    buffer_size:
        Pending message bytes that trigger a flush (records are time-sorted within a flush).
    recording:
        For a streamed recording (``flatuav sim``, ``hil``): the recorder's name. A metadata
        record ``flatuav.recording`` with ``complete = false`` is written and flushed at once;
        :meth:`close` writes a second one with ``complete = true``, the stop time and reason. A
        log whose writer died keeps only the first: readers report it as an incomplete recording
        (:data:`flatuav.logs.conventions.META_RECORDING`). A recording whose file stops taking
        bytes (disk full, I/O error) is cut back to the end of its last whole flush (or a few
        flushes further, to make room) and closed there with ``complete = false`` and the
        reason, its summary and footer (:meth:`close`); the write error is raised, naming the file.

    Notes
    -----
    Times: ``log_time`` = ``publish_time`` = the ``timestamp`` field (µs since PX4 boot) x 1000 (ns).
    Topics ``/fmu/out/<uorb_name>[<instance>]``; channel metadata ``px4.uorb_name``, ``px4.instance``.

    Examples
    --------
    >>> with LogWriter("/tmp/x.mcap") as log:                        # doctest: +SKIP
    ...     att = log.topic("vehicle_attitude", PX4_FORMATS["vehicle_attitude"])
    ...     log.write_batch(att, {"timestamp": t_us, "q[0]": qw, ...})
    """

    def __init__(self, path: str | Path | IO[bytes], metadata: dict[str, dict[str, str]] | None = None,
                 chunk_size: int = 1 << 20, compression: str = "zstd",
                 buffer_size: int = 8 << 20, recording: str | None = None) -> None:
        if isinstance(path, (str, Path)):
            self._stream: IO[bytes] = open(path, "wb")  # noqa: SIM115 - closed in close()
            self._owns_stream = True
        else:
            self._stream = path
            self._owns_stream = False
        self._out = RecordStream(self._stream)
        self._chunks = ChunkQueue(self._out, chunk_size, buffer_size, compression)
        self._schemas: dict[tuple[str, str, bytes], tuple[int, bytes]] = {}  # -> (id, record)
        self._channels: dict[int, bytes] = {}  # id -> Channel record
        self._topics: dict[str, TopicHandle] = {}
        self._layouts: dict[str, tuple] = {}  # format name -> (formats, fields, layout)
        self._merged: tuple[object, dict[str, list[Field]]] = (self, {})  # (formats, with PX4's)
        self._metadata_indexes: list[bytes] = []  # MetadataIndex records
        self._metadata_count = 0
        self._closed = False
        self._write(MCAP0_MAGIC)
        self._write(header_record(PROFILE, LIBRARY))
        for name, values in (metadata or {}).items():
            self.metadata(name, values)
        self._recording: dict[str, str] | None = None
        self._checkpoints: list[_Checkpoint] = []  # the last CHECKPOINTS_KEPT whole flushes
        if recording is not None:
            self._recording = {"recorder": recording, "started_utc": _utc_now()}
            self.metadata(META_RECORDING, {**self._recording, "complete": "false"})
            self._out.on_flushed = self._mark_checkpoint
            self._out.flush()

    # -- context manager ---------------------------------------------------------------------
    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    # -- registration ------------------------------------------------------------------------
    def _write(self, data: bytes | memoryview) -> None:
        self._out.write(data)

    def _schema_id(self, name: str, encoding: str, data: bytes) -> int:
        key = (name, encoding, data)
        schema = self._schemas.get(key)
        if schema is None:
            schema_id = len(self._schemas) + 1
            schema = (schema_id, schema_record(schema_id, name, encoding, data))
            self._schemas[key] = schema
            self._write(schema[1])
        return schema[0]

    def schema_text(self, name: str) -> str:
        """The text of a schema registered under ``name`` (to encode variable-size messages)."""
        return next(data.decode() for (schema, _encoding, data) in self._schemas if schema == name)

    def _channel(self, topic: str, schema_id: int, encoding: str,
                 metadata: dict[str, str]) -> int:
        channel_id = len(self._channels) + 1
        record = channel_record(channel_id, schema_id, topic, encoding, metadata)
        self._channels[channel_id] = record
        self._write(record)
        return channel_id

    def topic(self, name: str, fields: list[Field], instance: int = 0,
              schema_name: str | None = None,
              formats: dict[str, list[Field]] | None = None, mcap_topic: str | None = None,
              channel_metadata: dict[str, str] | None = None) -> TopicHandle:
        """Register a uORB topic instance; returns the handle for :meth:`write_batch`.

        Parameters
        ----------
        name:
            uORB name (``vehicle_attitude``); the MCAP topic is ``/fmu/out/<name>[<instance>]``.
        fields:
            ULog-style ``(ulog_type, array_size, field_name)`` list (see :mod:`flatuav.logs.px4_topics`).
        instance:
            Multi-instance index (0 for the first).
        schema_name:
            ROS 2 type name; default ``px4_msgs/msg/<CamelCase of name>``.
        formats:
            Extra ULog formats to resolve nested types (default :data:`PX4_FORMATS`).
        mcap_topic, channel_metadata:
            Override the topic name / add channel metadata (e.g. for MAVLink channels).
        """
        full_schema = schema_name or _default_schema(name)
        text, parsed, renames = self._layout(name, list(fields), formats)
        mcap_topic = mcap_topic or topic_name(name, instance)
        if mcap_topic in self._topics:
            raise ValueError(f"topic {mcap_topic} registered twice")
        schema_id = self._schema_id(full_schema, "ros2msg", text.encode())
        channel_meta = {"px4.uorb_name": name, "px4.instance": str(instance), "px4.format": name}
        channel_meta.update(channel_metadata or {})
        if renames:
            channel_meta["px4.renamed_fields"] = json.dumps({r: u for u, r in renames.items()})
        channel_id = self._channel(mcap_topic, schema_id, "cdr", channel_meta)
        handle = TopicHandle(channel_id, mcap_topic, full_schema, parsed.dtype, parsed.flat_names,
                             renames=renames)
        self._topics[mcap_topic] = handle
        return handle

    def _layout(self, name: str, fields: list[Field], formats: dict[str, list[Field]] | None
                ) -> tuple[str, ParsedSchema, dict[str, str]]:
        """Schema text, CDR layout and renamed fields of format ``name``; the instances of a
        topic share them (computed once per format and ``formats`` object)."""
        cached = self._layouts.get(name)
        if cached is not None and cached[0] is formats and cached[1] == fields:
            return cached[2]
        if self._merged[0] is not formats:  # PX4's formats under the log's own, once per log
            self._merged = (formats, {**PX4_FORMATS, **(formats or {})})
        all_formats = self._merged[1]
        if all_formats.get(name) is not fields:
            all_formats = {**all_formats, name: fields}
        parsed = fixed_layout(name, all_formats)
        ulog_flat = [n for n, t in flat_field_names(fields, all_formats) if t != "string"]
        renames = {u: r for u, r in zip(ulog_flat, parsed.flat_names, strict=False) if u != r}
        layout = (ros2msg_text(name, all_formats), parsed, renames)
        self._layouts[name] = (formats, fields, layout)
        return layout

    def raw_topic(self, topic: str, encoding: str, schema_name: str = "",
                  schema_encoding: str = "", schema_data: bytes = b"",
                  metadata: dict[str, str] | None = None) -> TopicHandle:
        """Register a channel of opaque payloads (e.g. raw MAVLink bytes, JSON)."""
        if topic in self._topics:
            return self._topics[topic]
        schema_id = (self._schema_id(schema_name, schema_encoding, schema_data)
                     if schema_name else 0)
        channel_id = self._channel(topic, schema_id, encoding, dict(metadata or {}))
        handle = TopicHandle(channel_id, topic, schema_name, None, [])
        self._topics[topic] = handle
        return handle

    # -- writing -----------------------------------------------------------------------------
    def write_batch(self, handle: TopicHandle, columns: dict[str, np.ndarray],
                    log_time_ns: np.ndarray | None = None) -> int:
        """Encode and queue a batch of messages of one topic; returns the number written.

        Parameters
        ----------
        handle:
            From :meth:`topic`.
        columns:
            pyulog-flat field name -> 1-D array (all the same length). ``timestamp`` (µs since
            boot) is required unless ``log_time_ns`` is given; fields not given are written as 0.
        log_time_ns:
            Optional MCAP log/publish time per message (ns); default ``timestamp * 1000``.
        """
        if handle.dtype is None:
            raise ValueError(f"{handle.topic}: schema has variable-size fields, use write_encoded")
        lengths = {v.shape[0] if type(v) is np.ndarray and v.ndim == 1 else
                   len(np.asarray(v).reshape(-1)) for v in columns.values()}
        if len(lengths) > 1:
            raise ValueError(f"{handle.topic}: columns have different lengths {sorted(lengths)}")
        count = lengths.pop() if lengths else 0
        if count == 0:
            return 0
        if handle.renames:
            columns = {handle.renames.get(k, k): v for k, v in columns.items()}
        if "timestamp" in columns and log_time_ns is None:
            log_time_ns = np.asarray(columns["timestamp"], dtype=np.uint64) * np.uint64(1000)
        unknown = columns.keys() - handle.field_names
        if unknown:
            raise ValueError(f"{handle.topic}: unknown fields {sorted(unknown)[:5]}")
        if log_time_ns is None:
            if "timestamp" not in columns:
                raise ValueError(f"{handle.topic}: need a timestamp column or log_time_ns")
            log_time_ns = np.asarray(columns["timestamp"], dtype=np.uint64) * np.uint64(1000)
        payload = encode_fixed(handle.dtype, columns, count)
        records = fixed_records(handle.channel_id, handle.sequence,
                                payload.view(np.uint8).reshape(count, -1),
                                np.asarray(log_time_ns, dtype=np.uint64))
        handle.sequence += count
        self._chunks.push(records)
        return count

    def write_encoded(self, handle: TopicHandle, payloads: list[bytes],
                      log_time_ns: np.ndarray) -> int:
        """Queue already-encoded payloads (any length) of one channel with their times (ns)."""
        count = len(payloads)
        if count == 0:
            return 0
        log_times = np.asarray(log_time_ns, dtype=np.uint64).reshape(-1)
        if len(log_times) != count:
            raise ValueError(f"{handle.topic}: {count} payloads but {len(log_times)} times")
        records = encoded_records(handle.channel_id, handle.sequence, payloads, log_times)
        handle.sequence += count
        self._chunks.push(records)
        return count

    def write_raw(self, topic: str, data: bytes, log_time_ns: int,
                  encoding: str = "mavlink") -> None:
        """Write one opaque message (e.g. a raw MAVLink packet) on a schemaless channel."""
        handle = self._topics.get(topic) or self.raw_topic(topic, encoding)
        self.write_encoded(handle, [bytes(data)], np.array([log_time_ns], dtype=np.uint64))

    def metadata(self, name: str, values: dict[str, str]) -> None:
        """Write an MCAP metadata record ``name`` with string keys and values."""
        data = metadata_record(name, {str(k): str(v) for k, v in values.items()})
        self._metadata_indexes.append(metadata_index_record(self._out.offset, len(data), name))
        self._metadata_count += 1
        self._write(data)

    # -- chunks ------------------------------------------------------------------------------
    def flush(self) -> None:
        """Write every queued message as chunks and flush the stream.

        One channel per chunk (channels with less than ``chunk_size / 4`` bytes queued share
        one), messages in the order they were written (a ULog's file order, which is
        information too), so a reader of one topic decompresses only its chunks; chunks of a
        flush window cover the same time span. Chunk data are slices of the queued records: no
        copy beyond joining a channel's batches (:meth:`ChunkQueue.flush`).
        """
        self._chunks.flush()

    # -- summary -----------------------------------------------------------------------------
    def close(self, stop_reason: str = "end of run") -> None:
        """Flush, write the summary section and footer, close the file (idempotent).

        ``stop_reason`` goes into the closing ``flatuav.recording`` record of a recording.

        Raises
        ------
        OSError
            The file could not be written (naming it), here or earlier. The file is closed all
            the same: a recording keeps what it had flushed whole (see :meth:`_close_failed`),
            another output is left to its owner to discard. An error already raised by an
            earlier write is not raised again.
        """
        if self._closed:
            return
        reported = self._out.failed
        if reported is None:
            try:
                self.flush()
                if self._recording is not None:
                    self.metadata(META_RECORDING, {**self._recording, "complete": "true",
                                                   "stopped_utc": _utc_now(), "stop_reason": stop_reason})
                write_summary(self._out, [record for _id, record in self._schemas.values()],
                              list(self._channels.values()), self._chunks.stats,
                              self._chunks.chunk_indexes, self._metadata_indexes,
                              self._metadata_count)
                self._closed = True
                if self._owns_stream:
                    self._stream.close()
                return
            except OSError as exc:
                if self._out.failed is None:  # closing the file itself failed (NFS, FUSE)
                    self._out.failed = exc
        self._closed = True
        self._close_failed(stop_reason)
        if reported is None:
            raise self._out.failed

    @property
    def failed(self) -> OSError | None:
        """The write error that stopped this file, or None."""
        return self._out.failed

    def _mark_checkpoint(self) -> None:
        import errno

        if self._owns_stream and os.fstat(self._stream.fileno()).st_nlink == 0:  # removed, or its folder
            raise self._out._failure(FileNotFoundError(errno.ENOENT, "removed while being written"))
        self._checkpoints = self._checkpoints[1 - CHECKPOINTS_KEPT:]
        self._checkpoints.append(_Checkpoint(
            offset=self._out.offset, chunk_indexes=len(self._chunks.chunk_indexes),
            stats=ChunkStats(self._chunks.stats.message_count, self._chunks.stats.start,
                             self._chunks.stats.end, dict(self._chunks.stats.per_channel)),
            metadata_indexes=len(self._metadata_indexes), metadata_count=self._metadata_count,
            schemas=len(self._schemas), channels=len(self._channels)))

    def _close_failed(self, stop_reason: str) -> None:
        """Close a file that stopped taking bytes: a recording is cut back to its last whole
        flush (:class:`_Checkpoint`) and closed there with a ``flatuav.recording`` record saying
        ``complete = false`` and why, the summary and the footer. Where those do not fit, it is
        cut back one flush further (up to :data:`CHECKPOINTS_KEPT`) to make room: a log every
        MCAP reader opens beats its last second. Failing that, it ends at the last whole flush
        with the closing record alone, or without it (our reader recovers every flushed chunk
        and calls the log incomplete)."""

        if not self._owns_stream:
            return
        fd = self._stream.fileno()
        keep = os.dup(fd)
        null = os.open(os.devnull, os.O_WRONLY)  # the buffered rest goes nowhere, not after the cut
        os.dup2(null, fd)
        os.close(null)
        try:
            self._stream.close()
        except OSError:
            pass
        try:
            if self._recording is None or not self._checkpoints:
                return
            failure = self._out.failed
            reason = stop_reason if "write error" in stop_reason else \
                f"stopped by a write error ({failure.strerror or failure}); {stop_reason}"
            closing = metadata_record(META_RECORDING, {**self._recording, "complete": "false",
                                                       "stopped_utc": _utc_now(), "stop_reason": reason})
            for point in reversed(self._checkpoints):
                if self._try_close_at(keep, point, closing):
                    return
            point = self._checkpoints[-1]
            os.ftruncate(keep, point.offset)
            try:  # no summary fits anywhere: the closing record alone
                _write_all(keep, closing, point.offset)
            except OSError:
                os.ftruncate(keep, point.offset)
        except OSError:
            pass
        finally:
            os.close(keep)

    def _try_close_at(self, fd: int, point: _Checkpoint, closing: bytes) -> bool:
        """Cut the file at ``point`` and write ``closing``, the summary and the footer there;
        True if the file system took them (else the file is left cut at ``point``)."""
        os.ftruncate(fd, point.offset)
        tail = RecordStream(io.BytesIO())
        tail.offset = point.offset
        indexes = [*self._metadata_indexes[:point.metadata_indexes],
                   metadata_index_record(point.offset, len(closing), META_RECORDING)]
        tail.write(closing)
        write_summary(tail, [record for _id, record in self._schemas.values()][:point.schemas],
                      list(self._channels.values())[:point.channels], point.stats,
                      self._chunks.chunk_indexes[:point.chunk_indexes], indexes, point.metadata_count + 1)
        try:
            _write_all(fd, tail.stream.getvalue(), point.offset)
            return True
        except OSError:
            os.ftruncate(fd, point.offset)
            return False


#: How many flushes back a recording that filled its disk may be cut to make room for its
#: summary (a flush is about a second of a run).
CHECKPOINTS_KEPT = 8


def write_summary(out: RecordStream, schemas: list[bytes], channels: list[bytes],
                  stats: ChunkStats, chunk_indexes: list[bytes],
                  metadata_indexes: list[bytes], metadata_count: int) -> None:
    """Write DataEnd, the summary section, the footer and the closing magic, then flush.

    The summary repeats every Schema and Channel, then one Statistics record, the ChunkIndex and
    MetadataIndex records, and a SummaryOffset per group; the Footer's CRC covers the summary and
    the Footer's own leading fields (MCAP spec, "Footer").

    Parameters
    ----------
    out:
        The file's stream (its offset locates the summary).
    schemas, channels:
        Every Schema and Channel record written in the data section, in id order (bytes).
    stats:
        Message statistics of all chunks.
    chunk_indexes, metadata_indexes:
        One index record (bytes) per chunk / metadata record written.
    metadata_count:
        Number of metadata records written.
    """
    out.write(data_end_record(0))
    summary_start = out.offset
    summary: list[bytes] = []
    size = 0
    offsets: list[bytes] = []

    def group(opcode: int, records: list[bytes]) -> None:
        nonlocal size
        if not records:
            return
        length = sum(len(record) for record in records)
        summary.extend(records)
        offsets.append(summary_offset_record(opcode, summary_start + size, length))
        size += length

    group(Opcode.SCHEMA, schemas)
    group(Opcode.CHANNEL, channels)
    group(Opcode.STATISTICS, [statistics_record(
        stats.message_count, len(schemas), len(channels), 0, metadata_count, len(chunk_indexes),
        stats.start or 0, stats.end, dict(stats.per_channel))])
    group(Opcode.CHUNK_INDEX, chunk_indexes)
    group(Opcode.METADATA_INDEX, metadata_indexes)
    summary_offset_start = summary_start + size
    summary_data = b"".join(summary + offsets)
    out.write(summary_data)
    footer_prefix = bytes([int(Opcode.FOOTER)]) + (20).to_bytes(8, "little")
    footer_prefix += summary_start.to_bytes(8, "little")
    footer_prefix += summary_offset_start.to_bytes(8, "little")
    crc = zlib.crc32(footer_prefix, zlib.crc32(summary_data))
    out.write(footer_record(summary_start, summary_offset_start, crc))
    out.write(MCAP0_MAGIC)
    out.flush()


def _write_all(fd: int, data: bytes, offset: int) -> None:
    """``os.pwrite`` all of ``data`` at ``offset`` (a short write continues), then fsync."""

    view = memoryview(data)
    while view:
        written = os.pwrite(fd, view, offset)
        view, offset = view[written:], offset + written
    os.fsync(fd)


def _utc_now() -> str:
    import datetime

    return datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")


def _default_schema(name: str) -> str:
    return schema_name(name)


__all__ = ["CDR_HEADER", "LogWriter", "TopicHandle"]
