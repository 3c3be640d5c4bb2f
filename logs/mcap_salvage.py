"""Salvage the records of a damaged MCAP file: skip a bad record and resync on the next valid one."""

from __future__ import annotations

import io
import mmap
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.stream_reader import breakup_chunk

__all__ = ["SalvageReport", "Skipped", "salvage_records"]

MAGIC = b"\x89MCAP0\r\n"
_HEAD = 9  # opcode + uint64 length
_MAX_LISTED = 20  # skipped ranges listed one by one; the rest are only counted

_PARSERS: dict[int, Callable[[ReadDataStream, int], McapRecord]] = {
    Opcode.HEADER: lambda s, n: Header.read(s),
    Opcode.FOOTER: lambda s, n: Footer.read(s),
    Opcode.SCHEMA: lambda s, n: Schema.read(s),
    Opcode.CHANNEL: lambda s, n: Channel.read(s),
    Opcode.MESSAGE: lambda s, n: Message.read(s, n),
    Opcode.CHUNK: lambda s, n: Chunk.read(s),
    Opcode.MESSAGE_INDEX: lambda s, n: MessageIndex.read(s),
    Opcode.CHUNK_INDEX: lambda s, n: ChunkIndex.read(s),
    Opcode.ATTACHMENT: lambda s, n: Attachment.read(s),
    Opcode.ATTACHMENT_INDEX: lambda s, n: AttachmentIndex.read(s),
    Opcode.STATISTICS: lambda s, n: Statistics.read(s),
    Opcode.METADATA: lambda s, n: Metadata.read(s),
    Opcode.METADATA_INDEX: lambda s, n: MetadataIndex.read(s),
    Opcode.SUMMARY_OFFSET: lambda s, n: SummaryOffset.read(s),
    Opcode.DATA_END: lambda s, n: DataEnd.read(s),
}


@dataclass(frozen=True)
class Skipped:
    """A damaged byte range that was skipped (offsets in the file, bytes)."""

    offset: int
    length: int
    reason: str


@dataclass
class SalvageReport:
    """What a salvage scan skipped: a bounded list of ranges plus totals (never raw bytes)."""

    skipped: list[Skipped] = field(default_factory=list)
    skipped_ranges: int = 0
    skipped_bytes: int = 0
    bad_chunks: int = 0

    def add(self, offset: int, length: int, reason: str) -> None:
        """Count one skipped range; keep its details while fewer than 20 are listed."""
        self.skipped_ranges += 1
        self.skipped_bytes += length
        if len(self.skipped) < _MAX_LISTED:
            self.skipped.append(Skipped(offset, length, reason[:120]))

    def summary(self) -> str:
        """One line: counts, then the first ranges as ``offset+length``."""
        if not self.skipped_ranges:
            return "nothing skipped"
        listed = ", ".join(f"{s.offset}+{s.length} ({s.reason})" for s in self.skipped[:5])
        more = self.skipped_ranges - min(5, len(self.skipped))
        return (f"skipped {self.skipped_ranges} damaged range(s), {self.skipped_bytes} bytes"
                + (f", {self.bad_chunks} chunk(s) failing their CRC" if self.bad_chunks else "")
                + f": {listed}" + (f" and {more} more" if more > 0 else ""))


class _ExactBytes(io.BytesIO):
    """A body whose reads must be whole: mcap's ``ReadDataStream`` accepts a short read, so a
    field whose length prefix runs past the record would parse, truncated."""

    def read(self, size: int | None = -1) -> bytes:
        data = super().read(size)
        if size is not None and size >= 0 and len(data) < size:
            raise EOFError("field runs past the record")
        return data


