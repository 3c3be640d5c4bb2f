"""Resyncing walks of a damaged ULog's definitions and data sections: skip a damaged record, find
the next valid one. Offsets are file offsets (bytes); timestamps µs since boot.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

_SYNC = b"\x2f\x73\x13\x20\x25\x0c\xbb\x12"
_KNOWN = frozenset(b"IMPQALCDOS")
_TYPE_BYTE = re.compile(b"[IMPQALCDOS]")
_D, _A = ord("D"), ord("A")
#: Files up to this size mark pyulog's headers for the salvage walk to reuse (one byte a byte).
MARKS_MAX_BYTES = 64 << 20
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
                 latest_us: int, walked: tuple[np.ndarray, np.ndarray] | None = None
                 ) -> SalvageWalk:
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
        Latest plausible timestamp (log start +
        :data:`~flatuav.logs.timestamps.PLAUSIBLE_SPAN_US`).
    walked:
        Optional ``(offsets, sizes)`` of the headers pyulog's walk found in this segment
        (:func:`flatuav.logs.ulog_scan.walk_segment`): where this walk is on them, their framing
        is not followed again one header at a time. The result is the same without them.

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

    The runs of headers that check are taken by :class:`_CleanRuns` (a plain loop over the
    framing, the checks vectorised); the per-header checks below decide only where a run stops.
    """
    offsets: list[int] = []
    types: list[int] = []
    sizes: list[int] = []
    skipped: list[tuple[int, int]] = []
    truncated = None
    runs = _CleanRuns(raw, end, formats, subscribe, latest_us, walked)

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
        pos = runs.take(pos, offsets, types, sizes)
        if pos >= end:
            break
        state = check(pos)
        if state == 1:
            size = raw[pos] | (raw[pos + 1] << 8)
            offsets.append(pos)
            types.append(raw[pos + 2])
            sizes.append(size)
            if raw[pos + 2] == _A:
                runs.subscribe(pos)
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


