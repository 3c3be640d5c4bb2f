"""Rotations and axis conventions shared by every package: quaternion, ZYX Euler, rotation matrix.
Frames: quaternions Hamilton, w first (PX4's order), body FRD -> local NED; Euler angles PX4's ZYX
(``matrix::Eulerf``: yaw about NED z, then pitch, then roll), radians.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "GRAVITY_M_S2", "euler_to_quaternion", "frd_to_flu", "ned_to_enu", "enu_to_ned",
    "quaternion_to_euler", "quaternion_to_rotation", "rotation_to_quaternion",
    "euler_to_quaternion_floats", "euler_to_rotation_floats", "quaternion_to_euler_floats",
    "quaternion_to_rotation_floats",
]  # fmt: skip

#: Standard gravity, m/s² (ISO 80000-3; PX4's ``CONSTANTS_ONE_G``), along +z of NED.
GRAVITY_M_S2 = 9.80665


def quaternion_to_euler(q_wxyz: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (rad, ZYX) of quaternions rotating body FRD into NED.

    Parameters
    ----------
    q_wxyz:
        (..., 4) Hamilton quaternions, w first. Normalised here (logged values drift); a zero
        quaternion gives NaN.

    Returns
    -------
    numpy.ndarray
        (..., 3) roll, pitch, yaw in rad: roll and yaw in (-pi, pi], pitch in [-pi/2, pi/2]
        (the sine is clipped to [-1, 1] so a unit quaternion at gimbal lock gives +-pi/2).
    """
    q = np.asarray(q_wxyz, dtype=float)
    if q.shape == (4,):  # one quaternion (a control loop's tick): floats, no array overhead
        return np.array(quaternion_to_euler_floats(*q.tolist()))
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q / np.where(norm == 0.0, np.nan, norm), -1, 0)
    sin_pitch = np.clip(2.0 * (w * y - z * x), -1.0, 1.0)
    return np.stack((np.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y)),
                     np.asin(sin_pitch),
                     np.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))), axis=-1)


def quaternion_to_euler_floats(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """:func:`quaternion_to_euler` of one quaternion (w first; normalised here) in plain floats
    (``math`` only: numba compiles it as it stands). NaN for a zero or non-finite quaternion.

    Returns
    -------
    tuple
        Roll, pitch, yaw (rad, ZYX).
    """
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if norm == 0.0 or not math.isfinite(norm):
        return (math.nan, math.nan, math.nan)
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    sin_pitch = max(-1.0, min(1.0, 2.0 * (w * y - z * x)))
    return (math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y)), math.asin(sin_pitch),
            math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def euler_to_quaternion(roll_rad, pitch_rad, yaw_rad) -> np.ndarray:
    """Quaternions (w first, body FRD -> NED) of ZYX Euler angles.

    Parameters
    ----------
    roll_rad, pitch_rad, yaw_rad:
        Scalars or arrays of one shape (broadcast), rad.

    Returns
    -------
    numpy.ndarray
        (..., 4) unit quaternions w, x, y, z: (4,) for scalars, (N, 4) for (N,) angles.
    """
    angles = [np.asarray(a, dtype=float) for a in (roll_rad, pitch_rad, yaw_rad)]
    if all(a.ndim == 0 for a in angles):  # one attitude (a control loop's tick): floats
        return np.array(euler_to_quaternion_floats(*(float(a) for a in angles)))
    cr, sr = np.cos(0.5 * angles[0]), np.sin(0.5 * angles[0])
    cp, sp = np.cos(0.5 * angles[1]), np.sin(0.5 * angles[1])
    cy, sy = np.cos(0.5 * angles[2]), np.sin(0.5 * angles[2])
    return np.stack((cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy), axis=-1)


