"""ArduPilot DataFlash logs (``.bin``, and ``.log`` text dumps) read with pymavlink's DFReader
classes as a FlightLog, and converted to MCAP. Frames NED / FRD as ArduPilot's; ``timestamp`` µs
since boot (see :class:`DataflashData`).
"""

from __future__ import annotations

import contextlib
import functools
import json
import mmap
import os
import re
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flatuav.errors import InputError

from . import conventions as cv
from .dataflash_topics import (
    ERROR_SUBSYSTEMS,
    EVENTS,
    DataflashContext,
    dataflash_derivations,
    detect_firmware,
)
from .derived import Derivation, Getter, add_derived
from .flight_log import (
    FlightLog,
    LogMessage,
    MavlinkSource,
    ParameterChange,
    TopicInfo,
    cached_parse,
    rate_hz,
)
from .ulog_file import Problem
from .ulog_scan import gather_rows

HEADER = b"\xa3\x95"
FMT_TYPE = 0x80
SCHEMA_PACKAGE = "dataflash_msgs"
TOPIC_PREFIX = "/ardupilot/"
#: DataFlash format char -> numpy dtype of the field as stored (little endian).
FORMAT_DTYPES: dict[str, str | tuple[str, tuple[int]]] = {
    "b": "i1", "B": "u1", "h": "<i2", "H": "<u2", "i": "<i4", "I": "<u4", "f": "<f4", "d": "<f8",
    "q": "<i8", "Q": "<u8", "n": "S4", "N": "S16", "Z": "S64", "a": ("<i2", (32,)), "c": "<i2",
    "C": "<u2", "e": "<i4", "E": "<u4", "L": "<i4", "M": "u1", "g": "<f2",
}  # fmt: skip
#: Format chars DFReader scales: value = stored / divisor (centi-units, 1e-7 degrees).
SCALED = {"c": 100.0, "C": 100.0, "e": 100.0, "E": 100.0, "L": 1e7}
#: DataFlash format char -> ULog-style type of the decoded column (MCAP schema).
COLUMN_TYPES = {
    "b": "int8_t", "B": "uint8_t", "h": "int16_t", "H": "uint16_t", "i": "int32_t",
    "I": "uint32_t", "f": "float", "d": "double", "q": "int64_t", "Q": "uint64_t", "n": "string",
    "N": "string", "Z": "string", "a": "int16_t", "c": "double", "C": "double", "e": "double",
    "E": "double", "L": "double", "M": "uint8_t", "g": "float",
}  # fmt: skip


@dataclass(frozen=True)
class Format:
    """One message type of the log (from its FMT record, units from FMTU/UNIT/MULT)."""

    type_id: int
    name: str
    length: int
    format: str
    columns: tuple[str, ...]
    units: tuple[str, ...] = ()
    instance_field: str | None = None

    def unit(self, column: str) -> str:
        """The unit of a column as the log states it (``deg``, ``cm/s``; ``""``: not stated)."""
        i = self.columns.index(column)
        return self.units[i] if i < len(self.units) else ""


def _dtype(fmt: Format) -> np.dtype:
    return np.dtype([(f"f{i}", FORMAT_DTYPES[c]) for i, c in enumerate(fmt.format)])


def _time_column(fmt: Format) -> tuple[str, int] | None:
    """(column, µs per unit) of a format's time since boot, or None (see the module docstring)."""
    columns = fmt.columns
    if "TimeUS" in columns:
        return "TimeUS", 1
    gps_week = fmt.name.startswith("GPS") and ("Week" in columns or "GWk" in columns)
    if gps_week or (fmt.name.startswith("GPS") and "T" in columns):
        return ("T", 1000) if "T" in columns else None
    if "TimeMS" in columns:
        return "TimeMS", 1000
    return None


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Silence the process's stdout and stderr (pymavlink prints from Python and from C)."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    with tempfile.TemporaryFile() as sink:
        try:
            os.dup2(sink.fileno(), 1)
            os.dup2(sink.fileno(), 2)
            with contextlib.redirect_stdout(None), contextlib.redirect_stderr(None):
                yield
        finally:
            sys.stdout.flush() if sys.stdout else None
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)


