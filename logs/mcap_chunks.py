"""Crash-safe chunking of queued MCAP message records: the flushing half of the writer.

:class:`ChunkQueue` holds the message records :class:`flatuav.logs.mcap_writer.LogWriter` queues
(:mod:`flatuav.logs.mcap_records`) and writes them as Chunk records, each followed at once by its
MessageIndex records, when the queue reaches ``buffer_size`` or on :meth:`ChunkQueue.flush`. The
stream is flushed after every flush window, so a file whose writer died before ``close`` still
holds every flushed chunk whole (:func:`flatuav.logs.open_log` recovers it by scanning). It keeps the
ChunkIndex records and message statistics that the summary section (:mod:`flatuav.logs.mcap_summary`)
needs. Times are ns; no frame applies.
"""

from __future__ import annotations

import io
import zlib
from dataclasses import dataclass, field
from typing import IO

import numpy as np

try:
    import zstandard
except ImportError:  # pragma: no cover - mcap depends on it
    zstandard = None

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import Chunk, ChunkIndex

from .mcap_records import PendingRecords, join_pending
from .ulog_scan import gather_segments


class RecordStream:
    """The output byte stream and the offset of the next byte written to it."""

    def __init__(self, stream: IO[bytes]) -> None:
        self.stream = stream
        self.offset = 0

    def write(self, data: bytes | memoryview) -> None:
        """Write ``data`` and advance :attr:`offset` by its length."""
        self.stream.write(data)
        self.offset += len(data)


@dataclass
class ChunkStats:
    """Message statistics of the chunks written so far (times in ns)."""

    message_count: int = 0
    start: int | None = None
    end: int = 0
    per_channel: dict[int, int] = field(default_factory=dict)


class ChunkQueue:
    """Queue of message records written out as chunks (with message indexes).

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
        self.chunk_indexes: list[ChunkIndex] = []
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
            self._out.stream.flush()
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
        self._out.stream.flush()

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
        chunk = Chunk(compression=self.compression, data=compressed,
                      message_start_time=start_time, message_end_time=end_time,
                      uncompressed_crc=zlib.crc32(data), uncompressed_size=len(data))
        builder = RecordBuilder()
        chunk.write(builder)
        chunk_bytes = builder.end()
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
            pairs = np.empty((len(group), 2), dtype="<u8")
            pairs[:, 0] = times[group]
            pairs[:, 1] = out_offsets[group]
            body = pairs.tobytes()
            index_offsets[channel_id] = index_start + index_buffer.tell()
            index_buffer.write(bytes([int(Opcode.MESSAGE_INDEX)]))
            index_buffer.write((2 + 4 + len(body)).to_bytes(8, "little"))
            index_buffer.write(channel_id.to_bytes(2, "little"))
            index_buffer.write(len(body).to_bytes(4, "little"))
            index_buffer.write(body)
            self.stats.per_channel[channel_id] = (self.stats.per_channel.get(channel_id, 0)
                                                  + len(group))
        index_bytes = index_buffer.getvalue()
        self._out.write(index_bytes)
        self.chunk_indexes.append(ChunkIndex(
            message_start_time=start_time, message_end_time=end_time,
            chunk_start_offset=chunk_offset, chunk_length=len(chunk_bytes),
            message_index_offsets=index_offsets, message_index_length=len(index_bytes),
            compression=self.compression, compressed_size=len(compressed),
            uncompressed_size=len(data)))
        self.stats.message_count += len(sizes)
        self.stats.start = start_time if self.stats.start is None else min(self.stats.start,
                                                                           start_time)
        self.stats.end = max(self.stats.end, end_time)
