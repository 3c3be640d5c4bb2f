"""Uniform time scaling: the paper's timing and the stretch of a timing by one factor.
Frame: PX4 local NED (m, rad); time in s.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.interpolate import BPoly, PPoly

from flatuav.errors import InputError
from flatuav.validate import CEILINGS, check_ceiling, grid_points

from ..limits import Limits
from .base import FlatPath, Timing, check_path, fast_evaluator, flat_output_derivatives


def scaled(timing: Timing, factor: float) -> Timing:
    """The same path, ``factor`` times slower (``u_k(t) = u(t / k)``).

    Speeds scale by ``1/k``, accelerations by ``1/k^2``, jerk by ``1/k^3``; ``info`` is copied.
    """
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


#: Field of :class:`~flatuav.planning.limits.Limits` behind each flat-output column bound.
_VELOCITY_COLUMN_FIELDS = {3: "yaw_rate_rad_s", 4: "arm_rate_rad_s", 0: "vx_max_m_s", 1: "vy_max_m_s"}
_ACCELERATION_COLUMN_FIELDS = {0: "ax_max_m_s2", 1: "ay_max_m_s2"}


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


def slowdown_factor(
    path: FlatPath, timing: Timing, limits: Limits, rate_hz: float = 2000.0
) -> float:
    """Smallest ``k >= 1`` making every bound hold on a dense grid once time is stretched by k.

    The grid is ``rate_hz`` plus both sides of every knot of the path (where a cubic's jerk
    jumps, so its extreme one-sided values are sampled) plus the timing's own nodes (where a
    smoothed timing's fourth derivative jumps, so the jerk has a kink and can peak there: the
    paper's grasp planned through its grip point peaked 1.2e-4 above the bound between two 2 kHz
    samples); ``k`` carries a 1e-4 margin.
    """
    n = grid_points(timing.duration_s, rate_hz, "slow-down check")
    t = np.linspace(0.0, timing.duration_s, max(n - 1, 200) + 1)
    nodes = np.asarray(timing.t_grid, dtype=float)
    t = np.union1d(t, nodes[(nodes >= 0.0) & (nodes <= timing.duration_s)])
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


def _needs(path: FlatPath, limits: Limits, n_samples: int = 20001) -> list[tuple[str, float]]:
    """``(limits field, T)``: the uniform-scaling duration each bound alone asks for, s.

    Speeds scale as ``1/T``, accelerations as ``1/T^2`` and jerk as ``1/T^3``, so ``T`` is
    ``max|q'|/V``, ``sqrt(max|q''|/A)``, ... over ``n_samples`` values of ``u``.
    """
    u0, u1 = check_path(path)
    uu = np.linspace(u0, u1, int(n_samples))
    span = u1 - u0
    evaluate = fast_evaluator(path)
    qd = evaluate(uu, 1) * span
    qdd = evaluate(uu, 2) * span**2
    names = ["speed_m_s", "climb_rate_m_s", "descent_rate_m_s"]
    names += [_VELOCITY_COLUMN_FIELDS[col] for col, _ in limits.velocity_column_bounds()]
    need = list(zip(names, _velocity_ratios(qd, limits), strict=True))
    names = ["accel_m_s2"] + [_ACCELERATION_COLUMN_FIELDS[c] for c, _ in
                              limits.acceleration_column_bounds()]
    need += [(n, math.sqrt(r)) for n, r in zip(names, _acceleration_ratios(qdd, limits), strict=True)]
    if limits.jerk_m_s3 is not None:
        qddd = evaluate(uu, 3) * span**3
        need.append(("jerk_m_s3",
                     (np.linalg.norm(qddd[:, :3], axis=1).max() / limits.jerk_m_s3) ** (1 / 3)))
    return need


def check_duration(duration_s: float, path: FlatPath, limits: Limits) -> None:
    """Refuse a timing longer than :attr:`flatuav.validate.Ceilings.plan_duration_s`, naming the
    bound that makes it so long (the one whose uniform-scaling duration is the largest).

    Called as soon as a timing's duration is known, before any grid sized by it is allocated.
    """
    if math.isfinite(duration_s) and duration_s <= CEILINGS.plan_duration_s:
        return
    with np.errstate(all="ignore"):
        name, _ = max(_needs(path, limits, 2001), key=lambda item: item[1])
    check_ceiling("the plan's duration", duration_s, CEILINGS.plan_duration_s, "s",
                  f"[limits].{name} = {getattr(limits, name):g} is too small")


def uniform_scaling(path: FlatPath, limits: Limits, n_samples: int = 20001) -> Timing:
    """The paper's timing: ``u = u0 + (u1 - u0) t / T`` with the smallest ``T`` meeting the bounds.

    Speeds scale as ``1/T``, accelerations as ``1/T^2`` and jerk as ``1/T^3``, so ``T`` is the
    largest of ``max|q'|/V``, ``sqrt(max|q''|/A)``, ... over ``n_samples`` values of ``u``. The
    trajectory does not start or end at rest unless the path's derivative vanishes there.

    Raises
    ------
    flatuav.errors.InputError
        A path that does not move.

    Notes
    -----
    :func:`uniform_scaling` is the paper's approach (section 3.2): ``u = t / T`` with the smallest
    ``T`` for which the worst bound just holds; :func:`scaled` and :func:`slowdown_factor` stretch any
    timing by the one factor that meets every bound. Frame: PX4 local NED (m, rad); time in s.
    """
    u0, u1 = check_path(path)
    span = u1 - u0
    need = _needs(path, limits, n_samples)
    binding = int(np.argmax([t for _, t in need]))
    duration = need[binding][1] * (1.0 + 1e-9)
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
        {"binding": binding},
    )
