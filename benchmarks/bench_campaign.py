"""Benchmark campaigns: runs per hour of ``flatuav campaign`` on Dask against a plain sequential loop
of the same runs (the same request, flight and analysis code, no Dask) in the same session, the
scaling from 1 to 2 workers, and Dask's overhead per run.

Each configuration runs in a fresh process. The sequential loop is timed after one warm-up run
(numba's cache loaded); the campaign's flight phase is from the first attempt's start to the last
attempt's end in ``attempts.jsonl`` (each worker's first run includes its own warm-up), its whole
command (cluster start, nominal plan, report pages) is given too. Overhead per run = the flight
phase x slots / runs - the mean run time the workers measured. Goal (issue 19): Dask's overhead
< 5 % of a ``builtin`` run. The same runs flown on the ``builtin`` backend (the built-in vehicle
through MAVSDK on its lockstep clock, :func:`builtin_section`) are measured the same way in the
same session. The ``px4`` backend has a section of its own (``bench_campaign_px4.py``).

Run: ``.venv/bin/python -m benchmarks.run --only campaign --write BENCHMARKS.md``
"""

from __future__ import annotations

import json
import os
import resource
import statistics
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
#: The first runs of the same spec on the built-in vehicle (a few wall seconds each, not 0.4).
BUILTIN_RUNS = 12
BUILTIN_SPEC = SPEC.replace('backend = "closed-loop"', 'backend = "builtin"').replace(
    f"runs = {RUNS}", f"runs = {BUILTIN_RUNS}")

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
        builtin = _builtin_measure(Path(tmp))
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
        *_builtin_rows(builtin),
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
        *_builtin_notes(builtin),
    ]
    return "\n".join(lines)


def _builtin_measure(folder: Path) -> dict:
    """The first :data:`BUILTIN_RUNS` runs of the same spec on the ``builtin`` backend: the plain
    sequential loop, then the campaign on 1 and on 2 workers; the load average around them."""
    spec = folder / "builtin.toml"
    spec.write_text(BUILTIN_SPEC)
    load0 = os.getloadavg()
    sequential = _sequential(spec)
    one = _campaign(spec, folder / "builtin-w1", 1)
    two = _campaign(spec, folder / "builtin-w2", 2)
    ends = sorted(json.loads(line)["time"] for line in
                  (folder / "builtin-w1" / "attempts.jsonl").read_text().splitlines()
                  if json.loads(line)["event"] != "started")
    # one worker flies the runs one after another: after its first run (its own warm-up, as the
    # sequential loop's untimed one) each run costs the flight, its analysis and Dask's handling;
    # medians, as a burst of other sessions' work on the shared cores hits a few runs, not all
    one["warm_per_run_s"] = statistics.median(b - a for a, b in zip(ends, ends[1:], strict=False))
    return {"sequential": sequential, "one": one, "two": two, "load": (load0, os.getloadavg())}


def _builtin_rows(m: dict) -> list[str]:
    """The ``builtin`` rows of the table (the closed-loop rows' columns)."""
    n, seq = BUILTIN_RUNS, m["sequential"]
    rows = [("plain sequential loop (run_task, no Dask), 1 process", seq["wall_s"], None, seq["cpu_s"])]
    rows += [(f"flatuav campaign --workers {w}", m[k]["flight_s"], m[k]["command_s"], m[k]["cpu_s"])
             for w, k in ((1, "one"), (2, "two"))]
    return [f"| backend `builtin`, {n} runs: {label} | {flight:.1f} | "
            f"{'—' if command is None else f'{command:.1f}'} | {3600 * n / flight:,.0f} | {cpu / n:.2f} |"
            for label, flight, command, cpu in rows]


def _builtin_notes(m: dict) -> list[str]:
    """What the ``builtin`` figures say: scaling, Dask's overhead per run against the goal."""
    n, one, two, seq = BUILTIN_RUNS, m["one"], m["two"], m["sequential"]
    seq_median = statistics.median(seq["run_s"])
    overhead_s = one["warm_per_run_s"] - seq_median
    share = overhead_s / seq_median
    (l0, l0_5, _), (l1, l1_5, _) = m["load"]
    return [
        f"- `builtin` (the first {n} of the same runs on the built-in vehicle through MAVSDK on "
        "its lockstep clock: take-off, 3 s hover, the plan, PX4's hold and landing): scaling 1 -> "
        f"2 workers {one['flight_s'] / two['flight_s']:.2f}x; sequential loop "
        f"{seq['wall_s'] / n:.2f} s per run, campaign on 1 worker {one['flight_s'] / n:.2f} s per "
        f"run in its flight phase. Load average over these runs {l0:.1f} (5 min {l0_5:.1f}) -> "
        f"{l1:.1f} (5 min {l1_5:.1f}).",
        f"- Dask's overhead per `builtin` run (1 worker): {one['warm_per_run_s']:.3f} s per run "
        f"once the worker is warm (median time between two runs' ends after the first; each run "
        f"flown, analysed and sent back through Dask, the next already waiting on the worker) "
        f"against {seq_median:.3f} s per run of the plain loop (median): {overhead_s * 1000:+.0f} ms, "
        f"**{100 * share:+.1f} %** of a `builtin` run, goal < 5 %: "
        f"{'met' if share < 0.05 else '**not met**'}.",
    ]


if __name__ == "__main__":
    print(run())
