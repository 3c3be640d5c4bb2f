"""The planner: task spec -> geometry -> timing -> certification -> flatness -> :class:`Plan`.
Frame: PX4 local NED (m) about the task's home; time s from the start of the manoeuvre.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flatuav.errors import InputError
from flatuav.geodesy import Home
from flatuav.validate import grid_points

from . import timing as timing_mod
from .bspline import BSplineCurve
from .certify import certify_dynamics, certify_timing
from .constraints import ConstraintCheck, constraint_entry, worst_sample_entry
from .flatness import flatness_map
from .limits import Limits
from .optimize import optimize_path, single_blas_thread
from .paper_path import GripMiss, closest_parameter, curve_from_polygon, grip_miss
from .plan_io import Plan, PlanLimits, PlanTiming, Task
from .profile import FLAT_OUTPUT_COLUMNS, flat_output_curve
from .spec import TaskSpec, check_consistency, clearance_m, load_task
from .timing import Timing
from .vehicle import VehicleParams, load_vehicle

CERTIFY_RATE_HZ = 1000.0


@dataclass
class PlanResult:
    """Everything the planner made (the :class:`Plan` plus what the CLI reports).

    Attributes
    ----------
    plan:
        The PLAN.json content.
    spec, vehicle, limits:
        Inputs (limits as used: the vehicle's arm rate fills an unset arm-rate bound).
    curve:
        Flat-output B-spline (x, y, z, yaw, arm_angle) over u in [0, 1].
    paper_curve:
        The clamped cubic through the spec's own control polygon (mode "paper": the same as
        ``curve``'s position), or ``None`` without control points.
    paper_grip_miss, grip_miss:
        Closest approach to the grip point of the paper's curve and of ours.
    timing, uniform:
        Time-optimal timing and the paper's uniform scaling of ``curve``.
    grip_time_s:
        When the vehicle is at the grip point (the gripper closes), s.
    stage_times_s:
        Wall time of each stage, s.
    """

    plan: Plan
    spec: TaskSpec
    vehicle: VehicleParams
    limits: Limits
    curve: BSplineCurve
    paper_curve: BSplineCurve | None
    paper_grip_miss: GripMiss | None
    grip_miss: GripMiss
    timing: Timing
    uniform: Timing
    grip_time_s: float
    stage_times_s: dict[str, float] = field(default_factory=dict)
    optimizer: dict[str, Any] = field(default_factory=dict)


def effective_limits(spec: TaskSpec, vehicle: VehicleParams) -> Limits:
    """The task's limits, with the vehicle's arm rate as the arm-rate bound when none is given."""
    limits = spec.limits
    if limits.arm_rate_rad_s is None:
        limits = dataclasses.replace(limits, arm_rate_rad_s=vehicle.arm_max_rate_rad_s)
    elif limits.arm_rate_rad_s > vehicle.arm_max_rate_rad_s:
        raise InputError(
            f"{spec.source}: [limits].arm_rate_rad_s = {limits.arm_rate_rad_s:g} exceeds the "
            f"vehicle's arm rate {vehicle.arm_max_rate_rad_s:g} rad/s ([arm].max_rate_rad_s)"
        )
    return limits


def _check_arm_profile(spec: TaskSpec, vehicle: VehicleParams) -> None:
    lo, hi = vehicle.arm_min_angle_rad, vehicle.arm_max_angle_rad
    for name, value in (
        ("arm_stowed_deg", spec.profile.arm_stowed_rad),
        ("arm_grip_deg", spec.profile.arm_grip_rad),
    ):
        if not lo - 1e-9 <= value <= hi + 1e-9:
            raise InputError(
                f"{spec.source}: [profile].{name} = {math.degrees(value):g} is outside the vehicle's "
                f"arm range {math.degrees(lo):g}..{math.degrees(hi):g} deg: the grip cannot be reached"
            )


def geometry(
    spec: TaskSpec, clearance: float, limits: Limits | None = None
) -> tuple[BSplineCurve, float, dict[str, Any]]:
    """Position curve, grip parameter and optimiser info for the task's mode (``limits`` are
    needed for objective "time")."""
    if spec.mode == "paper":
        knots = None if spec.path.knots is None else np.asarray(spec.path.knots)
        curve = curve_from_polygon(spec.control_polygon_ned_m(), spec.path.degree, knots)
        miss = grip_miss(curve, np.asarray(spec.grip_ned_m))
        if miss.distance_m > spec.planning_tolerance_m:
            which = ("grip_planning_tolerance_m" if spec.grip_planning_tolerance_m is not None
                     else "grip_tolerance_m")
            raise InputError(
                f"{spec.source}: [task].grip is {miss.distance_m:.3f} m from the fixed path of mode "
                f"'paper' ({which} {spec.planning_tolerance_m:g} m); move the control points or "
                "use mode 'optimize'"
            )
        for i, w in enumerate(spec.waypoints):
            _, dist = closest_parameter(curve, np.asarray(w.position_ned_m))
            if dist > w.tolerance_m:
                raise InputError(
                    f"{spec.source}: [waypoints[{i}]] is {dist:.3f} m from the fixed path of mode "
                    f"'paper' (tolerance {w.tolerance_m:g} m)"
                )
        return curve, miss.u, {"mode": "paper"}
    if spec.path.objective == "time":
        return _fastest_smoothing(spec, clearance, limits)
    res = optimize_path(spec, clearance)
    info = {
        "mode": "optimize",
        "objective": "length",
        "smoothing": spec.path.smoothing,
        "solver": "scipy SLSQP",
        "iterations": res.iterations,
        "rounds": res.rounds,
        "solve_time_s": res.solve_time_s,
        "length_m": res.length_m,
    }
    return res.curve, res.u_grip, info


#: Smoothing weights tried by objective "time" (log grid).
TIME_OBJECTIVE_SMOOTHING = (0.3, 1.0, 3.0, 10.0, 30.0)


def _fastest_smoothing(
    spec: TaskSpec, clearance: float, limits: Limits
) -> tuple[BSplineCurve, float, dict[str, Any]]:
    """Objective "time": solve the path NLP for each smoothing weight of
    :data:`TIME_OBJECTIVE_SMOOTHING` and keep the path whose time-optimal timing (coarse grid of
    300 points) is shortest. A 1-D search over the one knob that trades length for roundness,
    using the real timing rather than a proxy of it."""
    t0 = time.perf_counter()
    best = None
    tried = []
    last_error: InputError | None = None
    iterations = 0
    for weight in TIME_OBJECTIVE_SMOOTHING:
        trial = dataclasses.replace(spec, path=dataclasses.replace(spec.path, smoothing=weight))
        try:
            res = optimize_path(trial, clearance)
            flat = flat_output_curve(res.curve, spec.profile, res.u_grip)
            with np.errstate(over="ignore"):
                duration = timing_mod.time_optimal(flat, limits, n_grid=300).duration_s
        except InputError as exc:
            last_error = exc
            continue
        iterations += res.iterations
        tried.append((weight, duration))
        if best is None or duration < best[1]:
            best = (weight, duration, res)
    if best is None:
        assert last_error is not None
        raise last_error
    weight, _, res = best
    info = {
        "mode": "optimize",
        "objective": "time",
        "smoothing": weight,
        "smoothing_tried": [{"smoothing": w, "duration_s": d} for w, d in tried],
        "solver": "scipy SLSQP + time-optimal timing per smoothing weight",
        "iterations": iterations,
        "rounds": res.rounds,
        "solve_time_s": time.perf_counter() - t0,
        "length_m": res.length_m,
    }
    return res.curve, res.u_grip, info


def geometric_checks(
    spec: TaskSpec,
    curve: BSplineCurve,
    clearance: float,
    timing: Any,
    rate_hz: float,
    vehicle: VehicleParams | None = None,
) -> dict[str, ConstraintCheck]:
    """Grip/waypoint distances and the floor on a ``rate_hz`` time grid (eq. 18 clearance is
    certified by :func:`flatuav.planning.certify.certify_timing`).

    Entries follow :mod:`flatuav.planning.certify`'s schema: ``kind`` upper/lower, ``max`` the worst
    value, ``limit``, ``margin`` (positive = holds), ``where`` (time, s), ``holds``, ``method``,
    ``units``.
    """
    n = grid_points(timing.duration_s, rate_hz, "geometric check")
    t = np.linspace(0.0, timing.duration_s, max(n - 1, 1000) + 1)
    u = timing.u(t)
    pts = curve.evaluate(u)[:, :3]
    method = f"dense grid, {len(t)} samples ({len(t) / max(timing.duration_s, 1e-9):.0f} Hz)"
    out: dict[str, ConstraintCheck] = {}
    targets = [("grip_distance", spec.grip_ned_m, spec.planning_tolerance_m)]
    targets += [
        (f"waypoint_{i}_distance", w.position_ned_m, w.tolerance_m)
        for i, w in enumerate(spec.waypoints)
    ]
    for name, point, tol in targets:
        u_best, dist = closest_parameter(curve, np.asarray(point))
        where = float(np.interp(u_best, u, t))
        out[name] = constraint_entry(
            "upper", tol, dist, where, "m", "closest point on the curve (Newton)"
        )
    if spec.min_height_m is not None:
        out["min_height"] = worst_sample_entry(
            "lower", spec.min_height_m, -pts[:, 2], t, "m", method
        )
    if vehicle is not None and curve.dim >= 5:
        alpha = curve.evaluate(u)[:, 4]
        out["arm_angle_max"] = worst_sample_entry(
            "upper", vehicle.arm_max_angle_rad, alpha, t, "rad", method
        )
        out["arm_angle_min"] = worst_sample_entry(
            "lower", vehicle.arm_min_angle_rad, alpha, t, "rad", method
        )
    return out


def _time_at_parameter(timing: Any, u: float) -> float:
    """Time at which the timing reaches path parameter ``u`` (monotone), s."""
    t = np.linspace(0.0, timing.duration_s, 20001)
    uu = timing.u(t)
    return float(np.interp(u, uu, t))


def plan_task(
    spec: TaskSpec,
    vehicle: VehicleParams | None = None,
    on_stage: Callable[[str], None] | None = None,
) -> PlanResult:
    """Plan a parsed task (BLAS single-threaded: see :func:`flatuav.planning.optimize.single_blas_thread`).

    ``on_stage(name)`` is called as each stage starts (``geometry``, ``timing``, ``sampling``,
    ``certification``, ``flatness``), e.g. to advance a progress bar.

    Raises
    ------
    flatuav.errors.InputError
        Unreachable grip point, bounds that cannot all hold, a bad vehicle file, ...

    Notes
    -----
    Frame: PX4 local NED (x north, y east, z down, m) with origin at the task's home; time in s from
    the start of the manoeuvre. Stages:

    1. geometry (:mod:`flatuav.planning.paper_path` for mode "paper", :mod:`flatuav.planning.optimize` for mode
       "optimize") gives the position B-spline; :mod:`flatuav.planning.profile` adds yaw and arm angle
       (flat outputs of eq. 14);
    2. timing (:mod:`flatuav.planning.timing`): time-optimal (TOPP, rest to rest) and, for comparison, the
       paper's uniform scaling;
    3. samples at the output rate (50 Hz, the paper's 0.02 s control period) with the gripper command
       (0 open, 1 closed from the grip time on);
    4. certification (:mod:`flatuav.planning.certify`) of every kinematic bound and eq. 18 clearance on a
       1 kHz grid and on the B-spline derivative control points, plus this module's checks (grip
       point, waypoints, floor, arm range) on the same grid;
    5. flatness map (:mod:`flatuav.planning.flatness`): thrust, attitude, body rates, rotor forces F1..F4 at
       the plan samples (their feasibility joins the constraints) and, as ``task.dynamics_1khz``, the
       same feasibility at 1 kHz (a bang-bang timing fails it for a few ms at each acceleration
       switch; a jerk bound fixes that).
    """
    with single_blas_thread():
        return _plan_task(spec, vehicle, on_stage)


def _plan_task(
    spec: TaskSpec, vehicle: VehicleParams | None, on_stage: Callable[[str], None] | None
) -> PlanResult:
    stage: dict[str, float] = {}
    notify = on_stage or (lambda _name: None)
    t0 = time.perf_counter()
    vehicle = load_vehicle(spec.vehicle_path) if vehicle is None else vehicle
    clearance = clearance_m(spec, vehicle.arm_length_m)
    check_consistency(spec, vehicle.arm_length_m)
    _check_arm_profile(spec, vehicle)
    limits = effective_limits(spec, vehicle)
    stage["inputs"] = time.perf_counter() - t0

    notify("geometry")
    t1 = time.perf_counter()
    position, u_grip, opt_info = geometry(spec, clearance, limits)
    curve = flat_output_curve(position, spec.profile, u_grip)
    paper = None
    paper_miss = None
    if spec.path.control_points_ned_m:
        paper = curve_from_polygon(spec.control_polygon_ned_m(), spec.path.degree)
        paper_miss = grip_miss(paper, np.asarray(spec.grip_ned_m))
    stage["geometry"] = time.perf_counter() - t1

    notify("timing")
    t2 = time.perf_counter()
    try:
        with np.errstate(over="ignore"):  # inf bounds where the path's tangent vanishes are fine
            timing = timing_mod.time_optimal(curve, limits)
            uniform = timing_mod.uniform_scaling(curve, limits)
    except InputError as exc:
        hint = ""
        if spec.mode == "optimize" and spec.path.rest_derivatives > 0:
            hint = (
                f" ([path].rest_derivatives = {spec.path.rest_derivatives} stops the path's tangent "
                "at the ends; the time-optimal timing already starts and ends at rest, use 0)"
            )
        raise InputError(f"{spec.source}: timing failed: {exc}{hint}") from None
    paper_timing = None
    if paper is not None:
        paper_flat = flat_output_curve(paper, spec.profile, paper_miss.u)
        with np.errstate(over="ignore"):
            paper_topp = timing_mod.time_optimal(paper_flat, limits)
        paper_timing = {
            "duration_s": paper_topp.duration_s,
            "uniform_scaling_duration_s": timing_mod.uniform_scaling(paper_flat, limits).duration_s,
        }
    stage["timing"] = time.perf_counter() - t2

    notify("sampling")
    t3 = time.perf_counter()
    samples = timing_mod.sample_columns(curve, timing, spec.output_rate_hz)
    grip_time = _time_at_parameter(timing, u_grip)
    samples["gripper"] = (samples["t"] >= grip_time - 1e-9).astype(float)
    stage["sampling"] = time.perf_counter() - t3

    notify("certification")
    t4 = time.perf_counter()
    constraints = certify_timing(
        curve,
        timing,
        limits,
        rate_hz=CERTIFY_RATE_HZ,
        obstacles=spec.obstacles,
        clearance_m=clearance,
    )
    constraints.update(geometric_checks(spec, curve, clearance, timing, CERTIFY_RATE_HZ, vehicle))
    # The flatness map at 1 kHz: a bang-bang (plain time-optimal) timing switches its acceleration
    # instantly, i.e. asks for an instant change of attitude; at 1 kHz that shows as rotor forces
    # outside [0, F_max] for a few ms. Reported in task.dynamics_1khz; the plan's constraints
    # carry the flatness map at the plan's own samples (what the vehicle is commanded).
    dynamics_1khz = certify_dynamics(curve, timing, vehicle, rate_hz=CERTIFY_RATE_HZ)
    stage["certification"] = time.perf_counter() - t4

    notify("flatness")
    t5 = time.perf_counter()
    flat = flatness_map(
        np.column_stack([samples["ax"], samples["ay"], samples["az"]]),
        np.column_stack([samples["jx"], samples["jy"], samples["jz"]]),
        samples["yaw"],
        samples["yaw_rate"],
        vehicle,
        t_s=samples["t"],
        arm_angle_rad=samples["arm_angle"],
    )
    samples.update(flat.columns())
    constraints.update(flat.summary())
    stage["flatness"] = time.perf_counter() - t5

    miss = grip_miss(curve, np.asarray(spec.grip_ned_m))
    task = Task(
        name=spec.name,
        mode=spec.mode,
        start_ned_m=np.array(spec.start_ned_m, dtype=float),
        grip_point_ned_m=np.array(spec.grip_ned_m, dtype=float),
        grip_tolerance_m=spec.grip_tolerance_m,
        grip_planning_tolerance_m=spec.planning_tolerance_m,
        end_ned_m=np.array(spec.end_ned_m, dtype=float),
        waypoints_ned_m=np.array([w.position_ned_m for w in spec.waypoints], float).reshape(-1, 3),
        waypoint_tolerances_m=tuple(w.tolerance_m for w in spec.waypoints),
        obstacles=spec.obstacles,
        clearance_margin_m=spec.clearance_margin_m,
        home=Home(**spec.home),
        limits=PlanLimits.from_limits(limits),
        grip_time_s=grip_time,
        clearance_m=clearance,
        timing=PlanTiming(
            method=timing.method,
            duration_s=timing.duration_s,
            uniform_scaling_duration_s=uniform.duration_s,
            paper_curve_duration_s=None if paper_timing is None else paper_timing["duration_s"],
            paper_curve_uniform_scaling_duration_s=(
                None if paper_timing is None else paper_timing["uniform_scaling_duration_s"]
            ),
        ),
        grip_miss_m=miss.distance_m,
        dynamics_1khz=dynamics_1khz,
        paper_grip_miss_m=None if paper_miss is None else paper_miss.distance_m,
        planner=opt_info,
    )
    spline = {
        "columns": list(FLAT_OUTPUT_COLUMNS),
        "u_grip": u_grip,
        "parameter_domain": list(curve.domain),
        **curve.to_dict(),
        "paper": None if paper is None else {**paper.to_dict(), "columns": ["x", "y", "z"]},
    }
    plan = Plan(
        samples=samples,
        rate_hz=spec.output_rate_hz,
        frame="NED",
        constraints=constraints,
        spline=spline,
        vehicle=vehicle,
        task=task,
    )
    stage["total"] = time.perf_counter() - t0
    return PlanResult(
        plan=plan,
        spec=spec,
        vehicle=vehicle,
        limits=limits,
        curve=curve,
        paper_curve=paper,
        paper_grip_miss=paper_miss,
        grip_miss=miss,
        timing=timing,
        uniform=uniform,
        grip_time_s=grip_time,
        stage_times_s=stage,
        optimizer=opt_info,
    )


def plan_file(path: str | Path, on_stage: Callable[[str], None] | None = None) -> PlanResult:
    """Read a task TOML and plan it."""
    return plan_task(load_task(path), on_stage=on_stage)
