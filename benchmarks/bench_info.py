"""Benchmark ``flatuav info LOG`` against pyulog's ``ulog_info LOG`` on small sample ULogs.

Whole process (interpreter start, imports, reading, printing), each command run 5 times per log,
interleaved so load changes hit both alike; median wall and child CPU time (user + sys).
Target (issue 13): ``flatuav info`` <= 2x ``ulog_info`` on the same file.

Run: ``.venv/bin/python -m benchmarks.run --only info --write BENCHMARKS.md``
"""

from __future__ import annotations

import os
from pathlib import Path

from ._process import heavy_imports, interleaved_medians, script, ulog_info

REPO = Path(__file__).resolve().parents[1]
SAMPLES = Path(os.environ.get("FLATUAV_SAMPLE_DATA", REPO.parent / "shared" / "data")) / "ulog"
LOGS = ("foxmcap__test_ulog.ulg", "roboto__test.ulg", "pyulog__sample_appended_multiple.ulg")
RUNS = 5
TARGET_RATIO = 2.0
#: Modules the info path must not import.
HEAVY = ("pandas", "numba", "scipy", "matplotlib", "rerun", "mavsdk", "flatuav.hil.plant",
         "flatuav.hil.vehicle.core", "flatuav.planning.plan_io")


def commands(log: Path) -> dict[str, list[str]]:
    """What is timed on ``log``: label -> argv."""
    return {
        "flatuav info": [*script("flatuav", ["-m", "flatuav"]), "info", str(log)],
        "ulog_info": ulog_info(str(log)),
    }


def run() -> str:
    """Measure and return the Markdown section."""
    load_before = os.getloadavg()[0]
    rows, ratios = [], []
    for name in LOGS:
        log = SAMPLES / name
        medians = interleaved_medians(commands(log), RUNS)
        ours, ref = medians["flatuav info"], medians["ulog_info"]
        ratio = ours[0] / ref[0]
        ratios.append(ratio)
        rows.append(f"| {name} | {log.stat().st_size / 1e6:.2f} | {ours[0]:.3f} ({ours[1]:.3f}) | "
                    f"{ref[0]:.3f} ({ref[1]:.3f}) | {ratio:.2f}x | "
                    f"{'yes' if ratio <= TARGET_RATIO else '**no**'} |")
    load_after = os.getloadavg()[0]
    heavy = heavy_imports(["info", str(SAMPLES / LOGS[0])], HEAVY)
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
