"""Benchmark the start-up of the ``flatuav`` command: whole-process ``flatuav --help`` against
``python -c pass`` and pyulog's ``ulog_info --help`` (the reference tool) in the same run.

Each command runs 7 times as its own process (interleaved, so load changes hit all three alike);
the table gives the median wall time and the median CPU time (user + sys) of the child.
Target (issue 13): ``flatuav --help`` <= 0.3 s wall.

Run: ``.venv/bin/python -m benchmarks.run --only cli --write BENCHMARKS.md``
"""

from __future__ import annotations

import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGET_S = 0.3
RUNS = 7
#: Modules that ``flatuav --help`` must not import (the packages' heavy work).
HEAVY = ("numpy", "pandas", "numba", "scipy", "matplotlib", "mavsdk", "pymavlink", "rerun",
         "mcap", "pyulog", "flatuav.hil.vehicle.core", "flatuav.hil.plant", "flatuav.logs.reader")


def _script(name: str, fallback: list[str]) -> list[str]:
    """The console script ``name`` beside this interpreter, else the equivalent ``python -c``."""
    path = Path(sys.executable).parent / name
    return [str(path)] if path.exists() else [sys.executable, *fallback]


def commands() -> dict[str, list[str]]:
    """What is timed: label -> argv."""
    return {
        "python -c pass (interpreter start)": [sys.executable, "-c", "pass"],
        "flatuav --help": [*_script("flatuav", ["-m", "flatuav"]), "--help"],
        "pyulog 1.3.0 ulog_info --help (reference)": [
            *_script("ulog_info", ["-c", "import sys; from pyulog.info import main; "
                                         "sys.argv[0] = 'ulog_info'; sys.exit(main())"]),
            "--help",
        ],
    }


def time_once(argv: list[str]) -> tuple[float, float]:
    """Run ``argv`` once (output discarded); (wall s, child CPU s = user + sys)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    proc = subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, timeout=120,
                          cwd=tempfile.gettempdir())  # a neutral folder, as a user would run it
    wall = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} failed: {proc.stderr.decode()[-1000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def heavy_imports() -> list[str]:
    """Heavy modules loaded by building the ``flatuav`` app and rendering its help."""
    code = ("import contextlib, io, sys\nfrom flatuav.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n    main(['--help'])\n"
            f"print(' '.join(m for m in {HEAVY!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         cwd=tempfile.gettempdir())
    if out.returncode != 0:
        raise RuntimeError(out.stderr[-1000:])
    return out.stdout.split()


def measure() -> dict[str, tuple[float, float]]:
    """Median (wall s, CPU s) of :data:`RUNS` interleaved runs of each command."""
    cmds = commands()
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
    medians = measure()
    load_after = os.getloadavg()[0]
    heavy = heavy_imports()
    ours_wall, ours_cpu = medians["flatuav --help"]
    ref_wall, _ = medians["pyulog 1.3.0 ulog_info --help (reference)"]
    lines = [
        f"Whole-process start-up, median of {RUNS} interleaved runs each (wall time, and the "
        f"child's CPU time user + sys). Load average {load_before:.1f} -> {load_after:.1f} on "
        f"{os.cpu_count()} cores during the run: on a shared machine wall time is inflated by "
        "waiting for a core, CPU time much less. Target (issue 13): `flatuav --help` "
        f"<= {TARGET_S} s.",
        "",
        "| command | wall s (median) | CPU s (median) |",
        "|---|---:|---:|",
    ]
    lines += [f"| `{label}` | {wall:.3f} | {cpu:.3f} |" for label, (wall, cpu) in medians.items()]
    lines += [
        "",
        f"- `flatuav --help`: {ours_wall:.3f} s wall ({ours_cpu:.3f} s CPU), "
        f"{ours_wall / ref_wall:.2f}x `ulog_info --help`; target <= {TARGET_S} s wall: "
        f"**{'met' if ours_wall <= TARGET_S else 'not met'}**"
        f"{'' if ours_wall <= TARGET_S else f' (CPU time {ours_cpu:.3f} s)'}.",
        "- heavy modules imported by `flatuav --help`: "
        + (", ".join(f"`{m}`" for m in heavy) if heavy else "none")
        + f" (checked: {', '.join(HEAVY)}).",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    print(run())
