"""Real-time factor of the built-in vehicle's grasp flight through MAVSDK on its lockstep clock.

1. ``flatuav.campaign.builtin_flight.fly_builtin`` with the shipped paper grasp (``examples/paper_grasp.toml``),
   offboard (take-off, the 7.7 s plan streamed at 50 Hz, hold, land) and as a mission: the uploader
   drives the vehicle's clock, the vehicle records its MCAP log. Rate = the flight's simulated s
   (arm to landed, the vehicle's clock) / its wall s; also the whole call (vehicle start, MAVSDK
   connect, health, parameters, flight, stop). Median (and best: the least disturbed by the
   machine's other jobs) of ``REPEATS``, after one warm-up flight.
   Where the CPU went: per thread of this process (``/proc/self/task``) over one flight.
2. The same vehicle with no client, ``lockstep`` running free for 30 s simulated (on the ground):
   the vehicle's own cost, without MAVSDK and the uploader.
3. The reference, measured in the same run: PX4 SIH (10040), PX4's own simulator, which a user
   would otherwise fly this grasp on through MAVSDK; it is paced by the wall clock (1.00 is its
   ceiling), measured as in ``bench_px4`` (ATTITUDE.time_boot_ms against the wall clock, 20 s).

Target (issue 20): the grasp flight >= 30x real time on an idle 2-core machine. The load average
is recorded at the start and the end: on a loaded machine every wake-up of the four threads a
lockstep step passes through waits for a core, so the rate there is a floor, not the figure.

Run: ``.venv/bin/python -m benchmarks.run --only builtin --write BENCHMARKS.md``.
"""

from __future__ import annotations

import os
import socket
import statistics
import tempfile
import threading
import time
from pathlib import Path

REPEATS = 7
FREE_RUN_S = 30.0
TARGET = 30.0


