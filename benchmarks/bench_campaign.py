"""Benchmark campaigns: runs per hour of ``flatuav campaign`` on Dask against a plain sequential loop
of the same runs (the same request, flight and analysis code, no Dask) in the same session, the
scaling from 1 to 2 workers, and Dask's overhead per run.

Each configuration runs in a fresh process. The sequential loop is timed after one warm-up run
(numba's cache loaded); the campaign's flight phase is from the first attempt's start to the last
attempt's end in ``attempts.jsonl`` (each worker's first run includes its own warm-up), its whole
command (cluster start, nominal plan, report pages) is given too. Overhead per run = the flight
phase x slots / runs - the mean run time the workers measured. Goal (issue 19): Dask's overhead
< 5 % of a ``builtin`` run; ``builtin`` is not measured while its backend is not installed in this
build (the table says so). The ``px4`` backend has a section of its own (``bench_campaign_px4.py``).

Run: ``.venv/bin/python -m benchmarks.run --only campaign --write BENCHMARKS.md``
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

RUNS = 30  # of the paper's grasp planned at 3 m/s
SPEC = f"""[campaign]
task = "grasp_3ms.toml"
backend = "closed-loop"
runs = {RUNS}
seed = 2

[vary]
"gains.pos_kp" = {{ uniform = [1.3, 1.9] }}
"gains.sm_pitch_d" = {{ uniform = [12.0, 16.0] }}
"""

SEQUENTIAL = """
import json, sys, time
from pathlib import Path
from flatuav.campaign.spec import load_spec
from flatuav.campaign.runner import prepare_inputs, build_request
from flatuav.campaign.worker import run_task
spec = load_spec(sys.argv[1])
inputs = prepare_inputs(spec)
run_task(build_request(spec, inputs, "warm-up", 0, 1))
times = []
start = time.perf_counter()
for i in range(spec.runs):
    t = time.perf_counter()
    result = run_task(build_request(spec, inputs, "bench", i, 1))
    times.append(time.perf_counter() - t)
print(json.dumps({"wall_s": time.perf_counter() - start, "run_s": times}))
"""


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _sequential(spec: Path) -> dict:
    cpu = _children_cpu_s()
    proc = subprocess.run([sys.executable, "-c", SEQUENTIAL, str(spec)], capture_output=True,
                          text=True, timeout=3600, check=True)
    return {**json.loads(proc.stdout.strip().splitlines()[-1]), "cpu_s": _children_cpu_s() - cpu}


def _campaign(spec: Path, out: Path, workers: int) -> dict:
    t = time.perf_counter()
    cpu = _children_cpu_s()  # the command and its worker processes (reaped by it)
    proc = subprocess.run([sys.executable, "-m", "flatuav", "campaign", str(spec), "-o", str(out),
                           "--workers", str(workers)], capture_output=True, text=True, timeout=3600)
    command_s = time.perf_counter() - t
    cpu_s = _children_cpu_s() - cpu
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr[-2000:])
    events = [json.loads(line) for line in (out / "attempts.jsonl").read_text().splitlines()]
    starts = [e["time"] for e in events if e["event"] == "started"]
    ends = [e["time"] for e in events if e["event"] != "started"]
    run_s = [json.loads(p.read_text())["wall_s"] for p in sorted(out.glob("runs/*/RUN.json"))]
    return {"command_s": command_s, "flight_s": max(ends) - min(starts), "run_s": run_s,
            "cpu_s": cpu_s}


def run() -> str:
    """Measure and return the Markdown section."""
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="bench-campaign-") as tmp:
        spec = Path(tmp) / "spec.toml"
        spec.write_text(SPEC)
        from flatuav.examples import example_path

        # the paper's grasp planned at 3 m/s, which the SM-PID grasps: the report pages (made
        # for the misses) do not weigh on the whole command
        task = example_path("paper_grasp").read_text().replace("speed_m_s = 4.0", "speed_m_s = 3.0")
        (Path(tmp) / "grasp_3ms.toml").write_text(task)
        sequential = _sequential(spec)
        one = _campaign(spec, Path(tmp) / "w1", 1)
        two = _campaign(spec, Path(tmp) / "w2", 2)
    load_after = os.getloadavg()[0]
    seq_mean = sequential["wall_s"] / RUNS
    rows = [("plain sequential loop (run_task, no Dask), 1 process", sequential["wall_s"], None,
             3600 / seq_mean, sequential["cpu_s"])]
    for label, m in (("flatuav campaign --workers 1", one), ("flatuav campaign --workers 2", two)):
        rows.append((label, m["flight_s"], m["command_s"], 3600 * RUNS / m["flight_s"], m["cpu_s"]))
    overhead_s = one["flight_s"] / RUNS - sum(one["run_s"]) / RUNS
    run_mean = sum(one["run_s"]) / RUNS
    scaling = one["flight_s"] / two["flight_s"]
    lines = [
        f"{RUNS} closed-loop runs of the paper's grasp (take-off, 3 s hover, the 7.7 s plan, 2 s "
        "hold: 22 s simulated each; flight, MCAP log and the report's analysis per run), the same "
        f"runs in each configuration. Load average {load_before:.1f} -> {load_after:.1f} on "
        f"{os.cpu_count()} cores during the run (other sessions share this machine: wall times "
        "are inflated by waiting for a core).",
        "",
        "| configuration | flight phase s | whole command s | runs per hour (flight phase) | "
        "CPU s per run (whole process tree) |",
        "|---|---:|---:|---:|---:|",
    ]
    for label, flight, command, per_hour, cpu in rows:
        lines.append(f"| {label} | {flight:.1f} | {'—' if command is None else f'{command:.1f}'} | "
                     f"{per_hour:,.0f} | {cpu / RUNS:.2f} |")
    lines += [
        "| backend `px4` | — | — | in its own section, campaign_px4 (real PX4 SITL runs) | — |",
        "| backend `builtin` | — | — | not measured: not wired into campaigns yet | — |",
        "",
        f"- Scaling 1 -> 2 workers: {scaling:.2f}x the throughput of one (ideal 2.0 on 2 cores "
        "shared with the campaign process and, here, other sessions).",
        f"- Dask's overhead per run (1 worker): {overhead_s * 1000:.0f} ms beside a mean run of "
        f"{run_mean:.2f} s measured on the worker ({100 * overhead_s / run_mean:.1f} % of a "
        "closed-loop run; the goal is < 5 % of a `builtin` run, which flies the same 22 s on the "
        "simulated clock through MAVLink and is longer).",
        f"- Sequential loop: {seq_mean:.2f} s per run; campaign, 1 worker: "
        f"{one['flight_s'] / RUNS:.2f} s per run in its flight phase. CPU per run includes each "
        "process's start (imports, numba's cache), the embedded cluster, the nominal plan and the "
        "report with its pages: the load-independent cost of the whole command.",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    print(run())
