"""ULog -> MCAP conversion: every topic, instance and field, plus everything else in the ULog.
Times: MCAP log_time ns since boot (or UTC with ``utc=True``); message ``timestamp`` µs since boot.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import numpy as np

from . import conventions as cv
from .cdr import flat_message_encoder
from .mcap_writer import LogWriter
from .px4_topics import TOPIC_TYPES, schema_name
from .timestamps import PLAUSIBLE_SPAN_US, plausible_stamps_us
from .ulog_file import Problem, UlogFile

#: Problems listed by :meth:`ConversionReport.lines` (the rest are counted).
MAX_PROBLEM_LINES = 50
#: File bytes per conversion window.
WINDOW_BYTES = 16 << 20

@dataclass
class ConversionReport:
    """What a conversion wrote and what it skipped."""

    source: Path
    output: Path
    topics: int = 0
    messages: int = 0
    extra_messages: int = 0
    problems: list[Problem] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    seconds: float = 0.0

    def lines(self) -> list[str]:
        """Human-readable report lines."""
        out = [f"{self.source} -> {self.output}: {self.topics} topic instances, "
               f"{self.messages} data messages, {self.extra_messages} other messages"]
        out += [f"note: {n}" for n in self.notes]
        if self.problems:
            out.append(f"skipped / damaged ({len(self.problems)}):")
            out += [f"  {p}" for p in self.problems[:MAX_PROBLEM_LINES]]
            if len(self.problems) > MAX_PROBLEM_LINES:
                out.append(f"  ... {len(self.problems) - MAX_PROBLEM_LINES} more (all of them in the "
                           "MCAP's flatuav.conversion metadata)")
        else:
            out.append("nothing skipped")
        return out


def _encoder(name: str) -> Callable[[dict], bytes]:
    return flat_message_encoder(name, cv.EXTRA_SCHEMAS[name])


def _utc_offset_us(log: UlogFile) -> int | None:
    for topic in ("vehicle_gps_position", "sensor_gps"):
        for dataset in log.datasets:
            if dataset.name != topic:
                continue
            names = dataset.subscription.dtype.names
            if "time_utc_usec" not in names:
                continue
            array = log.decode(dataset)
            utc = array["time_utc_usec"].astype(np.int64)
            boot = array["timestamp"].astype(np.int64)
            valid = utc > 10**15  # after 2001
            if valid.any():
                return int(np.median(utc[valid] - boot[valid]))
    return None


def _text(value: object) -> str:
    return value if isinstance(value, str) else repr(value)


def _metadata(log: UlogFile, source: Path, offset_us: int) -> dict[str, dict[str, str]]:
    ulog = log.ulog
    meta: dict[str, dict[str, str]] = {
        cv.META_HEADER: {
            "file_version": str(ulog._file_version),
            "start_timestamp_us": str(ulog.start_timestamp),
            "compat_flags": json.dumps(list(ulog._compat_flags)),
            "incompat_flags": json.dumps(list(ulog._incompat_flags)),
            "appended_offsets": json.dumps([int(o) for o in ulog._appended_offsets]),
            "has_data_appended": str(bool(ulog.has_data_appended)),
            "sync_count": str(ulog._sync_seq_cnt),
            "log_time_base": "utc" if offset_us else "boot",
            "log_time_offset_us": str(offset_us),
        },
        cv.META_INFO: {k: _text(v) for k, v in ulog.msg_info_dict.items()},
        cv.META_INFO_TYPES: dict(ulog._msg_info_dict_types),
        cv.META_INFO_MULTIPLE: {k: json.dumps([[_text(x) for x in part] for part in v])
                                for k, v in ulog.msg_info_multiple_dict.items()},
        cv.META_PARAMETERS: {k: repr(v) for k, v in ulog.initial_parameters.items()},
        cv.META_PARAMETER_TYPES: {k: ("int32_t" if isinstance(v, int) else "float")
                                  for k, v in ulog.initial_parameters.items()},
        cv.META_FORMATS: {name: json.dumps(fmt.fields) for name, fmt in
                          ulog.message_formats.items()},
    }
    for bit, values in ulog._default_parameters.items():
        meta[f"{cv.META_PARAMETERS_DEFAULT}{bit}"] = {k: repr(v) for k, v in values.items()}
    return meta


def convert_ulog(source: str | Path, output: str | Path | BinaryIO, utc: bool = False,
                 progress: Callable[[int, int], None] | None = None,
                 salvage: bool = True) -> ConversionReport:
    """Convert a ULog to MCAP (px4_msgs ros2msg schemas, CDR) losing nothing.

    Parameters
    ----------
    source:
        ``.ulg`` file.
    output:
        ``.mcap`` file to write (or a binary stream).
    utc:
        Shift MCAP log_time to UTC using GPS time (see Notes).
    progress:
        Optional ``callback(done_bytes, total_bytes)``.
    salvage:
        Resync after damage (:class:`flatuav.logs.ulog_file.UlogFile`); ``False``: exactly the
        messages pyulog reads.

    Returns
    -------
    ConversionReport
        Counts and every problem found (offset, topic).

    Notes
    -----
    The ULog is indexed once (:class:`flatuav.logs.ulog_file.UlogFile`, pyulog-exact), then the file is
    processed in windows of file offsets: for each window and topic the data messages are decoded into
    pyulog's dtype and CDR-encoded as one numpy batch (:class:`flatuav.logs.mcap_writer.LogWriter`), so memory
    stays bounded and chunks are time-ordered within a window. Conventions (topic and schema names,
    metadata, extra channels, time base) are in :mod:`flatuav.logs.conventions`.

    ``utc=True`` shifts MCAP log_time to UTC (ns since the Unix epoch) by the median of
    ``time_utc_usec - timestamp`` over valid GPS samples (``vehicle_gps_position`` or ``sensor_gps``);
    message ``timestamp`` fields stay boot time. Without GPS time the log keeps boot time and the report
    says so.
    """
    started = time.perf_counter()
    source = Path(source)
    output = Path(output) if isinstance(output, (str, Path)) else output
    log = UlogFile(source, salvage=salvage)
    report = ConversionReport(source, output, problems=list(log.problems))
    offset_us = 0
    time_base = "boot"
    if utc:
        found = _utc_offset_us(log)
        if found is None:
            report.notes.append("--utc: no GPS UTC time in the log; log_time kept as boot time")
        else:
            offset_us, time_base = found, "utc"
            report.notes.append(f"--utc: log_time = boot time + {found} us (GPS time_utc_usec)")
    meta = _metadata(log, source, offset_us)
    meta[cv.META_HEADER]["log_time_base"] = time_base
    formats = {name: fmt.fields for name, fmt in log.ulog.message_formats.items()}
    total = int(log.buf.size)
    with LogWriter(output, metadata=meta, buffer_size=64 << 20) as writer:
        handles = []
        for dataset in log.datasets:
            type_name = TOPIC_TYPES.get(dataset.name, dataset.name)
            try:
                handle = writer.topic(dataset.name, formats[dataset.name], dataset.multi_id,
                                      schema_name(type_name), formats)
            except (ValueError, KeyError, RecursionError) as exc:
                report.problems.append(_unusable(dataset, exc))
                continue
            known = handle.field_names | handle.renames.keys()
            keep = [n for n in dataset.subscription.dtype.names if n in known]
            if handle.dtype is None or not keep:
                report.problems.append(_unusable(dataset, ValueError("no fixed CDR layout")))
                continue
            if "timestamp" not in dataset.subscription.dtype.names:
                report.problems.append(Problem(
                    int(dataset.offsets[0]), "topic without timestamp field (damaged format?): "
                    "log_time set to the log start", "", dataset.name, dataset.count))
            handles.append((dataset, handle, keep))
        report.topics = len(handles)
        start_us = int(log.ulog.start_timestamp)
        carry: dict[tuple[str, int], int] = {}
        implausible: dict[tuple[str, int], int] = {}
        for window_start in range(0, max(total, 1), WINDOW_BYTES):
            window_end = window_start + WINDOW_BYTES
            for dataset, handle, keep in handles:
                lo, hi = np.searchsorted(dataset.offsets, [window_start, window_end])
                if hi <= lo:
                    continue
                array = log.decode(dataset, slice(int(lo), int(hi)))
                columns = {name: array[name] for name in keep}
                if "timestamp" in array.dtype.names:
                    key = (dataset.name, dataset.multi_id)
                    stamps, carry[key], fixed = plausible_stamps_us(
                        array["timestamp"], start_us, carry.get(key, start_us))
                    if fixed:
                        implausible[key] = implausible.get(key, 0) + fixed
                else:
                    stamps = np.full(len(array), start_us, dtype=np.uint64)
                report.messages += writer.write_batch(handle, columns,
                                                      _log_time_ns(stamps, offset_us))
            writer.flush()
            if progress:
                progress(min(window_end, total), total)
        for (name, multi_id), count in sorted(implausible.items()):
            report.problems.append(Problem(
                int(log.dataset(name, multi_id).offsets[0]), "messages with an implausible "
                f"timestamp (more than {PLAUSIBLE_SPAN_US // 86_400_000_000} days after the log "
                "start) kept, log_time set to the topic's previous timestamp", "", name, count))
        report.extra_messages = _write_extras(writer, log, offset_us, report)
        writer.metadata(cv.META_CONVERSION, {
            "source": str(source), "source_size": str(total), "tool": "flatuav convert",
            "topics": str(report.topics), "messages": str(report.messages),
            "problems": json.dumps([str(p) for p in report.problems]),
            "notes": json.dumps(report.notes)})
    report.seconds = time.perf_counter() - started
    return report


def _unusable(dataset, exc: Exception) -> Problem:
    first = int(dataset.offsets[0]) if len(dataset.offsets) else 0
    return Problem(first, "topic with an unusable (damaged) format not converted",
                   f"{type(exc).__name__}: {exc}", dataset.name, dataset.count)


def _log_time_ns(stamps_us: np.ndarray, offset_us: int) -> np.ndarray:
    """MCAP log_time (ns) from plausible µs stamps plus the UTC offset, never below 0."""
    shifted = stamps_us.astype(np.int64) + np.int64(offset_us)
    return np.maximum(shifted, 0).astype(np.uint64) * np.uint64(1000)


def _write_extras(writer: LogWriter, log: UlogFile, offset_us: int,
                  report: ConversionReport) -> int:
    ulog = log.ulog
    written = 0
    start_us = int(ulog.start_timestamp)

    def channel(topic: str, name: str):
        return writer.raw_topic(topic, "cdr", name, "ros2msg", cv.EXTRA_SCHEMAS[name].encode())

    def times(stamps: list[int], what: str) -> np.ndarray:
        limit = start_us + PLAUSIBLE_SPAN_US
        clean = np.array([min(max(int(s), 0), limit + 1) for s in stamps], dtype=np.uint64)
        fixed_stamps, _last, fixed = plausible_stamps_us(clean, start_us, start_us)
        if fixed:
            report.problems.append(Problem(0, f"{what} with an implausible timestamp kept, "
                                              "log_time set to the previous one", "", "", fixed))
        return _log_time_ns(fixed_stamps, offset_us)

    changes = [c for c in ulog.changed_parameters if isinstance(c[2], int | float)]
    if len(changes) < len(ulog.changed_parameters):  # a damaged 'P' message: text, or bytes
        odd = [c for c in ulog.changed_parameters if not isinstance(c[2], int | float)]
        report.problems.append(Problem(0, "parameter changes with a value that is not a number "
                                          "skipped (a ULog parameter is int32_t or float)",
                                       f"first: {odd[0][1]!r}", "", len(odd)))
    if changes:
        encode = _encoder(cv.PARAMETER_CHANGE_SCHEMA)
        payloads = [encode({"timestamp": int(t), "name": k,
                            "type": "int32_t" if isinstance(v, int) else "float",
                            "value": float(v)}) for t, k, v in changes]
        written += writer.write_encoded(channel(cv.PARAMETER_CHANGES_TOPIC,
                                                cv.PARAMETER_CHANGE_SCHEMA), payloads,
                                        times([c[0] for c in changes], "parameter changes"))
    rows = [(m.timestamp, m.log_level, False, 0, m.message) for m in ulog.logged_messages]
    for tag, items in ulog.logged_messages_tagged.items():
        rows += [(m.timestamp, m.log_level, True, int(tag), m.message) for m in items]
    if rows:
        encode = _encoder(cv.LOGGED_MESSAGE_SCHEMA)
        payloads = [encode({"timestamp": int(t), "level": int(level), "tagged": tagged,
                            "tag": tag, "text": text}) for t, level, tagged, tag, text in rows]
        written += writer.write_encoded(channel(cv.LOGGED_MESSAGES_TOPIC,
                                                cv.LOGGED_MESSAGE_SCHEMA), payloads,
                                        times([r[0] for r in rows], "logged messages"))
    if ulog.dropouts:
        encode = _encoder(cv.DROPOUT_SCHEMA)
        payloads = [encode({"timestamp": int(d.timestamp), "duration_ms": int(d.duration)})
                    for d in ulog.dropouts]
        written += writer.write_encoded(channel(cv.DROPOUTS_TOPIC, cv.DROPOUT_SCHEMA), payloads,
                                        times([d.timestamp for d in ulog.dropouts], "dropouts"))
    return written