def euler_to_quaternion_floats(roll_rad: float, pitch_rad: float,
                               yaw_rad: float) -> tuple[float, float, float, float]:
    """:func:`euler_to_quaternion` of one attitude in plain floats (``math`` only, so numba
    compiles it as it stands: the HIL bridge's per-step kernel, :mod:`flatuav.hil.bridge.step_kernel`).

    Returns
    -------
    tuple
        w, x, y, z (body FRD -> NED, Hamilton).
    """
    half_roll, half_pitch, half_yaw = 0.5 * roll_rad, 0.5 * pitch_rad, 0.5 * yaw_rad
    cr, sr = math.cos(half_roll), math.sin(half_roll)
    cp, sp = math.cos(half_pitch), math.sin(half_pitch)
    cy, sy = math.cos(half_yaw), math.sin(half_yaw)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def euler_to_rotation_floats(roll_rad: float, pitch_rad: float, yaw_rad: float) -> tuple[float, ...]:
    """``R = Rz(yaw) Ry(pitch) Rx(roll)`` (body FRD -> NED) of ZYX Euler angles (rad), row-major as
    9 floats (``math`` only: numba compiles it as it stands).

    Returns
    -------
    tuple
        r00, r01, r02, r10, ..., r22 with ``v_ned = R @ v_frd``.
    """
    cf, sf = math.cos(roll_rad), math.sin(roll_rad)
    ct, st = math.cos(pitch_rad), math.sin(pitch_rad)
    cp, sp = math.cos(yaw_rad), math.sin(yaw_rad)
    return (ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp,
            ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp,
            -st, sf * ct, cf * ct)


def quaternion_to_rotation(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrices R (body FRD -> NED: ``v_ned = R @ v_frd``) of quaternions.

    Parameters
    ----------
    q_wxyz:
        (..., 4) Hamilton quaternions, w first; normalised here.

    Returns
    -------
    numpy.ndarray
        (..., 3, 3) proper orthogonal matrices; the columns are the body axes in NED.
    """
    q = np.asarray(q_wxyz, dtype=float)
    if q.shape == (4,):  # one quaternion (a simulator's 4 ms step): floats, no array overhead
        return np.array(quaternion_to_rotation_floats(*q.tolist())).reshape(3, 3)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def quaternion_to_rotation_floats(w: float, x: float, y: float, z: float) -> tuple[float, ...]:
    """:func:`quaternion_to_rotation` of one quaternion (w first; normalised here) in plain floats,
    row-major as 9 floats (``math`` only: numba compiles it as it stands).

    Returns
    -------
    tuple
        r00, r01, r02, r10, ..., r22 with ``v_ned = R @ v_frd``.
    """
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    return (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y))


def rotation_to_quaternion(rot: np.ndarray) -> np.ndarray:
    """Quaternions (w first, w >= 0) of rotation matrices body FRD -> NED.

    Parameters
    ----------
    rot:
        (..., 3, 3) proper orthogonal matrices.

    Returns
    -------
    numpy.ndarray
        (..., 4) unit quaternions; each from the largest of w, x, y, z (Shepperd's method), so it
        stays accurate near 180° rotations.
    """
    r = np.asarray(rot, dtype=float)
    m00, m11, m22 = r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]
    # 4 * (w², x², y², z²) from the trace and the diagonal
    sq = np.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22,
                   1 - m00 - m11 + m22], axis=-1)  # fmt: skip
    k = np.argmax(sq, axis=-1)
    s = np.sqrt(np.maximum(np.take_along_axis(sq, k[..., None], axis=-1)[..., 0], 1e-300))
    d21, d02, d10 = r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]
    s01, s02, s12 = r[..., 0, 1] + r[..., 1, 0], r[..., 0, 2] + r[..., 2, 0], r[..., 1, 2] + r[..., 2, 1]
    cands = np.stack([
        np.stack([s * s, d21, d02, d10], axis=-1),
        np.stack([d21, s * s, s01, s02], axis=-1),
        np.stack([d02, s01, s * s, s12], axis=-1),
        np.stack([d10, s02, s12, s * s], axis=-1),
    ], axis=-2) / (2.0 * s[..., None, None])  # fmt: skip
    q = np.take_along_axis(cands, k[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def ned_to_enu(v_ned: np.ndarray) -> np.ndarray:
    """(..., 3) vectors NED (north, east, down) -> ENU (east, north, up); same units."""
    v = np.asarray(v_ned, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def enu_to_ned(v_enu: np.ndarray) -> np.ndarray:
    """(..., 3) vectors ENU (east, north, up) -> NED (north, east, down); same units."""
    return ned_to_enu(v_enu)  # the swap is its own inverse


def frd_to_flu(v_frd: np.ndarray) -> np.ndarray:
    """(..., 3) body vectors FRD (PX4) <-> FLU (ROS): y and z change sign; its own inverse."""
    v = np.asarray(v_frd, dtype=float)
    return np.stack([v[..., 0], -v[..., 1], -v[..., 2]], axis=-1)
