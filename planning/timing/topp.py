"""Time-optimal rest-to-rest timing (TOPP) of a path; method in :func:`time_optimal`.

Frame: PX4 local NED (m, rad); time in s. With a jerk bound the result goes on to :mod:`.jerk`.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import PPoly

from flatuav.errors import InputError

from ..limits import Limits
from .base import FlatPath, Timing, check_path, fast_evaluator
from .jerk import smoothed_for_jerk
from .topp_kernel import (
    SUB_FRACTIONS,
    accel_limit_curve,
    passes,
    segment_ratios,
    velocity_limit_curve,
)
from .uniform import check_duration

DEFAULT_GRID_POINTS = 1000
SAFETY = 3e-5


def _grid(path: FlatPath, u0: float, u1: float, n_grid: int) -> np.ndarray:
    """``n_grid`` uniform points plus the path's interior knots (if it has ``knots``).

    At a knot of a cubic B-spline the third derivative jumps and the acceleration along the path
    has a kink; putting the knot on the grid makes the bounds hold exactly there.
    """
    u = np.linspace(u0, u1, n_grid)
    knots = getattr(path, "knots", None)
    if knots is None:
        return u
    k = np.asarray(knots, dtype=float)
    k = k[(k > u0) & (k < u1)]
    if k.size == 0:
        return u
    u = np.union1d(u, k)
    # drop grid points closer than 1e-3 of a step to a knot (keep the knot)
    step = (u1 - u0) / (n_grid - 1)
    near = np.min(np.abs(u[:, None] - k[None, :]), axis=1)
    keep = (near == 0) | (near > 1e-3 * step)
    return u[keep]


def time_optimal(
    path: FlatPath,
    limits: Limits,
    n_grid: int = DEFAULT_GRID_POINTS,
    *,
    max_refinements: int = 8,
) -> Timing:
    """Minimum-time rest-to-rest timing of ``path`` under ``limits`` (TOPP).

    Parameters
    ----------
    path:
        Geometric path of flat outputs (x, y, z NED m, yaw rad, arm angle rad).
    limits:
        Bounds; with ``jerk_m_s3`` set the result is smoothed and slowed until jerk holds.
    n_grid:
        Number of grid points in ``u`` (uniform).
    max_refinements:
        How many rounds of local repair (lowering the limit curve at the nodes of segments whose
        check at 5 points overshoots) before the exact global fall-back ``x -> k x``.

    Returns
    -------
    Timing
        ``method="topp"`` (``u_ddot`` piecewise constant) or ``"topp-smoothed"`` with a jerk bound.

    Raises
    ------
    flatuav.errors.InputError
        A path that cannot be timed (stationary point with curvature, non-finite derivatives), or
        one whose timing lasts longer than the ceiling (naming the bound that makes it so).

    Notes
    -----
    The classic numerical-integration / reachability
    method on ``x = u_dot^2`` over a grid of ``u``: every velocity bound is an upper bound on ``x``
    at a grid point (speed ``|q'|^2 x <= V^2``, climb ``-q'_z sqrt(x) <= V_c``, descent, yaw and arm
    rates, per-axis boxes); the acceleration norm ``|q' s + q'' x| <= A`` (``s = u_ddot``) is handled
    exactly as the interval of admissible ``s`` for a given ``x`` (the roots of a quadratic), and its
    discriminant gives the acceleration limit curve ``x <= A |q'| / |q' x q''|``. A backward pass from
    rest at the end and a forward pass from rest at the start, each step keeping ``s`` admissible at
    both ends of the step (toppra's "interpolation" discretisation, in closed form), give the
    profile; ``u_ddot`` is constant on each grid segment (``x`` linear in ``u``). The profile is then
    checked at both nodes and 3 interior points of every segment; where the discretisation overshoots
    a bound (the profile clipped to a sharp dip of the limit curve, curvature between nodes) the limit
    curve is lowered at that segment's nodes by the overshoot and the passes rerun (local repair, at
    most ``max_refinements`` rounds); whatever remains is removed exactly by scaling ``x`` by one
    factor ``k < 1`` (speeds scale by ``sqrt(k)``, accelerations by ``k``). The internal bounds are
    ``1 - 3e-5`` of the limits so that the 1 kHz certification sees no rounding-level overshoot.
    """
    if n_grid < 3:
        raise InputError(f"time_optimal: n_grid must be >= 3, got {n_grid}")
    u0, u1 = check_path(path)
    u = _grid(path, u0, u1, int(n_grid))
    evaluate = fast_evaluator(path)
    u_sub = (u[:-1, None] + np.diff(u)[:, None] * SUB_FRACTIONS).ravel()
    qd, qd_sub = np.split(evaluate(np.r_[u, u_sub], 1), [len(u)])
    qdd, qdd_sub = np.split(evaluate(np.r_[u, u_sub], 2), [len(u)])
    if not (np.all(np.isfinite(qd)) and np.all(np.isfinite(qdd))):
        raise InputError("path: derivatives are not finite")
    p1 = np.ascontiguousarray(qd[:, :3])
    p2 = np.ascontiguousarray(qdd[:, :3])
    axis_acc_true = np.array(
        [
            limits.ax_max_m_s2 if limits.ax_max_m_s2 is not None else 1e301,
            limits.ay_max_m_s2 if limits.ay_max_m_s2 is not None else 1e301,
        ]
    )
    # internal bounds start a hair (3e-5) inside the limits so that the 1 kHz certification, which
    # samples other points than the segment check below, sees no rounding-level overshoot
    scale = 1.0 - SAFETY
    acc = limits.accel_m_s2 * scale
    axis_acc = np.where(axis_acc_true < 1e300, axis_acc_true * scale, 1e301)
    mvc = np.minimum(
        velocity_limit_curve(qd, limits, scale), accel_limit_curve(p1, p2, acc, axis_acc)
    )
    mvc = np.minimum(mvc, 1e30)
    target, accept = 1.0 - 0.5 * SAFETY, 1.0 - 0.25 * SAFETY
    repairs = 0
    while True:
        x = passes(u, mvc, p1, p2, acc, axis_acc, 0.0, 0.0)
        r_vel, r_acc = segment_ratios(u, x, limits, qd, qdd, qd_sub, qdd_sub)
        factor = np.minimum(
            np.where(r_acc > accept, target / np.maximum(r_acc, 1e-300), 1.0),
            np.where(r_vel > accept, (target / np.maximum(r_vel, 1e-300)) ** 2, 1.0),
        )
        bad = np.flatnonzero(factor < 1.0)
        if bad.size == 0 or repairs >= max_refinements:
            break
        # local repair: lower the limit curve at both nodes of each offending segment
        repairs += 1
        mvc[bad] = np.minimum(mvc[bad], x[bad] * factor[bad])
        mvc[bad + 1] = np.minimum(mvc[bad + 1], x[bad + 1] * factor[bad])
    global_factor = float(factor.min())
    if global_factor < 1.0:
        # last resort, exact: x -> k x scales every speed by sqrt(k) and acceleration by k
        x = x * global_factor
        r_vel, r_acc = segment_ratios(u, x, limits, qd, qdd, qd_sub, qdd_sub)
    timing = _timing_from_profile(u, x, "topp")
    check_duration(timing.duration_s, path, limits)  # before any grid sized by it
    timing.info.update(
        n_grid=int(n_grid),
        local_repairs=repairs,
        global_factor=global_factor,
        segment_ratio_velocity=float(r_vel.max()),
        segment_ratio_accel=float(r_acc.max()),
    )
    if limits.jerk_m_s3 is not None:
        return smoothed_for_jerk(path, timing, limits)
    return timing


def _timing_from_profile(u: np.ndarray, x: np.ndarray, method: str) -> Timing:
    """Timing with ``u_ddot`` constant on each segment (``x = u_dot^2`` linear in ``u``)."""
    sd = np.sqrt(np.maximum(x, 0.0))
    du = np.diff(u)
    denom = sd[:-1] + sd[1:]
    if np.any(denom <= 0):
        bad = int(np.flatnonzero(denom <= 0)[0])
        raise InputError(
            f"path: the timing must stop at u={u[bad]:.4g}..{u[bad + 1]:.4g} (a sharp corner or a "
            "point where the path's derivative vanishes while it curves); smooth the path there"
        )
    dt = 2.0 * du / denom
    t = np.concatenate([[0.0], np.cumsum(dt)])
    sdd = np.diff(x) / (2.0 * du)
    coeffs = np.vstack([0.5 * sdd, sd[:-1], u[:-1]])
    poly = PPoly(coeffs, t, extrapolate=True)
    return Timing(float(t[-1]), u, sd, t, method, poly, {})
