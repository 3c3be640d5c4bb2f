"""Lockstep rate of ``flatuav hil`` with real PX4 v1.14 SITL, beside PX4 SIH's own rate.

1. ``flatuav hil`` + PX4 none_iris (10016), no client: PX4 sits disarmed on our plant, lockstep
   as fast as PX4 answers (``--speed 0``); simulated s per wall s over 60 s simulated.
2. The paper grasp flown through MAVSDK (:func:`flatuav.demo_px4.fly_on_px4`: health, offboard
   take-off, settle, the 7.7 s plan, land): simulated s per wall s of the whole run.
3. PX4 SIH (10040) on the same machine: PX4 simulates itself and is paced by the wall clock;
   its rate is the slope of ATTITUDE.time_boot_ms (PX4's clock) against the wall clock over 20 s
   (pymavlink on PX4's API link).

Needs ``FLATUAV_PX4_BUILD`` (default ``../shared/px4/px4_sitl_default``). Run:
``.venv/bin/python -m benchmarks.run --only px4 --write BENCHMARKS.md``.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PX4_BUILD = Path(os.environ.get("FLATUAV_PX4_BUILD", ROOT.parent / "shared" / "px4" /
                                "px4_sitl_default"))


def hover_rate(sim_s: float = 60.0) -> tuple[float, float, float]:
    """(rate, simulated s, wall s) of the bridge + PX4, no client, from lockstep start."""
    from flatuav.demo_px4 import free_px4_instance
    from flatuav.hil.bridge import BridgeConfig, HilBridge

    bridge = HilBridge(BridgeConfig(px4_dir=PX4_BUILD, instance=free_px4_instance(), speed=0,
                                    duration_s=None, connect_timeout_s=90))
    marks: dict[str, float] = {}

    def on_step(t_s: float) -> None:
        if bridge.stats.lockstep_started_s is not None and "t0" not in marks:
            marks.update(t0=t_s, w0=time.monotonic())
        if "t0" in marks and t_s - marks["t0"] >= sim_s:
            marks.update(t1=t_s, w1=time.monotonic())
            bridge.stop()

    thread = threading.Thread(target=bridge.run, args=(on_step,), daemon=True)
    thread.start()
    thread.join(sim_s * 20 + 120)
    bridge.stop()
    thread.join(20)
    if bridge.px4 is not None:
        shutil.rmtree(bridge.px4.workdir, ignore_errors=True)
    if "t1" not in marks:
        raise RuntimeError("hover run did not finish")
    sim, wall = marks["t1"] - marks["t0"], marks["w1"] - marks["w0"]
    return sim / wall, sim, wall


def grasp_rate() -> tuple[float, float, float]:
    from flatuav.demo_px4 import PX4_TUNING, autopilot_limits, fly_on_px4
    from flatuav.examples import example_path
    from flatuav.planning.planner import plan_file

    plan = plan_file(example_path("paper_grasp")).plan
    out = Path(tempfile.mkdtemp(prefix="flatuav-bench-px4-"))
    try:
        flight = fly_on_px4(plan, PX4_BUILD, out, params={**autopilot_limits(plan), **PX4_TUNING})
    finally:
        shutil.rmtree(out, ignore_errors=True)
    return flight.rate, flight.sim_s, flight.wall_s


def sih_rate(window_s: float = 20.0) -> tuple[float, float, float]:
    """PX4 SIH's simulated s per wall s: ATTITUDE.time_boot_ms against the wall clock."""
    from pymavlink import mavutil

    from flatuav.demo_px4 import free_px4_instance
    from flatuav.hil.bridge.px4_process import Px4Process

    instance = free_px4_instance()
    with Px4Process(PX4_BUILD, instance, autostart=10040) as px4:
        link = mavutil.mavlink_connection(f"udpin:127.0.0.1:{14540 + instance}")
        try:
            px4.wait_ready(120.0)
            samples = []
            end = time.monotonic() + window_s
            while time.monotonic() < end:
                msg = link.recv_match(type="ATTITUDE", blocking=True, timeout=1.0)
                if msg is not None:
                    samples.append((time.monotonic(), msg.time_boot_ms * 1e-3))
        finally:
            link.close()
            shutil.rmtree(px4.workdir, ignore_errors=True)
    wall, sim = np.array(samples).T
    slope = float(np.polyfit(wall - wall[0], sim - sim[0], 1)[0])
    return slope, float(sim[-1] - sim[0]), float(wall[-1] - wall[0])


def run() -> str:
    if not PX4_BUILD.exists():
        return f"Skipped: no PX4 build at {PX4_BUILD} (set FLATUAV_PX4_BUILD)."
    load0 = os.getloadavg()[0]
    rows = []
    for name, what, fn in (
            ("flatuav hil + PX4 none_iris (10016), --speed 0", "no client, disarmed on the plant, "
             "60 s simulated", hover_rate),
            ("flatuav hil + PX4 none_iris (10016), --speed 0", "paper grasp through MAVSDK "
             "(health, offboard take-off, plan, land)", grasp_rate),
            ("PX4 SIH (10040), PX4's own simulator", "idle, ATTITUDE.time_boot_ms vs wall clock, "
             "20 s", sih_rate)):
        rate, sim, wall = fn()
        rows.append(f"| {name} | {what} | {sim:.1f} | {wall:.1f} | {rate:.2f} |")
    load1 = os.getloadavg()[0]
    return "\n".join([
        "Lockstep rate of `flatuav hil` with real PX4 v1.14.3 SITL (simulated seconds per wall "
        "second; IMU/lockstep step 4 ms, plant at 1 kHz RK4), with PX4 SIH's rate measured on the "
        "same machine in the same run. SIH is paced by the wall clock, so 1.00 is its ceiling; "
        "the bridge is bounded by PX4's and the plant's CPU time (2 shared cores: load average "
        f"{load0:.1f} at the start, {load1:.1f} at the end).",
        "",
        "| simulator | run | simulated s | wall s | sim s / wall s |",
        "|---|---|---:|---:|---:|",
        *rows,
    ])
