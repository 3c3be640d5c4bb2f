"""Benchmark a large ArduPilot DataFlash log: flatuav's reading, report, conversion and replay
against pymavlink's own reading of the same file (DFReader), in the same run.

The large log is a real one tiled: the data records of a real ArduCopter 4.1 log
(``bomav__00000-2021-12-02_13-34-15.bin``, 38.6 s) repeated, each copy's ``TimeUS`` moved on by the
log's span, until the file reaches ``FLATUAV_BENCH_DATAFLASH_MB`` (default 120 MB; 100 MB+ logs are
common). It is written to a temporary folder, never into the repository.

Each operation runs in a fresh interpreter (imports, numba's cached kernels and a small log read
first): time of the operation only, peak memory = ``ru_maxrss`` at the end minus the RSS then. The 1-minute load average is
recorded before and after (the machine's 2 cores are shared).

Run: ``.venv/bin/python -m benchmarks.run --only dataflash --write BENCHMARKS.md``
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SAMPLES = Path(os.environ.get("FLATUAV_SAMPLE_DATA", REPO.parent / "shared" / "data")) / "mavlink"
SOURCE = "bomav__00000-2021-12-02_13-34-15.bin"
#: Records written once (formats, units, parameters, version texts), not tiled.
ONCE = {"FMT", "FMTU", "UNIT", "MULT", "PARM", "MSG", "VER"}

_SNIPPET = """
import json, os, resource, sys, time, io, contextlib
sys.path.insert(0, {repo!r})
def rss():
    return int(open('/proc/self/statm').read().split()[1]) * os.sysconf('SC_PAGE_SIZE')
{setup}
base = rss()
started = time.perf_counter()
{work}
seconds = time.perf_counter() - started
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
print(json.dumps({{"seconds": seconds, "peak": peak, "base": base, "result": result}}))
"""

_QUIET = "with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):\n"
#: Imports and a warm-up on the small source log, so that what is measured is the large log's
#: work only (pandas, pymavlink, numba's cached kernels loaded in every flatuav run).
_WARM = ("import pandas, numpy\nfrom pymavlink import DFReader, mavutil\n"
         "from flatuav.logs import open_log\nfrom flatuav.logs import dataflash, dataflash_topics\n"
         "from flatuav.logs import dataflash_scan, ulog_scan\n"
         "_w = open_log({sample!r})\n_w.frame('ATT')\n_w.frame('vehicle_attitude')\n"
         "dataflash._CACHE.clear()\n"
         "dataflash_scan.scan_records(numpy.zeros(dataflash_scan.JIT_MIN_BYTES, numpy.uint8))\n"
         "ulog_scan.gather_rows(numpy.zeros(8 << 20, numpy.uint8), numpy.arange(1 << 20), 8)\n")
_OPS = {
    "pymavlink read": (
        "from pymavlink import DFReader",
        _QUIET + "    r = DFReader.DFReader_binary({path!r})\n    n = 0\n"
                 "    while r.recv_msg() is not None:\n        n += 1\nresult = n"),
    "pymavlink index": (
        "from pymavlink import DFReader",
        _QUIET + "    r = DFReader.DFReader_binary({path!r})\nresult = sum(r.counts)"),
    "flatuav open": (
        _WARM,
        "log = open_log({path!r})\nresult = log.data.records"),
    "flatuav all topics": (
        _WARM,
        "log = open_log({path!r})\nn = 0\nfor t in log.topics:\n"
        "    n += len(log.frame(t.name, t.instance))\nresult = n"),
    "flatuav report": (
        _WARM + "from flatuav.analysis.report import make_report\nimport matplotlib.pyplot\n",
        "an, files = make_report({path!r}, {out!r} + '.html')\nresult = len(an.verdicts)"),
    "flatuav convert": (
        _WARM + "from flatuav.logs.dataflash import convert_dataflash\n",
        "report = convert_dataflash({path!r}, {out!r} + '.mcap')\nresult = report.messages"),
    "flatuav replay": (
        _WARM + "from flatuav.logs.replay import replay\nimport pathlib, rerun\n",
        "s = replay(open_log({path!r}), save=pathlib.Path({out!r} + '.rrd'))\n"
        "result = sum(s.entities.values())"),
}


def tile(source: Path, target: Path, size_bytes: int) -> dict:
    """Write ``target``: ``source``'s records, its data records repeated with TimeUS shifted."""
    sys.path.insert(0, str(REPO))
    from flatuav.logs.dataflash import read_dataflash

    data = read_dataflash(source)
    raw = np.frombuffer(source.read_bytes(), dtype=np.uint8)
    head, body = [], []  # (offset, length, has TimeUS first) of each record
    for (name, _instance), table in data.tables.items():
        timed = bool(table.fmt.columns) and table.fmt.columns[0] == "TimeUS"
        for offset in table.offsets.tolist():
            (head if name in ONCE else body).append((offset, table.fmt.length, timed))
    head.sort()
    body.sort()
    template = np.concatenate([raw[o:o + n] for o, n, _t in body])
    starts = np.cumsum([0] + [n for _o, n, _t in body[:-1]])
    stamp_at = starts[[t for _o, _n, t in body]] + 3  # TimeUS: the first field, after the header
    columns = stamp_at[:, None] + np.arange(8)
    stamps = template[columns].copy().view("<u8").reshape(-1)
    span_us = int(stamps.max() - stamps.min()) + 10_000
    copies = 0
    with target.open("wb") as out:
        out.write(b"".join(raw[o:o + n].tobytes() for o, n, _t in head))
        while out.tell() < size_bytes:
            block = template.copy()
            block[columns] = (stamps + np.uint64(span_us * copies)).view(np.uint8).reshape(-1, 8)
            out.write(block.tobytes())
            copies += 1
    return {"copies": copies, "span_s": span_us / 1e6, "records": len(head) + len(body) * copies}