def _thread_cpu() -> dict[int, float]:
    """CPU s (user + system) of each thread of this process."""
    out = {}
    tick = os.sysconf("SC_CLK_TCK")
    for tid in os.listdir("/proc/self/task"):
        try:
            fields = Path(f"/proc/self/task/{tid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        out[int(tid)] = (int(fields[11]) + int(fields[12])) / tick
    return out


def _flights(mode: str, plan, folder: Path) -> dict[str, object]:
    from flatuav.campaign.builtin_flight import fly_builtin
    from flatuav.hil.vehicle import core

    fly_builtin(plan, folder / "warm.mcap", mode=mode)
    flight_rates, call_rates, cpu, sim = [], [], [], 0.0
    for k in range(REPEATS):
        cpu0 = time.process_time()
        flight = fly_builtin(plan, folder / f"{mode}{k}.mcap", mode=mode)
        if not flight.ok:
            raise RuntimeError(f"{mode} flight failed: {flight.outcome}")
        cpu.append(time.process_time() - cpu0)
        report = flight.report
        sim = report.flight_vehicle_s
        flight_rates.append(report.flight_vehicle_s / report.flight_s)
        call_rates.append(flight.rate)
    # one more flight, to see which thread spent the CPU
    vehicle_tids: list[int] = []
    start = core.BuiltinVehicle.start

    def spy(self):
        started = start(self)
        vehicle_tids.append(self._thread.native_id)
        return started

    core.BuiltinVehicle.start = spy
    samples: dict[int, float] = {}
    done = threading.Event()

    def sample() -> None:  # a thread's counters vanish with it: keep its last reading
        while not done.is_set():
            samples.update(_thread_cpu())
            time.sleep(0.02)

    before = _thread_cpu()
    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    try:
        fly_builtin(plan, folder / f"{mode}-threads.mcap", mode=mode)
    finally:
        done.set()
        sampler.join()
        core.BuiltinVehicle.start = start
    main = threading.main_thread().native_id
    spent = {tid: c - before.get(tid, 0.0) for tid, c in samples.items()}
    split = {"vehicle thread": sum(spent.get(t, 0.0) for t in vehicle_tids),
             "uploader (main thread)": spent.get(main, 0.0),
             "MAVSDK's threads": sum(c for t, c in spent.items()
                                     if t not in vehicle_tids and t != main and t != sampler.native_id)}
    return {"sim_s": sim, "flight_rate": statistics.median(flight_rates), "best_rate": max(flight_rates),
            "call_rate": statistics.median(call_rates), "cpu_s": statistics.median(cpu),
            "rates": flight_rates, "split": split}


def _step_costs(folder: Path) -> dict[str, float]:
    """CPU µs of one control step of the vehicle climbing in a takeoff (recording, one link), best
    of 3 x 1000 steps, and what leaving out each part saves: the profile in four numbers."""
    from flatuav.hil.vehicle import BuiltinVehicle, VehicleConfig, core
    from flatuav.hil.vehicle.px4_modes import FlightMode

    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # where the telemetry goes (unread)
    sink.bind(("127.0.0.1", 0))

    def cost(leave_out: str | None) -> float:
        best = float("inf")
        for k in range(3):
            vehicle = BuiltinVehicle(VehicleConfig(api_local_port=0, api_remote=sink.getsockname(),
                                                   gcs_local_port=None, lockstep=True,
                                                   record=folder / f"step{k}.mcap"))
            try:
                vehicle.commander.arm()
                vehicle.switch_mode(FlightMode.AUTO_TAKEOFF)
                for _ in range(50):
                    vehicle.tick()
                if leave_out == "telemetry":
                    vehicle.endpoint.send_telemetry = lambda: None
                elif leave_out == "plant":
                    state = vehicle.plant.state
                    vehicle.plant.step = lambda _sp, _dt, state=state: state
                elif leave_out == "recording":
                    core.record_tick, saved = (lambda _rec, _vehicle: None), core.record_tick
                cpu0 = time.process_time()
                for _ in range(1000):
                    vehicle.tick()
                best = min(best, (time.process_time() - cpu0) * 1e3)
                if leave_out == "recording":
                    core.record_tick = saved
            finally:
                vehicle.close()
        return best

    try:
        total = cost(None)
        return {"step": total, **{part: total - cost(part) for part in ("plant", "telemetry", "recording")}}
    finally:
        sink.close()


def _free_run(folder: Path) -> float:
    from flatuav.hil.vehicle import BuiltinVehicle, VehicleConfig

    config = VehicleConfig(api_local_port=0, api_remote=None, gcs_local_port=None, lockstep=True,
                           duration_s=FREE_RUN_S, record=folder / "free.mcap")
    vehicle = BuiltinVehicle(config)
    wall0 = time.perf_counter()
    vehicle.run()
    return FREE_RUN_S / (time.perf_counter() - wall0)


def run() -> str:
    from flatuav.examples import example_path
    from flatuav.planning.planner import plan_file

    plan = plan_file(example_path("paper_grasp")).plan
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="flatuav-bench-builtin-") as tmp:
        folder = Path(tmp)
        results = {mode: _flights(mode, plan, folder) for mode in ("offboard", "mission")}
        free = _free_run(folder)
        steps = _step_costs(folder)
    sih = None
    try:
        from benchmarks.bench_px4 import PX4_BUILD, sih_rate

        if PX4_BUILD.exists():
            sih = sih_rate()
    except Exception as exc:  # no PX4 here: say so in the table
        sih = exc
    load1 = os.getloadavg()[0]
    rows = []
    for mode, r in results.items():
        what = ("take-off, plan streamed at 50 Hz, hold, land" if mode == "offboard"
                else "mission upload, take-off, 14 items, land")
        rows.append(f"| built-in vehicle, lockstep, through MAVSDK ({mode}) | {what} | {r['sim_s']:.1f} | "
                    f"**{r['flight_rate']:.1f}x** (best {r['best_rate']:.1f}x) | {r['call_rate']:.1f}x | "
                    f"{r['cpu_s']:.2f} |")
    rows.append(f"| built-in vehicle, lockstep, no client | {FREE_RUN_S:g} s on the ground, recording | "
                f"{FREE_RUN_S:.1f} | {free:.1f}x | | |")
    if isinstance(sih, tuple):
        rows.append(f"| PX4 SIH (10040), PX4's own simulator (reference) | idle, ATTITUDE.time_boot_ms vs "
                    f"wall clock | {sih[1]:.1f} | {sih[0]:.2f}x | | |")
    else:
        rows.append(f"| PX4 SIH (reference) | not measured: {sih or 'no PX4 build'} | | | | |")
    offboard = results["offboard"]
    split = ", ".join(f"{name} {cpu:.2f} s" for name, cpu in offboard["split"].items())
    met = all(r["flight_rate"] >= TARGET for r in results.values())
    cpu_rate = min(r["sim_s"] / r["cpu_s"] for r in results.values())
    return "\n".join([
        "The paper grasp (`examples/paper_grasp.toml`) flown on the built-in vehicle through MAVSDK "
        "(`flatuav.campaign.builtin_flight.fly_builtin`) on the vehicle's lockstep clock, which the uploader "
        "drives (docs/concepts/simulated-clock.md); 1 kHz physics, 50 Hz control, telemetry and MCAP "
        f"recording. Median (best) of {REPEATS} flights after a warm-up; 2 shared cores, load average "
        f"{load0:.1f} at the start, {load1:.1f} at the end.",
        "",
        "| simulator | run | simulated s | flight: sim s / wall s | whole call (start, connect, "
        "flight, stop) | CPU s of the call |",
        "|---|---|---:|---:|---:|---:|",
        *rows,
        "",
        f"- Target (issue 20): the grasp flight >= {TARGET:g}x real time on an idle 2-core machine: "
        f"**{'met' if met else 'not met'}** here (offboard {offboard['flight_rate']:.1f}x, "
        f"mission {results['mission']['flight_rate']:.1f}x"
        + ("" if load0 < 1.5 and load1 < 1.5 else f"; measured under a load average of "
           f"{max(load0, load1):.1f}, not idle") + ").",
        f"- Offboard rates of the {REPEATS} flights: "
        + ", ".join(f"{x:.1f}x" for x in offboard["rates"]) + "; on CPU time, the whole call "
        f"simulates at least {cpu_rate:.0f}x real time (simulated s / CPU s of all its threads).",
        f"- CPU of one offboard flight by thread: {split}.",
        f"- One control step (20 ms simulated, climbing, recording) costs {steps['step']:.0f} µs of CPU; "
        f"leaving out the plant and controller saves {steps['plant']:.0f} µs, the MAVLink telemetry "
        f"{steps['telemetry']:.0f} µs, the MCAP recording {steps['recording']:.0f} µs (each measured "
        f"alone); the vehicle alone could step at {20e3 / steps['step']:.0f}x real time on one core.",
        "- The flights are the same on any load (tests/firmware/test_upload_lockstep.py checks "
        "bit-identical logs with six busy loops beside): only the wall time changes.",
    ])


if __name__ == "__main__":
    print(run())
