"""Chain rule from a timing ``t -> u(t)`` to flat-output derivatives, and the plan's sample columns.

Frame: PX4 local NED (x, y, z in m; yaw, arm angle in rad); time in s from the manoeuvre start.
``v = q1 u_dot``, ``a = q1 u_ddot + q2 u_dot^2``, ``j = q1 u_dddot + 3 q2 u_dot u_ddot +
q3 u_dot^3`` with ``qk`` the k-th path derivative in ``u``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from flatuav.errors import InputError

from .topp_kernel import fast_evaluator

if TYPE_CHECKING:
    from .timing import Timing


def _five(q: np.ndarray) -> np.ndarray:
    """Pad a position-only ``(n, 3)`` path with zero yaw and arm angle to ``(n, 5)``."""
    q = np.asarray(q, dtype=float)
    if q.shape[1] >= 5:
        return q
    return np.hstack([q, np.zeros((q.shape[0], 5 - q.shape[1]))])


def flat_output_derivatives(path: Any, timing: Timing, t: np.ndarray) -> dict[str, np.ndarray]:
    """Flat outputs and their time derivatives at times ``t`` (s), each ``(len(t), 5)``.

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


def sample_times(duration_s: float, rate_hz: float) -> np.ndarray:
    """``0, 1/rate, 2/rate, ...`` up to ``duration_s``, with ``duration_s`` itself appended."""
    if not (rate_hz > 0 and math.isfinite(rate_hz)):
        raise InputError(f"rate_hz must be positive and finite, got {rate_hz}")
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
