"""Byte encoding of MCAP Message, MessageIndex and Metadata records (MCAP spec), for the writer.

Message records of a batch of one channel are built with numpy at once. Times are ns; bytes only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from mcap.opcode import Opcode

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
    raw = text.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace").encode()
    return len(raw).to_bytes(4, "little") + raw


def metadata_record(name: str, values: dict[str, str]) -> bytes:
    """An MCAP Metadata record (opcode 0x0C: name, then a map of string pairs), in one join;
    same bytes as ``mcap.records.Metadata.write`` without a struct call per string."""
    pairs = b"".join(_prefixed(k) + _prefixed(v) for k, v in values.items())
    body = _prefixed(name) + len(pairs).to_bytes(4, "little") + pairs
    return bytes([int(Opcode.METADATA)]) + len(body).to_bytes(8, "little") + body
