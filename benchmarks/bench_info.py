"""Benchmark ``flatuav info LOG`` against pyulog's ``ulog_info LOG`` on small sample ULogs.

Whole process (interpreter start, imports, reading, printing), each command run 5 times per log,
interleaved so load changes hit both alike; median wall and child CPU time (user + sys).
Target (issue 13): ``flatuav info`` <= 2x ``ulog_info`` on the same file.

Run: ``.venv/bin/python -m benchmarks.run --only info --write BENCHMARKS.md``
"""

from __future__ import annotations

import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SAMPLES = Path(os.environ.get("FLATUAV_SAMPLE_DATA", REPO.parent / "shared" / "data")) / "ulog"
LOGS = ("foxmcap__test_ulog.ulg", "roboto__test.ulg", "pyulog__sample_appended_multiple.ulg")
RUNS = 5
TARGET_RATIO = 2.0
#: Modules the info path must not import.
HEAVY = ("pandas", "numba", "scipy", "matplotlib", "rerun", "mavsdk", "flatuav.hil.plant",
         "flatuav.hil.vehicle.core", "flatuav.planning.plan_io")


def _script(name: str, fallback: list[str]) -> list[str]:
    """The console script ``name`` beside this interpreter, else the equivalent ``python -c``."""
    path = Path(sys.executable).parent / name
    return [str(path)] if path.exists() else [sys.executable, *fallback]


def commands(log: Path) -> dict[str, list[str]]:
    """What is timed on ``log``: label -> argv."""
    return {
        "flatuav info": [*_script("flatuav", ["-m", "flatuav"]), "info", str(log)],
        "ulog_info": [*_script("ulog_info", ["-c", "import sys; from pyulog.info import main; "
                                                   "sys.argv[0] = 'ulog_info'; sys.exit(main())"]),
                      str(log)],
    }


def time_once(argv: list[str]) -> tuple[float, float]:
    """Run ``argv`` once (output discarded); (wall s, child CPU s = user + sys)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    proc = subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, timeout=300)
    wall = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} failed: {proc.stderr.decode()[-1000:]}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def heavy_imports(log: Path) -> list[str]:
    """Heavy modules loaded by a whole ``flatuav info LOG`` (run in-process under redirect)."""
    code = ("import contextlib, io, sys\nfrom flatuav.cli import main\n"
            f"with contextlib.redirect_stdout(io.StringIO()):\n    main(['info', {str(log)!r}])\n"
            f"print(' '.join(m for m in {HEAVY!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    if out.returncode != 0:
        raise RuntimeError(out.stderr[-1000:])
    return out.stdout.split()


def measure(log: Path) -> dict[str, tuple[float, float]]:
    """Median (wall s, CPU s) of :data:`RUNS` interleaved runs of each command on ``log``."""
    cmds = commands(log)
    for argv in cmds.values():  # warm the file cache and .pyc files
        time_once(argv)
    samples: dict[str, list[tuple[float, float]]] = {label: [] for label in cmds}
    for _ in range(RUNS):
        for label, argv in cmds.items():
            samples[label].append(time_once(argv))
    return {label: (statistics.median(w for w, _ in runs), statistics.median(c for _, c in runs))
            for label, runs in samples.items()}


def run() -> str:
    """Measure and return the Markdown section."""
    load_before = os.getloadavg()[0]
    rows, ratios = [], []
    for name in LOGS:
        log = SAMPLES / name
        medians = measure(log)
        ours, ref = medians["flatuav info"], medians["ulog_info"]
        ratio = ours[0] / ref[0]
        ratios.append(ratio)
        rows.append(f"| {name} | {log.stat().st_size / 1e6:.2f} | {ours[0]:.3f} ({ours[1]:.3f}) | "
                    f"{ref[0]:.3f} ({ref[1]:.3f}) | {ratio:.2f}x | "
                    f"{'yes' if ratio <= TARGET_RATIO else '**no**'} |")
    load_after = os.getloadavg()[0]
    heavy = heavy_imports(SAMPLES / LOGS[0])
    lines = [
        f"`flatuav info LOG` against pyulog 1.3.0's `ulog_info LOG`, whole process, median of "
        f"{RUNS} interleaved runs per log: wall s (child CPU s, user + sys). Load average "
        f"{load_before:.1f} -> {load_after:.1f} on {os.cpu_count()} cores during the run (a "
        f"shared machine inflates wall time). Target (issue 13): ratio <= {TARGET_RATIO:.0f}x.",
        "",
        "| log | MB | flatuav info s | ulog_info s | ratio | met |",
        "|---|---:|---:|---:|---:|---|",
        *rows,
        "",
        f"- worst ratio {max(ratios):.2f}x: target **{'met' if max(ratios) <= TARGET_RATIO else 'not met'}**.",
        "- heavy modules imported by `flatuav info` of a small ULog: "
        + (", ".join(f"`{m}`" for m in heavy) if heavy else "none")
        + f" (checked: {', '.join(HEAVY)}).",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    print(run())
