"""Walk the message headers of a ULog data section exactly as pyulog 1.3.0 does, and gather bytes:
numpy (clean runs vectorised, chunk by chunk) and plain Python at damage; numba-compiled (cached)
kernels only for damage that defeats the plain walk, or gathers of :data:`JIT_MIN_BYTES` or more."""

from __future__ import annotations

import functools
from types import FunctionType, SimpleNamespace

import numpy as np

#: Bytes gathered from which the numba-compiled gather is used.
JIT_MIN_BYTES = 4 << 20
#: Headers the clean walk takes in plain Python before it goes on in numpy (:func:`clean_run`):
#: a short run between two damaged spots costs ~0.7 us a header, not a numpy chunk's ~1 ms.
CLEAN_PYTHON_HEADERS = 2048
#: Bytes of the first numpy chunk of a clean run; each next one is twice as large, up to
#: :data:`CLEAN_CHUNK_MAX_BYTES` (scratch: 7 bytes per byte of it; 2 MB chunks keep it in the CPU's
#: caches: the one-hour log in 0.36 s and 63 MB, against 0.5 s and 104 MB with 8 MB chunks).
CLEAN_CHUNK_BYTES = 256 << 10
CLEAN_CHUNK_MAX_BYTES = 2 << 20
#: Rounds of dropping candidates without a predecessor after which :func:`clean_run` walks the
#: chunk in Python instead (bytes that repeat with the period of their own "size" link into long
#: chains, each round drops one link of each: seen in a damaged log, 18 000 rounds).
CLEAN_MAX_ROUNDS = 64
#: Headers the plain-Python walk tries, over a whole segment, before it hands over to the compiled
#: one (damage that is not a run of corrupt headers: each such header costs ~10 us in Python).
PLAIN_MAX_STEPS = 100_000
#: Headers the plain-Python walk takes at a time where the clean walk stopped, before the clean
#: walk tries again (a damaged spot is a few headers; the clean walk is 30x faster on the rest).
RESUME_STEPS = 16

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


def _find(buf: np.ndarray, start: int, stop: int, pattern: np.ndarray) -> int:
    """First index >= start where ``pattern`` fits entirely before ``stop``, or -1."""
    found = buf[start:max(start, stop)].tobytes().find(pattern.tobytes())
    return start + found if found >= 0 else -1


def _find_loop(buf, start, stop, pattern):
    """:func:`_find` as a loop, for numba."""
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


def _corrupt_run(buf, pos, read_until, known):
    """How many headers from ``pos``, one byte apart, :func:`_walk` takes as corrupt (unknown type
    and type 0, size 0 or size > 10000; payload inside the file and the segment) and steps over
    one byte at a time once sync searches are off: vectorised, in chunks."""
    n = buf.shape[0]
    run = 0
    chunk = 4096
    while True:
        first = pos + run
        stop = min(first + chunk, n - 2)  # headers with 3 bytes in the file
        if stop <= first:
            return run
        sizes = buf[first:stop].astype(np.int64) | (buf[first + 1:stop + 1].astype(np.int64) << 8)
        kinds = buf[first + 2:stop + 2]
        ends = np.arange(first + 3, stop + 3, dtype=np.int64) + sizes
        corrupt = (~known[kinds]) & ((kinds == 0) | (sizes == 0) | (sizes > 10000))
        corrupt &= (ends <= n) & (ends <= read_until)
        other = np.flatnonzero(~corrupt)
        if len(other):
            return run + int(other[0])
        run += stop - first
        chunk = min(chunk * 4, 1 << 20)


def _corrupt_run_loop(buf, pos, read_until, known):
    """:func:`_corrupt_run` as a loop, for numba."""
    n = buf.shape[0]
    p = pos
    while p + 3 <= n:
        size = np.int64(buf[p]) | (np.int64(buf[p + 1]) << 8)
        kind = buf[p + 2]
        end = p + 3 + size
        if known[kind] or not (kind == 0 or size == 0 or size > 10000):
            break
        if end > n or end > read_until:
            break
        p += 1
    return p - pos


def _add_event(events, n_events, kind, a, b, c):
    """Write event ``(kind, a, b, c)`` at row ``n_events`` if ``events`` has room; the new count."""
    if n_events >= events.shape[0]:
        return n_events
    events[n_events, 0] = kind
    events[n_events, 1] = a
    events[n_events, 2] = b
    events[n_events, 3] = c
    return n_events + 1


