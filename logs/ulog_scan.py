"""Walk the message stream of a ULog data section (numba), the way pyulog 1.3.0 does.

The walk only looks at the 3-byte message headers (``uint16 msg_size, uint8 msg_type``), so it
runs at memory speed. It reproduces ``ULog._read_file_data`` of pyulog 1.3.0
(``pyulog/core.py``) step by step, so the messages it finds are exactly those pyulog would parse:

* a message whose payload runs past the end of the file ends the walk (truncated log);
* a message past ``read_until`` (the next appended-data offset) ends the segment;
* an unknown type with ``msg_type == 0``, ``msg_size == 0`` or ``msg_size > 10000`` is corruption:
  the walk steps one byte past the header start and searches the rest of the file for the sync
  sequence (``ULog.SYNC_BYTES``); the first failed search disables later searches;
* another unknown type (``R``, ``F`` or a future one) is skipped, and the sync sequence is searched
  in its payload only.

Unlike pyulog, every such event is recorded with its file offset so the converter can report what
it skipped and where.
"""

from __future__ import annotations

import numba
import numpy as np

from flatuav.numba_cache import drop_stale_numba_cache

drop_stale_numba_cache(__file__, __name__)

SYNC_BYTES = np.frombuffer(b"\x2f\x73\x13\x20\x25\x0c\xbb\x12", dtype=np.uint8)

#: Message types pyulog handles in the data section: I M P Q A L C D O S.
KNOWN_DATA_TYPES = np.zeros(256, dtype=np.bool_)
for _code in b"IMPQALCDOS":
    KNOWN_DATA_TYPES[_code] = True

# Event kinds recorded by the walk.
EV_TRUNCATED_HEADER = 1  # fewer than 3 bytes left at the end: (offset, bytes left, 3)
EV_TRUNCATED_MESSAGE = 2  # payload cut by the end of the file: (offset, bytes present, msg_size)
EV_CORRUPT_HEADER = 3  # type 0 / size 0 / size > 10000, a run: (first, last offset, count)
EV_UNKNOWN_TYPE = 4  # unknown but plausible type, skipped: (offset, msg_type, msg_size)
EV_RESYNC = 5  # skipped bytes up to a sync sequence: (from offset, to offset, 0)
EV_NO_SYNC = 6  # no sync sequence in the rest of the file: (from offset, 0, 0)
EV_SEGMENT_END = 7  # read_until (appended-data offset) reached: (offset, read_until, 0)

EVENT_NAMES = {
    EV_TRUNCATED_HEADER: "truncated message header at end of file",
    EV_TRUNCATED_MESSAGE: "truncated message at end of file",
    EV_CORRUPT_HEADER: "corrupt message header",
    EV_UNKNOWN_TYPE: "unknown message type skipped",
    EV_RESYNC: "bytes skipped up to the next sync sequence",
    EV_NO_SYNC: "no sync sequence found after corruption",
    EV_SEGMENT_END: "end of segment (appended data follows)",
}


@numba.njit(cache=True)
def _find(buf: np.ndarray, start: int, stop: int, pattern: np.ndarray) -> int:
    """First index >= start where ``pattern`` fits entirely before ``stop``, or -1."""
    m = pattern.shape[0]
    last = stop - m
    i = start
    while i <= last:
        if buf[i] == pattern[0]:
            j = 1
            while j < m and buf[i + j] == pattern[j]:
                j += 1
            if j == m:
                return i
        i += 1
    return -1


@numba.njit(cache=True)
def _add_event(events, n_events, kind, a, b, c):  # pragma: no cover - compiled
    """Write event ``(kind, a, b, c)`` at row ``n_events`` if ``events`` has room; the new count."""
    if n_events >= events.shape[0]:
        return n_events
    events[n_events, 0] = kind
    events[n_events, 1] = a
    events[n_events, 2] = b
    events[n_events, 3] = c
    return n_events + 1