def read_formats(data: np.ndarray, scan) -> dict[int, object]:
    """pymavlink's ``DFFormat`` of every message type, from the log's FMT records (the last
    definition of a type wins), with units, multipliers and instance fields from its UNIT, MULT
    and FMTU records, as ``DFReader_binary`` builds them."""
    import struct

    from pymavlink import DFReader

    formats: dict[int, object] = {FMT_TYPE: DFReader.DFFormat(FMT_TYPE, "FMT", 89, "BBnNZ",
                                                               "Type,Length,Name,Format,Columns")}

    def bodies(type_id: int):
        fmt = formats[type_id]
        unpack = struct.Struct(fmt.msg_struct).unpack
        for offset in scan.offsets[scan.types == type_id].tolist():
            yield unpack(data[offset + 3:offset + fmt.len].tobytes())

    for ftype, length, name, chars, columns in bodies(FMT_TYPE):
        formats[ftype] = DFReader.DFFormat(ftype, DFReader.null_term(name), length,
                                           DFReader.null_term(chars),
                                           DFReader.null_term(columns),
                                           oldfmt=formats.get(ftype))
    by_name = {f.name: t for t, f in formats.items()}
    units, mults = {}, {}
    if "UNIT" in by_name:
        for values in bodies(by_name["UNIT"]):
            units[chr(values[1])] = DFReader.null_term(values[2])
    if "MULT" in by_name:
        for values in bodies(by_name["MULT"]):
            mults[chr(values[1])] = float(f"{values[2]:.7g}")
    if "FMTU" in by_name:
        fmtu = formats[by_name["FMTU"]]
        for values in bodies(by_name["FMTU"]):
            target = formats.get(int(values[1]))
            if target is None:
                continue
            if "UnitIds" in fmtu.colhash:
                target.set_unit_ids(DFReader.null_term(values[fmtu.colhash["UnitIds"]]), units)
            if "MultIds" in fmtu.colhash:
                target.set_mult_ids(DFReader.null_term(values[fmtu.colhash["MultIds"]]), mults)
    return formats


@dataclass
class _Table:
    """Where one topic instance's records are: byte offsets (binary) or decoded rows (text)."""

    fmt: Format
    instance: int
    offsets: np.ndarray | None = None
    rows: list[list] | None = None
    ranks: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    @property
    def count(self) -> int:
        return len(self.offsets) if self.offsets is not None else len(self.rows or [])


