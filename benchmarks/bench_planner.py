"""Planner timing benchmark: flatuav's TOPP vs toppra 0.6.10 vs python-control 0.10.2 flatsys.

Paths (PX4 local NED, the paper's x-height plane, y = 0):

* ``example``: the flat-output curve ``flatuav plan examples/paper_grasp.toml`` makes (optimised to
  pass the grip point within 5 cm; x, y, z, yaw, arm angle);
* ``paper curve``: the clamped cubic through the paper's fixed control points (section 3.2).

Bounds: the example's ``[limits]`` (speed 4 m/s, climb 10 m/s, descent 4 m/s, |a| 5 m/s^2, plus
the vehicle's arm rate 3 rad/s on the example) without its jerk bound, which toppra cannot take. How they are given to toppra (its constraints are
linear in ``(u_ddot, u_dot^2)``):

* speed ``|v| <= V``: exact, as the linear second-order row ``|q'|^2 u_dot^2 <= V^2``;
* climb / descent: exact, as the joint-velocity box ``-climb <= vz <= descent`` (arm rate and yaw
  rate as boxes on their own coordinates);
* ``|a| <= A``: the paths are planar (y = 0) so ``|a| = |(ax, az)|``; toppra gets the circumscribed
  64-gon ``n_k . (ax, az) <= A`` (allows up to ``A / cos(pi/64) = 1.0012 A``, so toppra's optimum
  can only be at most that much *faster* than the exact norm). A second toppra row uses the
  inscribed per-axis box ``|ax|, |az| <= A / sqrt 2`` (what a box-only tool guarantees).

toppra runs on the same grid as ours (1000 points + the knots) with its "interpolation"
discretisation and the constant-acceleration parametriser. python-control's
``flatsys.point_to_point`` cannot follow a given path: it plans its own rest-to-rest legs
start -> grip -> end (stopping at the grip) on a ``BSplineFamily``, with the exact norm bounds as
``NonlinearConstraint`` at its 16 collocation times per leg; its duration is the smallest leg time
(5 bisection steps) for which the solver succeeds. Every timing is checked on a 1 ms grid.
"""

from __future__ import annotations

import dataclasses
import math
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from flatuav.planning.certify import certify_timing
from flatuav.planning.limits import Limits
from flatuav.planning.timing import fast_evaluator, time_optimal, uniform_scaling

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "paper_grasp.toml"
N_GRID = 1000
REPEATS = 7
CONTROL_TIMEPTS = 16  # python-control collocation times per leg (its constraints hold there)
CONTROL_BISECTIONS = 5


def _median_time(fn: Callable[[], Any], repeats: int = REPEATS) -> tuple[float, Any]:
    fn()  # warm-up (numba cache load, imports)
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def _check_dense(
    vel: np.ndarray, acc: np.ndarray, limits: Limits, extra: dict[int, float]
) -> tuple[bool, str]:
    """Worst ratios to the bounds on a 1 ms grid; returns (all hold, text)."""
    ratios = {
        "speed": np.linalg.norm(vel[:, :3], axis=1).max() / limits.speed_m_s,
        "climb": max(-vel[:, 2].min(), 0.0) / limits.climb_rate_m_s,
        "descent": max(vel[:, 2].max(), 0.0) / limits.descent_rate_m_s,
        "accel": np.linalg.norm(acc[:, :3], axis=1).max() / limits.accel_m_s2,
    }
    for col, lim in extra.items():
        if vel.shape[1] > col:
            ratios[f"rate{col}"] = np.abs(vel[:, col]).max() / lim
    worst = max(ratios, key=ratios.get)
    holds = all(r <= 1.0 + 1e-9 for r in ratios.values())
    return holds, f"{worst} {ratios[worst]:.5f}"


def _extra_limits(limits: Limits) -> dict[int, float]:
    extra = {}
    if limits.yaw_rate_rad_s is not None:
        extra[3] = limits.yaw_rate_rad_s
    if limits.arm_rate_rad_s is not None:
        extra[4] = limits.arm_rate_rad_s
    return extra


# ------------------------------------------------------------------------------------------ toppra


