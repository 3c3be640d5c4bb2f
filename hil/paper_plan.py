"""The grasp path for Figure 13 when no PLAN.json is given: the paper's control points.
Frame: NED, x north = the paper's x, y = 0, z = -height (m); 50 Hz samples.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import BSpline

PAPER_CONTROL_POINTS_XH = np.array(
    [(0, 10), (2, 5.3), (4, 2), (6, 0.6), (8, 0.6), (10, 2), (12, 5.3), (14, 10)], dtype=float
)
DURATION_S = 20.0
RATE_HZ = 50.0


def paper_plan_samples(duration_s: float = DURATION_S, rate_hz: float = RATE_HZ) -> dict[str, np.ndarray]:
    """PLAN.json-style sample columns (t, x, y, z, vx.., ax.., yaw, arm_angle, arm_rate).

    Notes
    -----
    Section 3.2: start (0, 10), grip (7, 0.5), end (14, 10) in the paper's (x, height) plane, and the
    six control points (2, 5.3), (4, 2), (6, 0.6), (8, 0.6), (10, 2), (12, 5.3). We take the clamped
    cubic B-spline with control polygon start, the six points, end (knots uniform in u), and time it
    with the quintic smoothstep ``u(t) = 10 s^3 - 15 s^4 + 6 s^5``, ``s = t / T``, ``T = 20 s`` (rest
    to rest), sampled at 50 Hz. NED: x north = the paper's x, y = 0, z = -height. Yaw 0; the arm
    tilts to 0.5 rad around the grip (a smooth bump) and back. A real plan from ``flatuav plan``
    (PLAN.json) replaces this when given to ``flatuav paper-sim --plan``.
    """
    ctrl = PAPER_CONTROL_POINTS_XH
    degree = 3
    n = len(ctrl)
    inner = np.linspace(0.0, 1.0, n - degree + 1)
    knots = np.concatenate([[0.0] * degree, inner, [1.0] * degree])
    spline = BSpline(knots, ctrl, degree)
    t = np.arange(0.0, duration_s + 1e-9, 1.0 / rate_hz)
    s = t / duration_s
    u = 10 * s**3 - 15 * s**4 + 6 * s**5
    du = (30 * s**2 - 60 * s**3 + 30 * s**4) / duration_s
    ddu = (60 * s - 180 * s**2 + 120 * s**3) / duration_s**2
    pos = spline(u)
    d1 = spline.derivative(1)(u)
    d2 = spline.derivative(2)(u)
    vel = d1 * du[:, None]
    acc = d2 * du[:, None] ** 2 + d1 * ddu[:, None]
    arm = 0.5 * np.exp(-(((t - duration_s / 2) / (duration_s / 8)) ** 2))
    arm_rate = np.gradient(arm, t)
    zeros = np.zeros_like(t)
    return {
        "t": t, "x": pos[:, 0], "y": zeros, "z": -pos[:, 1],
        "vx": vel[:, 0], "vy": zeros, "vz": -vel[:, 1],
        "ax": acc[:, 0], "ay": zeros, "az": -acc[:, 1],
        "yaw": zeros, "arm_angle": arm, "arm_rate": arm_rate,
    }  # fmt: skip