class DataflashData:
    """A DataFlash log indexed by (message name, instance); columns decoded on demand.

    Binary logs: the records are found by :mod:`flatuav.logs.dataflash_scan` (pymavlink's own
    indexer stops at the first unknown message type and loses the rest of a damaged log); the
    formats are pymavlink's ``DFFormat`` built from the log's FMT, UNIT, MULT and FMTU records as
    ``DFReader_binary`` builds them (:func:`read_formats`); the records of one message type are
    decoded together with numpy from the file's memory map, with DFReader's scaling (format chars
    ``c C e E`` / 100, ``L`` / 1e7), so the values equal DFReader's own. Text logs: ``DFReader_text``
    gives every message, its prints silenced at the file-descriptor level (some come from C).

    Time: ``timestamp`` = µs since boot, from ``TimeUS`` (µs) or ``TimeMS`` (ms; a GPS message's
    ``T``, its ``TimeMS`` being GPS time of week); a message without a time field (old logs' EV,
    MSG, PARM; ArduCopter 3.1's ATT) gets the time interpolated between the timed records around
    it, by record number (what DFReader's GPS-interpolated clock does for such logs).

    Attributes
    ----------
    formats:
        Message name -> :class:`Format`.
    tables:
        (name, instance) -> where its records are.
    problems:
        What reading skipped (see the module docstring).
    records:
        Whole records read.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.size = path.stat().st_size
        if self.size == 0:
            raise InputError(f"{path}: empty file, expected an ArduPilot DataFlash log")
        self.formats: dict[str, Format] = {}
        self.tables: dict[tuple[str, int], _Table] = {}
        self.problems: list[Problem] = []
        self.records = 0
        self._data: np.ndarray | None = None
        with path.open("rb") as handle:
            binary = handle.read(3) == b"\xa3\x95\x80"
        try:
            with _quiet():
                self._read_binary() if binary else self._read_text()
        except InputError:
            raise
        except Exception as exc:  # noqa: BLE001 - pymavlink raises many types on bad input
            raise InputError(f"{path}: not a readable DataFlash log "
                             f"({type(exc).__name__}: {str(exc)[:120]})") from None
        if not self.tables:
            raise InputError(f"{path}: no DataFlash message in this file")
        self._anchors: tuple[np.ndarray, np.ndarray] | None = None

    # -- binary ------------------------------------------------------------------------------
    def _read_binary(self) -> None:
        from .dataflash_scan import scan_records

        with self.path.open("rb") as handle:  # the map stays valid after the file is closed
            self._map = mmap.mmap(handle.fileno(), 0, access=mmap.ACCESS_READ)
        self._data = np.frombuffer(self._map, dtype=np.uint8)
        size = len(self._data)
        scan = scan_records(self._data)
        formats = read_formats(self._data, scan)
        order = np.argsort(scan.types, kind="stable")  # records grouped by type, file order kept
        bounds = np.searchsorted(scan.types[order], np.arange(257))
        for type_id in np.unique(scan.types).tolist():
            fmt = formats.get(type_id)
            if fmt is None:
                continue
            ranks = order[bounds[type_id]:bounds[type_id + 1]]  # record numbers, file order
            ours = Format(type_id, fmt.name, int(fmt.len), fmt.format, tuple(fmt.columns),
                          tuple(fmt.units or ()), fmt.instance_field)
            self.formats[ours.name] = ours
            self._split_instances(ours, scan.offsets[ranks], ranks)
        self.records = len(scan.offsets)
        del order, bounds
        for offset, count in scan.skipped:
            if offset + count == size and not self._data[offset:].any():
                continue  # block-based logs end with zero padding: that is not damage
            self.problems.append(Problem(int(offset), "bytes skipped: not a whole DataFlash "
                                         "record (bad header or damaged data); reading resumed "
                                         "at the next record header", f"{count} bytes"))
        if scan.truncated_at >= 0:
            at = scan.truncated_at
            kind = formats.get(int(self._data[at + 2]))
            name = kind.name if kind is not None else f"type {int(self._data[at + 2])}"
            length = int(scan.lengths[int(self._data[at + 2])])
            self.problems.append(Problem(at, f"truncated: the last record ({name}) is cut short, "
                                         f"{size - at} of {length} bytes present; skipped"))

    def _split_instances(self, fmt: Format, offsets: np.ndarray, ranks: np.ndarray) -> None:
        """One table per value of the format's instance field (one table without one)."""
        if fmt.instance_field is None:
            self.tables[(fmt.name, 0)] = _Table(fmt, 0, offsets, ranks=ranks)
            return
        column = fmt.columns.index(fmt.instance_field)
        values = self._field(fmt, offsets, column).astype(np.int64)
        for instance in np.unique(values).tolist():
            pick = values == instance
            self.tables[(fmt.name, int(instance))] = _Table(fmt, int(instance), offsets[pick],
                                                            ranks=ranks[pick])

    def _field(self, fmt: Format, offsets: np.ndarray, column: int) -> np.ndarray:
        """One column of some records, as stored (no scaling)."""
        dtype = _dtype(fmt)
        start = 3 + dtype.fields[f"f{column}"][1]
        width = np.dtype(FORMAT_DTYPES[fmt.format[column]]).itemsize
        rows = gather_rows(self._data, offsets + start, width)
        return rows.view(np.dtype(FORMAT_DTYPES[fmt.format[column]])).reshape(-1)

    def _decode_binary(self, table: _Table) -> dict[str, np.ndarray]:
        fmt, offsets = table.fmt, table.offsets
        dtype = _dtype(fmt)
        body = fmt.length - 3
        if dtype.itemsize != body:
            raise InputError(f"{self.path}: format {fmt.name} ({fmt.format}) is {dtype.itemsize} "
                             f"bytes but its records are {body}: damaged FMT record")
        rows = gather_rows(self._data, offsets + 3, body)
        values = rows.view(dtype).reshape(-1)
        return {name: _column(values[f"f{i}"], char)
                for i, (name, char) in enumerate(zip(fmt.columns, fmt.format, strict=False))}

    # -- text --------------------------------------------------------------------------------
    def _read_text(self) -> None:
        from pymavlink import DFReader

        reader = DFReader.DFReader_text(str(self.path))
        raw = self.path.read_bytes()
        start = raw.find(b"FMT,")
        lines = [line for line in raw[start:].split(b"\n") if line.strip()] if start >= 0 else []
        truncated = not raw.endswith(b"\n")
        messages = []
        while (message := reader.recv_msg()) is not None:
            messages.append(message)
        if truncated and messages:
            last = raw[raw.rfind(b"\n") + 1:]
            self.problems.append(Problem(len(raw) - len(last), "truncated: the last line is cut "
                                         f"short ({len(last)} bytes, no end of line); skipped"))
            messages.pop()
        unparsed = len(lines) - len(messages) - (1 if truncated else 0)
        if unparsed > 0:
            self.problems.append(Problem(start, "text lines that are not a DataFlash message of a "
                                         "known format (too few fields, unknown name, bad "
                                         "number): skipped", count=unparsed))
        for rank, message in enumerate(messages):
            fmt = reader.formats[message.get_type()]
            name = fmt.name
            if name not in self.formats:
                self.formats[name] = Format(int(fmt.type), name, int(fmt.len), fmt.format,
                                            tuple(fmt.columns), tuple(fmt.units or ()),
                                            fmt.instance_field)
            ours = self.formats[name]
            instance = int(getattr(message, ours.instance_field)) if ours.instance_field else 0
            table = self.tables.setdefault((name, instance), _Table(ours, instance, rows=[]))
            table.rows.append([*(getattr(message, c) for c in ours.columns), rank])
        self.records = len(messages)
        for table in self.tables.values():
            table.ranks = np.array([r[-1] for r in table.rows], dtype=np.int64)

    def _decode_text(self, table: _Table) -> dict[str, np.ndarray]:
        fmt = table.fmt
        out = {}
        for i, (name, char) in enumerate(zip(fmt.columns, fmt.format, strict=False)):
            values = [row[i] for row in table.rows]
            kind = COLUMN_TYPES.get(char, "double")
            if char == "M" and values and isinstance(values[0], str):
                out[name] = np.array(values, dtype=object)  # ArduCopter 3.1: the mode's name
            elif kind == "string":
                out[name] = np.array([str(v) for v in values], dtype=object)
            elif char == "a":
                out[name] = np.array([list(v) for v in values], dtype=np.int16)
            else:
                out[name] = np.array(values, dtype=_NUMPY[kind])
        return out

    # -- columns -----------------------------------------------------------------------------
    def columns(self, name: str, instance: int = 0) -> dict[str, np.ndarray]:
        """Columns of one topic instance: ``timestamp`` (µs since boot) and the log's fields
        (DFReader's values; ``a`` arrays as ``Name[0..31]``, strings as objects)."""
        return dict(self._columns(name, instance))

    @functools.lru_cache(maxsize=4)  # noqa: B019 - one DataflashData per file, kept in _CACHE
    def _columns(self, name: str, instance: int) -> dict[str, np.ndarray]:
        table = self.tables[(name, instance)]
        raw = self._decode_binary(table) if table.offsets is not None else self._decode_text(table)
        out: dict[str, np.ndarray] = {"timestamp": self.timestamps(name, instance, raw)}
        for column, values in raw.items():
            if values.ndim == 2:
                for i in range(values.shape[1]):
                    out[f"{column}[{i}]"] = values[:, i]
            else:
                out[column] = values
        return out

    def timestamps(self, name: str, instance: int = 0,
                   raw: dict[str, np.ndarray] | None = None) -> np.ndarray:
        """µs since boot of one topic instance's records (see the module docstring)."""
        table = self.tables[(name, instance)]
        own = _time_column(table.fmt)
        if own is not None:
            column, scale = own
            if raw is not None:
                values = raw[column]
            elif table.offsets is not None:
                values = self._field(table.fmt, table.offsets, table.fmt.columns.index(column))
            else:
                index = table.fmt.columns.index(column)
                values = np.array([row[index] for row in table.rows], dtype=np.float64)
            return (np.asarray(values, dtype=np.float64) * scale).astype(np.uint64)
        ranks, times = self.anchors()
        if len(ranks) < 2:
            return (table.ranks * 1000).astype(np.uint64)
        inside = np.interp(table.ranks, ranks, times)
        slope = (times[-1] - times[0]) / max(ranks[-1] - ranks[0], 1)
        before, after = table.ranks < ranks[0], table.ranks > ranks[-1]
        inside[before] = times[0] - (ranks[0] - table.ranks[before]) * slope
        inside[after] = times[-1] + (table.ranks[after] - ranks[-1]) * slope
        return np.maximum(inside, 0).astype(np.uint64)

    def anchors(self) -> tuple[np.ndarray, np.ndarray]:
        """(record number, µs since boot) of every record with a time field, in file order."""
        if self._anchors is None:
            ranks, times = [], []
            for (name, instance), table in self.tables.items():
                if _time_column(table.fmt) is not None:
                    ranks.append(table.ranks)
                    times.append(self.timestamps(name, instance).astype(np.float64))
            rank = np.concatenate(ranks) if ranks else np.zeros(0, dtype=np.int64)
            stamp = np.concatenate(times) if times else np.zeros(0)
            order = np.argsort(rank, kind="stable")
            self._anchors = (rank[order], stamp[order])
        return self._anchors

    @property
    def timeless(self) -> bool:
        """No record carries a time: times are record numbers x 1 ms."""
        return len(self.anchors()[0]) < 2


