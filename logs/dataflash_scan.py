"""Every whole record of a binary DataFlash log and the bytes between them, found by a scan that
skips damage and resumes (pymavlink's indexer stops at the first unknown message type).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from types import FunctionType, SimpleNamespace

import numpy as np

HEAD1, HEAD2, FMT_TYPE, FMT_LENGTH = 0xA3, 0x95, 0x80, 89
JIT_MIN_BYTES = 4 << 20


@dataclass(frozen=True)
class Scan:
    """Record offsets and types in file order, skipped runs, a cut-off last record."""

    offsets: np.ndarray  # int64
    types: np.ndarray  # uint8
    lengths: np.ndarray  # int64[256], -1 for types without a FMT record
    skipped: list[tuple[int, int]]  # (offset, bytes)
    truncated_at: int  # offset of a last record cut short, -1 if none


def _walk(buf, lengths, offsets, types, skip_at, skip_len, fill):
    """One pass over ``buf``; with ``fill`` False only counts. Returns (records, skipped runs,
    truncated offset or -1)."""
    n = len(buf)
    pos = 0
    count = 0
    skips = 0
    skipping = -1
    truncated = -1
    while pos + 3 <= n:
        if buf[pos] == HEAD1 and buf[pos + 1] == HEAD2:
            kind = buf[pos + 2]
            length = lengths[kind]
            if length >= 3:
                if pos + length > n:
                    truncated = pos
                    break
                ok = True
                follow = pos + length
                if skipping >= 0 and follow + 2 <= n:
                    ok = buf[follow] == HEAD1 and buf[follow + 1] == HEAD2
                if ok:
                    if skipping >= 0:
                        if fill:
                            skip_at[skips] = skipping
                            skip_len[skips] = pos - skipping
                        skips += 1
                        skipping = -1
                    if fill:
                        offsets[count] = pos
                        types[count] = kind
                    count += 1
                    if kind == FMT_TYPE and length >= 5:
                        lengths[buf[pos + 3]] = buf[pos + 4]
                    pos = follow
                    continue
        if skipping < 0:
            skipping = pos
        pos += 1
    if skipping >= 0 and truncated < 0:
        if fill:
            skip_at[skips] = skipping
            skip_len[skips] = n - skipping
        skips += 1
    return count, skips, truncated


def _scan(buf, lengths):
    first = lengths.copy()
    count, skips, _t = _walk(buf, first, np.zeros(0, np.int64), np.zeros(0, np.uint8),
                             np.zeros(0, np.int64), np.zeros(0, np.int64), False)
    offsets = np.empty(count, dtype=np.int64)
    types = np.empty(count, dtype=np.uint8)
    skip_at = np.empty(skips, dtype=np.int64)
    skip_len = np.empty(skips, dtype=np.int64)
    _count, _skips, truncated = _walk(buf, lengths, offsets, types, skip_at, skip_len, True)
    return offsets, types, skip_at, skip_len, truncated


@functools.cache
def _compiled() -> SimpleNamespace:
    import numba

    from flatuav.numba_cache import drop_stale_numba_cache

    drop_stale_numba_cache(__file__, __name__)
    walk = numba.njit(cache=True)(_walk)
    scan_globals = {**_scan.__globals__, "_walk": walk}
    scan = FunctionType(_scan.__code__, scan_globals, _scan.__name__)
    return SimpleNamespace(scan=numba.njit(cache=True)(scan))


def scan_records(buf: np.ndarray) -> Scan:
    """Every whole record of a DataFlash log's bytes ``buf`` (uint8).

    A record is ``A3 95 <type>`` and the body its FMT record gives the length of (FMT itself, type
    0x80, is 89 bytes). Bytes that are not a record are skipped to the next header of a known
    type; when resuming after skipped bytes, the record found must be followed by another header
    (or the end of the file), so a stray ``A3 95`` inside garbage is not taken for a record. A
    DataFlash record has no checksum: damage inside a record whose header is intact cannot be
    seen. Compiled by numba (cached on disk) for logs of 4 MB and more, plain Python below.
    """
    lengths = np.full(256, -1, dtype=np.int64)
    lengths[FMT_TYPE] = FMT_LENGTH
    if buf.shape[0] >= JIT_MIN_BYTES:
        offsets, types, skip_at, skip_len, truncated = _compiled().scan(buf, lengths)
    else:  # bytes index faster than a numpy array in Python
        offsets, types, skip_at, skip_len, truncated = _scan(buf.tobytes(), lengths)
    return Scan(offsets, types, lengths, list(zip(skip_at.tolist(), skip_len.tolist(),
                                                  strict=True)), int(truncated))
