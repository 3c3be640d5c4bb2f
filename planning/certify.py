"""Certification of a timed path: every bound checked densely in time and through the convex hull.
Frame: PX4 local NED (m, m/s, ...); time s.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from .constraints import ConstraintCheck, worst_sample_entry
from .limits import Limits
from .timing import Timing, flat_output_derivatives, sample_times

__all__ = ["all_hold", "certify_timing", "hull_span_bounds", "violations"]

DEFAULT_RATE_HZ = 1000.0


def _entry(
    kind: str,
    limit: float,
    values: np.ndarray,
    t: np.ndarray,
    units: str,
    method: str,
    hull_bound: float | None = None,
) -> ConstraintCheck:
    """Dense entry (lower bounds strict: clearance must stay positive) plus the hull verdict."""
    entry = worst_sample_entry(kind, limit, values, t, units, method, strict=kind != "upper")
    if hull_bound is None:
        hull_holds = None
    else:
        hull_holds = bool(hull_bound <= limit) if kind == "upper" else bool(hull_bound > limit)
    return replace(
        entry, hull_bound=None if hull_bound is None else float(hull_bound), hull_holds=hull_holds
    )


def hull_span_bounds(
    curve: Any, u_lo: np.ndarray, u_hi: np.ndarray, values: np.ndarray
) -> np.ndarray:
    """Max of per-control-point ``values`` over the control points active on ``[u_lo, u_hi]``.

    ``curve`` is a B-spline (``degree``, ``knots``, ``n_ctrl``); on a knot span ``[T_j, T_j+1)``
    the curve lies in the hull of control points ``j - degree .. j``, so for a convex function
    ``g`` of the point (a norm, a coordinate) ``g(curve(u)) <= max g(P_i)`` over those points.
    """
    deg, knots = int(curve.degree), np.asarray(curve.knots)
    m = int(curve.control_points.shape[0])
    lo_span = np.clip(np.searchsorted(knots, u_lo, side="right") - 1, deg, m - 1)
    hi_span = np.clip(np.searchsorted(knots, u_hi, side="left") - 1, deg, m - 1)
    hi_span = np.maximum(hi_span, lo_span)
    idx = np.arange(m)
    mask = (idx[None, :] >= (lo_span - deg)[:, None]) & (idx[None, :] <= hi_span[:, None])
    return np.where(mask, np.asarray(values)[None, :], -np.inf).max(axis=1)


def _hull_curves(path: Any) -> list[Any] | None:
    if not hasattr(path, "derivative_curve"):
        return None
    try:
        return [path.derivative_curve(k) for k in (1, 2, 3)]
    except (AttributeError, TypeError, ValueError):
        return None


def _timing_segment_bounds(
    timing: Timing, t_dense: np.ndarray, dense: dict[str, np.ndarray]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
    """Per timing segment: u range, max u_dot, max |u_ddot|, max |u_dddot|; rigorous flag."""
    u = timing.grid_u
    if timing.method == "uniform":
        c = float(timing.sdot[0])
        return u[:-1], u[1:], np.array([c]), np.array([0.0]), np.array([0.0]), True
    sd = timing.sdot
    if timing.piecewise_constant_uddot:
        sdd = np.abs(np.diff(sd**2) / (2.0 * np.diff(u)))
        return u[:-1], u[1:], np.maximum(sd[:-1], sd[1:]), sdd, np.zeros_like(sdd), True
    seg = np.clip(np.searchsorted(timing.t_grid, t_dense, side="right") - 1, 0, len(u) - 2)
    n = len(u) - 1
    out = []
    for key in ("u_dot", "u_ddot", "u_dddot"):
        acc = np.zeros(n)
        np.maximum.at(acc, seg, np.abs(dense[key]))
        out.append(acc)
    out[0] = np.maximum(out[0], np.maximum(sd[:-1], sd[1:]))
    return u[:-1], u[1:], out[0], out[1], out[2], False


def certify_timing(
    path: Any,
    timing: Timing,
    limits: Limits,
    *,
    rate_hz: float = DEFAULT_RATE_HZ,
    obstacles: Sequence[Any] = (),
    clearance_m: float | None = None,
) -> dict[str, ConstraintCheck]:
    """Check every bound of ``limits`` (and eq. 18 clearance) for ``path`` timed by ``timing``.

    Parameters
    ----------
    path:
        Flat-output path (``evaluate``, ``domain``; ``derivative_curve`` for the hull check).
    timing:
        From :func:`flatuav.planning.timing.time_optimal` or :func:`flatuav.planning.timing.uniform_scaling`.
    limits:
        The bounds.
    rate_hz:
        Dense check rate, at least 1000 Hz.
    obstacles:
        Objects with ``distance_m(points_ned_m) -> distances to the surface`` (e.g.
        :class:`flatuav.planning.spec.Obstacle`).
    clearance_m:
        Required distance from the vehicle centre to every obstacle surface (eq. 18: arm length
        + margin); ``None`` = 0.

    Returns
    -------
    dict
        ``{name: ConstraintCheck}`` (see Notes); names ``speed``, ``climb_rate``,
        ``descent_rate``, ``accel``, optionally ``jerk``, ``yaw_rate``, ``arm_rate``, ``vx``,
        ``vy``, ``ax``, ``ay``, and ``clearance_<i>`` per obstacle.

    Notes
    -----
    Frame: PX4 local NED (m, m/s, ...); time s. The result is the ``constraints`` block of PLAN.json:
    one entry per bound ``{"kind", "limit", "max", "margin", "where", "holds", "method", "units",
    "hull_bound", "hull_holds"}`` where ``max`` is the worst value found (the minimum for lower bounds
    such as obstacle clearance), ``margin`` is how far inside the bound it stays (negative: violated),
    ``where`` the time of the worst value (s) and ``holds`` the dense verdict.

    Two methods:

    * **dense**: the chain-rule derivatives evaluated on a time grid of at least 1 kHz (default 1 kHz;
      the grid includes both ends).
    * **convex hull** (``hull_bound``): a B-spline's derivative of order k lies in the convex hull of
      its derivative control points on each knot span, so on any ``u`` interval ``|q^(k)(u)|`` is at
      most the largest norm of the control points active there. For a uniform scaling (``u = t/T``)
      this bounds the trajectory directly (``|v| <= max|Q1| / T``, ``|a| <= max|Q2| / T^2``, ...): the
      hull certifies the bound for every instant, not only the samples. For the time-optimal timing the
      hull of the geometric derivatives is combined with the ``u_dot`` profile per timing segment
      (``u_ddot`` is constant and ``u_dot`` monotone there): ``|v| <= H1 max(u_dot)``,
      ``|a| <= H1 |u_ddot| + H2 max(u_dot)^2`` (triangle inequality),
      ``|j| <= 3 H2 max(u_dot) |u_ddot| + H3 max(u_dot)^3`` (inside segments). These are rigorous but
      conservative upper bounds: a time-optimal timing saturates the acceleration, so its hull bound is
      usually above the limit even though the bound holds (``hull_holds`` false does not mean
      violated). For the smoothed (jerk-limited) timing ``u_dot, u_ddot, u_dddot`` are bounded from the
      dense samples, so the hull bound there is not rigorous between samples; ``method`` says which.
    * obstacle clearance (eq. 18: distance from the vehicle centre to the obstacle surface > arm length
      + margin) is checked densely; between two samples the position moves at most
      ``max speed x dt``, so the guaranteed minimum is the sampled one less ``max speed x dt / 2``,
      reported as ``hull_bound`` for these entries.
    """
    if not rate_hz >= DEFAULT_RATE_HZ:
        raise ValueError(f"certification needs at least {DEFAULT_RATE_HZ:g} Hz, got {rate_hz}")
    t = sample_times(timing.duration_s, rate_hz, "certification")
    d = flat_output_derivatives(path, timing, t)
    v, a, j = d["velocity"], d["acceleration"], d["jerk"]
    speed = np.linalg.norm(v[:, :3], axis=1)
    dense_method = f"dense {rate_hz:g} Hz ({len(t)} samples)"

    curves = _hull_curves(path)
    hull: dict[str, float | None] = {}
    rigorous = False
    if curves is not None:
        u_lo, u_hi, sd_max, sdd_max, sddd_max, rigorous = _timing_segment_bounds(timing, t, d)
        q1, q2, q3 = (np.asarray(c.control_points) for c in curves)

        def span(c: Any, vals: np.ndarray) -> np.ndarray:
            return np.maximum(hull_span_bounds(c, u_lo, u_hi, vals), 0.0)

        h1 = span(curves[0], np.linalg.norm(q1[:, :3], axis=1))
        h2 = span(curves[1], np.linalg.norm(q2[:, :3], axis=1))
        h3 = span(curves[2], np.linalg.norm(q3[:, :3], axis=1))
        hull["speed"] = float(np.max(h1 * sd_max))
        hull["climb_rate"] = float(np.max(span(curves[0], -q1[:, 2]) * sd_max))
        hull["descent_rate"] = float(np.max(span(curves[0], q1[:, 2]) * sd_max))
        hull["accel"] = float(np.max(h1 * sdd_max + h2 * sd_max**2))
        hull["jerk"] = float(np.max(h1 * sddd_max + 3 * h2 * sd_max * sdd_max + h3 * sd_max**3))
        for name, col in (("yaw_rate", 3), ("arm_rate", 4), ("vx", 0), ("vy", 1)):
            if col >= q1.shape[1]:
                continue
            hull[name] = float(np.max(span(curves[0], np.abs(q1[:, col])) * sd_max))
        for name, col in (("ax", 0), ("ay", 1)):
            h1c = span(curves[0], np.abs(q1[:, col]))
            h2c = span(curves[1], np.abs(q2[:, col]))
            hull[name] = float(np.max(h1c * sdd_max + h2c * sd_max**2))
    if curves is None:
        method = dense_method + "; no convex-hull check (path is not a B-spline)"
    elif timing.method == "uniform":
        method = (
            dense_method + "; convex hull of derivative control points (exact for uniform timing)"
        )
    elif rigorous:
        method = dense_method + "; convex hull x u_dot profile (rigorous, conservative)"
    else:
        method = dense_method + "; convex hull x sampled u_dot/u_ddot/u_dddot (not rigorous)"

    out: dict[str, ConstraintCheck] = {}

    def add(name: str, kind: str, limit: float | None, values: np.ndarray, units: str) -> None:
        if limit is not None:
            out[name] = _entry(kind, limit, values, t, units, method, hull.get(name))

    add("speed", "upper", limits.speed_m_s, speed, "m/s")
    add("climb_rate", "upper", limits.climb_rate_m_s, -v[:, 2], "m/s")
    add("descent_rate", "upper", limits.descent_rate_m_s, v[:, 2], "m/s")
    add("accel", "upper", limits.accel_m_s2, np.linalg.norm(a[:, :3], axis=1), "m/s^2")
    add("jerk", "upper", limits.jerk_m_s3, np.linalg.norm(j[:, :3], axis=1), "m/s^3")
    add("yaw_rate", "upper", limits.yaw_rate_rad_s, np.abs(v[:, 3]), "rad/s")
    add("arm_rate", "upper", limits.arm_rate_rad_s, np.abs(v[:, 4]), "rad/s")
    add("vx", "upper", limits.vx_max_m_s, np.abs(v[:, 0]), "m/s")
    add("vy", "upper", limits.vy_max_m_s, np.abs(v[:, 1]), "m/s")
    add("ax", "upper", limits.ax_max_m_s2, np.abs(a[:, 0]), "m/s^2")
    add("ay", "upper", limits.ay_max_m_s2, np.abs(a[:, 1]), "m/s^2")

    need = 0.0 if clearance_m is None else float(clearance_m)
    pos = d["position"][:, :3]
    drift = float(speed.max()) * 0.5 * float(np.max(np.diff(t))) if len(t) > 1 else 0.0
    for i, obs in enumerate(obstacles):
        dist = np.asarray(obs.distance_m(pos), dtype=float)
        entry = _entry(
            "lower",
            need,
            dist,
            t,
            "m",
            dense_method + "; guaranteed min = sampled min - max speed x dt/2",
        )
        guaranteed = float(dist.min() - drift)
        out[f"clearance_{i}"] = replace(
            entry,
            hull_bound=guaranteed,
            hull_holds=bool(guaranteed > need),
            obstacle=obs.to_dict() if hasattr(obs, "to_dict") else {"repr": repr(obs)},
        )
    return out


def all_hold(constraints: Mapping[str, ConstraintCheck]) -> bool:
    """True when every entry's dense verdict ``holds``."""
    return all(c.holds for c in constraints.values())