_NUMPY = {"int8_t": np.int8, "uint8_t": np.uint8, "int16_t": np.int16, "uint16_t": np.uint16,
          "int32_t": np.int32, "uint32_t": np.uint32, "int64_t": np.int64, "uint64_t": np.uint64,
          "float": np.float32, "double": np.float64}


def _column(values: np.ndarray, char: str) -> np.ndarray:
    """A decoded column as DFReader gives it: scaled (centi-units, 1e-7 deg), strings null-ended."""
    if char in SCALED:
        return values.astype(np.float64) / SCALED[char]
    if char in "nNZ":
        return np.array([_text(v) for v in values.tolist()], dtype=object)
    if char == "g":
        return values.astype(np.float32)
    return values


def _text(raw: bytes) -> str:
    raw = raw.split(b"\0", 1)[0]
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        return raw.decode("iso-8859-1")


_CACHE: dict[tuple[str, int, int], DataflashData] = {}


def read_dataflash(path: str | Path) -> DataflashData:
    """Index a DataFlash log (cached per path, size and mtime)."""
    return cached_parse(_CACHE, path, DataflashData, keep=3)


def context_of(formats: dict[str, Format], get: Getter, texts: list[str],
               parameters: dict) -> DataflashContext:
    """The :class:`DataflashContext` of a log: firmware and type from VER / MSG / FRAME_CLASS."""
    ver = get("VER", 0)
    build = int(ver["BU"][-1]) if ver is not None and "BU" in ver and len(ver["BU"]) else None
    firmware, mav_type = detect_firmware(texts, build, parameters)
    return DataflashContext(firmware, mav_type,
                            {n: (f.format, f.columns) for n, f in formats.items()},
                            {n: dict(zip(f.columns, f.units, strict=False))
                             for n, f in formats.items() if f.units})


