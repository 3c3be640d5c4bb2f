"""Byte encoding of MCAP records (MCAP spec, "Records") for the writer: the bytes of ``mcap.records``'
``write`` methods without importing it (its dataclasses were ~15 ms of each ``flatuav convert``'s
start-up); a batch of one channel's messages is built with numpy at once. Times in ns."""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np


class Opcode:
    """MCAP record opcodes (``mcap.opcode.Opcode``'s values)."""

    HEADER = 0x01
    FOOTER = 0x02
    SCHEMA = 0x03
    CHANNEL = 0x04
    MESSAGE = 0x05
    CHUNK = 0x06
    MESSAGE_INDEX = 0x07
    CHUNK_INDEX = 0x08
    STATISTICS = 0x0B
    METADATA = 0x0C
    METADATA_INDEX = 0x0D
    SUMMARY_OFFSET = 0x0E
    DATA_END = 0x0F

#: Message record header: opcode, record length, channel id, sequence, log time, publish time.
RECORD_HEADER = np.dtype([("opcode", "u1"), ("length", "<u8"), ("channel_id", "<u2"),
                          ("sequence", "<u4"), ("log_time", "<u8"), ("publish_time", "<u8")])
MESSAGE_OVERHEAD = 2 + 4 + 8 + 8  # record content before the payload


@dataclass
class PendingRecords:
    """Message records waiting for the next chunk (one batch of one channel)."""

    channel_id: int
    records: np.ndarray  # flat uint8, all records of the batch back to back
    starts: np.ndarray  # record start offsets into ``records``
    log_times: np.ndarray  # ns


def fixed_records(channel_id: int, first_sequence: int, payload: np.ndarray,
                  log_times: np.ndarray) -> PendingRecords:
    """Message records of a batch of equal-size payloads, built as one structured array.

    Parameters
    ----------
    channel_id:
        MCAP channel id of every record.
    first_sequence:
        Sequence number of the first record (the next ones count up, wrapping at 2**32).
    payload:
        ``(count, size)`` uint8 array, one encoded message per row.
    log_times:
        ``(count,)`` uint64 log (= publish) time per message, ns.

    Returns
    -------
    PendingRecords
        The records back to back, with their start offsets and times.
    """
    count, size = payload.shape
    record_dtype = np.dtype([("header", RECORD_HEADER), ("data", "u1", (size,))])
    records = np.empty(count, dtype=record_dtype)
    header = records["header"]
    header["opcode"] = int(Opcode.MESSAGE)
    header["length"] = MESSAGE_OVERHEAD + size
    header["channel_id"] = channel_id
    header["sequence"] = np.arange(first_sequence, first_sequence + count, dtype=np.uint64
                                   ).astype(np.uint32)
    header["log_time"] = log_times
    header["publish_time"] = log_times
    records["data"] = payload
    starts = np.arange(count, dtype=np.int64) * record_dtype.itemsize
    return PendingRecords(channel_id, records.view(np.uint8).reshape(-1), starts, log_times)


def encoded_records(channel_id: int, first_sequence: int, payloads: list[bytes],
                    log_times: np.ndarray) -> PendingRecords:
    """Message records of already-encoded payloads of any length (headers built with numpy).

    Parameters
    ----------
    channel_id:
        MCAP channel id of every record.
    first_sequence:
        Sequence number of the first record (the next ones count up, wrapping at 2**32).
    payloads:
        One ``bytes`` per message (at least one).
    log_times:
        ``(len(payloads),)`` uint64 log (= publish) time per message, ns.

    Returns
    -------
    PendingRecords
        The records back to back, with their start offsets and times.
    """
    count = len(payloads)
    sizes = np.fromiter((len(p) for p in payloads), dtype=np.int64, count=count)
    headers = np.empty(count, dtype=RECORD_HEADER)
    headers["opcode"] = int(Opcode.MESSAGE)
    headers["length"] = MESSAGE_OVERHEAD + sizes
    headers["channel_id"] = channel_id
    headers["sequence"] = (np.arange(count, dtype=np.uint64) + first_sequence).astype(np.uint32)
    headers["log_time"] = log_times
    headers["publish_time"] = log_times
    header_bytes = headers.tobytes()
    hsize = RECORD_HEADER.itemsize
    parts = []
    for index, payload in enumerate(payloads):
        parts.append(header_bytes[index * hsize:(index + 1) * hsize])
        parts.append(payload)
    flat = np.frombuffer(b"".join(parts), dtype=np.uint8)
    starts = np.zeros(count, dtype=np.int64)
    np.cumsum(sizes[:-1] + hsize, out=starts[1:])
    return PendingRecords(channel_id, flat, starts, log_times)