def measure(op: str, path: Path, out: Path) -> dict:
    """One operation in a fresh interpreter: seconds, peak and base RSS (bytes), its result."""
    setup, work = _OPS[op]
    fmt = {"path": str(path), "out": str(out), "sample": str(SAMPLES / SOURCE)}
    code = _SNIPPET.format(repo=str(REPO), setup=setup.format(**fmt), work=work.format(**fmt))
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            cwd=REPO, timeout=3600, env={**os.environ, "MPLBACKEND": "Agg"})
    if result.returncode != 0:
        raise RuntimeError(f"{op} failed:\n{result.stderr[-3000:]}")
    return json.loads(result.stdout.strip().splitlines()[-1])


def run() -> str:
    """Measure and return the Markdown section."""
    megabytes = float(os.environ.get("FLATUAV_BENCH_DATAFLASH_MB", "120"))
    tmp = Path(tempfile.mkdtemp(prefix="flatuav_bench_dataflash_"))
    try:
        big = tmp / "tiled.bin"
        started = time.perf_counter()
        made = tile(SAMPLES / SOURCE, big, int(megabytes * 1e6))
        made_s = time.perf_counter() - started
        size = big.stat().st_size
        load_before = os.getloadavg()[0]
        results = {op: measure(op, big, tmp / op.replace(" ", "_")) for op in _OPS}
        load_after = os.getloadavg()[0]
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    reference = results["pymavlink read"]

    def row(op: str, what: str) -> str:
        r = results[op]
        extra = max(r["peak"] - r["base"], 0)
        ratio = r["seconds"] / reference["seconds"]
        return (f"| {op} | {what} | {r['seconds']:.1f} | {ratio:.2f}x | {extra / 1e6:.0f} "
                f"({extra / size:.1f}x) | {r['peak'] / 1e6:.0f} |")

    lines = [
        f"A {size / 1e6:.0f} MB ArduCopter 4.1 DataFlash log ({made['records']:,} records, "
        f"{made['copies']} copies of the data of `{SOURCE}` with TimeUS moved on by "
        f"{made['span_s']:.1f} s each: {made['copies'] * made['span_s'] / 60:.0f} min of flight; "
        f"tiled in {made_s:.0f} s). Each operation in a fresh interpreter, time of the operation "
        "only; extra peak = RSS above the interpreter after imports, numba's cached kernels and a "
        f"small log read (and as a multiple of the log size). Load average (1 min) "
        f"{load_before:.1f} before, {load_after:.1f} after, on 2 shared cores. Reference: "
        "pymavlink 2.4.50's own reading, `DFReader_binary(path)` then "
        "`recv_msg()` until the end.",
        "",
        "| operation | what it does | s | vs pymavlink read | extra peak MB | peak RSS MB |",
        "|---|---|---:|---:|---:|---:|",
        row("pymavlink read", f"index + decode every message ({reference['result']:,})"),
        row("pymavlink index", "`DFReader_binary(path)` only: formats, offsets, clock"),
        row("flatuav open", "`open_log`: record scan, formats, every record's time, PARM/MSG/EV"),
        row("flatuav all topics", "open + every topic's frame, derived uORB topics included"),
        row("flatuav report", "`flatuav report`: Figures 16-19, verdicts, HTML"),
        row("flatuav convert", "`flatuav convert` to MCAP, every record"),
        row("flatuav replay", "`flatuav replay --save` to a Rerun .rrd"),
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    print(run())
