"""Benchmark the ``px4`` campaign backend: runs per hour of ``flatuav campaign`` on real PX4 SITL
(1 and 2 workers) against a plain sequential loop of the same runs in the same session.

The runs are the first :data:`PX4_RUNS` of ``examples/campaign_px4.toml`` (the paper's grasp under
the issue's uncertainty; raising ``runs`` keeps the earlier ones, so these are the example
campaign's own first runs). The sequential loop calls
:func:`flatuav.campaign.worker.run_task` on each run's request in one process (the same flight and
the same analysis of PX4's ULog with the MCAP's truth as a campaign run, no Dask, no report pages);
no warm-up run is left out (one PX4 flight is 10-25 s of wall clock: a numba cache load is lost in it).
The campaign's flight phase is from the first attempt's start to the last attempt's end in
``attempts.jsonl``; its whole command (cluster start, nominal plan, report pages of the worst runs)
is given too. The load average is recorded before each configuration and at the end.

The PX4 build is ``FLATUAV_PX4_BUILD`` (default ``../shared/px4/px4_sitl_default``); without one the
section says so.

Run: ``.venv/bin/python -m benchmarks.run --only campaign_px4 --write BENCHMARKS.md``
"""

from __future__ import annotations

import json
import math
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PX4_BUILD = Path(os.environ.get("FLATUAV_PX4_BUILD", ROOT.parent / "shared" / "px4" / "px4_sitl_default"))
EXAMPLE = ROOT / "examples" / "campaign_px4.toml"
PX4_RUNS = 4  # the example's first runs: about a minute of PX4 each, 3 configurations

PX4_SEQUENTIAL = """
import json, sys, time
from flatuav.campaign.runner import build_request, prepare_inputs
from flatuav.campaign.spec import load_spec
from flatuav.campaign.worker import run_task
spec = load_spec(sys.argv[1])
inputs = prepare_inputs(spec)
runs = []
start = time.perf_counter()
for i in range(spec.runs):
    t = time.perf_counter()
    result = run_task(build_request(spec, inputs, "bench", i, 1))
    runs.append({"wall_s": time.perf_counter() - t, "sim_s": result.outcome.sim_s,
                 "status": result.outcome.status, "grasp": result.metrics.get("grasp"),
                 "tip_m": result.metrics.get("tip_closest_approach_m")})
print(json.dumps({"wall_s": time.perf_counter() - start, "runs": runs}))
"""


def px4_spec_text(runs: int) -> str:
    """``examples/campaign_px4.toml`` with ``runs`` runs, its task and PX4 build as absolute paths
    (the spec is written into a temporary folder)."""
    text = EXAMPLE.read_text()
    replacements = {"runs": str(runs), "task": json.dumps(str(EXAMPLE.parent / "paper_grasp.toml")),
                    "px4": json.dumps(str(PX4_BUILD))}
    for key, value in replacements.items():
        text, count = re.subn(rf"(?m)^{key} = .*$", f"{key} = {value}", text)
        if count != 1:
            raise RuntimeError(f"{EXAMPLE}: no single '{key} = ' line to replace")
    return text


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _px4_sequential(spec: Path) -> dict:
    cpu = _children_cpu_s()
    proc = subprocess.run([sys.executable, "-c", PX4_SEQUENTIAL, str(spec)], capture_output=True,
                          text=True, timeout=3600, check=True)
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    return {"flight_s": out["wall_s"], "command_s": None, "runs": out["runs"],
            "cpu_s": _children_cpu_s() - cpu}


def _px4_campaign(spec: Path, out: Path, workers: int) -> dict:
    import pandas as pd

    t = time.perf_counter()
    cpu = _children_cpu_s()  # the command and its worker processes, PX4s included (reaped by it)
    proc = subprocess.run([sys.executable, "-m", "flatuav", "campaign", str(spec), "-o", str(out),
                           "--workers", str(workers)], capture_output=True, text=True, timeout=3600)
    command_s = time.perf_counter() - t
    cpu_s = _children_cpu_s() - cpu
    if proc.returncode not in (0, 3):
        raise RuntimeError(proc.stderr[-2000:])
    events = [json.loads(line) for line in (out / "attempts.jsonl").read_text().splitlines()]
    starts = [e["time"] for e in events if e["event"] == "started"]
    ends = [e["time"] for e in events if e["event"] != "started"]
    frame = pd.read_parquet(out / "runs.parquet")
    runs = [{"wall_s": float(r.wall_s), "sim_s": float(r.sim_s), "status": r.status,
             "grasp": bool(r.grasp), "tip_m": r.tip_closest_approach_m}
            for r in frame.sort_values("run").itertuples()]
    errors = [e.get("message", "") for e in events if e["event"] == "error"]
    return {"flight_s": max(ends) - min(starts), "command_s": command_s, "runs": runs,
            "cpu_s": cpu_s, "attempts": len(starts), "errors": errors}


def _span(values: list[float]) -> str:
    """``"62-64"``, or ``"63"`` when every value rounds alike."""
    low, high = f"{min(values):.0f}", f"{max(values):.0f}"
    return low if low == high else f"{low}-{high}"


def _tip_spread(configurations: list[dict]) -> str:
    """How far apart each run's gripper-tip closest approach came in the configurations (mm): the
    flights are on PX4's clock, so only PX4 SITL's own run-to-run spread should be left."""
    spreads = []
    for k in range(PX4_RUNS):
        tips = [m["runs"][k]["tip_m"] for m in configurations]
        if any(t is None or math.isnan(t) for t in tips):
            return "not all runs were judged"
        spreads.append(1000 * (max(tips) - min(tips)))
    return (f"each run's gripper-tip closest approach within {max(spreads):.1f} mm across the three "
            f"(per run {', '.join(f'{x:.1f}' for x in spreads)} mm)")


