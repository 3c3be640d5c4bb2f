"""Benchmark logs/: ULog -> MCAP conversion vs pyulog's parse alone vs ``ulog2csv``, peak memory,
and the replay of a synthetic one-hour log to a Rerun .rrd.

Each measurement runs in a fresh interpreter (``subprocess``): time of the operation only (imports
and numba's cached-JIT loading done first, on a tiny log), peak memory = ``ru_maxrss`` at the end
minus the RSS after imports. Targets (issue 4): convert <= 1.5x pyulog parse time, peak memory
<= 3x the log size, one-hour replay <= 10 s.

Run: ``.venv/bin/python -m benchmarks.run --only logs --write BENCHMARKS.md``
(``FLATUAV_BENCH_HOURS`` sets the synthetic log's length, default 1).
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

REPO = Path(__file__).resolve().parents[1]
SAMPLES = Path(os.environ.get("FLATUAV_SAMPLE_DATA", REPO.parent / "shared" / "data")) / "ulog"

_SNIPPET = """
import json, os, resource, sys, time
sys.path.insert(0, {repo!r})
def rss():
    return int(open('/proc/self/statm').read().split()[1]) * os.sysconf('SC_PAGE_SIZE')
{setup}
base = rss()
started = time.perf_counter()
{work}
seconds = time.perf_counter() - started
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
print(json.dumps({{"seconds": seconds, "peak": peak, "base": base}}))
"""

_WARM = ("from flatuav.logs.ulog_writer import synthetic_flight\n"
         "synthetic_flight({tiny!r}, 1.0)\n")

_OPS = {
    "pyulog": ("from pyulog import ULog", "ULog({path!r})"),
    "flatuav": ("from flatuav.logs.ulog_to_mcap import convert_ulog\n" + _WARM
                + "convert_ulog({tiny!r}, {tiny!r} + '.mcap')",
                "convert_ulog({path!r}, {out!r})"),
    "ulog2csv": ("from pyulog.ulog2csv import convert_ulog2csv",
                 "convert_ulog2csv({path!r}, None, {out!r}, ',', None, None)"),
    "replay": ("from flatuav.logs import open_log\nfrom flatuav.logs.replay import replay\n" + _WARM
               + "replay(open_log({tiny!r}), save=__import__('pathlib').Path({tiny!r} + '.rrd'))",
               "replay(open_log({path!r}), save=__import__('pathlib').Path({out!r}))"),
}


def best_of(repeats: int, op: str, path: Path, out: Path, tiny: Path) -> dict[str, float]:
    """Fastest of ``repeats`` fresh-interpreter runs (the machine is shared: take the minimum);
    memory from the same run."""
    runs = [measure(op, path, out, tiny) for _ in range(repeats)]
    return min(runs, key=lambda r: r["seconds"])


def measure(op: str, path: Path, out: Path, tiny: Path) -> dict[str, float]:
    """Run one operation in a fresh interpreter; returns seconds, peak and base RSS (bytes)."""
    setup, work = _OPS[op]
    fmt = {"path": str(path), "out": str(out), "tiny": str(tiny)}
    code = _SNIPPET.format(repo=str(REPO), setup=setup.format(**fmt), work=work.format(**fmt))
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            cwd=REPO, timeout=1800)
    if result.returncode != 0:
        raise RuntimeError(f"{op} on {path.name} failed:\n{result.stderr[-2000:]}")
    return json.loads(result.stdout.strip().splitlines()[-1])


def _row(name: str, size: int, parse: dict, ours: dict, csv: dict | None) -> str:
    ratio = ours["seconds"] / parse["seconds"]
    extra = max(ours["peak"] - ours["base"], 0)
    csv_text = f"{csv['seconds']:.2f}" if csv else "-"
    return (f"| {name} | {size / 1e6:.1f} | {parse['seconds']:.2f} | {ours['seconds']:.2f} | "
            f"{ratio:.2f}x | {csv_text} | {extra / 1e6:.0f} ({extra / size:.1f}x) | "
            f"{ours['peak'] / 1e6:.0f} |")


def run() -> str:
    """Measure and return the Markdown section."""
    hours = float(os.environ.get("FLATUAV_BENCH_HOURS", "1"))
    tmp = Path(tempfile.mkdtemp(prefix="flatuav_bench_logs_"))
    tiny = tmp / "tiny.ulg"
    sys.path.insert(0, str(REPO))
    from flatuav.logs.ulog_writer import synthetic_flight

    synthetic_flight(tiny, 1.0)
    started = time.perf_counter()
    synthetic = tmp / "synthetic_1h.ulg"
    synthetic_flight(synthetic, 3600.0 * hours)
    write_s = time.perf_counter() - started
    logs = sorted(SAMPLES.glob("*.ulg"), key=lambda p: p.stat().st_size)
    rows = []
    totals = {"size": 0, "pyulog": 0.0, "flatuav": 0.0}
    csv_for = {"px4sih__mission_offboard.ulg", "pyulog__sample.ulg"}
    for path in [*logs, synthetic]:
        size = path.stat().st_size
        repeats = 1 if path == synthetic else 3
        parse = best_of(repeats, "pyulog", path, tmp / "unused", tiny)
        ours = best_of(repeats, "flatuav", path, tmp / (path.stem + ".mcap"), tiny)
        csv = None
        if path.name in csv_for or path == synthetic:
            csv_dir = tmp / (path.stem + "_csv")
            csv_dir.mkdir(exist_ok=True)
            csv = measure("ulog2csv", path, csv_dir, tiny)
        name = "synthetic one-hour log" if path == synthetic else path.name
        rows.append(_row(name, size, parse, ours, csv))
        if path != synthetic:
            totals["size"] += size
            totals["pyulog"] += parse["seconds"]
            totals["flatuav"] += ours["seconds"]
    replay = measure("replay", synthetic, tmp / "synthetic.rrd", tiny)
    rrd_size = (tmp / "synthetic.rrd").stat().st_size
    mcap_size = (tmp / "synthetic_1h.mcap").stat().st_size
    lines = [
        "ULog -> MCAP (`flatuav convert`) against pyulog 1.3.0 parsing alone (`ULog(path)`) and "
        "pyulog's `ulog2csv`, each in a fresh interpreter, times of the operation only (best of 3 "
        "runs for the sample logs, one run for the synthetic log and ulog2csv; the 2 cores are "
        "shared with other jobs, so single runs vary by 2-10x). Peak "
        "memory: extra RSS over the interpreter after imports (and as a multiple of the log size); "
        "absolute peak RSS in the last column. Targets: convert <= 1.5x pyulog parse, extra "
        "memory <= 3x log size, one-hour replay <= 10 s.",
        "",
        "| log | MB | pyulog parse s | flatuav convert s | ratio | ulog2csv s | extra peak MB | "
        "peak RSS MB |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
        *rows,
        f"| **all {len(logs)} sample logs** | {totals['size'] / 1e6:.1f} | "
        f"{totals['pyulog']:.2f} | {totals['flatuav']:.2f} | "
        f"{totals['flatuav'] / totals['pyulog']:.2f}x | | | |",
        "",
        f"Synthetic log: {3600 * hours:.0f} s, 11 topics at PX4-like rates (592 msg/s), written "
        f"in {write_s:.1f} s by `flatuav.logs.ulog_writer.synthetic_flight`; its MCAP is "
        f"{mcap_size / 1e6:.0f} MB.",
        "",
        "| replay (one-hour log -> .rrd) | s | extra peak MB | .rrd MB | target |",
        "|---|---:|---:|---:|---|",
        f"| `flatuav replay LOG --save OUT.rrd` | {replay['seconds']:.2f} | "
        f"{max(replay['peak'] - replay['base'], 0) / 1e6:.0f} | {rrd_size / 1e6:.0f} | <= 10 s |",
    ]
    shutil.rmtree(tmp, ignore_errors=True)
    return "\n".join(lines)


if __name__ == "__main__":
    print(run())