def join_pending(parts: list[PendingRecords]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Records, record starts and log times of one channel's queued batches, in order."""
    if len(parts) == 1:
        return parts[0].records, parts[0].starts, parts[0].log_times
    bases = np.cumsum([0] + [len(p.records) for p in parts[:-1]])
    return (np.concatenate([p.records for p in parts]),
            np.concatenate([p.starts + base for p, base in zip(parts, bases, strict=True)]),
            np.concatenate([p.log_times for p in parts]))


def message_index_record(channel_id: int, times: np.ndarray, offsets: np.ndarray) -> bytes:
    """A MessageIndex record (opcode 0x07): channel id, then (log time, offset in chunk) pairs."""
    pairs = np.empty((len(times), 2), dtype="<u8")
    pairs[:, 0] = times
    pairs[:, 1] = offsets
    body = pairs.tobytes()
    return (bytes([int(Opcode.MESSAGE_INDEX)]) + (2 + 4 + len(body)).to_bytes(8, "little")
            + channel_id.to_bytes(2, "little") + len(body).to_bytes(4, "little") + body)


def _prefixed(text: str) -> bytes:
    # MCAP strings are UTF-8: a file name's undecodable bytes (lone surrogates) become "\\xff"
    try:
        raw = text.encode()
    except UnicodeEncodeError:
        raw = text.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace").encode()
    return len(raw).to_bytes(4, "little") + raw


def metadata_record(name: str, values: dict[str, str]) -> bytes:
    """An MCAP Metadata record (opcode 0x0C: name, then a map of string pairs), in one join;
    same bytes as ``mcap.records.Metadata.write`` without a struct call per string."""
    pairs = b"".join(_prefixed(k) + _prefixed(v) for k, v in values.items())
    body = _prefixed(name) + len(pairs).to_bytes(4, "little") + pairs
    return bytes([int(Opcode.METADATA)]) + len(body).to_bytes(8, "little") + body


def _record(opcode: int, body: bytes) -> bytes:
    """opcode (uint8), body length (uint64), body."""
    return struct.pack("<BQ", opcode, len(body)) + body


def _text(value: str) -> bytes:
    """An MCAP string: uint32 length, UTF-8 bytes (strict, as ``mcap.records``)."""
    raw = value.encode()
    return struct.pack("<I", len(raw)) + raw


def header_record(profile: str, library: str) -> bytes:
    """Header (0x01): profile, library."""
    return _record(Opcode.HEADER, _text(profile) + _text(library))


def footer_record(summary_start: int, summary_offset_start: int, summary_crc: int) -> bytes:
    """Footer (0x02): summary start, summary offset start, summary CRC."""
    return _record(Opcode.FOOTER, struct.pack("<QQI", summary_start, summary_offset_start,
                                              summary_crc))


def schema_record(schema_id: int, name: str, encoding: str, data: bytes) -> bytes:
    """Schema (0x03): id, name, encoding, data (uint32-prefixed)."""
    return _record(Opcode.SCHEMA, struct.pack("<H", schema_id) + _text(name) + _text(encoding)
                   + struct.pack("<I", len(data)) + data)


def channel_record(channel_id: int, schema_id: int, topic: str, message_encoding: str,
                   metadata: dict[str, str]) -> bytes:
    """Channel (0x04): id, schema id, topic, message encoding, metadata map."""
    pairs = b"".join(_text(k) + _text(v) for k, v in metadata.items())
    return _record(Opcode.CHANNEL, struct.pack("<HH", channel_id, schema_id) + _text(topic)
                   + _text(message_encoding) + struct.pack("<I", len(pairs)) + pairs)


def chunk_record(start_time: int, end_time: int, uncompressed_size: int, uncompressed_crc: int,
                 compression: str, data: bytes) -> bytes:
    """Chunk (0x06): start / end time, uncompressed size and CRC, compression, records
    (uint64-prefixed)."""
    return _record(Opcode.CHUNK, struct.pack("<QQQI", start_time, end_time, uncompressed_size,
                                             uncompressed_crc) + _text(compression)
                   + struct.pack("<Q", len(data)) + data)


def chunk_index_record(start_time: int, end_time: int, chunk_start_offset: int,
                       chunk_length: int, message_index_offsets: dict[int, int],
                       message_index_length: int, compression: str, compressed_size: int,
                       uncompressed_size: int) -> bytes:
    """ChunkIndex (0x08): times, the chunk's offset and length, its message indexes' offsets per
    channel and length, compression, compressed and uncompressed size."""
    offsets = b"".join(struct.pack("<HQ", c, o) for c, o in message_index_offsets.items())
    return _record(Opcode.CHUNK_INDEX, struct.pack("<QQQQI", start_time, end_time,
                                                   chunk_start_offset, chunk_length, len(offsets))
                   + offsets + struct.pack("<Q", message_index_length) + _text(compression)
                   + struct.pack("<QQ", compressed_size, uncompressed_size))


def statistics_record(message_count: int, schema_count: int, channel_count: int,
                      attachment_count: int, metadata_count: int, chunk_count: int,
                      start_time: int, end_time: int,
                      channel_message_counts: dict[int, int]) -> bytes:
    """Statistics (0x0B): counts, message start / end time, messages per channel."""
    counts = b"".join(struct.pack("<HQ", c, n) for c, n in channel_message_counts.items())
    return _record(Opcode.STATISTICS, struct.pack(
        "<QHIIIIQQI", message_count, schema_count, channel_count, attachment_count,
        metadata_count, chunk_count, start_time, end_time, len(counts)) + counts)


def metadata_index_record(offset: int, length: int, name: str) -> bytes:
    """MetadataIndex (0x0D): the Metadata record's offset and length, its name."""
    return _record(Opcode.METADATA_INDEX, struct.pack("<QQ", offset, length) + _text(name))


def summary_offset_record(group_opcode: int, group_start: int, group_length: int) -> bytes:
    """SummaryOffset (0x0E): a summary group's opcode, start and length."""
    return _record(Opcode.SUMMARY_OFFSET, struct.pack("<BQQ", group_opcode, group_start,
                                                      group_length))


def data_end_record(data_section_crc: int) -> bytes:
    """DataEnd (0x0F): the data section's CRC (0: not computed)."""
    return _record(Opcode.DATA_END, struct.pack("<I", data_section_crc))
