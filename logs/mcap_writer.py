"""Streaming MCAP writer with px4_msgs ``ros2msg`` schemas and numpy-vectorised CDR encoding.

Records are those of the MCAP spec (serialised with the ``mcap`` library's record classes); only
the message records inside chunks are built with numpy, a whole batch of a topic at once. Schemas
and channels go to the data section as soon as a topic is registered and every chunk is written
when full (or on :meth:`LogWriter.flush`), so a file whose writer died before :meth:`close` still
holds every flushed chunk; :func:`flatuav.logs.open_log` recovers such a file by scanning it.

Time base: ``log_time`` and ``publish_time`` are the message's ``timestamp`` field (µs since PX4
boot) times 1000, i.e. ns since boot, unless the caller passes its own ``log_time_ns``.

This module registers schemas and channels and is the public face; the work is split into
:mod:`flatuav.logs.mcap_records` (a batch of messages -> Message records, numpy), :mod:`flatuav.logs.mcap_chunks`
(queue -> Chunk + MessageIndex records, the crash-safe flushing) and :mod:`flatuav.logs.mcap_summary`
(summary section and footer written by :meth:`LogWriter.close`).

Topics: :func:`flatuav.logs.px4_topics.topic_name` (``/fmu/out/<uorb_name>``, instance ``n > 0`` appended
as ``/fmu/out/<uorb_name><n>``); channel metadata ``px4.uorb_name``, ``px4.instance``,
``px4.format``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO

import numpy as np
from mcap.data_stream import RecordBuilder
from mcap.records import Channel, Header, MetadataIndex, Schema
from mcap.writer import MCAP0_MAGIC

from .cdr import CDR_HEADER, encode_fixed, fixed_layout, ros2msg_text
from .mcap_chunks import ChunkQueue, RecordStream
from .mcap_records import encoded_records, fixed_records, metadata_record
from .mcap_summary import write_summary
from .px4_topics import PX4_FORMATS, Field, flat_field_names, schema_name, topic_name

LIBRARY = "flatuav.logs.mcap_writer"
PROFILE = "ros2"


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

    Examples
    --------
    >>> with LogWriter("/tmp/x.mcap") as log:                        # doctest: +SKIP
    ...     att = log.topic("vehicle_attitude", PX4_FORMATS["vehicle_attitude"])
    ...     log.write_batch(att, {"timestamp": t_us, "q[0]": qw, ...})
    """

    def __init__(self, path: str | Path | IO[bytes], metadata: dict[str, dict[str, str]] | None = None,
                 chunk_size: int = 1 << 20, compression: str = "zstd",
                 buffer_size: int = 8 << 20) -> None:
        if isinstance(path, (str, Path)):
            self._stream: IO[bytes] = open(path, "wb")  # noqa: SIM115 - closed in close()
            self._owns_stream = True
        else:
            self._stream = path
            self._owns_stream = False
        self._out = RecordStream(self._stream)
        self._chunks = ChunkQueue(self._out, chunk_size, buffer_size, compression)
        self._schemas: dict[tuple[str, str, bytes], Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._topics: dict[str, TopicHandle] = {}
        self._metadata_indexes: list[MetadataIndex] = []
        self._metadata_count = 0
        self._closed = False
        self._write(MCAP0_MAGIC)
        builder = RecordBuilder()
        Header(profile=PROFILE, library=LIBRARY).write(builder)
        self._write(builder.end())
        for name, values in (metadata or {}).items():
            self.metadata(name, values)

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
            schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
            self._schemas[key] = schema
            builder = RecordBuilder()
            schema.write(builder)
            self._write(builder.end())
        return schema.id

    def _channel(self, topic: str, schema_id: int, encoding: str,
                 metadata: dict[str, str]) -> int:
        channel = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=encoding,
                          schema_id=schema_id, metadata=metadata)
        self._channels[channel.id] = channel
        builder = RecordBuilder()
        channel.write(builder)
        self._write(builder.end())
        return channel.id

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
        all_formats = dict(PX4_FORMATS)
        if formats:
            all_formats.update(formats)
        all_formats[name] = list(fields)
        full_schema = schema_name or _default_schema(name)
        text = ros2msg_text(name, all_formats)
        parsed = fixed_layout(name, all_formats)
        mcap_topic = mcap_topic or topic_name(name, instance)
        if mcap_topic in self._topics:
            raise ValueError(f"topic {mcap_topic} registered twice")
        ulog_flat = [n for n, t in flat_field_names(all_formats[name], all_formats) if t != "string"]
        renames = {u: r for u, r in zip(ulog_flat, parsed.flat_names, strict=False) if u != r}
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
        lengths = {len(np.asarray(v).reshape(-1)) for v in columns.values()}
        if len(lengths) > 1:
            raise ValueError(f"{handle.topic}: columns have different lengths {sorted(lengths)}")
        count = lengths.pop() if lengths else 0
        if count == 0:
            return 0
        if handle.renames:
            columns = {handle.renames.get(k, k): v for k, v in columns.items()}
        if "timestamp" in columns and log_time_ns is None:
            log_time_ns = np.asarray(columns["timestamp"], dtype=np.uint64) * np.uint64(1000)
        unknown = set(columns) - set(handle.flat_names)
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
        self._metadata_indexes.append(MetadataIndex(offset=self._out.offset, length=len(data),
                                                    name=name))
        self._metadata_count += 1
        self._write(data)

    # -- chunks ------------------------------------------------------------------------------
    def flush(self) -> None:
        """Write every queued message as chunks and flush the stream.

        One channel per chunk (channels with less than ``chunk_size / 4`` bytes queued share
        one), messages in the order they were written (a ULog's file order, which is
        information too), so a reader of one topic decompresses only its chunks; chunks of a
        flush window cover the same time span. Chunk data are slices of the queued records: no
        copy beyond joining a channel's batches (:meth:`flatuav.logs.mcap_chunks.ChunkQueue.flush`).
        """
        self._chunks.flush()

    # -- summary -----------------------------------------------------------------------------
    def close(self) -> None:
        """Flush, write the summary section and footer, close the file (idempotent)."""
        if self._closed:
            return
        self.flush()
        self._closed = True
        write_summary(self._out, list(self._schemas.values()), list(self._channels.values()),
                      self._chunks.stats, self._chunks.chunk_indexes, self._metadata_indexes,
                      self._metadata_count)
        if self._owns_stream:
            self._stream.close()


def _default_schema(name: str) -> str:
    return schema_name(name)


__all__ = ["CDR_HEADER", "LogWriter", "TopicHandle"]