def _toppra_solver(
    path: Any, limits: Limits, grid: np.ndarray | None, polygon: bool
) -> Callable[[], Any]:
    import toppra
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    evaluate = fast_evaluator(path)
    dof = int(np.asarray(path.evaluate(np.array([0.0]), 0)).shape[1])

    class Path(toppra.interpolator.AbstractGeometricPath):
        def __call__(self, s, order=0):
            s_arr = np.atleast_1d(np.asarray(s, dtype=float))
            out = evaluate(s_arr, order)
            return out if np.ndim(s) else out[0]

        @property
        def dof(self):
            return dof

        @property
        def path_interval(self):
            return np.array([0.0, 1.0])

        @property
        def waypoints(self):
            return None

    tp_path = Path()
    big = 1e6
    vlim = np.tile([-big, big], (dof, 1)).astype(float)
    vlim[2] = [-limits.climb_rate_m_s, limits.descent_rate_m_s]
    for col, lim in _extra_limits(limits).items():
        if col < dof:
            vlim[col] = [-lim, lim]
    a_max = limits.accel_m_s2
    if polygon:
        k = 64
        ang = 2 * np.pi * np.arange(k) / k
        rows = np.column_stack([np.cos(ang), np.sin(ang), np.zeros(k)])
        bounds = np.full(k, a_max)
    else:
        box = a_max / math.sqrt(2.0)
        rows = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]], float)
        bounds = np.full(4, box)
    f_mat = np.vstack([rows, [0.0, 0.0, 1.0]])
    g_vec = np.r_[bounds, limits.speed_m_s**2]

    def inv_dyn(q, qd, qdd):
        return np.array([qdd[0], qdd[2], qd[0] ** 2 + qd[1] ** 2 + qd[2] ** 2])

    def solve():
        c_vel = constraint.JointVelocityConstraint(vlim)
        c_acc = constraint.SecondOrderConstraint(
            inv_dyn,
            lambda _q: f_mat,
            lambda _q: g_vec,
            dof,
            discretization_scheme=constraint.DiscretizationType.Interpolation,
        )
        inst = algo.TOPPRA(
            [c_vel, c_acc], tp_path, gridpoints=grid, parametrizer="ParametrizeConstAccel"
        )
        return inst.compute_trajectory(0.0, 0.0)

    return solve


def _toppra_rows(path: Any, limits: Limits, grid: np.ndarray) -> list[dict[str, Any]]:
    import toppra

    toppra.setup_logging("WARNING")
    rows = []
    for label, polygon in (
        ("toppra 0.6.10, norm as 64-gon", True),
        ("toppra 0.6.10, per-axis box A/sqrt2", False),
    ):
        secs, traj = _median_time(_toppra_solver(path, limits, grid, polygon))
        t = np.arange(0.0, traj.duration, 1e-3)
        holds, worst = _check_dense(
            np.asarray(traj(t, 1)), np.asarray(traj(t, 2)), limits, _extra_limits(limits)
        )
        rows.append(
            {
                "method": label,
                "duration": float(traj.duration),
                "secs": secs,
                "holds": holds,
                "worst": worst,
            }
        )
    return rows


# ------------------------------------------------------------------------------ python-control


def _control_legs(points: list[tuple[float, float]], limits: Limits) -> dict[str, Any]:
    """Rest-to-rest legs through ``points`` (x, z NED) with control.flatsys.point_to_point."""
    import warnings

    import control.flatsys as fs
    from scipy.optimize import NonlinearConstraint

    warnings.filterwarnings("ignore", message="unable to solve optimal control problem")

    def forward(x, u, params=None):
        return [np.array([x[0], x[2], u[0]]), np.array([x[1], x[3], u[1]])]

    def reverse(zflag, params=None):
        zx, zz = zflag
        return np.array([zx[0], zz[0], zx[1], zz[1]]), np.array([zx[2], zz[2]])

    sys = fs.FlatSystem(forward, reverse, inputs=2, states=4)
    a_max, v_max = limits.accel_m_s2, limits.speed_m_s

    def bounds(x, u):
        return np.array([x[2] ** 2 + x[3] ** 2, u[0] ** 2 + u[1] ** 2, x[3]])

    cons = [
        (
            NonlinearConstraint,
            bounds,
            [0.0, 0.0, -limits.climb_rate_m_s],
            [v_max**2, a_max**2, limits.descent_rate_m_s],
        )
    ]

    def cost(x, u):
        return float(u[0] ** 2 + u[1] ** 2)

    def leg(p0, p1, duration):
        basis = fs.BSplineFamily(np.linspace(0.0, duration, 5), 5, 3, vars=2)
        return fs.point_to_point(
            sys,
            np.linspace(0.0, duration, CONTROL_TIMEPTS),
            [p0[0], p0[1], 0.0, 0.0],
            [0.0, 0.0],
            [p1[0], p1[1], 0.0, 0.0],
            [0.0, 0.0],
            basis=basis,
            cost=cost,
            constraints=cons,
        )

    def dense_ok(traj, duration) -> tuple[bool, np.ndarray, np.ndarray]:
        t = np.arange(0.0, duration, 1e-3)
        x, u = traj.eval(t)
        vel = np.column_stack([x[2], np.zeros_like(t), x[3]])
        acc = np.column_stack([u[0], np.zeros_like(t), u[1]])
        return _check_dense(vel, acc, limits, {})[0], vel, acc

    total, solves, vels, accs = 0.0, 0, [], []
    t0 = time.perf_counter()
    success = True
    for p0, p1 in zip(points[:-1], points[1:], strict=True):
        dist = math.dist(p0, p1)
        lo, hi = dist / v_max, 2.0 * dist / v_max + 2.0 * v_max / a_max
        best = None
        for _ in range(CONTROL_BISECTIONS):
            mid = 0.5 * (lo + hi)
            traj = leg(p0, p1, mid)
            solves += 1
            if traj.success:
                hi, best = mid, traj
            else:
                lo = mid
        if best is None:
            success = False
            break
        ok, vel, acc = dense_ok(best, hi)
        vels.append(vel)
        accs.append(acc)
        total += hi
    secs = time.perf_counter() - t0
    if not success:
        return {
            "method": "python-control 0.10.2 flatsys",
            "duration": float("nan"),
            "secs": secs,
            "holds": False,
            "worst": "no solution",
            "solves": solves,
        }
    holds, worst = _check_dense(np.vstack(vels), np.vstack(accs), limits, {})
    return {
        "method": "python-control 0.10.2 point_to_point (own path, stops at grip)",
        "duration": total,
        "secs": secs,
        "holds": holds,
        "worst": worst,
        "solves": solves,
    }