def _walk(buf, start, lag, read_until, has_sync, known, sync, fill, offsets, types, sizes,
          events, n_events, max_steps):
    """Walk messages from ``start``; returns (count, n_events, end position, has_sync, lag,
    paused).

    Only the 3-byte headers (``uint16 msg_size, uint8 msg_type``) are read. The walk reproduces
    ``ULog._read_file_data`` of pyulog 1.3.0 (``pyulog/core.py``) step by step, so the messages it
    finds are exactly those pyulog would parse:

    * a message whose payload runs past the end of the file ends the walk (truncated log);
    * a message past ``read_until`` (the next appended-data offset) ends the segment;
    * an unknown type with ``msg_type == 0``, ``msg_size == 0`` or ``msg_size > 10000`` is
      corruption: the walk steps one byte past the header start and searches the rest of the file
      for the sync sequence (``ULog.SYNC_BYTES``); the first failed search disables later ones;
    * another unknown type (``R``, ``F`` or a future one) is skipped, and the sync sequence is
      searched in its payload only.

    Unlike pyulog, every such event is recorded in ``events`` with its file offset, so the
    converter can report what it skipped and where.

    Once sync searches are off, a run of corrupt headers (pyulog steps over each one byte at a
    time) is stepped over at once by :func:`_corrupt_run`, with the same event.

    With ``fill`` False only counts; with ``fill`` True writes ``offsets/types/sizes``. Events are
    added to ``events`` after its first ``n_events`` rows. ``lag`` is how far pyulog's file
    position (``curr_file_pos``, which a sync search leaves behind) is before ``start``. After
    ``max_steps - 1`` headers (-1: no limit) the walk pauses: ``paused`` True, and the returned
    position and lag resume it.
    """
    n = buf.shape[0]
    pos = start
    curr = start - lag  # pyulog's curr_file_pos, which goes stale after a sync search
    count = 0
    steps = 0
    while True:
        steps += 1
        if steps == max_steps:
            return count, n_events, pos, has_sync, pos - curr, True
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
            if not has_sync:  # the corrupt headers after this one, as the merged run above
                run = _corrupt_run(buf, pos, read_until, known)
                if run:
                    for back in (1, 2):
                        k = n_events - back
                        if k >= 0 and events[k, 0] == EV_CORRUPT_HEADER:
                            if events[k, 2] == pos - 1:
                                events[k, 2] = pos + run - 1
                                events[k, 3] += run
                            break
                    pos += run
                    curr = pos
        else:
            n_events = _add_event(events, n_events, EV_UNKNOWN_TYPE, header_offset, msg_type,
                                  size)
            if has_sync:
                found = _find(buf, pos - size, pos, sync)
                if found >= 0:
                    n_events = _add_event(events, n_events, EV_RESYNC, pos - size,
                                          found + sync.shape[0], 0)
                    pos = found + sync.shape[0]
    return count, n_events, pos, has_sync, pos - curr, False


_KNOWN_BYTES = bytes(KNOWN_DATA_TYPES.astype(np.uint8))
_MESSAGE_REACH = 3 + 0xFFFF  # the most bytes a header and its payload span
_FIRST_KNOWN = min(b"IMPQALCDOS")  # the known types are the letters A..S: a range test first
_KNOWN_SPAN = max(b"IMPQALCDOS") - _FIRST_KNOWN + 1


def _clean_loop(buf: np.ndarray, start: int, end_of_data: int,
                max_headers: int) -> tuple[list[int], int, bool]:
    """:func:`_walk_clean` in plain Python on ints (a memoryview of the bytes) for at most
    ``max_headers`` headers; (header offsets, where it stopped, True when it met a header that
    is not clean or the end)."""
    view = memoryview(buf)
    known = _KNOWN_BYTES
    found: list[int] = []
    append = found.append
    pos = start
    for _ in range(max_headers):
        if pos + 3 > end_of_data:
            return found, pos, True
        msg_type = view[pos + 2]
        end = pos + 3 + (view[pos] | (view[pos + 1] << 8))
        if end > end_of_data or not known[msg_type] or (msg_type == 68 and end - pos < 5):
            return found, pos, True
        append(pos)
        pos = end
    return found, pos, False


def clean_run(buf: np.ndarray, start: int, end_of_data: int) -> tuple[np.ndarray, int]:
    """Header offsets (int64) of the clean run of messages from ``start``, and where it stopped:
    the chain of known-type headers whose payload ends by ``end_of_data``, vectorised.

    Parameters
    ----------
    buf:
        The whole file as ``uint8``.
    start:
        File offset of the first header (where the walk is).
    end_of_data:
        No message may end past this offset (the file's end or the segment's ``read_until``).

    Returns
    -------
    offsets, stop
        The run's header offsets, and the offset of the first header that is not clean (or of
        the end).

    Notes
    -----
    A chunk's every byte offset whose type byte is a known type, whose payload ends by
    ``end_of_data`` and (a ``D``) has at least 2 bytes is a candidate header, linked to the one
    at its end. Links only go forward, so the candidates reachable from ``start`` (the run) are
    those left when candidates without a linked predecessor are dropped until none is left: a
    few rounds, since false candidates (bytes of payloads) seldom link to each other (after
    :data:`CLEAN_MAX_ROUNDS` the chunk is walked in Python). The last one's end is where the run
    leaves the chunk, or stops. A one-hour log's 2.1 million headers: ~0.4 s, against 1.4 s of
    Python, and no numba (~1 s to load, ~130 MB).
    """
    pieces: list[np.ndarray] = []
    pos = start
    chunk = CLEAN_CHUNK_BYTES
    scratch_size = min(CLEAN_CHUNK_MAX_BYTES, max(end_of_data - start, 0)) + _MESSAGE_REACH + 1
    diff = np.empty(scratch_size, dtype=np.uint8)
    maybe = np.empty(scratch_size, dtype=np.bool_)
    is_node = np.zeros(scratch_size, dtype=np.bool_)
    node_at = np.empty(scratch_size, dtype=np.int32)
    while True:
        hi = min(pos + chunk, end_of_data - 2)  # headers before hi have their 3 bytes
        width = hi - pos
        if width <= 0:
            break
        segment = np.asarray(buf[pos:hi + 2])
        kinds = segment[2:]
        np.subtract(kinds, np.uint8(_FIRST_KNOWN), out=diff[:width])
        nodes = np.flatnonzero(np.less(diff[:width], np.uint8(_KNOWN_SPAN), out=maybe[:width]))
        types = kinds[nodes]
        keep = KNOWN_DATA_TYPES[types]
        nodes, types = nodes[keep], types[keep]
        sizes = _items(segment, 2)[nodes].view("<u2")
        ends = nodes + 3 + sizes
        fits = (ends <= end_of_data - pos) & ((types != 68) | (sizes >= 2))
        if not fits.all():
            nodes, ends = nodes[fits], ends[fits]
        if not len(nodes) or nodes[0] != 0:
            break
        count = len(nodes)
        is_node[nodes] = True
        linked = is_node[ends]
        is_node[nodes] = False  # all False again for the next chunk
        node_at[nodes] = np.arange(count, dtype=np.int32)
        successor = np.full(count, -1, dtype=np.int32)
        successor[linked] = node_at[ends[linked]]
        predecessors = np.bincount(successor[linked], minlength=count)
        predecessors[0] += 1  # the walk is there
        reached = np.ones(count, dtype=np.bool_)
        dropped = np.flatnonzero(predecessors == 0)
        for _round in range(CLEAN_MAX_ROUNDS):
            if not len(dropped):
                break
            reached[dropped] = False
            after = successor[dropped]
            after, lost = np.unique(after[after >= 0], return_counts=True)
            predecessors[after] -= lost
            dropped = after[predecessors[after] == 0]
        if len(dropped):  # long chains of false candidates (a run of repeated bytes): Python
            found, pos, stopped = _clean_loop(buf, pos, end_of_data, count)
            pieces.append(np.asarray(found, dtype=np.int64))
            if stopped:
                break
            continue
        run = nodes[reached]
        pieces.append(run + pos)
        last_end = pos + int(ends[np.flatnonzero(reached)[-1]])
        pos = last_end
        if last_end < hi:  # the next header is in this chunk and is not clean
            break
        chunk = min(chunk * 2, CLEAN_CHUNK_MAX_BYTES)
    if not pieces:
        return np.zeros(0, dtype=np.int64), pos
    return np.concatenate(pieces).astype(np.int64, copy=False), pos


