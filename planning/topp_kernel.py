"""Kernel of the time-optimal parametrisation: bounds along the path and the two O(N) passes.

See :mod:`flatuav.planning.timing` for the method. Everything here works on ``x = u_dot^2`` at grid points
of the path parameter; positions/derivatives are NED (m, rad). The passes are plain Python over
numpy arrays, compiled with numba (``cache=True``) when it imports; the bound curves are numpy
vectorised over the grid.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .limits import Limits

_TINY = 1e-300


# ---------------------------------------------------------------------------------------------
# The forward/backward passes (sequential; compiled with numba when available)


def _interval(
    ax: float, ay: float, az: float, bx: float, by: float, bz: float, lim: float, clamp: bool
):
    """Interval of ``s`` with ``|a s + b| <= lim``; ``(nan, nan)`` when empty.

    ``clamp`` treats a slightly negative discriminant as zero: at a point on the acceleration
    limit curve the interval is the single ``s = -a.b/|a|^2`` and rounding must not empty it.
    """
    aa = ax * ax + ay * ay + az * az
    ab = ax * bx + ay * by + az * bz
    bb = bx * bx + by * by + bz * bz
    if aa < 1e-300:
        if bb <= lim * lim:
            return -1e300, 1e300
        return math.nan, math.nan
    disc = ab * ab - aa * (bb - lim * lim)
    if disc < 0.0:
        if not clamp:
            return math.nan, math.nan
        disc = 0.0
    r = math.sqrt(disc)
    return (-ab - r) / aa, (-ab + r) / aa


def _axis_interval(a: float, b: float, lim: float):
    """Interval of ``s`` with ``|a s + b| <= lim`` in one dimension."""
    if abs(a) < 1e-300:
        if abs(b) <= lim:
            return -1e300, 1e300
        return math.nan, math.nan
    lo = (-lim - b) / a
    hi = (lim - b) / a
    if lo > hi:
        lo, hi = hi, lo
    return lo, hi


def _passes_py(
    u: np.ndarray,
    mvc: np.ndarray,
    p1: np.ndarray,
    p2: np.ndarray,
    acc: float,
    axis_acc: np.ndarray,
    x_start: float,
    x_end: float,
) -> np.ndarray:
    """Backward then forward pass over ``x = u_dot^2``; returns ``x`` at the grid points."""
    n = u.shape[0]
    back = np.empty(n)
    back[n - 1] = min(mvc[n - 1], x_end)
    for i in range(n - 2, -1, -1):
        d2 = 2.0 * (u[i + 1] - u[i])
        x = back[i + 1]
        lo, _ = _interval(
            p1[i + 1, 0],
            p1[i + 1, 1],
            p1[i + 1, 2],
            p2[i + 1, 0] * x,
            p2[i + 1, 1] * x,
            p2[i + 1, 2] * x,
            acc,
            True,
        )
        if math.isnan(lo):
            lo = 0.0
        lo2, _ = _interval(
            p1[i, 0] - d2 * p2[i, 0],
            p1[i, 1] - d2 * p2[i, 1],
            p1[i, 2] - d2 * p2[i, 2],
            p2[i, 0] * x,
            p2[i, 1] * x,
            p2[i, 2] * x,
            acc,
            False,
        )
        if not math.isnan(lo2) and lo2 > lo:
            lo = lo2
        for k in range(2):
            if axis_acc[k] < 1e300:
                alo, _ = _axis_interval(p1[i + 1, k], p2[i + 1, k] * x, axis_acc[k])
                if not math.isnan(alo) and alo > lo:
                    lo = alo
        xp = x - d2 * lo
        if xp < 0.0:
            xp = 0.0
        back[i] = min(mvc[i], xp)
    fwd = np.empty(n)
    fwd[0] = min(back[0], x_start)
    for i in range(n - 1):
        d2 = 2.0 * (u[i + 1] - u[i])
        x = fwd[i]
        _, hi = _interval(
            p1[i, 0], p1[i, 1], p1[i, 2], p2[i, 0] * x, p2[i, 1] * x, p2[i, 2] * x, acc, True
        )
        if math.isnan(hi):
            hi = 0.0
        _, hi2 = _interval(
            p1[i + 1, 0] + d2 * p2[i + 1, 0],
            p1[i + 1, 1] + d2 * p2[i + 1, 1],
            p1[i + 1, 2] + d2 * p2[i + 1, 2],
            p2[i + 1, 0] * x,
            p2[i + 1, 1] * x,
            p2[i + 1, 2] * x,
            acc,
            False,
        )
        if not math.isnan(hi2) and hi2 < hi:
            hi = hi2
        for k in range(2):
            if axis_acc[k] < 1e300:
                _, ahi = _axis_interval(p1[i, k], p2[i, k] * x, axis_acc[k])
                if not math.isnan(ahi) and ahi < hi:
                    hi = ahi
        xn = x + d2 * hi
        if xn < 0.0:
            xn = 0.0
        fwd[i + 1] = min(back[i + 1], xn)
    return fwd


try:  # numba turns the two O(N) scalar loops into machine code (cached on disk after first use)
    import numba as _numba

    from flatuav.numba_cache import drop_stale_numba_cache

    drop_stale_numba_cache(__file__, __name__)

    _interval_jit = _numba.njit(cache=True)(_interval)
    _axis_interval_jit = _numba.njit(cache=True)(_axis_interval)
    _g = dict(_passes_py.__globals__)
    _g.update(_interval=_interval_jit, _axis_interval=_axis_interval_jit)
    _passes = _numba.njit(cache=True)(type(_passes_py)(_passes_py.__code__, _g, "_passes"))
except ImportError:  # pragma: no cover - numba is a declared dependency
    _passes = _passes_py


# ---------------------------------------------------------------------------------------------
# Bounds along the path


def _velocity_limit_curve(qd: np.ndarray, limits: Limits, scale: float = 1.0) -> np.ndarray:
    """Upper bound on ``x = u_dot^2`` from every velocity-type bound, per grid point."""
    p1 = qd[:, :3]
    with np.errstate(divide="ignore", over="ignore"):
        bounds = [(scale * limits.speed_m_s) ** 2 / np.maximum(np.sum(p1 * p1, axis=1), _TINY)]
        climb = np.where(
            p1[:, 2] < 0,
            (scale * limits.climb_rate_m_s / np.maximum(-p1[:, 2], _TINY)) ** 2,
            np.inf,
        )
        descent = np.where(
            p1[:, 2] > 0,
            (scale * limits.descent_rate_m_s / np.maximum(p1[:, 2], _TINY)) ** 2,
            np.inf,
        )
        bounds += [climb, descent]
        for col, lim in limits.velocity_column_bounds():
            bounds.append((scale * lim / np.maximum(np.abs(qd[:, col]), _TINY)) ** 2)
    return np.min(np.vstack(bounds), axis=0)


def _accel_limit_curve(
    p1: np.ndarray, p2: np.ndarray, acc: float, axis_acc: np.ndarray
) -> np.ndarray:
    """Largest ``x`` for which some ``u_ddot`` keeps the acceleration bounds, per grid point."""
    cross = np.linalg.norm(np.cross(p1, p2), axis=1)
    speed = np.linalg.norm(p1, axis=1)
    singular = speed < 1e-12
    with np.errstate(divide="ignore", invalid="ignore"):
        x_norm = np.where(cross > 1e-300, acc * speed / cross, np.inf)
        # where q' = 0 the acceleration is q'' x alone
        x_norm = np.where(singular, acc / np.maximum(np.linalg.norm(p2, axis=1), _TINY), x_norm)
    if not np.any(np.isfinite(axis_acc) & (axis_acc < 1e300)):
        return x_norm
    # per-axis boxes: bisection on x for the intersection of the admissible intervals
    hi = np.minimum(x_norm, 1e12)
    lo = np.zeros_like(hi)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        ok = _feasible(p1, p2, mid, acc, axis_acc)
        lo = np.where(ok, mid, lo)
        hi = np.where(ok, hi, mid)
    return lo


def _feasible(
    p1: np.ndarray, p2: np.ndarray, x: np.ndarray, acc: float, axis_acc: np.ndarray
) -> np.ndarray:
    lo, hi = _interval_vec(p1, p2 * x[:, None], acc)
    for k in range(2):
        if axis_acc[k] < 1e300:
            a, b = p1[:, k], p2[:, k] * x
            with np.errstate(divide="ignore", invalid="ignore"):
                l1 = (-axis_acc[k] - b) / a
                h1 = (axis_acc[k] - b) / a
            l1, h1 = np.minimum(l1, h1), np.maximum(l1, h1)
            flat = np.abs(a) < 1e-300
            l1 = np.where(flat, np.where(np.abs(b) <= axis_acc[k], -np.inf, np.nan), l1)
            h1 = np.where(flat, np.where(np.abs(b) <= axis_acc[k], np.inf, np.nan), h1)
            lo, hi = np.maximum(lo, l1), np.minimum(hi, h1)
    return hi >= lo


def _interval_vec(a: np.ndarray, b: np.ndarray, lim: float) -> tuple[np.ndarray, np.ndarray]:
    aa = np.sum(a * a, axis=1)
    ab = np.sum(a * b, axis=1)
    bb = np.sum(b * b, axis=1)
    disc = ab * ab - aa * (bb - lim * lim)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.sqrt(disc)
        lo = (-ab - r) / aa
        hi = (-ab + r) / aa
    return lo, hi


SUB_FRACTIONS = np.array([0.25, 0.5, 0.75])


def fast_evaluator(path: Any):
    """``evaluate(u, k)`` for ``path``: scipy's compiled B-spline when the path is a B-spline
    (``degree``, ``knots``, ``control_points``; the same curve to 1e-12), else ``path.evaluate``."""
    try:
        from scipy.interpolate import BSpline

        spline = BSpline(
            np.asarray(path.knots, float), np.asarray(path.control_points, float), int(path.degree)
        )
    except (AttributeError, TypeError, ValueError):
        return lambda u, k: np.asarray(path.evaluate(u, k), dtype=float)
    u0, u1 = (float(v) for v in path.domain)

    def evaluate(u: np.ndarray, k: int) -> np.ndarray:
        uu = np.clip(np.asarray(u, dtype=float), u0, u1)
        return spline(uu, k) if k > 0 else spline(uu)

    return evaluate


def segment_ratios(
    u: np.ndarray,
    x: np.ndarray,
    limits: Limits,
    qd_nodes: np.ndarray,
    qdd_nodes: np.ndarray,
    qd_sub: np.ndarray,
    qdd_sub: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Worst (value / bound) per grid segment, for the velocity-type and the acceleration bounds.

    Checked at both nodes and the 3 interior points :data:`SUB_FRACTIONS` of every segment
    (path derivatives there given as ``(n_seg * 3, dim)``), with ``u_ddot`` constant and ``x``
    linear in ``u`` on the segment (the profile the passes produce).
    """
    du = np.diff(u)
    sdd = np.diff(x) / (2.0 * du)
    n_seg = len(du)
    dim = qd_nodes.shape[1]
    qd = np.empty((n_seg, 5, dim))
    qdd = np.empty_like(qd)
    qd[:, 1:4] = qd_sub.reshape(n_seg, 3, dim)
    qdd[:, 1:4] = qdd_sub.reshape(n_seg, 3, dim)
    qd[:, 0], qd[:, 4] = qd_nodes[:-1], qd_nodes[1:]
    qdd[:, 0], qdd[:, 4] = qdd_nodes[:-1], qdd_nodes[1:]
    allfrac = np.r_[0.0, SUB_FRACTIONS, 1.0]
    xx = np.maximum(x[:-1, None] + (2.0 * du * sdd)[:, None] * allfrac, 0.0)
    qd = qd.reshape(n_seg * 5, dim)
    qdd = qdd.reshape(n_seg * 5, dim)
    xx = xx.ravel()
    ss = np.repeat(sdd, 5)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio_v = np.sqrt(xx / _velocity_limit_curve(qd, limits))
    ratio_v = np.where(np.isfinite(ratio_v), ratio_v, 0.0)
    accel = qd[:, :3] * ss[:, None] + qdd[:, :3] * xx[:, None]
    ratio_a = np.sqrt(np.einsum("ij,ij->i", accel, accel)) / limits.accel_m_s2
    for k, lim in limits.acceleration_column_bounds():
        ratio_a = np.maximum(ratio_a, np.abs(accel[:, k]) / lim)
    return ratio_v.reshape(n_seg, 5).max(axis=1), ratio_a.reshape(n_seg, 5).max(axis=1)