# ------------------------------------------------------------------------------------------ run


def _timing_row(
    method: str, path: Any, limits: Limits, make_timing: Callable[[], Any]
) -> tuple[dict[str, Any], Any]:
    """Median compute time of ``make_timing`` and the certification of its timing, as a row."""
    secs, timing = _median_time(make_timing)
    cert = certify_timing(path, timing, limits)
    worst = max(cert, key=lambda k: cert[k]["max"] / cert[k]["limit"])
    row = {
        "method": method,
        "duration": timing.duration_s,
        "secs": secs,
        "holds": all(c["holds"] for c in cert.values()),
        "worst": f"{worst} {cert[worst]['max'] / cert[worst]['limit']:.5f}",
    }
    return row, timing


def _ours(path: Any, limits: Limits) -> list[dict[str, Any]]:
    topp, timing = _timing_row(
        "flatuav TOPP", path, limits, lambda: time_optimal(path, limits, N_GRID)
    )
    topp["timing"] = timing
    uniform, _ = _timing_row(
        "uniform scaling (the paper's)", path, limits, lambda: uniform_scaling(path, limits)
    )
    return [topp, uniform]


def _table(title: str, rows: list[dict[str, Any]], ref: dict[str, Any]) -> str:
    lines = [
        f"**{title}**",
        "",
        "| timing | duration (s) | vs toppra 64-gon | compute (ms, median) | bounds on 1 ms grid (worst ratio) |",
        "| --- | ---: | ---: | ---: | --- |",
    ]
    for r in rows:
        ratio = r["duration"] / ref["duration"] if ref else float("nan")
        holds = "hold" if r["holds"] else "**violated**"
        lines.append(
            f"| {r['method']} | {r['duration']:.3f} | {ratio:.4f} | {1e3 * r['secs']:.1f} | {holds} ({r['worst']}) |"
        )
    return "\n".join(lines)


def run() -> str:
    """Markdown section: durations, compute times and 1 ms-grid checks for both paths."""
    from flatuav.planning.paper_path import paper_curve
    from flatuav.planning.planner import plan_file

    result = plan_file(EXAMPLE)
    # toppra has no jerk bound: compare both tools on the example's second-order bounds (the
    # example's jerk_m_s3 only smooths the plan; the jerk-limited timing is not time-optimal).
    limits = dataclasses.replace(result.limits, jerk_m_s3=None)
    paths = [("example `examples/paper_grasp.toml` (optimised flat outputs)", result.curve, limits)]
    paper_limits = Limits(
        speed_m_s=limits.speed_m_s,
        climb_rate_m_s=limits.climb_rate_m_s,
        descent_rate_m_s=limits.descent_rate_m_s,
        accel_m_s2=limits.accel_m_s2,
    )
    paths.append(("paper curve (fixed control points of section 3.2)", paper_curve(), paper_limits))
    sections, summary = [], []
    for title, path, lim in paths:
        ours = _ours(path, lim)
        grid = ours[0]["timing"].grid_u
        tp = _toppra_rows(path, lim, grid)
        rows = ours[:1] + tp + ours[1:]
        if path is result.curve:
            spec = result.spec
            pts = [(p[0], p[2]) for p in (spec.start_ned_m, spec.grip_ned_m, spec.end_ned_m)]
            rows.append(_control_legs(pts, lim))
        sections.append(_table(title, rows, tp[0]))
        summary.append(
            f"- {title}: TOPP {ours[0]['duration']:.3f} s vs toppra {tp[0]['duration']:.3f} s "
            f"(ratio {ours[0]['duration'] / tp[0]['duration']:.4f}, target <= 1.005), planning "
            f"{tp[0]['secs'] / ours[0]['secs']:.1f}x faster than toppra (target >= 5x); "
            f"uniform scaling {ours[1]['duration']:.2f} s."
        )
    head = (
        "Time-optimal timing of the same geometric path under the same bounds (see "
        "`benchmarks/bench_planner.py` for how the norm bounds were mapped to toppra). Compute "
        f"times are the median of {REPEATS} warm runs of the timing alone (grid {N_GRID} points + "
        "knots for both tools); python-control's time is its whole bisection."
    )
    return "\n\n".join([head, "\n".join(summary), *sections])


if __name__ == "__main__":
    print(run())
