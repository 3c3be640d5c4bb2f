"""Real-time factor of the plant + controller (hil/) vs rotorpy's quadrotor, same run.

flatuav: the 20 s grasp manoeuvre (hil.paper_plan, the paper's control points) with the full
7-DOF quadrotor + arm model (RK4, 1 kHz) and the SM-PID controller (50 Hz), (a) as one compiled
batch run (hil.fast_loop.run_closed_loop, what paper-sim uses) and (b) through the interactive
``ClosedLoop.step`` API in 20 ms slices (what the built-in vehicle does); (c) the readable numpy
reference model (hil.model) for 1 s of hover under fixed inputs, for scale.
rotorpy 3.0.0: its ``Multirotor`` (hummingbird parameters) hovering under its ``SE3Control``,
stepped at 1 kHz (controller every step, as rotorpy's own simulate loop) for the same 20 s.
CPU time by ``time.process_time``, best of the repeats; real-time factor = simulated s / CPU s.
"""

from __future__ import annotations

import time

import numpy as np

DURATION_S = 20.0


def _cpu(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        best = min(best, time.process_time() - t0)
    return best


def flatuav_batch() -> float:
    """CPU s of the compiled 20 s grasp run (after a warm-up compile)."""
    from flatuav.hil import paper_sim as ps
    from flatuav.hil.paper_plan import paper_plan_samples

    sim = ps.PaperSim()
    sp, start = ps.plan_setpoints(paper_plan_samples(DURATION_S))
    sim.run("smpid", sp, position_ned_m=tuple(start))  # compile / load cache
    return _cpu(lambda: sim.run("smpid", sp, position_ned_m=tuple(start)), 5)


def flatuav_interactive() -> float:
    """CPU s of the same manoeuvre through ClosedLoop.step in 20 ms slices."""
    from flatuav.hil import paper_sim as ps
    from flatuav.hil.closed_loop import ClosedLoop, Setpoint
    from flatuav.hil.paper_plan import paper_plan_samples

    sp, start = ps.plan_setpoints(paper_plan_samples(DURATION_S))
    setpoints = [
        Setpoint(position_ned_m=row[0:3], velocity_ned_m_s=row[3:6], acceleration_ned_m_s2=row[6:9],
                 yaw_rad=row[9], arm_angle_rad=row[10], arm_rate_rad_s=row[11])
        for row in sp
    ]  # fmt: skip
    loop = ClosedLoop()

    def run() -> None:
        loop.reset(tuple(start))
        for s in setpoints:
            loop.step(s, 0.02)

    run()
    return _cpu(run, 3)


def reference_numpy(seconds: float = 1.0) -> float:
    """CPU s per simulated second of the numpy reference model (fixed inputs)."""
    from flatuav.hil import model as ref
    from flatuav.planning.vehicle import load_vehicle

    mp = ref.ModelParams.from_vehicle(load_vehicle())
    cmd = np.full(4, mp.total_mass * mp.g / 4)

    def run() -> None:
        x = ref.hover_state(mp)
        for _ in range(int(seconds * 1000)):
            x = ref.rk4_step(x, cmd, 0.0, 1e-3, mp)

    return _cpu(run, 1) / seconds


def rotorpy_hover() -> float | None:
    """CPU s of rotorpy's 20 s hover at 1 kHz, or None when rotorpy is not installed."""
    try:
        from rotorpy.controllers.quadrotor_control import SE3Control
        from rotorpy.vehicles.hummingbird_params import quad_params
        from rotorpy.vehicles.multirotor import Multirotor
    except ImportError:
        return None
    vehicle = Multirotor(quad_params)
    controller = SE3Control(quad_params)
    flat = {"x": np.zeros(3), "x_dot": np.zeros(3), "x_ddot": np.zeros(3), "x_dddot": np.zeros(3),
            "x_ddddot": np.zeros(3), "yaw": 0.0, "yaw_dot": 0.0, "yaw_ddot": 0.0}  # fmt: skip

    def run() -> None:
        state = dict(vehicle.initial_state)
        dt = 1e-3
        for k in range(int(DURATION_S / dt)):
            control = controller.update(k * dt, state, flat)
            state = vehicle.step(state, control, dt)

    return _cpu(run, 1)


def run() -> str:
    """Markdown section: CPU time and real-time factor per simulator."""
    batch = flatuav_batch()
    interactive = flatuav_interactive()
    ref_per_s = reference_numpy()
    rotorpy_cpu = rotorpy_hover()
    rows = [
        ("flatuav, compiled batch (paper-sim)", "20 s grasp, 7-DOF + arm, SM-PID", batch),
        ("flatuav, ClosedLoop.step in 20 ms slices", "20 s grasp, 7-DOF + arm, SM-PID", interactive),
        ("flatuav, numpy reference model (hil.model)", "1 s hover, fixed inputs, x20", ref_per_s * DURATION_S),
    ]
    if rotorpy_cpu is not None:
        rows.append(("rotorpy 3.0.0 Multirotor + SE3Control", "20 s hover, 6-DOF quadrotor", rotorpy_cpu))
    lines = [
        "Plant + controller at 1 kHz physics, 20 s simulated, one core (`time.process_time`, best of repeats).",
        "Target (issue 3): the 20 s grasp in <= 0.2 s CPU, i.e. >= 100x real time.",
        "",
        "| simulator | run | CPU s for 20 s | real-time factor |",
        "|---|---|---:|---:|",
    ]
    for name, what, cpu in rows:
        lines.append(f"| {name} | {what} | {cpu:.3f} | {DURATION_S / cpu:,.1f}x |")
    if rotorpy_cpu is None:
        lines.append("\nrotorpy is not installed (`pip install rotorpy==3.0.0`, the bench extra): not measured.")
    return "\n".join(lines)


if __name__ == "__main__":
    print(run())