def read_parameters(columns: dict[str, np.ndarray] | None) -> tuple[dict, list[ParameterChange],
                                                                    dict]:
    """PARM records -> (values at the start, changes during the log, firmware defaults).

    ArduPilot writes every parameter when a log starts, then one PARM record per change: the
    first record of a name is its start value, a later one with another value is a change.
    ``Default`` (ArduPilot 4.1+) gives the firmware defaults.
    """
    initial: dict[str, float | int] = {}
    changes: list[ParameterChange] = []
    defaults: dict[str, float] = {}
    current: dict[str, float | int] = {}
    if columns is None:
        return initial, changes, defaults
    has_default = "Default" in columns
    for i, (stamp, name, value) in enumerate(zip(columns["timestamp"].tolist(), columns["Name"],
                                                 columns["Value"].tolist(), strict=True)):
        value = int(value) if float(value).is_integer() else float(value)
        if name not in initial:
            initial[name] = value
        elif value != current.get(name, initial[name]):
            changes.append(ParameterChange(stamp / 1e6, name, value))
        current[name] = value
        if has_default:
            default = float(columns["Default"][i])
            if np.isfinite(default):
                defaults[name] = default
    return initial, changes, defaults


def logged_messages(get: Getter) -> list[LogMessage]:
    """MSG texts (INFO), ERR records (ERROR: subsystem and code), EV events (INFO: their names)."""
    out: list[LogMessage] = []
    if (c := get("MSG", 0)) is not None:
        out += [LogMessage(t / 1e6, "INFO", -1, str(x)) for t, x in
                zip(c["timestamp"].tolist(), c["Message"], strict=True)]
    if (c := get("ERR", 0)) is not None:
        for t, sub, code in zip(c["timestamp"].tolist(), c["Subsys"].tolist(),
                                c["ECode"].tolist(), strict=True):
            name = ERROR_SUBSYSTEMS.get(int(sub), f"subsystem {int(sub)}")
            what = "resolved" if int(code) == 0 else f"error code {int(code)}"
            out.append(LogMessage(t / 1e6, "ERROR" if int(code) else "NOTICE", -1,
                                  f"ERR {name}: {what}"))
    if (c := get("EV", 0)) is not None:
        out += [LogMessage(t / 1e6, "INFO", -1, f"EV {EVENTS.get(int(i), int(i))}") for t, i in
                zip(c["timestamp"].tolist(), c["Id"].tolist(), strict=True)]
    return sorted(out, key=lambda m: m.time_s)