@numba.njit(cache=True)
def _walk(buf, start, read_until, has_sync, known, sync, fill, offsets, types, sizes,
          events):  # pragma: no cover - compiled
    """Walk messages from ``start``; returns (count, n_events, end position, has_sync).

    With ``fill`` False only counts; with ``fill`` True writes ``offsets/types/sizes``.
    """
    n = buf.shape[0]
    pos = start
    curr = start  # pyulog's curr_file_pos, which goes stale after a sync search
    count = 0
    n_events = 0
    while True:
        if pos + 3 > n:
            if pos < n:
                n_events = _add_event(events, n_events, EV_TRUNCATED_HEADER, pos, n - pos, 3)
            break
        header_offset = pos
        size = np.int64(buf[pos]) | (np.int64(buf[pos + 1]) << 8)
        msg_type = np.int64(buf[pos + 2])
        pos += 3
        curr += 3
        available = min(size, n - pos)
        pos += available
        curr += available
        if available < size:
            n_events = _add_event(events, n_events, EV_TRUNCATED_MESSAGE, header_offset,
                                  available, size)
            break
        if curr > read_until:
            n_events = _add_event(events, n_events, EV_SEGMENT_END, header_offset, read_until, 0)
            break
        if known[msg_type]:
            if fill:
                offsets[count] = header_offset
                types[count] = msg_type
                sizes[count] = size
            count += 1
            if msg_type == 68 and size < 2:  # 'D' too short: pyulog's struct.error ends the walk
                break
            continue
        if msg_type == 0 or size == 0 or size > 10000:
            # runs of corrupt headers one byte apart become one event (first, last, count)
            merged = False
            for back in (1, 2):
                k = n_events - back
                if k >= 0 and events[k, 0] == EV_CORRUPT_HEADER:
                    if events[k, 2] == header_offset - 1:
                        events[k, 2] = header_offset
                        events[k, 3] += 1
                        merged = True
                    break
            if not merged:
                n_events = _add_event(events, n_events, EV_CORRUPT_HEADER, header_offset,
                                      header_offset, 1)
            pos = pos - 2 - size
            curr = pos
            if has_sync:
                found = _find(buf, pos, n, sync)
                if found >= 0:
                    n_events = _add_event(events, n_events, EV_RESYNC, pos,
                                          found + sync.shape[0], 0)
                    pos = found + sync.shape[0]
                else:
                    has_sync = False
                    n_events = _add_event(events, n_events, EV_NO_SYNC, pos, 0, 0)
        else:
            n_events = _add_event(events, n_events, EV_UNKNOWN_TYPE, header_offset, msg_type,
                                  size)
            if has_sync:
                found = _find(buf, pos - size, pos, sync)
                if found >= 0:
                    n_events = _add_event(events, n_events, EV_RESYNC, pos - size,
                                          found + sync.shape[0], 0)
                    pos = found + sync.shape[0]
    return count, n_events, pos, has_sync


def walk_segment(buf: np.ndarray, start: int, read_until: int,
                 has_sync: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int, bool]:
    """Walk one segment of the data section.

    Parameters
    ----------
    buf:
        The whole file as ``uint8``.
    start:
        File offset of the first message header.
    read_until:
        Stop at the first message ending past this offset (pyulog's ``read_until``).
    has_sync:
        Whether sync searches are still enabled.

    Returns
    -------
    offsets, types, sizes, events, end_position, has_sync
        Message header offsets (int64), types (uint8) and payload sizes (uint16) of the messages
        pyulog would parse; ``events`` is an (n, 4) int64 array ``(kind, a, b, c)``.
    """
    dummy_i8 = np.zeros(0, dtype=np.int64)
    dummy_u8 = np.zeros(0, dtype=np.uint8)
    dummy_u16 = np.zeros(0, dtype=np.uint16)
    events = np.zeros((4096, 4), dtype=np.int64)
    count, _n_events, _end, _sync = _walk(buf, start, read_until, has_sync, KNOWN_DATA_TYPES,
                                          SYNC_BYTES, False, dummy_i8, dummy_u8, dummy_u16, events)
    offsets = np.empty(count, dtype=np.int64)
    types = np.empty(count, dtype=np.uint8)
    sizes = np.empty(count, dtype=np.uint16)
    count, n_events, end, sync_left = _walk(buf, start, read_until, has_sync, KNOWN_DATA_TYPES,
                                            SYNC_BYTES, True, offsets, types, sizes, events)
    return offsets, types, sizes, events[:n_events].copy(), int(end), bool(sync_left)


@numba.njit(cache=True)
def gather_rows(buf, starts, width):  # pragma: no cover - compiled
    """Copy ``width`` bytes from each start offset into an (n, width) uint8 array."""
    out = np.empty((starts.shape[0], width), dtype=np.uint8)
    for i in range(starts.shape[0]):
        s = starts[i]
        out[i, :] = buf[s:s + width]
    return out


@numba.njit(cache=True)
def gather_u16(buf, starts):  # pragma: no cover - compiled
    """Little-endian uint16 at each offset."""
    out = np.empty(starts.shape[0], dtype=np.int64)
    for i in range(starts.shape[0]):
        out[i] = np.int64(buf[starts[i]]) | (np.int64(buf[starts[i] + 1]) << 8)
    return out


@numba.njit(cache=True)
def gather_u64(buf, starts):  # pragma: no cover - compiled
    """Little-endian uint64 at each offset."""
    out = np.empty(starts.shape[0], dtype=np.uint64)
    for i in range(starts.shape[0]):
        value = np.uint64(0)
        for j in range(8):
            value |= np.uint64(buf[starts[i] + j]) << np.uint64(8 * j)
        out[i] = value
    return out


@numba.njit(cache=True)
def gather_segments(buf, starts, sizes, total):  # pragma: no cover - compiled
    """Concatenate ``buf[starts[i]:starts[i] + sizes[i]]`` for all i (no per-byte index array)."""
    out = np.empty(total, dtype=np.uint8)
    position = 0
    for i in range(starts.shape[0]):
        size = sizes[i]
        out[position:position + size] = buf[starts[i]:starts[i] + size]
        position += size
    return out
