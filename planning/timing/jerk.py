"""Jerk-bounded timing: the bang-bang TOPP profile smoothed to C2, then slowed until jerk holds.

Method in :func:`smoothed_for_jerk`. Frame: PX4 local NED (m, rad); time in s.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import BPoly, BSpline, make_lsq_spline

from flatuav.errors import InputError
from flatuav.validate import CEILINGS

from ..limits import Limits
from .base import FlatPath, Timing
from .uniform import check_duration, scaled, slowdown_factor


def smoothed_for_jerk(path: FlatPath, timing: Timing, limits: Limits) -> Timing:
    """Smooth the TOPP profile ``timing`` to C2 and slow it uniformly until every bound holds.

    ``x(u) = u_dot^2`` is fitted by a least-squares cubic B-spline (6..36 inner knots tried, the
    shortest feasible kept), turned into a C3 ``u(t)`` (degree-7 Hermite pieces) and stretched in
    time by :func:`.uniform.slowdown_factor` so that speed, acceleration and ``limits.jerk_m_s3``
    hold. Returns ``method="topp-smoothed"``.
    """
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
        if not cand.duration_s <= CEILINGS.plan_duration_s:
            continue  # a fit that nearly stops somewhere; its slow-down grid would be huge
        factor = slowdown_factor(path, cand, limits)
        cand = scaled(cand, factor)
        if best is None or cand.duration_s < best.duration_s:
            cand.info.update(
                smoothing_inner_knots=n_inner,
                slowdown_factor=factor,
                topp_duration_s=timing.duration_s,
            )
            best = cand
    if best is None:
        raise InputError("path: could not smooth the time-optimal profile for the jerk bound")
    check_duration(best.duration_s, path, limits)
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