def firmware_version(get: Getter, texts: list[str]) -> str:
    """The firmware's version text: VER.FWS (ArduPilot 4.1+), else the first MSG like
    ``ArduCopter V3.6.4 (6c4da9e3)``."""
    ver = get("VER", 0)
    if ver is not None and "FWS" in ver and len(ver["FWS"]) and ver["FWS"][-1]:
        return str(ver["FWS"][-1])
    return next((t for t in texts if _is_version(t)), "")


def _is_version(text: str) -> bool:
    return bool(re.match(r"^(Ardu\w+|APM:\w+) V\d", text))


class DataflashFlightLog(FlightLog):
    """A DataFlash log as a FlightLog: ArduPilot's messages (``ATT``, ``IMU`` instance 1, ...) and
    the uORB topics made from them (:mod:`flatuav.logs.dataflash_topics`)."""

    data: DataflashData
    context: DataflashContext
    _derived: dict[tuple[str, int], Derivation]

    @classmethod
    def open(cls, path: Path) -> DataflashFlightLog:
        """Index the log (records located, nothing decoded but times, MSG, PARM, ERR, EV)."""
        data = read_dataflash(path)
        log = cls(path=Path(path), format="dataflash")
        log.data = data
        topics, spans = [], []
        for (name, instance), table in sorted(data.tables.items()):
            stamps = data.timestamps(name, instance)
            if not len(stamps):
                continue
            lo, hi = float(stamps.min()), float(stamps.max())
            spans += [lo, hi]
            suffix = f"/{instance}" if table.fmt.instance_field else ""
            topics.append(TopicInfo(name, instance, len(stamps), rate_hz(len(stamps), lo, hi),
                                    f"{SCHEMA_PACKAGE}/msg/{name.capitalize()}",
                                    f"{TOPIC_PREFIX}{name}{suffix}"))
        log.duration_s = (max(spans) - min(spans)) / 1e6 if spans else 0.0
        log._derived = {}
        log.topics = topics
        log.context = fill_dataflash_log(log, data.formats, data.records)
        log.problems = [str(p) for p in data.problems]
        if data.timeless:
            log.problems.append("no record carries a time (TimeUS/TimeMS): times are record "
                                "numbers x 1 ms")
        return log

    def _columns(self, topic: str, instance: int) -> dict[str, np.ndarray]:
        if (topic, instance) in self._derived:
            return self._derived[(topic, instance)].build(self._get)
        return self.data.columns(topic, instance)

    def _get(self, topic: str, instance: int = 0) -> dict[str, np.ndarray] | None:
        if (topic, instance) in self._derived:
            return self._derived[(topic, instance)].build(self._get)
        return self.data.columns(topic, instance) if (topic, instance) in self.data.tables \
            else None


