"""Attitude maths for log analysis: tilt and angle wrapping (Euler angles: :mod:`flatuav.frames`).

Frames: quaternions are Hamilton, w first (PX4 order), rotating body FRD into local NED; radians.
"""

from __future__ import annotations

import numpy as np


def tilt_angle(q_wxyz: np.ndarray) -> np.ndarray:
    """Angle (rad) between body z and NED z (down): ``acos(R33)``, R33 = 1 - 2(x^2 + y^2)."""
    q = np.asarray(q_wxyz, dtype=float).reshape(-1, 4)
    norm2 = np.sum(q * q, axis=1)
    norm2[norm2 == 0] = np.nan
    r33 = 1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2) / norm2
    return np.arccos(np.clip(r33, -1.0, 1.0))


def wrap_pi(angle_rad: np.ndarray) -> np.ndarray:
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(angle_rad, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi
