"""Timing of a geometric path: time-optimal path parametrisation (TOPP) and uniform scaling.

The path is any object with ``evaluate(u, derivative) -> (n, 5)`` flat outputs
``(x, y, z, yaw, arm_angle)`` in PX4 local NED (m, rad) and ``domain = (u0, u1)``, typically a
:class:`planning.bspline.BSplineCurve`. A timing is a monotone map ``t -> u(t)`` from
``[0, duration_s]`` onto the domain; velocities follow from the chain rule,
``v = q' u_dot``, ``a = q' u_ddot + q'' u_dot^2``, ``j = q' u_dddot + 3 q'' u_dot u_ddot + q''' u_dot^3``.

Time-optimal timing (:func:`time_optimal`) is the classic numerical-integration / reachability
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

With ``jerk_m_s3`` set the bang-bang profile (whose acceleration jumps) is smoothed: ``x(u)`` is
replaced by a least-squares cubic B-spline fit (C2, so ``u_dddot`` is finite and continuous) and
the whole timing is then slowed by the one factor ``k >= 1`` that brings every bound, jerk
included, back inside on a dense grid (speeds scale as 1/k, accelerations 1/k^2, jerk 1/k^3).
Several smoothing widths are tried and the shortest feasible result kept.

:func:`uniform_scaling` is the paper's approach (section 3.2): ``u = t / T`` with the smallest
``T`` for which the worst bound just holds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from scipy.interpolate import BPoly, BSpline, PPoly, make_lsq_spline

from flatuav.errors import InputError
from planning.limits import Limits
from planning.sampling import flat_output_derivatives, sample_columns, sample_times
from planning.topp_kernel import (
    SUB_FRACTIONS,
    _accel_limit_curve,
    _passes,
    _velocity_limit_curve,
    fast_evaluator,
    segment_ratios,
)

__all__ = [
    "FlatPath",
    "Limits",
    "Timing",
    "flat_output_derivatives",
    "sample_columns",
    "sample_times",
    "time_optimal",
    "uniform_scaling",
]

DEFAULT_GRID_POINTS = 1000
SAFETY = 3e-5


class FlatPath(Protocol):
    """A geometric path of flat outputs (x, y, z, yaw, arm_angle) over ``u`` in ``domain``."""

    @property
    def domain(self) -> tuple[float, float]: ...

    def evaluate(self, u: np.ndarray, derivative: int = 0) -> np.ndarray: ...


@dataclass(frozen=True)
class Timing:
    """A timing ``t -> u(t)`` of a path, ``t`` in ``[0, duration_s]`` seconds.

    Attributes
    ----------
    duration_s:
        Total time, s.
    grid_u:
        Path parameters of the nodes of the timing.
    sdot:
        ``u_dot`` at the nodes, 1/s.
    t_grid:
        Time of each node, s.
    method:
        ``"topp"``, ``"topp-smoothed"`` or ``"uniform"``.
    poly:
        Piecewise polynomial ``u(t)`` (scipy ``PPoly``/``BPoly``, called as ``poly(t, nu)``).
    info:
        Diagnostics (grid size, tightening factors, slow-down factor...).
    """

    duration_s: float
    grid_u: np.ndarray
    sdot: np.ndarray
    t_grid: np.ndarray
    method: str
    poly: PPoly | BPoly = field(repr=False)
    info: dict = field(default_factory=dict)

    def _eval(self, t: np.ndarray | float, nu: int) -> np.ndarray:
        tt = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), 0.0, self.duration_s)
        return np.asarray(self.poly(tt, nu))

    def u(self, t: np.ndarray | float) -> np.ndarray:
        """Path parameter at times ``t`` (s), clipped into the domain."""
        u0, u1 = self.grid_u[0], self.grid_u[-1]
        return np.clip(self._eval(t, 0), u0, u1)

    def u_dot(self, t: np.ndarray | float) -> np.ndarray:
        """``du/dt`` at ``t``, 1/s."""
        return self._eval(t, 1)

    def u_ddot(self, t: np.ndarray | float) -> np.ndarray:
        """``d2u/dt2`` at ``t``, 1/s^2 (piecewise constant for plain TOPP)."""
        return self._eval(t, 2)

    def u_dddot(self, t: np.ndarray | float) -> np.ndarray:
        """``d3u/dt3`` at ``t``, 1/s^3 (0 inside the segments of plain TOPP and uniform timing)."""
        return self._eval(t, 3)

    @property
    def piecewise_constant_uddot(self) -> bool:
        """True when ``u_ddot`` is constant between nodes (plain TOPP, uniform)."""
        return self.method in ("topp", "uniform")


# ---------------------------------------------------------------------------------------------
# Public API


def _check_path(path: FlatPath, name: str = "path") -> tuple[float, float]:
    try:
        u0, u1 = (float(v) for v in path.domain)
    except (AttributeError, TypeError, ValueError):
        raise InputError(f"{name}: needs a domain (u0, u1) and evaluate(u, derivative)") from None
    if not (math.isfinite(u0) and math.isfinite(u1) and u1 > u0):
        raise InputError(f"{name}: domain must be finite and increasing, got ({u0}, {u1})")
    return u0, u1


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
    """Minimum-time rest-to-rest timing of ``path`` under ``limits`` (TOPP, see module docstring).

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
        A path that cannot be timed (stationary point with curvature, non-finite derivatives).
    """
    if n_grid < 3:
        raise InputError(f"time_optimal: n_grid must be >= 3, got {n_grid}")
    u0, u1 = _check_path(path)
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
        _velocity_limit_curve(qd, limits, scale), _accel_limit_curve(p1, p2, acc, axis_acc)
    )
    mvc = np.minimum(mvc, 1e30)
    target, accept = 1.0 - 0.5 * SAFETY, 1.0 - 0.25 * SAFETY
    repairs = 0
    while True:
        x = _passes(u, mvc, p1, p2, acc, axis_acc, 0.0, 0.0)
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
    timing.info.update(
        n_grid=int(n_grid),
        local_repairs=repairs,
        global_factor=global_factor,
        segment_ratio_velocity=float(r_vel.max()),
        segment_ratio_accel=float(r_acc.max()),
    )
    if limits.jerk_m_s3 is not None:
        return _smoothed_for_jerk(path, timing, limits)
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


def _smoothed_for_jerk(path: FlatPath, timing: Timing, limits: Limits) -> Timing:
    """Smooth the TOPP profile to C2 and slow it uniformly until every bound, jerk too, holds."""
    u = timing.grid_u
    x = timing.sdot**2
    u0, u1 = u[0], u[-1]
    best: Timing | None = None
    for n_inner in (6, 10, 16, 24, 36):
        inner = np.linspace(u0, u1, n_inner + 2)[1:-1]
        knots = np.r_[[u0] * 4, inner, [u1] * 4]
        try:
            spl = make_lsq_spline(u, x, knots, k=3)
        except (ValueError, np.linalg.LinAlgError):
            continue
        c = spl.c.copy()
        c[0] = 0.0  # rest at both ends
        c[-1] = 0.0
        c = np.maximum(c, 0.0)
        fit = BSpline(knots, c, 3)
        if np.any(fit(u[1:-1]) <= 0):
            continue
        cand = _hermite_timing(u, fit)
        factor = _slowdown_factor(path, cand, limits)
        cand = _scaled(cand, factor)
        if best is None or cand.duration_s < best.duration_s:
            cand.info.update(
                smoothing_inner_knots=n_inner,
                slowdown_factor=factor,
                topp_duration_s=timing.duration_s,
            )
            best = cand
    if best is None:
        raise InputError("path: could not smooth the time-optimal profile for the jerk bound")
    best.info.update({k: v for k, v in timing.info.items() if k not in best.info})
    return best


def _hermite_timing(u: np.ndarray, fit: BSpline) -> Timing:
    """``u(t)`` for the smooth profile ``x(u) = fit(u)`` (``x = u_dot^2``, zero at both ends).

    Node times come from ``t = integral du / sqrt(x(u))`` (8-point Gauss-Legendre per segment; the
    end segments, where ``x`` vanishes linearly, use the exact formula for linear ``x``). Between
    nodes ``u(t)`` is the degree-7 Hermite polynomial matching ``u, u_dot = sqrt(x),
    u_ddot = x'/2, u_dddot = x'' u_dot / 2`` at both ends, so it is C3 and consistent with ``x``.
    """
    x = np.maximum(fit(u), 0.0)
    x[0] = x[-1] = 0.0
    sd = np.sqrt(x)
    du = np.diff(u)
    dt = 2.0 * du / (sd[:-1] + sd[1:])
    nodes, weights = np.polynomial.legendre.leggauss(8)
    uq = u[1:-2, None] + 0.5 * du[1:-1, None] * (nodes + 1.0)
    xq = np.maximum(fit(uq.ravel()).reshape(uq.shape), 1e-300)
    dt[1:-1] = 0.5 * du[1:-1] * np.sum(weights / np.sqrt(xq), axis=1)
    t = np.concatenate([[0.0], np.cumsum(dt)])
    sdd = 0.5 * fit.derivative(1)(u)
    sddd = 0.5 * fit.derivative(2)(u) * sd
    poly = _hermite7(t, u, sd, sdd, sddd)
    return Timing(float(t[-1]), u, sd, t, "topp-smoothed", poly, {})


def _hermite7(
    t: np.ndarray, y: np.ndarray, d1: np.ndarray, d2: np.ndarray, d3: np.ndarray
) -> BPoly:
    """Degree-7 Hermite interpolant (value and 3 derivatives at every node), Bernstein form.

    On ``[t_i, t_i + h]`` the Bernstein coefficients follow from ``B^(k)(0)`` and ``B^(k)(h)``
    (the vectorised equivalent of ``BPoly.from_derivatives(..., orders=7)``).
    """
    h = np.diff(t)
    y0, y1 = y[:-1], y[1:]
    a1, b1 = d1[:-1] * h, d1[1:] * h
    a2, b2 = d2[:-1] * h**2, d2[1:] * h**2
    a3, b3 = d3[:-1] * h**3, d3[1:] * h**3
    c = np.vstack(
        [
            y0,
            y0 + a1 / 7,
            y0 + 2 * a1 / 7 + a2 / 42,
            y0 + 3 * a1 / 7 + a2 / 14 + a3 / 210,
            y1 - 3 * b1 / 7 + b2 / 14 - b3 / 210,
            y1 - 2 * b1 / 7 + b2 / 42,
            y1 - b1 / 7,
            y1,
        ]
    )
    return BPoly(c, t)


def _scaled(timing: Timing, factor: float) -> Timing:
    """The same path, ``factor`` times slower (``u_k(t) = u(t / k)``)."""
    if factor == 1.0:
        return timing
    poly = timing.poly
    if isinstance(poly, BPoly):
        new = BPoly(poly.c, poly.x * factor)
    else:
        c = poly.c / factor ** np.arange(poly.c.shape[0] - 1, -1, -1)[:, None]
        new = PPoly(c, poly.x * factor)
    return Timing(
        timing.duration_s * factor,
        timing.grid_u,
        timing.sdot / factor,
        timing.t_grid * factor,
        timing.method,
        new,
        dict(timing.info),
    )


def _velocity_ratios(velocity: np.ndarray, limits: Limits) -> list[float]:
    """Largest value / bound of every velocity-type bound over ``(n, 5)`` flat-output velocities
    (NED m/s, rad/s): speed, climb (``-vz``), descent (``+vz``), then the per-column bounds."""
    ratios = [
        np.linalg.norm(velocity[:, :3], axis=1).max() / limits.speed_m_s,
        max(-velocity[:, 2].min(), 0.0) / limits.climb_rate_m_s,
        max(velocity[:, 2].max(), 0.0) / limits.descent_rate_m_s,
    ]
    for col, lim in limits.velocity_column_bounds():
        ratios.append(np.abs(velocity[:, col]).max() / lim)
    return ratios


def _acceleration_ratios(acceleration: np.ndarray, limits: Limits) -> list[float]:
    """Largest value / bound of the acceleration norm and the per-axis bounds (NED m/s^2)."""
    ratios = [np.linalg.norm(acceleration[:, :3], axis=1).max() / limits.accel_m_s2]
    for col, lim in limits.acceleration_column_bounds():
        ratios.append(np.abs(acceleration[:, col]).max() / lim)
    return ratios


def _slowdown_factor(
    path: FlatPath, timing: Timing, limits: Limits, rate_hz: float = 2000.0
) -> float:
    """Smallest ``k >= 1`` making every bound hold on a dense grid once time is stretched by k.

    The grid is ``rate_hz`` plus both sides of every knot of the path (where a cubic's jerk
    jumps, so its extreme one-sided values are sampled); ``k`` carries a 1e-4 margin.
    """
    t = np.linspace(0.0, timing.duration_s, max(int(timing.duration_s * rate_hz), 200) + 1)
    knots = np.asarray(getattr(path, "knots", []), dtype=float)
    if knots.size:
        u_t = timing.u(t)
        t_knots = np.interp(knots[(knots > u_t[0]) & (knots < u_t[-1])], u_t, t)
        eps = 1e-7 * timing.duration_s
        t = np.sort(np.clip(np.r_[t, t_knots - eps, t_knots + eps], 0.0, timing.duration_s))
    d = flat_output_derivatives(path, timing, t)
    v, a, j = d["velocity"], d["acceleration"], d["jerk"]
    k = max(
        1.0,
        max(_velocity_ratios(v, limits)),
        math.sqrt(max(_acceleration_ratios(a, limits))),
    )
    if limits.jerk_m_s3 is not None:
        k = max(k, (np.linalg.norm(j[:, :3], axis=1).max() / limits.jerk_m_s3) ** (1.0 / 3.0))
    return float(k * (1.0 + 1e-4)) if k > 1.0 else 1.0


def uniform_scaling(path: FlatPath, limits: Limits, n_samples: int = 20001) -> Timing:
    """The paper's timing: ``u = u0 + (u1 - u0) t / T`` with the smallest ``T`` meeting the bounds.

    Speeds scale as ``1/T``, accelerations as ``1/T^2`` and jerk as ``1/T^3``, so ``T`` is the
    largest of ``max|q'|/V``, ``sqrt(max|q''|/A)``, ... over ``n_samples`` values of ``u``. The
    trajectory does not start or end at rest unless the path's derivative vanishes there.
    """
    u0, u1 = _check_path(path)
    uu = np.linspace(u0, u1, int(n_samples))
    span = u1 - u0
    evaluate = fast_evaluator(path)
    qd = evaluate(uu, 1) * span
    qdd = evaluate(uu, 2) * span**2
    need = _velocity_ratios(qd, limits)
    need += [math.sqrt(ratio) for ratio in _acceleration_ratios(qdd, limits)]
    if limits.jerk_m_s3 is not None:
        qddd = evaluate(uu, 3) * span**3
        need.append((np.linalg.norm(qddd[:, :3], axis=1).max() / limits.jerk_m_s3) ** (1 / 3))
    duration = max(need) * (1.0 + 1e-9)
    if not (math.isfinite(duration) and duration > 0):
        raise InputError("path: uniform scaling needs a path that moves (all derivatives are zero)")
    poly = PPoly(np.array([[span / duration], [u0]]), np.array([0.0, duration]))
    return Timing(
        duration,
        np.array([u0, u1]),
        np.full(2, span / duration),
        np.array([0.0, duration]),
        "uniform",
        poly,
        {"binding": int(np.argmax(need))},
    )
