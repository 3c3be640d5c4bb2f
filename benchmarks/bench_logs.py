"""Benchmark logs/: ``flatuav convert`` against pyulog's parse (``ULog(path)``) as whole processes,
peak memory, ``ulog2csv``, and ``flatuav replay`` of a synthetic one-hour log to a Rerun .rrd.

Times (issue 20: start-up and conversion both count): each command as a whole process, the
median of interleaved runs (flatuav, pyulog, flatuav, ...; one warm-up each), wall and child CPU
(user + sys), with the load average before and after. Peak memory: a separate fresh interpreter
running the operation alone, ``ru_maxrss`` at the end minus the RSS after imports. Targets:
convert <= 1.5x pyulog's parse (issue 20), extra memory <= 3x the log size (issue 4), one-hour
replay <= 3 s on an idle machine (issue 20).

Run: ``.venv/bin/python -m benchmarks.run --only logs --write BENCHMARKS.md``
(``FLATUAV_BENCH_HOURS`` sets the synthetic log's length, default 1).
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ._process import script, time_once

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


RUNS = 5  # interleaved whole-process runs per sample log
#: runs of the one-hour log and its reference (one was noise: 0.52x-0.62x for the same code)
SYNTHETIC_RUNS = 3
REPLAY_RUNS = 3  # interleaved runs of the replay and its reference (one run is noise on 2 shared cores)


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


PYULOG_PARSE = "import sys; from pyulog import ULog; ULog(sys.argv[1])"


def whole_processes(cmds: dict[str, list[str]], runs: int) -> dict[str, tuple[float, float]]:
    """Median (wall s, child CPU s) of ``runs`` interleaved whole-process runs of each command."""
    for argv in cmds.values():  # warm the file cache and .pyc files
        time_once(argv, timeout_s=1800)
    samples: dict[str, list[tuple[float, float]]] = {label: [] for label in cmds}
    for _ in range(runs):
        for label, argv in cmds.items():
            samples[label].append(time_once(argv, timeout_s=1800))
    return {label: (statistics.median(w for w, _ in got), statistics.median(c for _, c in got))
            for label, got in samples.items()}


def _row(name: str, size: int, times: dict, memory: dict, csv: dict | None) -> str:
    (parse_w, parse_c), (ours_w, ours_c) = times["pyulog"], times["flatuav"]
    extra = max(memory["peak"] - memory["base"], 0)
    csv_text = f"{csv['seconds']:.2f}" if csv else "-"
    return (f"| {name} | {size / 1e6:.1f} | {parse_w:.2f} ({parse_c:.2f}) | "
            f"{ours_w:.2f} ({ours_c:.2f}) | {ours_w / parse_w:.2f}x | {ours_c / parse_c:.2f}x | "
            f"{csv_text} | {extra / 1e6:.0f} ({extra / size:.1f}x) | {memory['peak'] / 1e6:.0f} |")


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
    flatuav = script("flatuav", ["-m", "flatuav"])
    rows = []
    totals = {"size": 0, "pyulog": 0.0, "flatuav": 0.0}
    in_range: list[tuple[str, float, float]] = []  # (log, wall ratio, CPU ratio) of 0.4-15 MB
    csv_for = {"px4sih__mission_offboard.ulg", "pyulog__sample.ulg"}
    load0 = os.getloadavg()[0]
    for path in [*logs, synthetic]:
        size = path.stat().st_size
        out = tmp / (path.stem + ".mcap")
        times = whole_processes({
            "flatuav": [*flatuav, "convert", str(path), "-o", str(out), "--quiet"],
            "pyulog": [sys.executable, "-c", PYULOG_PARSE, str(path)],
        }, SYNTHETIC_RUNS if path == synthetic else RUNS)
        memory = measure("flatuav", path, out, tiny)
        csv = None
        if path.name in csv_for or path == synthetic:
            csv_dir = tmp / (path.stem + "_csv")
            csv_dir.mkdir(exist_ok=True)
            csv = measure("ulog2csv", path, csv_dir, tiny)
        if path == synthetic:
            hour_times = times
        name = "synthetic one-hour log" if path == synthetic else path.name
        rows.append(_row(name, size, times, memory, csv))
        if path != synthetic:
            totals["size"] += size
            totals["pyulog"] += times["pyulog"][0]
            totals["flatuav"] += times["flatuav"][0]
            if 0.35e6 <= size <= 15e6:
                in_range.append((path.name, times["flatuav"][0] / times["pyulog"][0],
                                 times["flatuav"][1] / times["pyulog"][1]))
    load1 = os.getloadavg()[0]
    rrd = tmp / "synthetic.rrd"
    replay_times = whole_processes({
        "flatuav": [*flatuav, "replay", str(synthetic), "--save", str(rrd)],
        "pyulog": [sys.executable, "-c", PYULOG_PARSE, str(synthetic)],
    }, REPLAY_RUNS)
    replay = measure("replay", synthetic, tmp / "synthetic_mem.rrd", tiny)
    load2 = os.getloadavg()[0]
    rrd_size = rrd.stat().st_size
    mcap_size = (tmp / "synthetic_1h.mcap").stat().st_size
    worst = max(in_range, key=lambda r: r[1])
    hour_ratio = hour_times["flatuav"][0] / hour_times["pyulog"][0]
    met = "**met**" if worst[1] <= 1.5 else "**not met**"
    replay_met = "met" if replay_times["flatuav"][0] <= 3.0 else "not met"
    lines = [
        "`flatuav convert LOG -o OUT.mcap` against pyulog 1.3.0's parse (`python -c \"from pyulog "
        "import ULog; ULog(path)\"`), both as whole processes (start-up counts), the median of "
        f"{RUNS} interleaved runs ({SYNTHETIC_RUNS} for the synthetic log): wall s (child CPU s, user + sys); "
        "pyulog's `ulog2csv` once, in-process. Peak memory from a separate fresh interpreter: "
        "extra RSS over the interpreter after imports (and as a multiple of the log size); "
        f"absolute peak RSS in the last column. Load average {load0:.1f} -> {load1:.1f} on 2 "
        "cores during the conversions (a shared machine inflates wall time; CPU time much less).",
        "",
        "| log | MB | pyulog parse s | flatuav convert s | wall ratio | CPU ratio | ulog2csv s | "
        "extra peak MB | peak RSS MB |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
        *rows,
        f"| **all {len(logs)} sample logs** | {totals['size'] / 1e6:.1f} | "
        f"{totals['pyulog']:.2f} | {totals['flatuav']:.2f} | "
        f"{totals['flatuav'] / totals['pyulog']:.2f}x | | | | |",
        "",
        f"- logs of 0.35-15 MB ({len(in_range)}): worst wall ratio {worst[1]:.2f}x ({worst[0]}), "
        f"median {statistics.median(r[1] for r in in_range):.2f}x; CPU ratios "
        f"{min(r[2] for r in in_range):.2f}-{max(r[2] for r in in_range):.2f}x. Target (issue 20) "
        f"<= 1.5x: {met}.",
        f"- one-hour log: {hour_ratio:.2f}x; target (issue 20) no worse than 0.58x: "
        f"**{'met' if hour_ratio <= 0.58 else 'not met'}**.",
        "",
        f"Synthetic log: {3600 * hours:.0f} s, 11 topics at PX4-like rates (592 msg/s), written "
        f"in {write_s:.1f} s by `flatuav.logs.ulog_writer.synthetic_flight`; its MCAP is "
        f"{mcap_size / 1e6:.0f} MB.",
        "",
        f"Replay: the median of {REPLAY_RUNS} interleaved whole-process runs of each.",
        "",
        "| replay (one-hour log -> .rrd), whole process | wall s (CPU s) | extra peak MB | "
        ".rrd MB | target |",
        "|---|---:|---:|---:|---|",
        f"| `flatuav replay LOG --save OUT.rrd` | {replay_times['flatuav'][0]:.2f} "
        f"({replay_times['flatuav'][1]:.2f}) | {max(replay['peak'] - replay['base'], 0) / 1e6:.0f} "
        f"| {rrd_size / 1e6:.0f} | <= 3 s idle: {replay_met} at load {load1:.1f} -> {load2:.1f} |",
        f"| reference: pyulog `ULog(path)` of the same log | {replay_times['pyulog'][0]:.2f} "
        f"({replay_times['pyulog'][1]:.2f}) | | | |",
    ]
    shutil.rmtree(tmp, ignore_errors=True)
    return "\n".join(lines)


if __name__ == "__main__":
    print(run())
