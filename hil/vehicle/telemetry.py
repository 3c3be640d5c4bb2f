"""Telemetry streams of the built-in vehicle: which messages go out at which rate, and how each is
built. Units and frames are MAVLink's: local NED metres, body FRD rad/s, degE7, mm, cm/s, cdeg.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from flatuav.frames import quaternion_to_euler
from flatuav.geodesy import Home

from .px4_modes import FlightMode, base_mode

M = mavlink2

ONBOARD_RATES_HZ: dict[int, float] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 20.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 5.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 5.0,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    M.MAVLINK_MSG_ID_ALTITUDE: 10.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 10.0,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 10.0,
}
NORMAL_RATES_HZ: dict[int, float] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 15.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 1.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    M.MAVLINK_MSG_ID_ALTITUDE: 1.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 1.0,
}

SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | M.MAV_SYS_STATUS_AHRS
    | M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_PREARM_CHECK
)

#: AUTOPILOT_VERSION.capabilities as PX4 sets them (``mavlink_main.cpp`` get_capabilities).
CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE | M.MAV_PROTOCOL_CAPABILITY_FTP * 0
    | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)
#: flight_sw_version 1.14.0 release (major<<24 | minor<<16 | patch<<8 | FIRMWARE_VERSION_TYPE_OFFICIAL)
FLIGHT_SW_VERSION = (1 << 24) | (14 << 16) | (0 << 8) | 255


@dataclass
class Snapshot:
    """Everything telemetry needs, in SI units (local NED, body FRD)."""

    t_s: float
    position_ned_m: np.ndarray
    velocity_ned_m_s: np.ndarray
    quaternion_wxyz: np.ndarray
    angular_velocity_frd_rad_s: np.ndarray
    armed: bool
    mode: FlightMode
    landed_state: int
    failsafe: bool
    battery_voltage_v: float
    battery_current_a: float
    battery_consumed_mah: float
    battery_remaining_pct: float
    thrust_fraction: float
    mission_seq: int
    mission_total: int
    mission_finished: bool
    servo_pulse_us: tuple[float, float, float]
    home: Home

    @cached_property
    def euler_rad(self) -> tuple[float, float, float]:
        """Roll, pitch, yaw (rad, ZYX) of the attitude."""
        roll, pitch, yaw = quaternion_to_euler(self.quaternion_wxyz).tolist()
        return roll, pitch, yaw

    @cached_property
    def lat_lon_deg(self) -> tuple[float, float]:
        """WGS-84 latitude, longitude (deg) of the position, PX4's projection about ``home``."""
        return self.home.to_lat_lon(float(self.position_ned_m[0]), float(self.position_ned_m[1]))


class StreamSchedule:
    """Per-link message intervals on the simulated clock.

    Default rates approximate PX4's stream configuration (``src/modules/mavlink/mavlink_main.cpp``,
    ``Mavlink::configure_streams_to_default``): the API link runs PX4's "onboard" profile (fast
    attitude/position), the GCS link the "normal" profile. Rates are per second of simulated time
    (PX4 in lockstep runs its streams on the simulated clock); SET_MESSAGE_INTERVAL changes them per
    link (-1 disables, 0 restores the default).

    Units and frames are MAVLink's: local NED metres, body FRD rad/s, degE7, mm, cm/s, cdeg.
    """

    def __init__(self, rates_hz: dict[int, float]) -> None:
        self.defaults = dict(rates_hz)
        self.interval_s = {mid: 1.0 / hz for mid, hz in rates_hz.items() if hz > 0}
        self.next_s = {mid: 0.0 for mid in self.interval_s}

    def set_interval(self, msg_id: int, interval_us: float, t_s: float = 0.0) -> bool:
        """SET_MESSAGE_INTERVAL semantics at simulated time ``t_s``; False for a message we cannot
        stream. The message then goes out at the multiples of its new interval (from ``t_s`` on),
        so when in a step the request came does not change when it is sent."""
        if msg_id not in self.defaults:
            return False
        if interval_us < 0:
            self.interval_s.pop(msg_id, None)
            self.next_s.pop(msg_id, None)
            return True
        interval = 1.0 / self.defaults[msg_id] if interval_us == 0 else max(interval_us * 1e-6, 1e-3)
        self.interval_s[msg_id] = interval
        self.next_s[msg_id] = math.ceil(t_s / interval - 1e-9) * interval
        return True

    def due(self, t_s: float) -> list[int]:
        out = []
        for mid, interval in self.interval_s.items():
            if t_s + 1e-9 >= self.next_s[mid]:
                out.append(mid)
                nxt = self.next_s[mid] + interval
                self.next_s[mid] = nxt if nxt > t_s else t_s + interval
        return out