def _parse(buf: mmap.mmap | bytes, pos: int, end: int, follow: bool = True) -> McapRecord | None:
    """The record at ``pos`` when it is whole and valid, else None.

    Most record bodies delimit their own fields: one that fills its length exactly is valid
    whatever follows (the next record may be the damaged one); one that does not (a damaged
    length, or a newer writer's extended record) only when a valid record follows it (``follow``:
    checked one record deep). A message's data is the rest of its length, so a message is valid
    when the byte after it starts a record."""
    if end - pos < _HEAD:
        return None
    opcode = buf[pos]
    parser = _PARSERS.get(opcode)
    if parser is None:
        return None
    length = int.from_bytes(buf[pos + 1:pos + _HEAD], "little")
    stop = pos + _HEAD + length
    if stop > end:
        return None
    stream = ReadDataStream(_ExactBytes(buf[pos + _HEAD:stop]))
    try:
        record = parser(stream, length)
    except Exception:  # noqa: BLE001 - any parse failure means "not a valid record here"
        return None
    if opcode != Opcode.MESSAGE and stream.count == length:
        return record  # fields that fill the length exactly: whatever follows may be damaged
    if stop < end and buf[stop] not in _PARSERS and buf[stop:stop + len(MAGIC)] != MAGIC:
        return None  # a message's data is "the rest": only what follows checks its length
    if opcode != Opcode.MESSAGE and not (follow and (stop >= end or _parse(buf, stop, end, False)
                                                     is not None)):
        return None
    return record


def _chained(buf: mmap.mmap | bytes, pos: int, end: int) -> bool:
    """True when the record after the one at ``pos`` is valid too (or the data ends there).

    A resync candidate found inside damaged bytes must be followed by a second valid record, so a
    chance look-alike (a known opcode with a small length) is not taken for a record.
    """
    stop = pos + _HEAD + int.from_bytes(buf[pos + 1:pos + _HEAD], "little")
    return stop >= end or _parse(buf, stop, end) is not None


def _resync(buf: mmap.mmap | bytes, start: int, end: int) -> int:
    """Offset of the next valid record at or after ``start`` (``end`` when there is none)."""
    window = 1 << 20
    pos = start
    while pos < end:
        stop = min(end, pos + window)
        view = np.frombuffer(buf, dtype=np.uint8, count=stop - pos, offset=pos)
        for candidate in np.flatnonzero((view >= 1) & (view <= 15)):
            at = pos + int(candidate)
            if _parse(buf, at, end) is not None and _chained(buf, at, end):
                return at
        pos = stop
    return end


def salvage_records(path: Path, report: SalvageReport) -> Iterator[tuple[int, McapRecord]]:
    """Yield ``(offset, record)`` for every valid record of the file, chunks broken up.

    Damaged records are skipped and counted in ``report``; the scan resyncs on the next valid
    record, so one bad byte loses at most the record (or chunk) it is in.

    Notes
    -----
    Used when a file has no usable summary (its writer died, or bytes were damaged). A record is
    ``opcode (1 byte) | length (uint64 LE) | body`` (MCAP specification, "Records"); a record is valid
    when its opcode is known, its length fits the file, its body parses with the mcap library and
    fills that length (or a valid record follows), and the byte after it starts another record (or
    ends the file). Chunks are kept only when their CRC holds.
    """
    with open(path, "rb") as handle:
        size = Path(path).stat().st_size
        if size == 0:
            return
        buf = mmap.mmap(handle.fileno(), 0, access=mmap.ACCESS_READ)
        try:
            pos = len(MAGIC) if buf[:len(MAGIC)] == MAGIC else 0
            end = size - len(MAGIC) if buf[size - len(MAGIC):] == MAGIC else size
            while pos < end:
                record = _parse(buf, pos, end)
                if record is None:
                    nxt = _resync(buf, pos + 1, end)
                    report.add(pos, nxt - pos, f"opcode 0x{buf[pos]:02x} not a valid record")
                    pos = nxt
                    continue
                length = int.from_bytes(buf[pos + 1:pos + _HEAD], "little")
                if isinstance(record, Chunk):
                    try:
                        inner = breakup_chunk(record, validate_crc=True)
                    except Exception as exc:  # noqa: BLE001 - a bad chunk loses its messages only
                        report.bad_chunks += 1
                        report.add(pos, _HEAD + length, f"chunk: {type(exc).__name__}")
                        inner = []
                    for item in inner:
                        yield pos, item
                else:
                    yield pos, record
                pos += _HEAD + length
        finally:
            buf.close()
