"""Index a ULog file once, decode any topic later with numpy, and say what was damaged."""

from __future__ import annotations

import contextlib
import copy
import io
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pyulog import ULog
from pyulog.core import ULogException

from flatuav.errors import InputError

from . import ulog_scan
from .timestamps import PLAUSIBLE_SPAN_US

HEADER_MAGIC = b"\x55\x4c\x6f\x67\x01\x12\x35"
_TYPE_D = ord("D")


@dataclass(frozen=True)
class Problem:
    """Something skipped or odd in a log: where (file offset), what, and on which topic."""

    offset: int
    kind: str
    detail: str = ""
    topic: str = ""
    count: int = 1

    def __str__(self) -> str:
        from .flight_log import bounded_text  # (the reader's module: not needed to convert)

        where = f"@{self.offset}" + (f" [{self.topic}]" if self.topic else "")
        many = f" x{self.count}" if self.count > 1 else ""
        return f"{where} {self.kind}{many}" + (f": {bounded_text(self.detail)}" if self.detail else "")


@dataclass
class Dataset:
    """One topic instance: its pyulog subscription and the offsets of its accepted D messages."""

    name: str
    multi_id: int
    subscription: object  # pyulog ULog._MessageAddLogged
    offsets: np.ndarray  # header offsets of accepted D messages, file order
    timestamps: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.uint64))

    @property
    def count(self) -> int:
        return int(len(self.offsets))


class _ArrayReader(io.RawIOBase):
    """A read-only file over a uint8 array (no copy) that remembers where pyulog stopped."""

    def __init__(self, buf: np.ndarray) -> None:
        self._view = memoryview(buf)
        self._pos = 0
        self.stopped_at = -1

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def read(self, size: int = -1) -> bytes:
        end = len(self._view) if size is None or size < 0 else min(self._pos + size,
                                                                   len(self._view))
        data = self._view[self._pos:end].tobytes() if end > self._pos else b""
        self._pos = max(self._pos, end)
        return data

    def seek(self, offset: int, whence: int = 0) -> int:
        base = {0: 0, 1: self._pos, 2: len(self._view)}[whence]
        if base + offset < 0:
            raise ValueError("negative seek position")
        self._pos = base + offset
        return self._pos

    def tell(self) -> int:
        return self._pos

    def close(self) -> None:
        if self.stopped_at < 0:
            self.stopped_at = self._pos
        super().close()


class _PrefixReader(io.BytesIO):
    """The file's first bytes as an in-memory file (C reads: pyulog reads the definitions message
    by message, ~5 us a read through :class:`_ArrayReader`) that remembers where pyulog stopped."""

    stopped_at = -1

    def seek(self, offset: int, whence: int = 0) -> int:
        # as _ArrayReader: a seek before the start raises (BytesIO would stop at 0), which ends
        # pyulog's walk over damaged definitions where it ends on a file
        base = (0, self.tell(), len(self.getbuffer()))[whence]
        if base + offset < 0:
            raise ValueError("negative seek position")
        return super().seek(base + offset)

    def close(self) -> None:
        if self.stopped_at < 0:
            self.stopped_at = self.tell()
        super().close()


#: pyulog parses the definitions from this many first bytes of the file (again from the whole
#: file when it stopped within a message's reach of their end).
DEFINITIONS_PREFIX_BYTES = 1 << 20
_MESSAGE_REACH = 3 + 0xFFFF  # the most a message header and payload span


class _Header:
    def __init__(self, msg_size: int, msg_type: int) -> None:
        self.msg_size = msg_size
        self.msg_type = msg_type


def read_ulog_bytes(path: Path) -> np.ndarray:
    """Map the file as read-only uint8 (pages are read on demand), refusing empty and non-ULog
    files with an InputError."""
    size = Path(path).stat().st_size
    data = (np.memmap(path, dtype=np.uint8, mode="r") if size else np.zeros(0, dtype=np.uint8))
    if data.size == 0:
        raise InputError(f"{path}: empty file, expected a ULog log")
    if data.size < 16 or data[:7].tobytes() != HEADER_MAGIC:
        raise InputError(f"{path}: not a ULog file (no 'ULog' magic in the 16-byte header)")
    return data