def _walk_clean(buf: np.ndarray, start: int, read_until: int) -> tuple[np.ndarray, int]:
    """Header offsets of the clean run of messages from ``start``, and where it stopped.

    The loop of :func:`_walk` for what a healthy log holds: known types whose payload ends inside
    the file and the segment. It stops at the first header that is anything else (damage, an
    unknown type, truncation, the segment's end, a 'D' too short), where :func:`_walk` takes over
    and decides what it is, so together they find what :func:`_walk` alone finds. The first
    :data:`CLEAN_PYTHON_HEADERS` headers in plain Python (a damaged log's short runs), the rest
    by :func:`clean_run`.
    """
    end_of_data = min(buf.shape[0], read_until)
    found, pos, stopped = _clean_loop(buf, start, end_of_data, CLEAN_PYTHON_HEADERS)
    head = np.asarray(found, dtype=np.int64)
    if stopped:
        return head, pos
    rest, pos = clean_run(buf, pos, end_of_data)
    return np.concatenate([head, rest]), pos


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

    Notes
    -----
    :func:`_walk_clean` takes every plain run of messages (vectorised, :func:`clean_run`); where
    it stops, the plain-Python :func:`_walk` decides what the header is (damage, an unknown type,
    the end) for :data:`RESUME_STEPS` headers, then the clean walk goes on. A damaged 3.6 MB log
    walks in ~30 ms instead of 0.3 s of :func:`_walk` alone, and no log imports numba for its
    walk (~1 s of start-up, ~130 MB) unless the plain walk has taken :data:`PLAIN_MAX_STEPS`
    headers of damage: then the numba walk (machine code cached on disk) does the whole segment.
    """
    events = np.zeros((4096, 4), dtype=np.int64)
    walked = _walk_plain(buf, start, read_until, has_sync, events)
    if walked is not None:
        return walked
    events[:] = 0  # too much damage for Python: the compiled walk does it all again
    dummy_i8 = np.zeros(0, dtype=np.int64)
    dummy_u8 = np.zeros(0, dtype=np.uint8)
    dummy_u16 = np.zeros(0, dtype=np.uint16)
    walk = _compiled().walk
    count, *_rest = walk(buf, start, 0, read_until, has_sync, KNOWN_DATA_TYPES, SYNC_BYTES,
                         False, dummy_i8, dummy_u8, dummy_u16, events, 0, -1)
    offsets = np.empty(count, dtype=np.int64)
    types = np.empty(count, dtype=np.uint8)
    sizes = np.empty(count, dtype=np.uint16)
    count, n_events, end, sync_left, _lag, _paused = walk(
        buf, start, 0, read_until, has_sync, KNOWN_DATA_TYPES, SYNC_BYTES, True, offsets, types,
        sizes, events, 0, -1)
    return offsets, types, sizes, events[:n_events].copy(), int(end), bool(sync_left)


def _walk_plain(buf: np.ndarray, start: int, read_until: int, has_sync: bool,
                events: np.ndarray) -> tuple | None:
    """:func:`walk_segment` without numba: clean runs by :func:`_walk_clean`, the headers where
    they stop by :func:`_walk`; None after :data:`PLAIN_MAX_STEPS` headers of :func:`_walk`."""
    pieces: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    pos, lag, n_events, budget = start, 0, 0, PLAIN_MAX_STEPS
    plain = np.asarray(buf)
    while budget > 0:
        head, pos = _walk_clean(buf, pos, read_until + lag)
        if len(head):
            pieces.append((head, np.asarray(buf[head + 2], dtype=np.uint8),
                           _items(buf, 2)[head].view("<u2").astype(np.uint16)))
        offsets = np.empty(RESUME_STEPS, dtype=np.int64)
        types = np.empty(RESUME_STEPS, dtype=np.uint8)
        sizes = np.empty(RESUME_STEPS, dtype=np.uint16)
        count, n_events, pos, has_sync, lag, paused = _walk(
            plain, pos, lag, read_until, has_sync, KNOWN_DATA_TYPES, SYNC_BYTES, True, offsets,
            types, sizes, events, n_events, RESUME_STEPS)
        pieces.append((offsets[:count], types[:count], sizes[:count]))
        if not paused:
            return (np.concatenate([p[0] for p in pieces]), np.concatenate([p[1] for p in pieces]),
                    np.concatenate([p[2] for p in pieces]), events[:n_events].copy(), int(pos),
                    bool(has_sync))
        budget -= RESUME_STEPS - 1
    return None


def _gather_rows(buf, starts, width):
    """Copy ``width`` bytes from each start offset into an (n, width) uint8 array."""
    out = np.empty((starts.shape[0], width), dtype=np.uint8)
    for i in range(starts.shape[0]):
        s = starts[i]
        out[i, :] = buf[s:s + width]
    return out


def _gather_u16(buf, starts):
    """Little-endian uint16 at each offset."""
    out = np.empty(starts.shape[0], dtype=np.int64)
    for i in range(starts.shape[0]):
        out[i] = np.int64(buf[starts[i]]) | (np.int64(buf[starts[i] + 1]) << 8)
    return out


def _gather_u64(buf, starts):
    """Little-endian uint64 at each offset."""
    out = np.empty(starts.shape[0], dtype=np.uint64)
    for i in range(starts.shape[0]):
        value = np.uint64(0)
        for j in range(8):
            value |= np.uint64(buf[starts[i] + j]) << np.uint64(8 * j)
        out[i] = value
    return out


def _gather_segments(buf, starts, sizes, total):
    """Concatenate ``buf[starts[i]:starts[i] + sizes[i]]`` for all i (no per-byte index array)."""
    out = np.empty(total, dtype=np.uint8)
    position = 0
    for i in range(starts.shape[0]):
        size = sizes[i]
        out[position:position + size] = buf[starts[i]:starts[i] + size]
        position += size
    return out


def _items(buf: np.ndarray, width: int) -> np.ndarray:
    """A read-only view of ``buf`` as one ``width``-byte item starting at every byte offset."""
    base = np.ascontiguousarray(buf)
    count = max(base.shape[0] - width + 1, 0)
    view = np.ndarray(shape=(count,), dtype=np.dtype((np.void, width)), buffer=base,
                      strides=(1,))
    view.flags.writeable = False
    return view


def gather_rows(buf: np.ndarray, starts: np.ndarray, width: int) -> np.ndarray:
    """Copy ``width`` bytes from each start offset into an (n, width) uint8 array.

    One fixed-size item copy per start from a view of the file as overlapping items: 29 ms for a
    one-hour log's 360 000 48-byte rows, where the numba kernel's first call in a process took
    seconds (loading its machine code) and a 2-D fancy index 62 ms.
    """
    if not starts.shape[0] or width <= 0:
        return np.empty((starts.shape[0], max(width, 0)), dtype=np.uint8)
    return _items(buf, width)[starts].view(np.uint8).reshape(starts.shape[0], width)


def gather_u16(buf: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """Little-endian uint16 at each offset, as int64."""
    if not starts.shape[0]:
        return np.zeros(0, dtype=np.int64)
    return _items(buf, 2)[starts].view("<u2").astype(np.int64)


def gather_u64(buf: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """Little-endian uint64 at each offset."""
    if not starts.shape[0]:
        return np.zeros(0, dtype=np.uint64)
    return _items(buf, 8)[starts].view("<u8").astype(np.uint64, copy=False)


def gather_segments(buf: np.ndarray, starts: np.ndarray, sizes: np.ndarray,
                    total: int) -> np.ndarray:
    """Concatenate ``buf[starts[i]:starts[i] + sizes[i]]`` for all i."""
    if total >= JIT_MIN_BYTES:
        return _compiled().gather_segments(buf, starts, sizes, total)
    if not starts.shape[0]:
        return np.empty(0, dtype=np.uint8)
    return np.concatenate([buf[s:s + n] for s, n in zip(starts.tolist(), sizes.tolist(),
                                                         strict=True)])


@functools.cache
def _compiled() -> SimpleNamespace:
    """The kernels compiled by numba (``cache=True``: later processes load the machine code)."""
    import numba

    from flatuav.numba_cache import drop_stale_numba_cache

    drop_stale_numba_cache(__file__, __name__)
    jit = numba.njit(cache=True)
    find, add_event, corrupt_run = jit(_find_loop), jit(_add_event), jit(_corrupt_run_loop)
    # _walk calls the helpers by global name: compile a copy whose globals name the compiled ones
    walk_globals = {**_walk.__globals__, "_find": find, "_add_event": add_event,
                    "_corrupt_run": corrupt_run}
    walk = FunctionType(_walk.__code__, walk_globals, _walk.__name__, _walk.__defaults__)
    walk.__qualname__ = _walk.__qualname__
    return SimpleNamespace(walk=jit(walk), gather_rows=jit(_gather_rows),
                                 gather_u16=jit(_gather_u16), gather_u64=jit(_gather_u64),
                                 gather_segments=jit(_gather_segments))
