"""Lockstep rate of ``flatuav hil`` with real PX4 v1.14 SITL, beside PX4 SIH's own rate.

1. ``flatuav hil`` + PX4 none_iris (10016), no client: PX4 sits disarmed on our plant, lockstep
   as fast as PX4 answers (``--speed 0``); simulated s per wall s over 60 s simulated, and the CPU
   each side spent per simulated second (the bridge's process, PX4's process from /proc).
2. The paper grasp flown through MAVSDK (:func:`flatuav.demo_px4.fly_on_px4`: health, offboard
   take-off, settle, the 7.7 s plan, land): simulated s per wall s of the whole run, CPU per
   side, and how late PX4 read each moving setpoint on its own clock, with the bridge holding the
   clock for the client (the default) and without (the pilot chasing the clock).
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


def px4_cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` (all its threads) so far."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def px4_threads_cpu_s(pid: int) -> dict[str, float]:
    """CPU seconds so far of each of PX4's threads, by name (``wq:INS0`` is EKF2, ``sim_rcv`` /
    ``sim_send`` simulator_mavlink, ``mavlink_ifN`` the MAVLink links, ``logger``...)."""
    out: dict[str, float] = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            stat = (task / "stat").read_text()
        except OSError:
            continue
        name = stat[stat.index("(") + 1:stat.rindex(")")]
        fields = stat.rsplit(")", 1)[1].split()
        out[name] = out.get(name, 0.0) + (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    return out


PX4_THREADS: dict[str, float] = {}  # the hover's per-thread CPU s of PX4, for run()'s table


def hover_rate(sim_s: float = 60.0) -> tuple[float, float, float, float, float]:
    """(rate, simulated s, wall s, bridge CPU s, PX4 CPU s) of the bridge + PX4, no client,
    from lockstep start."""
    from flatuav.demo_px4 import free_px4_instance
    from flatuav.hil.bridge import BridgeConfig, HilBridge
    from flatuav.hil.bridge.px4_process import FLIGHT_LINKS, Px4Process

    instance = free_px4_instance()
    bridge = HilBridge(BridgeConfig(instance=instance, speed=0, duration_s=None, connect_timeout_s=90))
    # PX4 as a flight starts it (campaign, demo): the API link alone (FLIGHT_LINKS)
    bridge.px4 = Px4Process(PX4_BUILD, instance, bridge.port, 10016, mavlink_links=FLIGHT_LINKS)
    marks: dict[str, float] = {}

    def on_step(t_s: float) -> None:
        if bridge.stats.lockstep_started_s is not None and "t0" not in marks:
            marks.update(t0=t_s, w0=time.monotonic(), c0=time.process_time(),
                         p0=px4_cpu_s(bridge.px4.proc.pid))
            marks["threads0"] = px4_threads_cpu_s(bridge.px4.proc.pid)
        if "t0" in marks and "t1" not in marks and t_s - marks["t0"] >= sim_s:
            marks.update(t1=t_s, w1=time.monotonic(), c1=time.process_time(),
                         p1=px4_cpu_s(bridge.px4.proc.pid))
            after = px4_threads_cpu_s(bridge.px4.proc.pid)
            PX4_THREADS.update({k: (v - marks["threads0"].get(k, 0.0)) / (t_s - marks["t0"])
                                for k, v in after.items()})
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
    return (sim / wall, sim, wall, marks["c1"] - marks["c0"], marks["p1"] - marks["p0"])


def grasp_rate(hold_clock: bool = True):
    """(rate, simulated s, wall s, bridge-process CPU s, PX4 CPU s, setpoint lateness s) of the
    paper grasp through MAVSDK; the bridge process's CPU includes MAVSDK and the pilot."""
    from flatuav.demo_px4 import PX4_TUNING, autopilot_limits, fly_on_px4
    from flatuav.examples import example_path
    from flatuav.hil.bridge import server
    from flatuav.planning.planner import plan_file

    plan = plan_file(example_path("paper_grasp")).plan
    out = Path(tempfile.mkdtemp(prefix="flatuav-bench-px4-"))
    px4_cpu: dict[str, float] = {}
    original_close = server.HilBridge.close

    def close(self) -> None:  # PX4's CPU just before the bridge stops it
        if self.px4 is not None and self.px4.poll() is None:
            px4_cpu["s"] = px4_cpu_s(self.px4.proc.pid)
        original_close(self)

    cpu0 = time.process_time()
    server.HilBridge.close = close
    try:
        flight = fly_on_px4(plan, PX4_BUILD, out, params={**autopilot_limits(plan), **PX4_TUNING},
                            hold_clock=hold_clock)
    finally:
        server.HilBridge.close = original_close
        shutil.rmtree(out, ignore_errors=True)
    return (flight.rate, flight.sim_s, flight.wall_s, time.process_time() - cpu0,
            px4_cpu.get("s", float("nan")), flight.setpoint_lateness_s)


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