class UlogFile:
    """A ULog file indexed for lazy, vectorised decoding.

    Parameters
    ----------
    path:
        The ``.ulg`` file.
    salvage:
        When pyulog's walk meets damage (corrupt headers, unknown types), walk the data section
        again with :func:`flatuav.logs.ulog_salvage.salvage_walk`, keeping every message whose
        header checks. ``False``: exactly the messages pyulog 1.3.0 reads.

    Attributes
    ----------
    ulog:
        The pyulog ``ULog`` object holding definitions and every non-data message (its
        ``data_list`` stays empty; use :meth:`decode`).
    datasets:
        Topic instances with data, sorted by (name, multi_id) like pyulog's ``data_list``.
    problems:
        What was skipped and where.

    Notes
    -----
    pyulog 1.3.0 is the reference parser: its own code parses the definitions section
    (``parse_header_only``) and every non-data message of the data section (info, multi-info,
    parameters, defaults, subscriptions, logged and tagged strings, dropouts), so those come out exactly
    as pyulog returns them. Only the data (``D``) messages are handled here: the numba walk of
    :mod:`flatuav.logs.ulog_scan` finds them, and a topic is decoded by gathering its payloads into pyulog's
    own packed dtype (``_MessageAddLogged.dtype``) - the same bytes pyulog would ``np.frombuffer``.
    Opening a log therefore costs one pass over the headers; reading one topic touches only its bytes.

    Every deviation from a clean log is recorded in :attr:`UlogFile.problems` with its file offset
    (and topic where one is known): truncation, corrupt headers with the bytes skipped to the next sync
    sequence, unknown message types, data messages of the wrong size, data without subscription,
    undecodable strings or messages. When pyulog's walk meets damage, the data section is walked
    again by :mod:`flatuav.logs.ulog_salvage` (``salvage=True``, the default), which resyncs at
    the next valid header instead of the next sync sequence: every intact message is kept.
    """

    def __init__(self, path: str | Path, salvage: bool = True) -> None:
        self.path = Path(path)
        self.salvage = salvage
        self.buf = read_ulog_bytes(self.path)
        self.problems: list[Problem] = []
        stream = self._definitions_from_prefix()
        try:  # pyulog prints "File corruption detected ..." on stdout: recorded as a Problem instead
            if stream is None:
                stream = _ArrayReader(self.buf)
                with contextlib.redirect_stdout(io.StringIO()):
                    self.ulog = ULog(stream, parse_header_only=True)
        except ULogException as exc:
            raise InputError(f"{self.path}: {exc}") from None
        except (struct.error, IndexError, ValueError, KeyError, RecursionError, TypeError) as exc:
            raise InputError(f"{self.path}: unreadable ULog definitions section ({exc})") from None
        self.data_start = stream.stopped_at
        if self.ulog.file_corruption:
            self._salvage_definitions()
        self._walk_and_parse()
        if not self.datasets and self.data_start >= self.buf.size:
            raise InputError(f"{self.path}: header only, the log has no data section")

    def _definitions_from_prefix(self) -> _PrefixReader | None:
        """pyulog's parse of the definitions from the file's first
        :data:`DEFINITIONS_PREFIX_BYTES` (into ``self.ulog``), when it read nothing past them: it
        stopped more than a message's reach before their end (it reads forward, then seeks back
        over the first data message). None: parse from the whole file."""
        prefix = int(min(self.buf.size, DEFINITIONS_PREFIX_BYTES))
        stream = _PrefixReader(self.buf[:prefix].tobytes())
        try:
            with contextlib.redirect_stdout(io.StringIO()):
                ulog = ULog(stream, parse_header_only=True)
        except (ULogException, struct.error, IndexError, ValueError, KeyError, RecursionError,
                TypeError):
            return None
        if prefix < self.buf.size and stream.stopped_at + _MESSAGE_REACH > prefix:
            return None
        self.ulog = ulog
        return stream

    def _salvage_definitions(self) -> None:
        """pyulog met damage in the definitions section: parse it again from the messages the
        resyncing walk (:func:`~flatuav.logs.ulog_salvage.salvage_definitions`) keeps."""
        from .ulog_salvage import salvage_definitions  # damage only: a clean log never imports it

        fixed = salvage_definitions(self.buf.tobytes()) if self.salvage else None
        if fixed is None:
            self.problems.append(Problem(16, "corruption in the definitions section",
                                         "pyulog skipped part of it"))
            return
        try:
            with contextlib.redirect_stdout(io.StringIO()):
                ulog = ULog(_ArrayReader(np.frombuffer(fixed.stream, dtype=np.uint8)),
                            parse_header_only=True)
        except (ULogException, struct.error, IndexError, ValueError, KeyError, RecursionError,
                TypeError):
            self.problems.append(Problem(16, "corruption in the definitions section",
                                         "pyulog skipped part of it"))
            return
        ulog._file_corrupt = True
        self.ulog, self.data_start = ulog, fixed.data_start
        skipped = sum(length for _, length in fixed.skipped)
        self.problems.append(Problem(16, "corruption in the definitions section",
                                     f"resynced: {len(fixed.skipped)} damaged run{'s' * (len(fixed.skipped) != 1)}, {skipped} bytes "
                                     f"skipped; {fixed.kept} definitions kept"))
        for offset, length in fixed.skipped:
            self.problems.append(Problem(offset, "damaged definitions skipped up to the next valid "
                                         "message", f"{length} bytes"))

    # -- walking -----------------------------------------------------------------------------
    def _segments(self) -> list[tuple[int, int, np.ndarray, np.ndarray, np.ndarray]]:
        """Walk the data section like ``ULog._load_file``; returns per-segment message arrays."""
        segments = []
        position = self.data_start
        has_sync = True
        appended = list(self.ulog._appended_offsets) if self.ulog.has_data_appended else []
        limit = 1 << 50
        for offset in appended:
            offsets, types, sizes, events, end, has_sync = ulog_scan.walk_segment(
                self.buf, position, min(int(offset), limit), has_sync)
            segments.append((position, offset, offsets, types, sizes))
            self._record_events(events, appended_segment=True)
            if offset > (1 << 63) - 1:
                self.problems.append(Problem(end, "bogus appended-data offset in FLAG_BITS",
                                             str(offset)))
                position = end
                break
            position = int(offset)
        offsets, types, sizes, events, _end, has_sync = ulog_scan.walk_segment(
            self.buf, position, limit, has_sync)
        segments.append((position, limit, offsets, types, sizes))
        if self.salvage and self._damaged(events):
            return self._salvage(segments)
        self._record_events(events, appended_segment=False)
        return segments

    def _damaged(self, last_events: np.ndarray) -> bool:
        """True when pyulog's walk met damage that skips bytes (in any segment)."""
        kinds = {ulog_scan.EV_CORRUPT_HEADER, ulog_scan.EV_UNKNOWN_TYPE, ulog_scan.EV_RESYNC,
                 ulog_scan.EV_NO_SYNC}
        earlier = any(p.kind in {ulog_scan.EVENT_NAMES[k] for k in kinds} for p in self.problems)
        return earlier or bool(len(last_events) and np.isin(last_events[:, 0], list(kinds)).any())

    def _salvage(self, segments: list) -> list:
        """Walk every segment again with the resyncing walk (see :mod:`.ulog_salvage`)."""
        from .ulog_salvage import DataFormat, salvage_walk  # damage only

        self.problems = [p for p in self.problems if p.offset < self.data_start]  # re-walked
        raw = self.buf.tobytes()
        formats: dict[int, DataFormat] = {}
        latest = int(self.ulog.start_timestamp) + PLAUSIBLE_SPAN_US

        def subscribe(offset: int) -> tuple[int, DataFormat] | None:
            size = int(self.buf[offset]) | (int(self.buf[offset + 1]) << 8)
            try:
                added = self._add_logged(raw[offset + 3:offset + 3 + size], _Header(size, 65))
                itemsize = added.dtype.itemsize
            except Exception:  # noqa: BLE001 - a damaged subscription is one skipped message
                return None
            stamp = added.timestamp_offset if added.timestamp_offset + 8 <= itemsize else -1
            return added.msg_id, DataFormat(itemsize, added.max_data_size, stamp)

        for _start, _until, offsets, types, _sizes in segments:  # subscriptions pyulog saw
            for offset in offsets[types == ord("A")].tolist():
                found = subscribe(int(offset))
                if found is not None:
                    formats.setdefault(*found)
        salvaged = []
        runs = skipped_bytes = 0
        for start, until, offsets, _types, sizes in segments:
            walk = salvage_walk(raw, int(start), int(min(until, len(raw))), formats, subscribe,
                                latest, walked=(offsets, sizes))
            salvaged.append((start, until, walk.offsets, walk.types, walk.sizes))
            for offset, length in walk.skipped:
                zeros = length > 16 and not np.count_nonzero(self.buf[offset:offset + length])
                self.problems.append(Problem(offset, "damaged bytes skipped up to the next valid "
                                             "message header", f"{length} bytes"
                                             + (" (all zero bytes)" if zeros else "")))
            runs += len(walk.skipped)
            skipped_bytes += sum(length for _, length in walk.skipped)
            if walk.truncated is not None:
                offset, present, size = walk.truncated
                self.problems.append(Problem(offset, "truncated message at end of file",
                                             f"{present} of {size} bytes present"))
        if runs:
            self.ulog._file_corrupt = True
        before = sum(len(seg[2]) for seg in segments)
        after = sum(len(seg[2]) for seg in salvaged)
        self.problems.insert(0, Problem(self.data_start, "damaged data section resynced",
                                        f"{runs} damaged run{'s' * (runs != 1)}, {skipped_bytes} bytes skipped; "
                                        f"{after} messages kept ({after - before:+d} against "
                                        "pyulog's walk)"))
        return salvaged

    def _record_events(self, events: np.ndarray, appended_segment: bool) -> None:
        if len(events) >= 4096:
            self.problems.append(Problem(int(events[-1, 1]), "more damage events not itemised",
                                         "event buffer full"))
        for kind, a, b, c in events.tolist():
            name = ulog_scan.EVENT_NAMES.get(kind, str(kind))
            if kind == ulog_scan.EV_SEGMENT_END:
                continue
            if kind == ulog_scan.EV_CORRUPT_HEADER:
                self.ulog._file_corrupt = True
                detail = ("type 0, size 0 or size > 10000" if c == 1 else
                          f"bytes {a}..{b + 2} tried as headers one byte at a time")
                if c > 1 and not np.count_nonzero(self.buf[a:b + 3]):
                    detail += " (all zero bytes)"
                self.problems.append(Problem(a, name, detail, "", c))
            elif kind in (ulog_scan.EV_TRUNCATED_MESSAGE, ulog_scan.EV_TRUNCATED_HEADER):
                self.problems.append(Problem(a, name, f"{b} of {c} bytes present"))
            elif kind == ulog_scan.EV_UNKNOWN_TYPE:
                self.problems.append(Problem(a, name, f"type 0x{b:02x} ({chr(b)!r}), size {c}"))
            elif kind == ulog_scan.EV_RESYNC:
                self.ulog._file_corrupt = True
                self.problems.append(Problem(a, name, f"{b - a} bytes skipped, resumed at {b}"))
            elif kind == ulog_scan.EV_NO_SYNC:
                self.problems.append(Problem(a, name, "later damage is skipped byte by byte"))
            else:
                self.problems.append(Problem(a, name))

    def _walk_and_parse(self) -> None:
        segments = self._segments()
        all_offsets: list[np.ndarray] = []
        all_types: list[np.ndarray] = []
        all_sizes: list[np.ndarray] = []
        for _start, _until, offsets, types, sizes in segments:
            keep = self._parse_non_data(offsets, types, sizes)
            all_offsets.append(offsets[:keep])
            all_types.append(types[:keep])
            all_sizes.append(sizes[:keep])
        offsets = np.concatenate(all_offsets)
        types = np.concatenate(all_types)
        sizes = np.concatenate(all_sizes)
        self._build_datasets(offsets, types, sizes)

    def _parse_non_data(self, offsets: np.ndarray, types: np.ndarray, sizes: np.ndarray) -> int:
        """Parse the non-D messages of a segment with pyulog's classes; returns how many of the
        segment's messages pyulog would keep (a ``struct.error`` ends a segment in pyulog)."""
        ulog = self.ulog
        buf = self.buf
        self._pending_stamped = getattr(self, "_pending_stamped", [])
        self._adds = getattr(self, "_adds", [])
        base = getattr(self, "_message_base", 0)
        for index in np.flatnonzero(types != _TYPE_D).tolist():
            offset = int(offsets[index])
            msg_type = int(types[index])
            size = int(sizes[index])
            data = buf[offset + 3: offset + 3 + size].tobytes()
            header = _Header(size, msg_type)
            try:
                if msg_type == ULog.MSG_TYPE_INFO:
                    info = ULog._MessageInfo(data, header)
                    ulog._msg_info_dict[info.key] = info.value
                    ulog._msg_info_dict_types[info.key] = info.type
                elif msg_type == ULog.MSG_TYPE_INFO_MULTIPLE:
                    ulog._add_message_info_multiple(ULog._MessageInfo(data, header,
                                                                      is_info_multiple=True))
                elif msg_type == ULog.MSG_TYPE_PARAMETER:
                    info = ULog._MessageInfo(data, header)
                    ulog._changed_parameters.append([None, info.key, info.value])
                    self._pending_stamped.append((base + index, "param",
                                                  ulog._changed_parameters[-1]))
                elif msg_type == ULog.MSG_TYPE_PARAMETER_DEFAULT:
                    ulog._add_parameter_default(ULog._MessageParameterDefault(data, header))
                elif msg_type == ULog.MSG_TYPE_ADD_LOGGED_MSG:
                    added = self._add_logged(data, header)
                    self._adds.append((base + index, offset, added))
                elif msg_type == ULog.MSG_TYPE_LOGGING:
                    ulog._logged_messages.append(ULog.MessageLogging(data, header))
                elif msg_type == ULog.MSG_TYPE_LOGGING_TAGGED:
                    tagged = ULog.MessageLoggingTagged(data, header)
                    ulog._logged_messages_tagged.setdefault(tagged.tag, []).append(tagged)
                elif msg_type == ULog.MSG_TYPE_DROPOUT:
                    dropout = ULog.MessageDropout(data, header, 0)
                    ulog._dropouts.append(dropout)
                    self._pending_stamped.append((base + index, "dropout", dropout))
                elif msg_type == ULog.MSG_TYPE_SYNC:
                    ulog._sync_seq_cnt += 1
            except struct.error as exc:
                self.problems.append(Problem(offset, f"malformed '{chr(msg_type)}' message ends "
                                             "the segment", f"{exc}; {len(offsets) - index - 1} "
                                             "later messages of the segment not read (as pyulog)"))
                self._message_base = base + index
                return index
            except (IndexError, KeyError, ValueError, OverflowError, UnicodeDecodeError,
                    RecursionError, TypeError) as exc:
                ulog._file_corrupt = True
                self.problems.append(Problem(offset, f"undecodable '{chr(msg_type)}' message "
                                             "skipped", f"{type(exc).__name__}: {exc}"))
        self._message_base = base + len(offsets)
        return len(offsets)

    def _add_logged(self, data: bytes, header: _Header):
        """pyulog's ``_MessageAddLogged``; its flattening depends only on the topic name (formats
        do not change in the data section), so instances after the first copy the first's."""
        cache = self.__dict__.setdefault("_add_cache", {})
        name = ULog.parse_string(data[3:])
        template = cache.get(name)
        if template is None:
            template = ULog._MessageAddLogged(data, header, self.ulog._message_formats)
            cache[name] = template
            return template
        added = copy.copy(template)
        added.multi_id, = struct.unpack("<B", data[0:1])
        added.msg_id, = struct.unpack("<H", data[1:3])
        added.buffer = bytearray()
        return added

    def _build_datasets(self, offsets: np.ndarray, types: np.ndarray, sizes: np.ndarray) -> None:
        ulog = self.ulog
        data_index = np.flatnonzero(types == _TYPE_D)
        data_offsets = offsets[data_index]
        msg_ids = (ulog_scan.gather_u16(self.buf, data_offsets + 3) if len(data_offsets)
                   else np.zeros(0, dtype=np.int64))
        data_sizes = sizes[data_index].astype(np.int64) - 2
        stamps = np.zeros(len(data_index), dtype=np.uint64)
        last_add: dict[int, tuple[int, int, object]] = {}
        for message_index, offset, added in self._adds:
            if added.msg_id in last_add:
                self.problems.append(Problem(offset, "subscription id reused",
                                             f"msg_id {added.msg_id}: earlier data of "
                                             f"{last_add[added.msg_id][2].message_name} dropped "
                                             "(as pyulog)", added.message_name))
            last_add[added.msg_id] = (message_index, offset, added)
        self.datasets: list[Dataset] = []
        # per msg_id lookup tables of its (last) subscription, then every D message at once: after
        # its subscription, of a size its format allows, its timestamp
        subscribed = np.zeros(1 << 16, dtype=bool)
        subscribed_at = np.full(1 << 16, np.iinfo(np.int64).max, dtype=np.int64)
        min_size = np.zeros(1 << 16, dtype=np.int64)
        max_size = np.zeros(1 << 16, dtype=np.int64)
        stamp_at = np.full(1 << 16, -1, dtype=np.int64)
        for msg_id, (message_index, _offset, added) in last_add.items():
            itemsize = added.dtype.itemsize
            subscribed[msg_id], subscribed_at[msg_id] = True, message_index
            min_size[msg_id], max_size[msg_id] = itemsize, added.max_data_size
            if added.timestamp_offset + 8 <= itemsize:
                stamp_at[msg_id] = 5 + added.timestamp_offset
        after = data_index > subscribed_at[msg_ids]
        size_ok = (data_sizes >= min_size[msg_ids]) & (data_sizes <= max_size[msg_ids])
        accepted = after & size_ok
        stamped = np.flatnonzero(accepted & (stamp_at[msg_ids] >= 0))
        stamps[stamped] = ulog_scan.gather_u64(self.buf, data_offsets[stamped]
                                               + stamp_at[msg_ids[stamped]])
        early = np.bincount(msg_ids[subscribed[msg_ids] & ~after], minlength=1 << 16)
        wrong = np.bincount(msg_ids[after & ~size_ok], minlength=1 << 16)
        # group the D messages by msg_id once (stable: file order kept inside a group; a radix
        # sort on 16-bit ids, ~10x faster than a merge sort of int64 on two million messages)
        by_id = np.argsort(msg_ids.astype(np.uint16), kind="stable")
        sorted_ids = msg_ids[by_id]
        for msg_id, (_message_index, _offset, added) in last_add.items():
            lo, hi = np.searchsorted(sorted_ids, [msg_id, msg_id + 1])
            mine = by_id[lo:hi]  # indexes into data_* arrays, file order
            if early[msg_id]:
                first = int(data_offsets[mine[~after[mine]][0]])
                self.problems.append(Problem(first, "data before its subscription skipped",
                                             f"msg_id {msg_id}", added.message_name,
                                             int(early[msg_id])))
            if wrong[msg_id]:
                where = mine[after[mine] & ~size_ok[mine]]
                seen = sorted(set(data_sizes[where].tolist()))[:5]
                self.problems.append(Problem(
                    int(data_offsets[where[0]]), "data messages of the wrong size skipped",
                    f"format {added.dtype.itemsize}..{added.max_data_size} B, messages {seen} B",
                    added.message_name, int(len(where))))
            good = mine[accepted[mine]]
            if len(good):
                self.datasets.append(Dataset(added.message_name, added.multi_id, added,
                                             data_offsets[good], stamps[good]))
        orphan = ~subscribed[msg_ids]
        if orphan.any():
            where = np.flatnonzero(orphan)
            ids = sorted(set(msg_ids[where].tolist()))[:5]
            self.problems.append(Problem(int(data_offsets[where[0]]),
                                         "data messages without subscription skipped",
                                         f"msg_ids {ids}", "", int(len(where))))
            ulog._file_corrupt = True
        if (~accepted).any():
            ulog._file_corrupt = True
        # pyulog's _last_timestamp: running max of accepted D timestamps, from the header's.
        running = np.maximum.accumulate(np.where(accepted, stamps, np.uint64(0))) if len(
            stamps) else stamps
        start = np.uint64(ulog.start_timestamp)
        for message_index, kind, target in self._pending_stamped:
            before = int(np.searchsorted(data_index, message_index))
            value = max(start, running[before - 1]) if before else start
            if kind == "param":
                target[0] = int(value)
            else:
                target.timestamp = int(value)
        ulog._changed_parameters = [tuple(p) for p in ulog._changed_parameters]
        if len(stamps):
            ulog._last_timestamp = int(max(start, running[-1]))
        self.datasets.sort(key=lambda d: (d.name, d.multi_id))

    # -- decoding ----------------------------------------------------------------------------
    def dataset(self, name: str, multi_id: int = 0) -> Dataset:
        """The dataset of a topic instance (KeyError if absent)."""
        for item in self.datasets:
            if item.name == name and item.multi_id == multi_id:
                return item
        raise KeyError(f"{name}[{multi_id}]")

    def decode(self, dataset: Dataset, rows: slice | np.ndarray | None = None) -> np.ndarray:
        """Decode a dataset (or some of its messages) into pyulog's packed structured dtype."""
        subscription = dataset.subscription
        offsets = dataset.offsets if rows is None else dataset.offsets[rows]
        itemsize = subscription.dtype.itemsize
        raw = ulog_scan.gather_rows(self.buf, offsets + 5, itemsize)
        return raw.view(subscription.dtype).reshape(-1)

    def data_dict(self, dataset: Dataset) -> dict[str, np.ndarray]:
        """``{flat field: array}`` exactly as pyulog's ``ULog.Data.data``."""
        array = self.decode(dataset)
        return {name: array[name] for name in array.dtype.names}
