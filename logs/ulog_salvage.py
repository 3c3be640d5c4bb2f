"""Resyncing walk of a damaged ULog data section: skip a damaged record, find the next valid header.

Offsets are file offsets (bytes); timestamps µs since boot.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

#: No sample log spans more than a week; a timestamp further from the log start is damaged.
PLAUSIBLE_SPAN_US = 7 * 86_400_000_000
#: A timestamp this far (µs) ahead of both its topic's neighbours (or behind both) is damaged.
SPIKE_US = 60_000_000

_SYNC = b"\x2f\x73\x13\x20\x25\x0c\xbb\x12"
_KNOWN = frozenset(b"IMPQALCDOS")
_TYPE_BYTE = re.compile(b"[IMPQALCDOS]")
_D, _A = ord("D"), ord("A")
#: Smallest payload of each non-data type (pyulog's structs), bytes.
_MIN_SIZE = {ord("I"): 2, ord("M"): 3, ord("P"): 2, ord("Q"): 3, ord("A"): 4, ord("L"): 9,
             ord("C"): 11, ord("O"): 2, ord("S"): 8}


@dataclass(frozen=True)
class DataFormat:
    """What a data message of one ``msg_id`` must look like: payload bytes after the msg_id
    (``min_size``..``max_size``) and where its uint64 ``timestamp`` is (-1: none)."""

    min_size: int
    max_size: int
    timestamp_offset: int


@dataclass
class SalvageWalk:
    """Messages found by :func:`salvage_walk` and the byte ranges it skipped."""

    offsets: np.ndarray  # int64 header offsets
    types: np.ndarray  # uint8
    sizes: np.ndarray  # uint16 payload sizes
    skipped: list[tuple[int, int]]  # (first offset, bytes) of each damaged run
    truncated: tuple[int, int, int] | None  # (offset, bytes present, size) of a cut last message


def salvage_walk(raw: bytes, start: int, end: int, formats: dict[int, DataFormat],
                 subscribe: Callable[[int], tuple[int, DataFormat] | None],
                 latest_us: int) -> SalvageWalk:
    """Walk ``raw[start:end]`` message by message, resyncing after every damaged record.

    Parameters
    ----------
    raw:
        The whole file.
    start, end:
        File offsets of the first header and of the end of the segment.
    formats:
        ``msg_id -> DataFormat`` of the subscriptions known so far (grown by ``subscribe``).
    subscribe:
        Called with the offset of each accepted ``A`` message; returns its ``(msg_id, format)``
        (or None when it does not parse), added to ``formats`` for the rest of the walk.
    latest_us:
        Latest plausible timestamp (log start + :data:`PLAUSIBLE_SPAN_US`).

    Notes
    -----
    Used instead of pyulog's walk (:mod:`flatuav.logs.ulog_scan`) once that walk met damage:
    pyulog jumps from a corrupt header to the next sync sequence (often tens of kB later) and
    trusts the size of any data message, so a few damaged bytes lose thousands of intact messages.
    Here a header is accepted only when it checks (known type and plausible size; a data message
    also a subscribed ``msg_id`` whose format fits its size, and a plausible timestamp); after a
    header that does not, the next position where two consecutive headers check is the resync
    point. A data message of an unknown ``msg_id`` is kept when the header after it checks (its
    subscription was damaged; the reader reports it as data without subscription).
    """
    offsets: list[int] = []
    types: list[int] = []
    sizes: list[int] = []
    skipped: list[tuple[int, int]] = []
    truncated = None

    def check(pos: int) -> int:
        """1: a valid header at ``pos``; 0: not one; -1: valid but cut by ``end``."""
        if pos + 3 > end:
            return 0
        size = raw[pos] | (raw[pos + 1] << 8)
        kind = raw[pos + 2]
        if kind not in _KNOWN or size == 0 or size > 10000:
            return 0
        if kind == _D:
            if size < 2 or pos + 5 > end:
                return 0
            fmt = formats.get(raw[pos + 3] | (raw[pos + 4] << 8))
            if fmt is None or not fmt.min_size <= size - 2 <= fmt.max_size:
                return 0
            at = pos + 5 + fmt.timestamp_offset
            if fmt.timestamp_offset >= 0 and at + 8 <= end:
                if int.from_bytes(raw[at:at + 8], "little") > latest_us:
                    return 0
        elif size < _MIN_SIZE.get(kind, 1) or (kind == ord("S") and raw[pos + 3:pos + 11] != _SYNC):
            return 0
        return -1 if pos + 3 + size > end else 1

    def orphan(pos: int) -> bool:
        """A data message of an unknown ``msg_id`` (its subscription damaged) whose size leads to
        a header that checks."""
        if pos + 5 > end or raw[pos + 2] != _D:
            return False
        size = raw[pos] | (raw[pos + 1] << 8)
        if not 2 <= size <= 10000 or (raw[pos + 3] | (raw[pos + 4] << 8)) in formats:
            return False
        after = pos + 3 + size
        return after == end or (after < end and check(after) == 1)

    def resync_point(pos: int) -> int:
        """First offset after ``pos`` where a header checks and so does the one after it."""
        search_from = pos + 3  # the type byte of a header at pos + 1
        while True:
            match = _TYPE_BYTE.search(raw, search_from, end)
            if match is None:
                return end
            candidate = match.start() - 2
            search_from = match.start() + 1
            state = check(candidate)
            if state == 1:
                after = candidate + 3 + (raw[candidate] | (raw[candidate + 1] << 8))
                if after >= end or check(after) != 0:
                    return candidate
            elif state == -1:
                return candidate

    pos = start
    while pos < end:
        state = check(pos)
        if state == 1:
            size = raw[pos] | (raw[pos + 1] << 8)
            offsets.append(pos)
            types.append(raw[pos + 2])
            sizes.append(size)
            if raw[pos + 2] == _A:
                added = subscribe(pos)
                if added is not None:
                    formats[added[0]] = added[1]
            pos += 3 + size
            continue
        if state == -1:
            size = raw[pos] | (raw[pos + 1] << 8)
            truncated = (pos, end - pos - 3, size)
            break
        if orphan(pos):  # framing holds, subscription lost: counted as data without subscription
            size = raw[pos] | (raw[pos + 1] << 8)
            offsets.append(pos)
            types.append(_D)
            sizes.append(size)
            pos += 3 + size
            continue
        if pos + 3 > end:
            truncated = (pos, end - pos, 3)
            break
        resume = resync_point(pos)
        skipped.append((pos, resume - pos))
        pos = resume
    return SalvageWalk(np.array(offsets, dtype=np.int64), np.array(types, dtype=np.uint8),
                       np.array(sizes, dtype=np.uint16), skipped, truncated)


def spikes(stamps_us: np.ndarray) -> np.ndarray:
    """Mask of damaged timestamps in one topic's file order: more than :data:`SPIKE_US` ahead of
    both neighbours or behind both (a topic's time runs forward); the first stamp never (real logs
    have out-of-order ends), the last when ahead of the one before by more than a minute and 1000
    of the topic's median steps; fewer than 3 stamps: none."""
    s = np.asarray(stamps_us, dtype=np.uint64).astype(np.float64)  # float: no wrap-around
    mask = np.zeros(len(s), dtype=bool)
    if len(s) < 3:
        return mask
    d_prev = s[1:-1] - s[:-2]  # interior: against the one before and the one after
    d_next = s[1:-1] - s[2:]
    mask[1:-1] = ((d_prev > SPIKE_US) & (d_next > SPIKE_US)) | (
        (d_prev < -SPIKE_US) & (d_next < -SPIKE_US))
    gaps = np.diff(s)
    typical = float(np.median(gaps[:-1]))
    last_gap = gaps[-1]  # a last stamp far ahead: a spike when 1000 typical steps and a minute
    mask[-1] = last_gap > SPIKE_US and last_gap > 1000 * typical
    return mask
