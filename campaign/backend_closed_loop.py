"""The ``closed-loop`` backend: one run flown in-process by :class:`flatuav.hil.closed_loop.ClosedLoop`
(plant 1 kHz RK4, SM-PID or PID 50 Hz, no MAVLink): take-off, settle, the plan, hold; MCAP log out.
Frames: PX4 local NED about the plan's home (z = 0 on the ground), body FRD.
"""

from __future__ import annotations

import inspect
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from flatuav.errors import InputError

from .backend import RunOutcome, RunRequest
from .params import Parameter
from .sampling import run_vehicle_and_gains
from .spec import DEFAULT_HOVER_S

__all__ = ["TAKEOFF_NAV_STATE", "fly_run", "flight_setpoints", "why_not"]

CONTROL_RATE_HZ = 50.0
TAKEOFF_SPEED_FRACTION = 0.5  # the climb's peak speed, as a fraction of the plan's climb limit
AIRBORNE_M = 0.5          # above this height the vehicle has left the ground
GROUND_CONTACT_M = -0.02  # the centre this far below the ground: it hit the ground
MAX_TILT_DEG = 90.0       # beyond this the controller has lost the vehicle
#: PX4 nav_state of each phase (vehicle_status): AUTO_TAKEOFF, AUTO_LOITER, OFFBOARD.
TAKEOFF_NAV_STATE, SETTLE_NAV_STATE, PLAN_NAV_STATE = 17, 4, 14
MAV_SEVERITY_CRITICAL, MAV_SEVERITY_INFO = 2, 6


def _plant_takes_conditions() -> bool:
    from flatuav.hil.closed_loop import ClosedLoop

    return "conditions" in inspect.signature(ClosedLoop).parameters


def why_not(parameter: Parameter) -> str | None:
    """Why closed-loop cannot vary ``parameter`` in this build (None: it can).

    The sensor parameters need simulated sensors (PX4 HIL only). Every other
    :class:`~flatuav.hil.conditions.FlightConditions` field is varied once
    :class:`~flatuav.hil.closed_loop.ClosedLoop` takes ``conditions=`` (the plant models them);
    until then it is refused rather than ignored.
    """
    if parameter.target != "conditions":
        return None
    if parameter.name.startswith("sensors."):
        return "closed-loop flies without simulated sensors (the sensor parameters are PX4 HIL's)"
    if not _plant_takes_conditions():
        return (f"the closed-loop plant does not model {parameter.field} in this build "
                "(hil.closed_loop.ClosedLoop takes no FlightConditions yet); nothing is faked")
    return None


