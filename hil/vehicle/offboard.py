"""Offboard setpoints: decoding SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT as PX4 does, into
local NED (m, m/s, m/s^2, rad).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from flatuav.geodesy import Home

M = mavlink2


@dataclass
class OffboardSetpoint:
    """The last valid offboard setpoint (local NED; None = not controlled)."""

    received_s: float
    position: np.ndarray | None
    velocity: np.ndarray | None
    acceleration: np.ndarray | None
    yaw_rad: float | None
    yaw_rate_rad_s: float | None


def decode_local_ned(msg, t_s: float, here_ned_m: np.ndarray,
                     yaw_rad: float) -> OffboardSetpoint | None:
    """SET_POSITION_TARGET_LOCAL_NED -> setpoint, or None if invalid / not for us.

    PX4 (``src/modules/mavlink/mavlink_receiver.cpp``, ``handle_message_set_position_target_local_ned``)
    reads the type_mask bits: 0-2 ignore position x/y/z, 3-5 velocity, 6-8 acceleration, 10 yaw,
    11 yaw rate (MAVSDK's position + yaw setpoint is 0x09F8). A NaN in a field that is used makes the
    setpoint invalid (ignored). Frames: LOCAL_NED (1), LOCAL_OFFSET_NED (7, relative to the current
    position), BODY_NED / BODY_OFFSET_NED / BODY_FRD (8, 9, 12: rotated by the current yaw). Output
    in local NED (m, m/s, m/s^2, rad). The commander's loss timeout is COM_OF_LOSS_T (s).
    """
    if msg.target_system not in (0, 1):
        return None
    mask = int(msg.type_mask)
    vals = [msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, msg.afx, msg.afy, msg.afz]
    if not all(math.isfinite(v) for i, v in enumerate(vals) if not mask & (1 << i)):
        return None
    frame = int(msg.coordinate_frame)
    pos = None if mask & 0b111 else np.array(vals[0:3], dtype=float)
    vel = None if mask & 0b111000 else np.array(vals[3:6], dtype=float)
    acc = None if mask & 0b111000000 else np.array(vals[6:9], dtype=float)
    yaw = None if mask & 1024 or not math.isfinite(msg.yaw) else float(msg.yaw)
    yaw_rate = None if mask & 2048 or not math.isfinite(msg.yaw_rate) else float(msg.yaw_rate)
    here = np.asarray(here_ned_m, dtype=float)
    if frame in (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED, M.MAV_FRAME_BODY_FRD):
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        vel = rot @ vel if vel is not None else None
        acc = rot @ acc if acc is not None else None
        pos = here + rot @ pos if pos is not None else None
    elif frame == M.MAV_FRAME_LOCAL_OFFSET_NED:
        pos = here + pos if pos is not None else None
    elif frame != M.MAV_FRAME_LOCAL_NED:
        return None
    return OffboardSetpoint(t_s, pos, vel, acc, yaw, yaw_rate)


def decode_global_int(msg, t_s: float, home: Home) -> OffboardSetpoint | None:
    """SET_POSITION_TARGET_GLOBAL_INT (degE7, m AMSL or relative) -> local NED setpoint."""
    if msg.target_system not in (0, 1):
        return None
    mask = int(msg.type_mask)
    pos = None
    if not mask & 0b111:
        if not math.isfinite(msg.alt):
            return None
        north, east = home.to_ned(msg.lat_int * 1e-7, msg.lon_int * 1e-7)
        rel = msg.coordinate_frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                       M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
        pos = np.array([north, east, -msg.alt if rel else home.alt_m - msg.alt])
    vel = None if mask & 0b111000 else np.array([msg.vx, msg.vy, msg.vz], dtype=float)
    if vel is not None and not np.all(np.isfinite(vel)):
        return None
    yaw = None if mask & 1024 or not math.isfinite(msg.yaw) else float(msg.yaw)
    return OffboardSetpoint(t_s, pos, vel, None, yaw, None)