def fill_dataflash_log(log: FlightLog, formats: dict[str, Format],
                       records: int) -> DataflashContext:
    """Parameters, logged messages, info, vehicle and the derived uORB topics of a FlightLog
    whose topics are a DataFlash log's messages (a ``.bin``/``.log``, or its MCAP): one code path
    for both readers. ``log`` must answer ``_get(name, instance)`` and hold ``_derived``."""
    log.parameters, log.changed_parameters, log.default_parameters = read_parameters(
        log._get("PARM", 0))
    log.logged_messages = logged_messages(log._get)
    texts = [m.text for m in log.logged_messages]
    context = context_of(formats, log._get, texts, log.parameters)
    have = {(t.name, t.instance) for t in log.topics}
    log.topics, log._derived = add_derived(log.topics,
                                           dataflash_derivations(have, context, log._get))
    log.info = {**describe(context, firmware_version(log._get, texts), log.parameters),
                **log.info}
    system = int(log.parameters.get("SYSID_THISMAV", 1) or 1)
    log.vehicle = MavlinkSource(system, 1, records, 0, 3, context.mav_type)
    log.sources = [log.vehicle]
    return context


def describe(ctx: DataflashContext, version: str, parameters: dict) -> dict[str, object]:
    """:attr:`FlightLog.info` of a DataFlash log: firmware version, vehicle, system id."""
    from .flight_modes import vehicle_type_name

    kind = vehicle_type_name(ctx.mav_type) if ctx.mav_type else "vehicle"
    info: dict[str, object] = {
        "sys_name": "ArduPilot", "vehicle": f"ArduPilot {ctx.firmware or '(firmware not stated)'}"
                                            f" {kind}",
        "mav_sys_id": int(parameters.get("SYSID_THISMAV", 1) or 1), "mav_autopilot": 3,
        "mav_type": ctx.mav_type}
    if version:
        info["firmware"] = version
    return info


def message_fields(fmt: Format, columns: dict[str, np.ndarray]) -> list[tuple[str, int, str]]:
    """ULog-style field list of a DataFlash message's MCAP schema: ``timestamp`` (µs since boot)
    and every column (scaled ones as double, ``a`` as int16[32], strings as string; a text log's
    mode names, format char ``M``, as string)."""
    fields = [("uint64_t", 0, "timestamp")]
    for name, char in zip(fmt.columns, fmt.format, strict=False):
        kind = COLUMN_TYPES[char]
        if name in columns and columns[name].dtype == object:
            kind = "string"
        fields.append((kind, 32 if char == "a" else 0, name))
    return fields


def mcap_topic(fmt: Format, instance: int) -> str:
    """``/ardupilot/<NAME>``, ``/ardupilot/<NAME>/<instance>`` for a message with an instance field."""
    return f"{TOPIC_PREFIX}{fmt.name}" + (f"/{instance}" if fmt.instance_field else "")


