"""The HIL bridge's compiled per-step kernel: ground contact and the truth its sensors read.
Frames: local NED (home at the origin), body FRD; SI units (layout of the output in :data:`TRUTH`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from flatuav.frames import (
    GRAVITY_M_S2,
    euler_to_quaternion_floats,
    euler_to_rotation_floats,
    quaternion_to_euler_floats,
    quaternion_to_rotation_floats,
)

from .. import fast_cache  # noqa: F401  (drops stale numba caches before compiling)
from ..fast_dynamics import pseudo_acceleration

#: Slices of the kernel's output vector (float64): what the bridge's sensors and recorder read.
TRUTH = {
    "position_ned_m": slice(0, 3),
    "velocity_ned_m_s": slice(3, 6),
    "acceleration_ned_m_s2": slice(6, 9),  # kinematic acceleration of B
    "quaternion_wxyz": slice(9, 13),  # body FRD -> NED, Hamilton
    "angular_velocity_frd_rad_s": slice(13, 16),
    "specific_force_frd_m_s2": slice(16, 19),  # the accelerometer's truth
    "magnetic_field_frd_gauss": slice(19, 22),  # the configured NED field in body axes
    "on_ground": slice(22, 23),  # 1.0 when resting on the ground
    "heading_rad": slice(23, 24),  # yaw of the quaternion (ZYX), as the recorder logs it
}
TRUTH_SIZE = 24

_euler_to_quaternion = njit(cache=True)(euler_to_quaternion_floats)
_euler_to_rotation = njit(cache=True)(euler_to_rotation_floats)
_quaternion_to_rotation = njit(cache=True)(quaternion_to_rotation_floats)
_quaternion_to_euler = njit(cache=True)(quaternion_to_euler_floats)


@njit(cache=True)
def ground_and_truth(x: np.ndarray, force_cmd: np.ndarray, arm_torque: float, ext: np.ndarray,
                     prm: np.ndarray, resting_xy: np.ndarray, hold_xy: bool,
                     mag_ned_gauss: np.ndarray, out: np.ndarray) -> bool:
    """Apply the flat ground at z = 0 to the 18-state ``x`` (in place), then write the truth of
    the step into ``out`` (:data:`TRUTH`); True when the vehicle rests on the ground.

    Parameters
    ----------
    x:
        The plant's 18-state after the step (:mod:`flatuav.hil.fast_dynamics`: Euler ZYX rad,
        position NED m, arm rad, body rates FRD rad/s, body velocity FRD m/s, arm rate, rotor speeds).
    force_cmd, arm_torque, ext, prm:
        The inputs held over the step (rotor force commands N, arm torque N m, the external
        generalized force, the model's constants): the pseudo-acceleration is evaluated under them.
    resting_xy, hold_xy:
        North and east (m) before the step; with ``hold_xy`` (resting before the step, under
        drag) friction holds the vehicle there.
    mag_ned_gauss:
        The magnetic field in NED (gauss).
    out:
        (:data:`TRUTH_SIZE`,) output.

    Notes
    -----
    The ground (as ``HilBridge``'s): no sinking; resting on it levels the vehicle and stops it.
    Resting, the accelerometer reads ``R^T (0, 0, -g0)`` (standard gravity); flying, the specific force at B:
    ``p'[3:6] + w x v - R^T (0, 0, g)`` (body FRD; ``p'`` the pseudo-acceleration, eq. 1). The
    NED velocity and acceleration are ``R v`` and ``R (p'[3:6] + w x v)`` with R of the Euler angles.
    Every operation is the one of the numpy code this replaces, in its order, except ``R @ v``
    (OpenBLAS sums its 3 products in its own order, with FMA): those 6 values may differ from it
    in the last bit (relative 2.2e-16).
    """
    on_ground = x[5] >= 0.0
    if on_ground:
        if hold_xy:
            x[3] = resting_xy[0]
            x[4] = resting_xy[1]
        x[5] = 0.0
        x[0] = 0.0
        x[1] = 0.0
        for i in range(7, 13):
            x[i] = 0.0
        if abs(x[13]) < 1e-3:
            x[13] = 0.0
    pdot = np.empty(7)
    pseudo_acceleration(x, force_cmd, arm_torque, ext, prm, pdot)
    phi, theta, psi = x[0], x[1], x[2]
    p, q, r = x[7], x[8], x[9]
    u, v, w = x[10], x[11], x[12]
    # w x v (body FRD), as flatuav.hil.plant's cross product
    cx, cy, cz = q * w - r * v, r * u - p * w, p * v - q * u
    ax, ay, az = pdot[3] + cx, pdot[4] + cy, pdot[5] + cz
    rot = _euler_to_rotation(phi, theta, psi)
    out[0], out[1], out[2] = x[3], x[4], x[5]
    out[3] = rot[0] * u + rot[1] * v + rot[2] * w
    out[4] = rot[3] * u + rot[4] * v + rot[5] * w
    out[5] = rot[6] * u + rot[7] * v + rot[8] * w
    out[6] = rot[0] * ax + rot[1] * ay + rot[2] * az
    out[7] = rot[3] * ax + rot[4] * ay + rot[5] * az
    out[8] = rot[6] * ax + rot[7] * ay + rot[8] * az
    qw, qx, qy, qz = _euler_to_quaternion(phi, theta, psi)
    out[9], out[10], out[11], out[12] = qw, qx, qy, qz
    out[13], out[14], out[15] = p, q, r
    # R^T @ vector as numpy's (OpenBLAS) transposed product: column sums from +0.0, left to right
    rq = _quaternion_to_rotation(qw, qx, qy, qz)
    if on_ground:  # standard gravity, as the bridge has always given PX4 at rest
        for i in range(3):
            out[16 + i] = 0.0 + rq[i] * 0.0 + rq[3 + i] * 0.0 + rq[6 + i] * -GRAVITY_M_S2
    else:  # the model's gravity in body axes, as flatuav.hil.model.gravity_body
        g = prm[10]
        gx = g * -math.sin(theta)
        gy = g * (math.sin(phi) * math.cos(theta))
        gz = g * (math.cos(phi) * math.cos(theta))
        out[16] = ax - gx
        out[17] = ay - gy
        out[18] = az - gz
    for i in range(3):
        out[19 + i] = (0.0 + rq[i] * mag_ned_gauss[0] + rq[3 + i] * mag_ned_gauss[1]
                       + rq[6 + i] * mag_ned_gauss[2])
    out[22] = 1.0 if on_ground else 0.0
    out[23] = _quaternion_to_euler(qw, qx, qy, qz)[2]
    return on_ground
