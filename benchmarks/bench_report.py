"""Benchmark: ``flatuav report`` on the largest sample log and on a synthetic one-hour ULog,
against the time pyulog alone needs to load the same file (measured in the same run).

Targets (issue 5): ≤ 5 s for px4sih__mission_offboard.ulg (14.6 MB), ≤ 20 s for one hour.

The one-hour log is made here: the real SITL flight's analysis topics tiled in time (timestamps
shifted by the flight's length each copy) and written as a ULog with numpy (header, formats,
info, parameters, subscriptions, data records in 10-s blocks), so it has PX4's real field layouts
and real dynamics, 52 flights back to back.
"""

from __future__ import annotations

import os
import struct
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO.parent / "shared" / "data" / "ulog" / "px4sih__mission_offboard.ulg"
TOPICS = ("vehicle_attitude", "vehicle_attitude_setpoint", "vehicle_local_position",
          "trajectory_setpoint", "vehicle_status", "vehicle_land_detected",
          "vehicle_global_position", "sensor_combined", "vehicle_angular_velocity",
          "actuator_motors")  # fmt: skip
_BASIC = {"int8_t": "i1", "uint8_t": "u1", "int16_t": "<i2", "uint16_t": "<u2", "int32_t": "<i4",
          "uint32_t": "<u4", "int64_t": "<i8", "uint64_t": "<u8", "float": "<f4",
          "double": "<f8", "bool": "u1", "char": "i1"}  # fmt: skip


def _msg(kind: bytes, body: bytes) -> bytes:
    return struct.pack("<HB", len(body), kind[0]) + body


def write_synthetic_ulog(path: str | Path, duration_s: float = 3600.0,
                         source: str | Path = SAMPLE) -> Path:
    """Write a ULog of ``duration_s`` by tiling ``source``'s analysis topics in time."""
    from pyulog import ULog

    src = ULog(str(source), message_name_filter_list=list(TOPICS))
    span_us = int(max(d.data["timestamp"][-1] for d in src.data_list)) + 1000
    copies = int(np.ceil(duration_s * 1e6 / span_us))
    out = bytearray(b"ULog\x01\x12\x35\x01" + struct.pack("<Q", 0))
    out += _msg(b"B", bytes(16) + bytes(24))
    for key, value in (("sys_name", "PX4"), ("ver_hw", "PX4_SITL")):
        out += _msg(b"I", bytes([len(f"char[{len(value)}] {key}")])
                    + f"char[{len(value)}] {key}".encode() + value.encode())
    rel = "uint32_t ver_sw_release"
    out += _msg(b"I", bytes([len(rel)]) + rel.encode() + struct.pack("<I", 0x010E03FF))
    for name, value in src.initial_parameters.items():
        key = f"int32_t {name}" if isinstance(value, int) else f"float {name}"
        out += _msg(b"P", bytes([len(key)]) + key.encode()
                    + (struct.pack("<i", value) if isinstance(value, int) else struct.pack("<f", value)))
    blocks: list[tuple[int, np.ndarray, np.ndarray]] = []  # (msg_id, timestamps, records)
    subscriptions = bytearray()  # 'A' starts the data section: after every 'F'
    for msg_id, d in enumerate(sorted(src.data_list, key=lambda d: d.name)):
        fmt = src.message_formats[d.name]
        if any(t not in _BASIC for t, _, _ in fmt.fields):
            continue
        out += _msg(b"F", (d.name + ":" + "".join(
            f"{t}{f'[{n}]' if n else ''} {f};" for t, n, f in fmt.fields)).encode())
        subscriptions += _msg(b"A", struct.pack("<BH", 0, msg_id) + d.name.encode())
        fields = list(fmt.fields)
        while fields and fields[-1][2].startswith("_padding"):
            fields.pop()  # PX4's logger does not write trailing padding
        dtype = np.dtype([("hdr_size", "<u2"), ("hdr_type", "u1"), ("msg_id", "<u2")] + [
            (f, _BASIC[t], (n,)) if n else (f, _BASIC[t]) for t, n, f in fields])
        n = len(d.data["timestamp"])
        one = np.zeros(n * copies, dtype=dtype)
        one["hdr_size"], one["hdr_type"], one["msg_id"] = dtype.itemsize - 3, ord("D"), msg_id
        for _t, size, f in fields:
            if f.startswith("_padding"):
                continue
            if size:
                for i in range(size):
                    one[f][:, i] = np.tile(d.data[f"{f}[{i}]"], copies)
            else:
                one[f] = np.tile(d.data[f], copies)
        one["timestamp"] = one["timestamp"] + np.repeat(np.arange(copies, dtype=np.uint64)
                                                        * np.uint64(span_us), n)
        blocks.append((msg_id, one["timestamp"].copy(), one.view(np.uint8).reshape(len(one), -1)))
    out += subscriptions
    end_us = int(duration_s * 1e6)
    step = 10_000_000
    for start in range(0, end_us, step):
        for _, ts, rec in blocks:
            lo, hi = np.searchsorted(ts, [start, min(start + step, end_us)])
            out += rec[lo:hi].tobytes()
    Path(path).write_bytes(bytes(out))
    return Path(path)


def _time(fn, repeat: int = 1) -> tuple[float, float]:
    """Best wall time and best CPU time (this process) of ``repeat`` calls, s."""
    best, best_cpu = float("inf"), float("inf")
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        fn()
        best = min(best, time.perf_counter() - t)
        best_cpu = min(best_cpu, time.process_time() - c)
    return best, best_cpu


def run() -> str:
    """Markdown section: report time vs pyulog load time, both logs."""
    sys.path.insert(0, str(REPO))
    from pyulog import ULog

    from flatuav.analysis.report import make_report

    rows = []
    with tempfile.TemporaryDirectory(prefix="flatuav-bench-report-") as tmp:
        tmp = Path(tmp)
        hour = write_synthetic_ulog(tmp / "synthetic_1h.ulg")
        for label, log, target in ((f"{SAMPLE.name} ({SAMPLE.stat().st_size / 1e6:.1f} MB)",
                                    SAMPLE, 5.0),
                                   (f"synthetic 1 h ULog ({hour.stat().st_size / 1e6:.0f} MB)",
                                    hour, 20.0)):
            t_pyulog, c_pyulog = _time(lambda log=log: ULog(str(log)), repeat=2)
            t_report, c_report = _time(
                lambda log=log: make_report(log, tmp / "r.html", json_path=tmp / "r.json"), 2)
            ok = "yes" if t_report <= target else "**no**"
            rows.append(f"| {label} | {t_report:.2f} ({c_report:.2f}) | {t_pyulog:.2f} "
                        f"({c_pyulog:.2f}) | ≤ {target:.0f} | {ok} |")
        load = os.getloadavg()[0]
    return "\n".join([
        "`flatuav report LOG -o REPORT.html --json SUMMARY.json` (read through `logs.open_log`,",
        "metrics, four figures rendered to PNG, HTML written), best of 2, in-process; pyulog: ",
        "`pyulog.ULog(path)` (all topics, the reference load), best of 2. Wall time, CPU time of",
        f"the process in brackets (the machine is shared: load average {load:.1f} on "
        f"{os.cpu_count()} cores during the run).",
        "",
        "| log | flatuav report, s (CPU s) | pyulog load only, s (CPU s) | target (s) | met |",
        "|---|---|---|---|---|",
        *rows,
    ])


if __name__ == "__main__":
    print(run())
