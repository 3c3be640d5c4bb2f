"""Attitude maths for log analysis: quaternion → Euler angles, tilt, angle wrapping.

Frames: quaternions are Hamilton, w first (PX4 order), rotating body FRD into local NED. Euler
angles are PX4's ZYX convention (``matrix::Eulerf``): yaw about NED z (clockwise from north seen
from above), then pitch, then roll. All angles in radians unless a name ends in ``_deg``.
"""

from __future__ import annotations

import numpy as np


def quaternion_to_euler(q_wxyz: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (rad) of unit quaternions, PX4's ZYX convention.

    Parameters
    ----------
    q_wxyz:
        (N, 4) quaternions, w first, body FRD → NED. Normalised here (logged values drift).

    Returns
    -------
    numpy.ndarray
        (N, 3) columns roll, pitch, yaw in rad; yaw in (-pi, pi].
    """
    q = np.asarray(q_wxyz, dtype=float).reshape(-1, 4)
    norm = np.linalg.norm(q, axis=1, keepdims=True)
    norm[norm == 0] = np.nan
    w, x, y, z = (q / norm).T
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.column_stack([roll, pitch, yaw])


def euler_to_quaternion(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """(N, 4) w-first quaternions (body FRD → NED) from ZYX Euler angles in rad."""
    cr, sr = np.cos(np.asarray(roll) / 2), np.sin(np.asarray(roll) / 2)
    cp, sp = np.cos(np.asarray(pitch) / 2), np.sin(np.asarray(pitch) / 2)
    cy, sy = np.cos(np.asarray(yaw) / 2), np.sin(np.asarray(yaw) / 2)
    return np.column_stack([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ])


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
