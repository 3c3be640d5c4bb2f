"""Benchmark the start-up of the ``flatuav`` command: whole-process ``flatuav --help`` against
``python -c pass`` and pyulog's ``ulog_info --help`` (the reference tool) in the same run.

Each command runs 7 times as its own process (interleaved, so load changes hit all three alike);
the table gives the median wall time and the median CPU time (user + sys) of the child.
Target (issue 13): ``flatuav --help`` <= 0.3 s wall.

Run: ``.venv/bin/python -m benchmarks.run --only cli --write BENCHMARKS.md``
"""

from __future__ import annotations

import os
import sys

from ._process import heavy_imports, interleaved_medians, script, ulog_info

TARGET_S = 0.3
RUNS = 7
#: Modules that ``flatuav --help`` must not import (the packages' heavy work).
HEAVY = ("numpy", "pandas", "numba", "scipy", "matplotlib", "mavsdk", "pymavlink", "rerun",
         "mcap", "pyulog", "flatuav.hil.vehicle.core", "flatuav.hil.plant", "dask", "distributed",
         "pyarrow")


def commands() -> dict[str, list[str]]:
    """What is timed: label -> argv."""
    return {
        "python -c pass (interpreter start)": [sys.executable, "-c", "pass"],
        "flatuav --help": [*script("flatuav", ["-m", "flatuav"]), "--help"],
        "pyulog 1.3.0 ulog_info --help (reference)": ulog_info("--help"),
    }


def run() -> str:
    """Measure and return the Markdown section."""
    load_before = os.getloadavg()[0]
    medians = interleaved_medians(commands(), RUNS)
    load_after = os.getloadavg()[0]
    heavy = heavy_imports(["--help"], HEAVY)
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