def _error_kinds(messages: list[str]) -> str:
    """The infrastructure errors of a configuration's attempts, by kind (their first words up to
    the simulated time, which differs), e.g. ``2 x 'flatuav hil stopped while take-off: ...'``."""
    kinds: dict[str, int] = {}
    for message in messages:
        kind = re.split(r" at t=| after ", message, maxsplit=1)[0][:120]
        kinds[kind] = kinds.get(kind, 0) + 1
    return "; ".join(f"{n} x '{kind} ...'" for kind, n in kinds.items()) or "none"


def run() -> str:
    """Measure and return the Markdown section."""
    if not (PX4_BUILD / "bin" / "px4").is_file():
        return f"Not measured: no PX4 build at {PX4_BUILD} (set FLATUAV_PX4_BUILD)."
    load: list[tuple[float, float, float]] = []
    with tempfile.TemporaryDirectory(prefix="bench-campaign-px4-") as tmp:
        spec = Path(tmp) / "campaign_px4.toml"
        spec.write_text(px4_spec_text(PX4_RUNS))
        load.append(os.getloadavg())
        sequential = _px4_sequential(spec)
        load.append(os.getloadavg())
        one = _px4_campaign(spec, Path(tmp) / "w1", 1)
        load.append(os.getloadavg())
        two = _px4_campaign(spec, Path(tmp) / "w2", 2)
        load.append(os.getloadavg())
    rows = (("plain sequential loop (run_task, no Dask), 1 process", sequential),
            ("flatuav campaign --workers 1", one), ("flatuav campaign --workers 2", two))
    sim = [r["sim_s"] for r in sequential["runs"]]
    lines = [
        f"The first {PX4_RUNS} runs of `examples/campaign_px4.toml` (the paper's grasp on real PX4 "
        "v1.14.3 SITL, none_iris, flying the plant through `flatuav hil` in lockstep; mass scale sd "
        "5 %, payload 0-50 g, mean wind 0-3 m/s from any direction, turbulence 0-0.5 m/s, servo "
        f"latency 0-40 ms, PX4's default sensor noise), {_span(sim)} s of PX4's "
        "simulated clock each (boot and health checks, offboard take-off, settling, the 7.7 s plan, "
        "the hold, the landing), the same runs in each configuration, one configuration after the "
        "other in this session. Each run: one PX4, one bridge and one MAVSDK pilot stepping each "
        "other in lockstep, then the analysis of PX4's ULog with the MCAP's truth.",
        "",
        "| configuration | flight phase s | whole command s | runs per hour (flight phase) | wall s "
        "per run (mean) | CPU s per run (whole process tree) | attempts | grasps | load average before (1 min) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for (label, m), before in zip(rows, load, strict=False):
        command = "—" if m["command_s"] is None else f"{m['command_s']:.1f}"
        grasps = sum(bool(r["grasp"]) for r in m["runs"])
        statuses = {r["status"] for r in m["runs"]}
        lines.append(
            f"| {label} | {m['flight_s']:.1f} | {command} | {3600 * PX4_RUNS / m['flight_s']:,.0f} | "
            f"{sum(r['wall_s'] for r in m['runs']) / PX4_RUNS:.1f} | {m['cpu_s'] / PX4_RUNS:.1f} | "
            f"{m.get('attempts', PX4_RUNS)} | {grasps}/{PX4_RUNS} ({', '.join(sorted(statuses))}) | "
            f"{before[0]:.1f} |")
    lines += [
        "",
        f"- Load average (1 / 5 min): {load[0][0]:.1f} / {load[0][1]:.1f} before the loop, "
        f"{load[1][0]:.1f} / {load[1][1]:.1f} before the 1-worker campaign, {load[2][0]:.1f} / "
        f"{load[2][1]:.1f} before the 2-worker one, {load[3][0]:.1f} / {load[3][1]:.1f} at the end, "
        f"on {os.cpu_count()} cores shared with other sessions.",
        f"- Campaign, 1 worker, against the loop: {sequential['flight_s'] / one['flight_s']:.2f}x "
        f"the loop's throughput ({(one['flight_s'] - sequential['flight_s']) / PX4_RUNS:+.1f} s "
        f"per run beside the loop's {sequential['flight_s'] / PX4_RUNS:.1f} s). That difference "
        "holds Dask's scheduling, a run's logs (about 19 MB) travelling back through Dask, PX4 "
        "SITL's own run-to-run variation and whatever the load did between the two (above): it "
        "is Dask's overhead alone only on a quiet machine.",
        f"- Scaling 1 -> 2 workers: {one['flight_s'] / two['flight_s']:.2f}x the throughput of one. "
        "A run keeps about one core busy (PX4, the bridge and the pilot wait on each other in "
        "lockstep), so 2 workers on 2 shared cores cannot reach 2x; the simulated clock keeps "
        "each flight's result independent of that.",
        f"- The same flights in each configuration: {_tip_spread([m for _, m in rows])}; "
        "the grasp verdicts are the table's.",
        f"- Infrastructure errors (each flown again; an attempt that ends so costs its wall time "
        f"and a re-flight): 1 worker {_error_kinds(one['errors'])}; 2 workers "
        f"{_error_kinds(two['errors'])}; the loop: "
        f"{sum(r['status'] == 'error' for r in sequential['runs'])} run(s) in error.",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    print(run())
