"""Telemetry streams of the built-in vehicle: which messages go out at which rate, and how each is
built. Units and frames are MAVLink's: local NED metres, body FRD rad/s, degE7, mm, cm/s, cdeg.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from flatuav.frames import quaternion_to_euler
from flatuav.geodesy import Home

from .fast_pack import packer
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


class _computed_once:
    """``functools.cached_property`` without its lock (Python 3.11 takes an RLock at every first
    read; a snapshot is read by one thread): computed at the first read, then a plain attribute."""

    def __init__(self, fn) -> None:
        self.fn, self.name = fn, fn.__name__
        self.__doc__ = fn.__doc__

    def __get__(self, obj, owner=None):
        if obj is None:
            return self
        value = obj.__dict__[self.name] = self.fn(obj)
        return value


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

    @_computed_once
    def euler_rad(self) -> tuple[float, float, float]:
        """Roll, pitch, yaw (rad, ZYX) of the attitude."""
        roll, pitch, yaw = quaternion_to_euler(self.quaternion_wxyz).tolist()
        return roll, pitch, yaw

    @_computed_once
    def lat_lon_deg(self) -> tuple[float, float]:
        """WGS-84 latitude, longitude (deg) of the position, PX4's projection about ``home``."""
        return self.home.to_lat_lon(float(self.position_ned_m[0]), float(self.position_ned_m[1]))

    @_computed_once
    def time_ms_us(self) -> tuple[int, int]:
        """The time since boot as MAVLink's ``time_boot_ms`` (wrapping at 2^32) and µs."""
        return int(self.t_s * 1000) & 0xFFFFFFFF, int(self.t_s * 1e6)

    @_computed_once
    def position_velocity(self) -> tuple[list[float], list[float]]:
        """Position (m) and velocity (m/s), local NED, as lists of floats."""
        return self.position_ned_m.tolist(), self.velocity_ned_m_s.tolist()

    @_computed_once
    def rates_frd(self) -> list[float]:
        """Body rates p, q, r (rad/s, FRD)."""
        return self.angular_velocity_frd_rad_s.tolist()

    @property
    def alt_amsl_m(self) -> float:
        """Altitude above mean sea level, m (the home altitude minus z)."""
        return self.home.alt_m - self.position_velocity[0][2]

    @property
    def heading_deg(self) -> float:
        """Yaw as a compass heading, deg in [0, 360)."""
        return math.degrees(self.euler_rad[2]) % 360.0

    @property
    def ground_speed_m_s(self) -> float:
        """Horizontal speed, m/s."""
        vel = self.position_velocity[1]
        return math.hypot(vel[0], vel[1])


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


def fields(msg_id: int, s: Snapshot) -> tuple | None:
    """The fields of message ``msg_id`` made from the snapshot, in the order of pymavlink's
    constructor (the XML's); None if we do not produce it."""
    ms, us = s.time_ms_us
    if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
        state = M.MAV_STATE_CRITICAL if s.failsafe else (
            M.MAV_STATE_ACTIVE if s.armed else M.MAV_STATE_STANDBY)
        return (M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base_mode(s.mode, s.armed),
                s.mode.custom_mode, state, 3)
    if msg_id == M.MAVLINK_MSG_ID_ATTITUDE:
        return (ms, *s.euler_rad, *s.rates_frd)
    if msg_id == M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
        return (ms, *s.quaternion_wxyz.tolist(), *s.rates_frd, [0.0, 0.0, 0.0, 0.0])
    pos, vel = s.position_velocity
    if msg_id == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
        return (ms, *pos, *vel)
    if msg_id == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
        lat, lon = s.lat_lon_deg
        return (ms, round(lat * 1e7), round(lon * 1e7), round(s.alt_amsl_m * 1000),
                round(-pos[2] * 1000), *(_clip16(v * 100) for v in vel),
                round(s.heading_deg * 100) % 36000)
    if msg_id == M.MAVLINK_MSG_ID_SYS_STATUS:
        return (SENSORS, SENSORS, SENSORS, 250, round(s.battery_voltage_v * 1000),
                round(s.battery_current_a * 100), round(s.battery_remaining_pct), 0, 0, 0, 0, 0, 0)
    if msg_id == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
        return (M.MAV_VTOL_STATE_UNDEFINED, s.landed_state)
    if msg_id == M.MAVLINK_MSG_ID_HOME_POSITION:
        h = s.home
        return (round(h.lat_deg * 1e7), round(h.lon_deg * 1e7), round(h.alt_m * 1000), 0.0, 0.0,
                0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, us)
    if msg_id == M.MAVLINK_MSG_ID_GPS_RAW_INT:
        lat, lon = s.lat_lon_deg
        alt_mm = round(s.alt_amsl_m * 1000)
        return (us, M.GPS_FIX_TYPE_3D_FIX, round(lat * 1e7), round(lon * 1e7), alt_mm, 70, 100,
                round(s.ground_speed_m_s * 100),
                round(math.degrees(math.atan2(vel[1], vel[0])) % 360.0 * 100) % 36000, 12,
                alt_mm, 500, 800, 200, 0, 0)
    if msg_id == M.MAVLINK_MSG_ID_BATTERY_STATUS:
        mv = round(s.battery_voltage_v * 1000)
        return (0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767, [mv] + [65535] * 9,
                round(s.battery_current_a * 100), round(s.battery_consumed_mah), -1,
                round(s.battery_remaining_pct))
    if msg_id == M.MAVLINK_MSG_ID_ALTITUDE:
        alt = s.alt_amsl_m
        return (us, alt, alt, -pos[2], -pos[2], float("nan"), float("nan"))
    if msg_id == M.MAVLINK_MSG_ID_VFR_HUD:
        speed = s.ground_speed_m_s
        return (speed, speed, round(s.heading_deg) % 360, round(100 * s.thrust_fraction),
                s.alt_amsl_m, -vel[2])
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
        return (seq, s.mission_total, state, int(s.mode == FlightMode.AUTO_MISSION))
    if msg_id == M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW:
        p = [round(v) for v in s.servo_pulse_us]
        return (us & 0xFFFFFFFF, 0, p[0], p[1], p[2], 0, 0, 0, 0, 0)
    if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
        return (CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0x26AC, 0x11,
                0x464C4154, [0] * 18)
    return None


def build(msg_id: int, mav: mavlink2.MAVLink, s: Snapshot):
    """Message ``msg_id`` made from the snapshot (a pymavlink message); None if we do not produce it."""
    values = fields(msg_id, s)
    return None if values is None else mavlink2.mavlink_map[msg_id](*values)


def encode(msg_id: int, mav: mavlink2.MAVLink, s: Snapshot) -> bytes | None:
    """Message ``msg_id`` made from the snapshot, packed with ``mav``'s sequence number and ids
    (:mod:`~flatuav.hil.vehicle.fast_pack`: the bytes ``build(...).pack(mav)`` gives, faster)."""
    values = fields(msg_id, s)
    return None if values is None else packer(msg_id).pack(mav, values)


def _clip16(x: float) -> int:
    return int(max(-32767, min(32767, round(x))))