def violations(constraints: Mapping[str, ConstraintCheck]) -> list[str]:
    """One line per violated entry: name, worst value, limit and time."""
    lines = []
    for name, c in constraints.items():
        if not c.holds:
            rel = "above" if c.kind == "upper" else "below"
            lines.append(
                f"{name} = {c.worst:.4g} {c.units} at t = {c.where_s:.3f} s is "
                f"{rel} its bound {c.limit:.4g}"
            )
    return lines


def certify_dynamics(
    path: Any, timing: Timing, vehicle: Any, *, rate_hz: float = DEFAULT_RATE_HZ
) -> dict[str, ConstraintCheck]:
    """Thrust, rotor-force and tilt feasibility of the flatness map on a dense time grid.

    Runs :func:`flatuav.planning.flatness.flatness_map` at ``rate_hz`` (angular acceleration by numerical
    differentiation of the body rates at that rate) and returns its per-constraint summary.
    A plain time-optimal timing switches its acceleration instantly (bang-bang), which asks for
    an instant change of attitude: expect ``rotor_force_*`` to fail there unless the timing was
    jerk-limited (``Limits.jerk_m_s3``).
    """
    from .flatness import flatness_map

    t = sample_times(timing.duration_s, rate_hz, "flatness-map")
    d = flat_output_derivatives(path, timing, t)
    res = flatness_map(
        d["acceleration"][:, :3],
        d["jerk"][:, :3],
        d["position"][:, 3],
        d["velocity"][:, 3],
        vehicle,
        t_s=t,
        arm_angle_rad=d["position"][:, 4],
    )
    method = f"flatness map, dense {rate_hz:g} Hz ({len(t)} samples)"
    return {name: replace(entry, method=method) for name, entry in res.summary().items()}