def convert_dataflash(source: str | Path, output: str | Path,
                      progress: Callable[[int, int], None] | None = None):
    """Convert a DataFlash log to MCAP, losing nothing: one channel per message and instance.

    Channels ``/ardupilot/<NAME>`` (``/ardupilot/<NAME>/<instance>`` for messages with an instance
    field, e.g. ``IMU/1``), schema ``dataflash_msgs/msg/<Name>`` (ros2msg, CDR): a ``timestamp``
    field (µs since boot, see the module docstring) then every field of the message, as DFReader
    gives it (``c C e E L`` scaled to float64); field names lower-cased for ROS 2 with the
    ArduPilot names in the channel metadata (``px4.renamed_fields``), units as the log states them
    in ``dataflash.units``. log_time = timestamp x 1000 (ns since boot). Metadata ``dataflash.log``:
    the formats, units, firmware and vehicle type, so the reader derives the same uORB topics
    from the MCAP as from the log.
    """
    from mcap_ros2._dynamic import serialize_dynamic

    from .cdr import ros2_renames
    from .mcap_writer import LogWriter
    from .ulog_to_mcap import ConversionReport

    started = time.perf_counter()
    source, output = Path(source), Path(output)
    log = DataflashFlightLog.open(source)
    data = log.data
    report = ConversionReport(source, output)
    report.problems = list(data.problems)
    ctx = log.context
    meta = {"source": str(source), "records": str(data.records), "firmware": ctx.firmware,
            "mav_type": str(ctx.mav_type), "version": str(log.info.get("firmware", "")),
            "formats": json.dumps({n: [f.type_id, f.length, f.format, list(f.columns),
                                       list(f.units), f.instance_field]
                                   for n, f in data.formats.items()})}
    keys = sorted(data.tables)
    with LogWriter(output, metadata={cv.META_DATAFLASH: meta}) as writer:
        for done, (name, instance) in enumerate(keys):
            fmt = data.formats[name]
            columns = data.columns(name, instance)
            fields = message_fields(fmt, columns)
            renames = ros2_renames(fields)
            schema = f"{SCHEMA_PACKAGE}/msg/{name.capitalize()}"
            handle = writer.topic(f"df_{name.lower()}", fields, instance=instance,
                                  schema_name=schema, formats={},
                                  mcap_topic=mcap_topic(fmt, instance),
                                  channel_metadata={
                                      "px4.uorb_name": name, "px4.instance": str(instance),
                                      "dataflash.message": name,
                                      "dataflash.format": fmt.format,
                                      "px4.renamed_fields": json.dumps(renames),
                                      "dataflash.units": json.dumps(dict(zip(
                                          fmt.columns, fmt.units, strict=False)))})
            log_times = columns["timestamp"].astype(np.uint64) * np.uint64(1000)
            if handle.dtype is not None:
                writer.write_batch(handle, columns, log_times)
            else:
                text = ros2msg_schema_text(writer, handle)
                encoders = serialize_dynamic(schema, text)
                encode = encoders.get(schema) or encoders[schema.replace("/msg/", "/")]
                ros2 = {ulog.split("[")[0]: r.split("[")[0] for r, ulog in renames.items()}
                names = [(n, ros2.get(n, n), length) for _t, length, n in fields]
                rows = []
                for i in range(len(log_times)):
                    row = {}
                    for column, field_name, length in names:
                        if length:
                            row[field_name.split("[")[0]] = [
                                int(columns[f"{column}[{k}]"][i]) for k in range(length)]
                        else:
                            value = columns[column][i]
                            row[field_name] = value.item() if hasattr(value, "item") else value
                    rows.append(encode(row))
                writer.write_encoded(handle, rows, log_times)
            report.messages += len(log_times)
            if progress:
                progress(done + 1, len(keys))
        report.topics = len(keys)
        writer.metadata(cv.META_CONVERSION, {
            "source": str(source), "source_size": str(data.size), "tool": "flatuav convert",
            "topics": str(report.topics), "messages": str(report.messages),
            "problems": json.dumps([str(p) for p in report.problems]), "notes": "[]"})
    report.seconds = time.perf_counter() - started
    return report


def ros2msg_schema_text(writer, handle) -> str:
    """The schema text the writer registered for a topic handle."""
    return writer.schema_text(handle.schema_name)


def formats_from_json(text: str) -> dict[str, Format]:
    """The formats an MCAP's ``dataflash.log`` metadata records (see :func:`convert_dataflash`)."""
    return {n: Format(int(t), n, int(length), fmt, tuple(cols), tuple(units), inst)
            for n, (t, length, fmt, cols, units, inst) in json.loads(text).items()}