def build(msg_id: int, mav: mavlink2.MAVLink, s: Snapshot):
    """Encode message ``msg_id`` from the snapshot; None if we do not produce it."""
    ms = int(s.t_s * 1000) & 0xFFFFFFFF
    us = int(s.t_s * 1e6)
    pos, vel = s.position_ned_m, s.velocity_ned_m_s
    lat, lon = s.lat_lon_deg
    alt_amsl = s.home.alt_m - float(pos[2])
    roll, pitch, yaw = s.euler_rad
    w = s.angular_velocity_frd_rad_s
    heading_deg = math.degrees(yaw) % 360.0
    ground_speed = math.hypot(float(vel[0]), float(vel[1]))
    if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
        state = M.MAV_STATE_CRITICAL if s.failsafe else (
            M.MAV_STATE_ACTIVE if s.armed else M.MAV_STATE_STANDBY)
        return mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4,
                                    base_mode(s.mode, s.armed), s.mode.custom_mode, state, 3)
    if msg_id == M.MAVLINK_MSG_ID_ATTITUDE:
        return mav.attitude_encode(ms, roll, pitch, yaw, float(w[0]), float(w[1]), float(w[2]))
    if msg_id == M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
        q = [float(v) for v in s.quaternion_wxyz]
        return mav.attitude_quaternion_encode(ms, *q, float(w[0]), float(w[1]), float(w[2]),
                                              [0.0, 0.0, 0.0, 0.0])
    if msg_id == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
        return mav.local_position_ned_encode(ms, *(float(v) for v in pos),
                                             *(float(v) for v in vel))
    if msg_id == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
        return mav.global_position_int_encode(
            ms, round(lat * 1e7), round(lon * 1e7), round(alt_amsl * 1000),
            round(-float(pos[2]) * 1000), *(_clip16(float(v) * 100) for v in vel),
            round(heading_deg * 100) % 36000)
    if msg_id == M.MAVLINK_MSG_ID_SYS_STATUS:
        return mav.sys_status_encode(
            SENSORS, SENSORS, SENSORS, 250, round(s.battery_voltage_v * 1000),
            round(s.battery_current_a * 100), round(s.battery_remaining_pct), 0, 0, 0, 0, 0, 0)
    if msg_id == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
        return mav.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, s.landed_state)
    if msg_id == M.MAVLINK_MSG_ID_HOME_POSITION:
        h = s.home
        return mav.home_position_encode(round(h.lat_deg * 1e7), round(h.lon_deg * 1e7),
                                        round(h.alt_m * 1000), 0.0, 0.0, 0.0,
                                        [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, us)
    if msg_id == M.MAVLINK_MSG_ID_GPS_RAW_INT:
        return mav.gps_raw_int_encode(
            us, M.GPS_FIX_TYPE_3D_FIX, round(lat * 1e7), round(lon * 1e7),
            round(alt_amsl * 1000), 70, 100, round(ground_speed * 100),
            round(math.degrees(math.atan2(vel[1], vel[0])) % 360.0 * 100) % 36000, 12,
            round(alt_amsl * 1000), 500, 800, 200, 0, 0)
    if msg_id == M.MAVLINK_MSG_ID_BATTERY_STATUS:
        mv = round(s.battery_voltage_v * 1000)
        return mav.battery_status_encode(
            0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767,
            [mv] + [65535] * 9, round(s.battery_current_a * 100),
            round(s.battery_consumed_mah), -1, round(s.battery_remaining_pct))
    if msg_id == M.MAVLINK_MSG_ID_ALTITUDE:
        return mav.altitude_encode(us, alt_amsl, alt_amsl, -float(pos[2]), -float(pos[2]),
                                   float("nan"), float("nan"))
    if msg_id == M.MAVLINK_MSG_ID_VFR_HUD:
        return mav.vfr_hud_encode(ground_speed, ground_speed, round(heading_deg) % 360,
                                  round(100 * s.thrust_fraction), alt_amsl, -float(vel[2]))
    if msg_id == M.MAVLINK_MSG_ID_MISSION_CURRENT:
        if s.mission_total == 0:
            state = M.MISSION_STATE_NO_MISSION
        elif s.mission_finished:
            state = M.MISSION_STATE_COMPLETE
        elif s.mode == FlightMode.AUTO_MISSION:
            state = M.MISSION_STATE_ACTIVE
        else:
            state = M.MISSION_STATE_NOT_STARTED if s.mission_seq == 0 else M.MISSION_STATE_PAUSED
        seq = min(s.mission_seq, max(s.mission_total - 1, 0))
        return mav.mission_current_encode(seq, s.mission_total, state,
                                          int(s.mode == FlightMode.AUTO_MISSION))
    if msg_id == M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW:
        p = [round(v) for v in s.servo_pulse_us]
        return mav.servo_output_raw_encode(us & 0xFFFFFFFF, 0, p[0], p[1], p[2], 0, 0, 0, 0, 0)
    if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
        return mav.autopilot_version_encode(
            CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0x26AC, 0x11,
            0x464C4154, [0] * 18)
    return None


def _clip16(x: float) -> int:
    return int(max(-32767, min(32767, round(x))))