class _CleanRuns:
    """The runs of headers that :func:`salvage_walk`'s ``check`` accepts, taken at once: a plain
    loop follows the framing (known type, size 1..10000, payload inside the segment) and numpy
    checks the rest (each data message's ``msg_id`` subscribed, its size fitting the format, its
    timestamp plausible; each other type's least size and the sync bytes), between subscriptions,
    which change the formats. ~0.5 us a message instead of ~7 us; where the walk is on the
    headers pyulog's walk found, their framing is checked in numpy too."""

    def __init__(self, raw: bytes, end: int, formats: dict[int, DataFormat],
                 subscribe: Callable[[int], tuple[int, DataFormat] | None],
                 latest_us: int, walked: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        self.raw, self.end, self.formats, self._subscribe = raw, end, formats, subscribe
        self.latest_us = np.uint64(latest_us)
        self.bytes = np.frombuffer(raw, dtype=np.uint8)
        self.known = np.zeros(1 << 16, dtype=bool)  # by msg_id: the format's fields
        self.min_size = np.zeros(1 << 16, dtype=np.int64)
        self.max_size = np.zeros(1 << 16, dtype=np.int64)
        self.stamp_at = np.full(1 << 16, -1, dtype=np.int64)
        for msg_id, fmt in formats.items():
            self._set(msg_id, fmt)
        self.least = np.ones(256, dtype=np.int64)  # least payload of each type
        for kind, least in _MIN_SIZE.items():
            self.least[kind] = least
        self.type_ok = bytes(kind in _KNOWN for kind in range(256))
        self.walked = None
        self.marks: bytes | None = None  # 1 at each header pyulog's walk found
        if walked is not None and len(walked[0]) and len(raw) <= MARKS_MAX_BYTES:
            self._index_walked(*walked)

    def _index_walked(self, offsets: np.ndarray, sizes: np.ndarray) -> None:
        """Where the framing of pyulog's headers holds (``fails``) and where the next header is
        not right after one (``breaks``), as sorted indexes."""
        offsets = np.asarray(offsets, dtype=np.int64)
        sizes = np.asarray(sizes, dtype=np.int64)
        kinds = self.bytes[np.minimum(offsets + 2, len(self.bytes) - 1)]
        ends = offsets + 3 + sizes
        framed = ((sizes != 0) & (sizes <= 10000) & (ends <= self.end)
                  & np.frombuffer(self.type_ok, dtype=bool)[kinds] & ~((kinds == _D) & (sizes < 2)))
        chained = np.zeros(len(offsets), dtype=bool)
        chained[:-1] = offsets[1:] == ends[:-1]
        self.walked = (offsets, np.flatnonzero(~framed), np.flatnonzero(~chained))
        marks = np.zeros(len(self.raw), dtype=np.uint8)
        marks[offsets] = 1
        self.marks = marks.tobytes()

    def _set(self, msg_id: int, fmt: DataFormat) -> None:
        self.known[msg_id] = True
        self.min_size[msg_id], self.max_size[msg_id] = fmt.min_size, fmt.max_size
        self.stamp_at[msg_id] = fmt.timestamp_offset

    def subscribe(self, pos: int) -> None:
        """The ``A`` message at ``pos`` was accepted: its format holds for the messages after it."""
        added = self._subscribe(pos)
        if added is not None:
            self.formats[added[0]] = added[1]
            self._set(*added)

    def _framing(self, pos: int) -> tuple[list[int], int, bool]:
        """Headers from ``pos`` whose type is known, size 1..10000 (data: 2 or more), payload
        inside the segment: (headers, where it stopped, whether at a header that is none of
        that). It stops early, on a header pyulog's walk found (after the first)."""
        raw, end, type_ok, marks = self.raw, self.end, self.type_ok, self.marks
        found: list[int] = []
        append = found.append
        while pos + 3 <= end:
            if marks is not None and found and marks[pos]:
                return found, pos, False
            size = raw[pos] | (raw[pos + 1] << 8)
            kind = raw[pos + 2]
            after = pos + 3 + size
            if not type_ok[kind] or size == 0 or size > 10000 or after > end or (
                    kind == _D and size < 2):
                break
            append(pos)
            pos = after
        return found, pos, True

    def _run(self, pos: int) -> np.ndarray:
        """:meth:`_framing` from ``pos`` to its end, as an array: on the headers pyulog's walk
        found, their framing is read from :meth:`_index_walked`'s indexes (numpy)."""
        parts: list[np.ndarray] = []
        while True:
            if self.walked is not None:
                offsets, fails, breaks = self.walked
                i = int(np.searchsorted(offsets, pos))
                if i < len(offsets) and offsets[i] == pos:
                    fail = int(fails[np.searchsorted(fails, i)]) if len(fails) and \
                        fails[-1] >= i else len(offsets)
                    cut = int(breaks[np.searchsorted(breaks, i)])  # the last index is a break
                    if fail <= cut:  # the header at ``fail`` ends the run, as in _framing
                        parts.append(offsets[i:fail])
                        break
                    parts.append(offsets[i:cut + 1])
                    last = int(offsets[cut])
                    pos = last + 3 + (self.raw[last] | (self.raw[last + 1] << 8))
            found, pos, ended = self._framing(pos)
            parts.append(np.asarray(found, dtype=np.int64))
            if ended:
                break
        return np.concatenate(parts) if len(parts) > 1 else parts[0]

    def _first_failing(self, heads: np.ndarray) -> int:
        """Index of the first header of ``heads`` (none an ``A``) that ``check`` refuses, or
        ``len(heads)``."""
        data = self.bytes
        sizes = data[heads].astype(np.int64) | (data[heads + 1].astype(np.int64) << 8)
        kinds = data[heads + 2]
        ok = sizes >= self.least[kinds]
        is_d = kinds == _D
        if is_d.any():
            at = heads[is_d]
            ids = data[at + 3].astype(np.int64) | (data[at + 4].astype(np.int64) << 8)
            payload = sizes[is_d] - 2
            fits = self.known[ids] & (self.min_size[ids] <= payload) & (payload <= self.max_size[ids])
            stamp_at = at + 5 + self.stamp_at[ids]
            stamped = (self.stamp_at[ids] >= 0) & (stamp_at + 8 <= self.end)
            if stamped.any():
                where = stamp_at[stamped]
                stamps = data[where[:, None] + np.arange(8)].copy().view("<u8").reshape(-1)
                late = np.zeros(len(at), dtype=bool)
                late[stamped] = stamps > self.latest_us
                fits &= ~late
            ok[is_d] &= fits
        is_s = kinds == ord("S")
        if is_s.any():
            at = heads[is_s]
            sync = data[at[:, None] + 3 + np.arange(8)]
            ok[is_s] &= (sync == np.frombuffer(_SYNC, dtype=np.uint8)).all(axis=1)
        failing = np.flatnonzero(~ok)
        return int(failing[0]) if len(failing) else len(heads)

    def take(self, pos: int, offsets: list[int], types: list[int], sizes: list[int]) -> int:
        """Append the run of headers from ``pos`` that check (subscribing each ``A``); returns
        where the run stopped."""
        heads = self._run(pos)
        if not len(heads):
            return pos
        kinds = self.bytes[heads + 2]
        subscriptions = np.flatnonzero(kinds == _A).tolist()
        first = 0
        for stop in [*subscriptions, len(heads)]:
            block = heads[first:stop]
            failing = self._first_failing(block) if len(block) else 0
            taken = heads[first:first + failing] if len(block) else block
            offsets.extend(taken.tolist())
            types.extend(kinds[first:first + len(taken)].tolist())
            sizes.extend((self.bytes[taken].astype(np.int64)
                          | (self.bytes[taken + 1].astype(np.int64) << 8)).tolist())
            if failing < len(block):
                return int(heads[first + failing])
            if stop == len(heads):
                last = int(heads[-1])
                return last + 3 + (self.raw[last] | (self.raw[last + 1] << 8))
            at = int(heads[stop])  # an A: its least size, then its format for what follows
            size = self.raw[at] | (self.raw[at + 1] << 8)
            if size < _MIN_SIZE[_A]:
                return at
            offsets.append(at)
            types.append(_A)
            sizes.append(size)
            self.subscribe(at)
            first = stop + 1
        return pos  # not reached


# -- definitions section -------------------------------------------------------------------------
_F, _I, _M, _P, _Q, _B, _L, _C = (ord(c) for c in "FIMPQBLC")
#: ULog value types of info and parameter keys (``char[N]`` aside), with their sizes in bytes.
_VALUE_SIZES = {"int8_t": 1, "uint8_t": 1, "bool": 1, "int16_t": 2, "uint16_t": 2, "int32_t": 4,
                "uint32_t": 4, "float": 4, "int64_t": 8, "uint64_t": 8, "double": 8}
_KEY = re.compile(rb"([a-z0-9_]+)(\[(\d+)\])? ([A-Za-z0-9_.\[\]-]+)")
_FORMAT = re.compile(rb"([A-Za-z0-9_]+):((?:[A-Za-z0-9_]+(?:\[\d+\])? [A-Za-z0-9_]+;)+)")
_TOPIC = re.compile(rb"[A-Za-z0-9_]+")
#: The longest definitions message accepted while resyncing (PX4's longest formats are ~2 KB).
_MAX_DEFINITION = 8192


@dataclass
class DefinitionsSalvage:
    """What :func:`salvage_definitions` kept of a damaged definitions section."""

    stream: bytes  # file header + every valid definitions message + the first subscription
    data_start: int  # file offset of the first data-section message
    kept: int  # definitions messages kept
    skipped: list[tuple[int, int]]  # (first offset, bytes) of each damaged run


def _keyed_value_ok(payload: bytes) -> bool:
    """An info / parameter payload: key length, ``type name`` key, then a value of that type."""
    if not payload:
        return False
    key_len = payload[0]
    match = _KEY.fullmatch(payload[1:1 + key_len])
    if match is None or 1 + key_len > len(payload):
        return False
    value = payload[1 + key_len:]
    if match.group(1) == b"char":
        if match.group(3) is None:
            return False
        try:
            value.decode("utf-8")
        except UnicodeDecodeError:
            return False
        return True
    size = _VALUE_SIZES.get(match.group(1).decode())
    count = int(match.group(3)) if match.group(3) else 1
    return size is not None and len(value) == size * count


def _definition_kind(raw: bytes, pos: int, formats: set[bytes]) -> str | None:
    """``"definition"`` or ``"end"`` (the first data-section message) when a whole, valid message
    starts at ``pos``; None otherwise. Checks the payload's content, not only the header."""
    if pos + 3 > len(raw):
        return None
    size = raw[pos] | (raw[pos + 1] << 8)
    kind = raw[pos + 2]
    payload = raw[pos + 3:pos + 3 + size]
    if len(payload) != size or size == 0 or size > _MAX_DEFINITION:
        return None
    if kind == _F:
        match = _FORMAT.fullmatch(payload)
        return "definition" if match is not None else None
    if kind in (_I, _P):
        return "definition" if _keyed_value_ok(payload) else None
    if kind == _M:
        return "definition" if payload[0] in (0, 1) and _keyed_value_ok(payload[1:]) else None
    if kind == _Q:
        return "definition" if payload[0] < 4 and _keyed_value_ok(payload[1:]) else None
    if kind == _B:
        return "definition" if pos == 16 and size >= 40 else None
    if kind == _A:
        name = payload[3:]
        return "end" if _TOPIC.fullmatch(name) and name in formats else None
    if kind in (_L, _C):
        level = payload[0]
        return "end" if 0x30 <= level <= 0x37 and size >= _MIN_SIZE[kind] else None
    return None


def _format_name(raw: bytes, pos: int) -> bytes:
    size = raw[pos] | (raw[pos + 1] << 8)
    return raw[pos + 3:pos + 3 + size].split(b":", 1)[0]


def salvage_definitions(raw: bytes) -> DefinitionsSalvage | None:
    """Walk a damaged definitions section message by message, skipping each damaged record.

    pyulog's own walk (``ULog._read_file_definitions``) trusts every header: a damaged size
    swallows the messages after it, and a damaged type byte makes it advance byte by byte until
    any known type byte, often inside a string, where it may take a subscription for the end of
    the section (every format after it lost). Here a message is kept only when its content checks
    (a format's ``name:type field;...`` text, an info's ``type key`` and a value of that size, a
    subscription to a format already defined), and a resync point must be followed by another
    valid message.

    Parameters
    ----------
    raw:
        The whole file (its 16-byte header first).

    Returns
    -------
    DefinitionsSalvage or None
        None when no valid end of the section (a subscription or logged string) is found.
    """
    formats: set[bytes] = set()
    kept: list[tuple[int, int]] = []
    skipped: list[tuple[int, int]] = []
    pos = 16

    def follows(at: int) -> bool:  # a valid message also starts right after the one at ``at``
        after = at + 3 + (raw[at] | (raw[at + 1] << 8))
        known = formats | {_format_name(raw, at)} if raw[at + 2] == _F else formats
        return _definition_kind(raw, after, known) is not None

    while pos + 3 <= len(raw):
        kind = _definition_kind(raw, pos, formats)
        if kind == "end":
            end_size = raw[pos] | (raw[pos + 1] << 8)
            stream = raw[:16] + b"".join(raw[p:p + 3 + n] for p, n in kept) + raw[pos:pos + 3 + end_size]
            return DefinitionsSalvage(stream, pos, len(kept), skipped)
        if kind == "definition":
            size = raw[pos] | (raw[pos + 1] << 8)
            kept.append((pos, size))
            if raw[pos + 2] == _F:
                formats.add(_format_name(raw, pos))
            pos += 3 + size
            continue
        start, pos = pos, pos + 1
        while pos + 3 <= len(raw):
            kind = _definition_kind(raw, pos, formats)
            if (kind == "end" and raw[pos + 2] == _A) or (kind is not None and follows(pos)):
                break
            pos += 1
        skipped.append((start, pos - start))
    return None