def _lateness(late: np.ndarray) -> str:
    if not len(late):
        return "-"
    late_ms = np.asarray(late) * 1e3
    return (f"{np.mean(late_ms == 0) * 100:.0f} % on time; median {np.median(late_ms):.0f}, "
            f"p99 {np.percentile(late_ms, 99) + 0.0:.0f}, max {late_ms.max() + 0.0:.0f} ms ({len(late_ms)})")


def run() -> str:
    if not PX4_BUILD.exists():
        return f"Skipped: no PX4 build at {PX4_BUILD} (set FLATUAV_PX4_BUILD)."
    loads = [os.getloadavg()[0]]
    rows, splits, lateness, rates = [], [], [], []
    hil = "flatuav hil + PX4 none_iris (10016), --speed 0"
    for name, what, fn in (
            (hil, "no client, disarmed on the plant, 60 s simulated", hover_rate),
            (hil, "paper grasp through MAVSDK (health, offboard take-off, plan, land), the bridge "
                  "holding the clock for each setpoint", grasp_rate),
            (hil, "the same grasp, the pilot chasing the clock (no hold)",
             lambda: grasp_rate(hold_clock=False)),
            ("PX4 SIH (10040), PX4's own simulator", "idle, ATTITUDE.time_boot_ms vs wall clock, "
             "20 s", sih_rate)):
        rate, sim, wall, *more = fn()
        rates.append(rate)
        loads.append(os.getloadavg()[0])
        rows.append(f"| {name} | {what} | {sim:.1f} | {wall:.1f} | {rate:.2f} | {loads[-1]:.1f} |")
        if more:
            bridge_cpu, px4_cpu = more[0], more[1]
            splits.append(f"| {what} | {bridge_cpu / sim * 1e3:.0f} | {px4_cpu / sim * 1e3:.0f} | "
                          f"{px4_cpu / (bridge_cpu + px4_cpu) * 100:.0f} % | "
                          f"{sim / (bridge_cpu + px4_cpu):.1f} |")
        if len(more) > 2:
            lateness.append(f"| {what} | {_lateness(more[2])} |")
    hover, grasp = rates[0], rates[1]  # the no-client hover and the grasp with the hold
    met = (f"**met** (hover {hover:.1f}x, grasp {grasp:.1f}x)" if min(hover, grasp) >= 10.0
           else f"**not met** (hover {hover:.1f}x, grasp {grasp:.1f}x)")
    return "\n".join([
        "Lockstep rate of `flatuav hil` with real PX4 v1.14.3 SITL (simulated seconds per wall "
        "second; IMU/lockstep step 4 ms, plant at 1 kHz RK4), with PX4 SIH's rate measured on the "
        "same machine in the same run. SIH is paced by the wall clock, so 1.00 is its ceiling; "
        "lockstep is bounded by the CPU time of PX4's step and the bridge's, one after the other "
        f"each step (2 shared cores: load average {loads[0]:.1f} at the start, after each run in "
        "the last column). Target (issue 20): >= 10x on an idle machine for the hover and the "
        f"grasp: {met}.",
        "",
        "| simulator | run | simulated s | wall s | sim s / wall s | load after |",
        "|---|---|---:|---:|---:|---:|",
        *rows,
        "",
        "How the CPU splits between PX4 and the bridge (CPU ms per simulated s; the bridge's "
        "process includes MAVSDK and the pilot in the grasp). The step's critical path alternates "
        "between the two, while PX4's other threads (its MAVLink link, the logger) run beside it "
        "on the second core, so the rate can exceed the last column, simulated s per CPU s of both:",
        "",
        "| run | bridge process ms/s | PX4 ms/s | PX4's share | sim s per CPU s |",
        "|---|---:|---:|---:|---:|",
        *splits,
        "",
        "PX4's CPU by thread in the hover (ms per simulated s): "
        + ", ".join(f"{name} {ms * 1e3:.1f}" for name, ms in sorted(
            PX4_THREADS.items(), key=lambda kv: -kv[1])[:12])
        + ". `sim_rcv`/`sim_send` are simulator_mavlink (our HIL messages in, its actuator "
          "outputs out), `wq:INS0` EKF2, `wq:rate_ctrl` the rate controller, `mavlink_if0` "
          "PX4's API link, the one MAVLink link a flight starts (px4_process.FLIGHT_LINKS; "
          "PX4's px4-rc.mavlink has four: GCS, API, payload, gimbal, each streaming telemetry "
          "on PX4's clock whether or not a client listens).",
        "",
        "When PX4 read each moving offboard setpoint (take-off ramp and plan, 50 Hz), on its own "
        "clock, against the step it was sent for (0 = read before that step's HIL_SENSOR; from "
        "the bridge's relay, which sees PX4 answer a PING sent after each setpoint):",
        "",
        "| run | lateness on PX4's clock |",
        "|---|---|",
        *lateness,
    ])
