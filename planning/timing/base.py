"""The timing of a path (:class:`Timing`, ``t -> u(t)``), the :class:`FlatPath` it times, and the
chain rule from a timing to flat-output derivatives and the plan's sample columns.
Frame: PX4 local NED (x, y, z m; yaw, arm angle rad); time in s from the manoeuvre start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from scipy.interpolate import BPoly, PPoly

from flatuav.errors import InputError
from flatuav.validate import grid_points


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


def check_path(path: FlatPath, name: str = "path") -> tuple[float, float]:
    """``(u0, u1)`` of ``path``, checked finite and increasing.

    Raises
    ------
    flatuav.errors.InputError
        No ``domain``/``evaluate``, or a domain that is not finite and increasing.
    """
    try:
        u0, u1 = (float(v) for v in path.domain)
    except (AttributeError, TypeError, ValueError):
        raise InputError(f"{name}: needs a domain (u0, u1) and evaluate(u, derivative)") from None
    if not (math.isfinite(u0) and math.isfinite(u1) and u1 > u0):
        raise InputError(f"{name}: domain must be finite and increasing, got ({u0}, {u1})")
    return u0, u1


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


def _five(q: np.ndarray) -> np.ndarray:
    """Pad a position-only ``(n, 3)`` path with zero yaw and arm angle to ``(n, 5)``."""
    q = np.asarray(q, dtype=float)
    if q.shape[1] >= 5:
        return q
    return np.hstack([q, np.zeros((q.shape[0], 5 - q.shape[1]))])


def flat_output_derivatives(path: Any, timing: Timing, t: np.ndarray) -> dict[str, np.ndarray]:
    """Flat outputs and their time derivatives at times ``t`` (s), each ``(len(t), 5)``.

    Chain rule with ``qk`` the k-th path derivative in ``u``: ``v = q1 u_dot``,
    ``a = q1 u_ddot + q2 u_dot^2``, ``j = q1 u_dddot + 3 q2 u_dot u_ddot + q3 u_dot^3``.

    Keys ``position`` (x, y, z, yaw, arm), ``velocity``, ``acceleration``, ``jerk``, plus
    ``u``, ``u_dot``, ``u_ddot``, ``u_dddot``. A position-only path (3 columns) gets zero yaw and
    arm angle. Inside plain-TOPP segments ``u_dddot = 0``; the
    jumps of ``u_ddot`` at the nodes (bang-bang switches) carry no jerk impulse here.
    """
    t = np.atleast_1d(np.asarray(t, dtype=float))
    u = timing.u(t)
    ud, udd, uddd = timing.u_dot(t), timing.u_ddot(t), timing.u_dddot(t)
    evaluate = fast_evaluator(path)
    q0, q1, q2, q3 = (_five(evaluate(u, k)) for k in range(4))
    c1, c2, c3 = ud[:, None], udd[:, None], uddd[:, None]
    return {
        "u": u,
        "u_dot": ud,
        "u_ddot": udd,
        "u_dddot": uddd,
        "position": q0,
        "velocity": q1 * c1,
        "acceleration": q1 * c2 + q2 * c1**2,
        "jerk": q1 * c3 + 3.0 * q2 * c1 * c2 + q3 * c1**3,
    }


def sample_times(duration_s: float, rate_hz: float, what: str = "sample") -> np.ndarray:
    """``0, 1/rate, 2/rate, ...`` up to ``duration_s``, with ``duration_s`` itself appended.

    ``what`` names the grid when its size is above the ceiling
    (:attr:`flatuav.validate.Ceilings.timing_grid_points`, checked before allocating).
    """
    if not (rate_hz > 0 and math.isfinite(rate_hz)):
        raise InputError(f"rate_hz must be positive and finite, got {rate_hz}")
    grid_points(duration_s, rate_hz, what)
    dt = 1.0 / rate_hz
    n = int(math.floor(duration_s / dt + 1e-9))
    t = np.arange(n + 1) * dt
    if duration_s - t[-1] > 1e-6:
        t = np.append(t, duration_s)
    else:
        t[-1] = duration_s if n > 0 else t[-1]
    return t


def sample_columns(
    path: Any,
    timing: Timing,
    rate_hz: float = 50.0,
    times: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Plan columns at ``rate_hz`` (the paper's 0.02 s control period by default).

    Returns ``t, x, y, z, vx, vy, vz, ax, ay, az, jx, jy, jz, yaw, yaw_rate, arm_angle,
    arm_rate`` (NED, SI; see :mod:`flatuav.planning.plan_io`); ``gripper`` is the planner's job.
    """
    t = sample_times(timing.duration_s, rate_hz) if times is None else np.asarray(times, float)
    d = flat_output_derivatives(path, timing, t)
    p, v, a, j = d["position"], d["velocity"], d["acceleration"], d["jerk"]
    out: dict[str, np.ndarray] = {"t": t}
    for i, name in enumerate("xyz"):
        out[name] = p[:, i]
    for prefix, arr in (("v", v), ("a", a), ("j", j)):
        for i, axis in enumerate("xyz"):
            out[prefix + axis] = arr[:, i]
    out["yaw"], out["yaw_rate"] = p[:, 3], v[:, 3]
    out["arm_angle"], out["arm_rate"] = p[:, 4], v[:, 4]
    return out