def _min_jerk(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity and acceleration shapes of a rest-to-rest minimum-jerk move over s in [0, 1]."""
    return (10 * s**3 - 15 * s**4 + 6 * s**5, 30 * s**2 - 60 * s**3 + 30 * s**4,
            60 * s - 180 * s**2 + 120 * s**3)


def flight_setpoints(plan, hold_s: float, hover_s: float = DEFAULT_HOVER_S
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """The whole flight's setpoints, one per control period (``hil.controllers.core.SP_*`` layout).

    Take-off: a minimum-jerk climb from the ground below the plan's first point (z = 0, the plan's
    home height) to that point, peaking at half the plan's climb limit; then ``hover_s`` of hover
    there (the pilot's wait before the manoeuvre: the SM-PID's integrators find the wind and the
    mass there); then the plan (its own 50 Hz samples); then ``hold_s`` holding its last point.

    Returns
    -------
    setpoints : (n, SETPOINT_SIZE)
    nav_state : (n,) PX4 nav_state of each period (take-off, loiter, offboard)
    gripper : (n,) 0 open, 1 closed (the plan's gripper column)
    plan_start_s : float
        Flight time at which the plan's t = 0 is flown.
    """
    from flatuav.hil.controllers.core import SETPOINT_SIZE, SP_ACC, SP_ARM, SP_POS, SP_VEL, SP_YAW
    from flatuav.hil.paper_sim import plan_setpoints

    dt = 1.0 / CONTROL_RATE_HZ
    plan_sp, start = plan_setpoints(plan.samples, 0.0, hold_s)
    climb_m = max(0.0, -float(start[2]))
    climb_limit = float(plan.task.limits.climb_rate_m_s) if plan.task and plan.task.limits else 2.0
    peak = TAKEOFF_SPEED_FRACTION * min(climb_limit, 4.0)
    takeoff_s = max(2.0, 1.875 * climb_m / peak)  # min-jerk peak speed = 1.875 h / T
    n_take = int(round(takeoff_s / dt))
    n_settle = int(round(hover_s / dt))
    pre = np.zeros((n_take + n_settle, SETPOINT_SIZE))
    s = np.arange(n_take) / n_take
    pos, vel, acc = _min_jerk(s)
    pre[:, SP_POS : SP_POS + 3] = start
    pre[:n_take, SP_POS + 2] = -climb_m * pos
    pre[:n_take, SP_VEL + 2] = -climb_m * vel / takeoff_s
    pre[:n_take, SP_ACC + 2] = -climb_m * acc / takeoff_s**2
    pre[:, SP_YAW] = plan_sp[0, SP_YAW]
    pre[:, SP_ARM] = plan_sp[0, SP_ARM]
    setpoints = np.vstack([pre, plan_sp])
    nav = np.concatenate([np.full(n_take, TAKEOFF_NAV_STATE), np.full(n_settle, SETTLE_NAV_STATE),
                          np.full(len(plan_sp), PLAN_NAV_STATE)])
    plan_t = np.asarray(plan.samples["t"], float)
    grip = np.asarray(plan.samples.get("gripper", np.zeros_like(plan_t)), float)
    tc = np.arange(len(plan_sp)) * dt
    gripper = np.concatenate([np.zeros(len(pre)), np.interp(np.minimum(tc, plan_t[-1]), plan_t, grip)])
    return setpoints, nav, (gripper >= 0.5).astype(float), len(pre) * dt


def fly_run(request: RunRequest) -> RunOutcome:
    """Fly one run on the closed loop (the backend contract, :mod:`flatuav.campaign.backend`).

    Status ``failed`` when the flight does not finish: the centre goes below the ground, the tilt
    passes 90 degrees, the state stops being finite, or the flight outlasts ``sim_timeout_s``;
    the message says which, when and where (these are also logged as the vehicle's
    ``log_message``). ``error`` (retryable) when the cancel flag stops it; ``error`` (not
    retryable) when an input file is bad.
    """
    started = time.perf_counter()
    try:
        with tempfile.TemporaryDirectory(prefix="flatuav-run-") as tmp:
            return _fly(request, Path(tmp), started)
    except InputError as exc:
        return RunOutcome("error", retryable=False, message=str(exc),
                          wall_s=time.perf_counter() - started)


def _fly(request: RunRequest, folder: Path, started: float) -> RunOutcome:
    from flatuav.hil.closed_loop import ClosedLoop, Setpoint
    from flatuav.hil.controllers.core import SP_ACC, SP_ARM, SP_ARM_RATE, SP_POS, SP_VEL, SP_YAW
    from flatuav.hil.paper_sim import SimRun
    from flatuav.hil.sim_log import write_run_mcap
    from flatuav.planning.plan_io import load_plan

    (folder / "plan.json").write_bytes(request.inputs["plan.json"])
    plan = load_plan(folder / "plan.json")
    vehicle, gains = run_vehicle_and_gains(request, plan, folder)
    controller = str(request.options.get("controller", "smpid"))
    hold_s = float(request.options.get("hold_s", 2.0))
    hover_s = float(request.options.get("hover_s", DEFAULT_HOVER_S))
    kwargs = {"conditions": request.conditions} if _plant_takes_conditions() else {}
    loop = ClosedLoop(vehicle, gains, controller, **kwargs)
    sp, nav, gripper, plan_start_s = flight_setpoints(plan, hold_s, hover_s)
    n = len(sp)
    dt = 1.0 / CONTROL_RATE_HZ
    loop.reset((float(sp[0, SP_POS]), float(sp[0, SP_POS + 1]), float(sp[0, SP_POS + 2])),
               float(sp[0, SP_YAW]), float(sp[0, SP_ARM]))
    states = np.empty((n + 1, len(loop.x)))
    states[0] = loop.x
    force = np.zeros((n, 4))
    torque = np.zeros(n)
    info = np.zeros((n, len(loop.info)))
    texts: list[tuple[float, int, str]] = [(0.0, MAV_SEVERITY_INFO, "closed-loop: take-off")]
    status, message, airborne = "ok", "", False
    max_steps = int(math.floor(request.sim_timeout_s / dt))
    flown = 0
    for k in range(n):
        if k >= max_steps:
            status = "failed"
            message = (f"timeout: the flight did not finish within {request.sim_timeout_s:g} s "
                       "simulated")
            break
        if k % 50 == 0 and request.cancel.is_set():
            return RunOutcome("error", retryable=True, message=f"stopped: {request.cancel.reason}",
                              sim_s=k * dt, wall_s=time.perf_counter() - started)
        row = sp[k]
        loop.step(Setpoint(row[SP_POS:SP_POS + 3], row[SP_VEL:SP_VEL + 3], row[SP_ACC:SP_ACC + 3],
                           float(row[SP_YAW]), float(row[SP_ARM]), float(gripper[k]),
                           float(row[SP_ARM_RATE])), dt)
        x = loop.x
        states[k + 1] = x
        force[k] = loop.hold[0:4]
        torque[k] = loop.hold[4]
        info[k] = loop.info
        flown = k + 1
        t = flown * dt
        height = -float(x[5])
        airborne = airborne or height > AIRBORNE_M
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, math.cos(x[0]) * math.cos(x[1])))))
        if not np.all(np.isfinite(x)):
            status, message = "failed", f"lost: the simulated state stopped being finite at t = {t:.2f} s"
        elif tilt > MAX_TILT_DEG:
            status, message = "failed", (f"lost control: tilt {tilt:.0f} deg at t = {t:.2f} s, "
                                         f"height {height:.2f} m")
        elif airborne and height < GROUND_CONTACT_M:
            status, message = "failed", (f"crashed: hit the ground at t = {t:.2f} s, N {x[3]:.2f} "
                                         f"E {x[4]:.2f} m (phase "
                                         f"{'plan' if nav[k] == PLAN_NAV_STATE else 'take-off'})")
        if status != "ok":
            break
        if k + 1 < n and nav[k + 1] != nav[k]:
            texts.append((t, MAV_SEVERITY_INFO, "closed-loop: hovering at the plan's first point"
                          if nav[k + 1] == SETTLE_NAV_STATE else "closed-loop: plan started"))
    if status == "failed":
        texts.append((flown * dt, MAV_SEVERITY_CRITICAL, message))
    else:
        texts.append((flown * dt, MAV_SEVERITY_INFO, "closed-loop: flight complete"))
    finite = np.all(np.isfinite(states[: flown + 1]), axis=1)
    m = flown if finite.all() else max(int(np.argmin(finite)), 1)  # log the finite states only
    run = SimRun(controller, np.arange(m + 1) * dt, states[: m + 1], sp[:m], force[:m], torque[:m],
                 info[:m], np.zeros((m, 7)))
    log = folder / "flight.mcap"
    write_run_mcap(log, run, loop.prm, {
        "backend": "closed-loop", "campaign": request.campaign, "run": str(request.run),
        "seed": str(request.seed), "plan_start_s": f"{plan_start_s:.3f}",
        "frames": "NED world about the plan's home (z = 0 on the ground), FRD body"},
        nav_state=nav, gripper=gripper, texts=texts)
    return RunOutcome(status, message=message, sim_s=flown * dt,
                      wall_s=time.perf_counter() - started,
                      metrics={"plan_start_s": plan_start_s},
                      files={"flight.mcap": log.read_bytes()}, log="flight.mcap")
