"""Simulated sensors for PX4's simulator_mavlink: HIL_SENSOR, HIL_GPS, HIL_STATE_QUATERNION.
Frames: body FRD, local NED; units as PX4 reads them (see :class:`SensorModel`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from flatuav.frames import GRAVITY_M_S2, quaternion_to_rotation
from flatuav.geodesy import Home

ACCEL_BITS = 0x7
GYRO_BITS = 0x38
MAG_BITS = 0x1C0
BARO_BITS = 0x1A00  # abs_pressure 0x200 | pressure_alt 0x800 | temperature 0x1000


def default_mag_ned_gauss() -> tuple[float, float, float]:
    total, incl, decl = 0.483, math.radians(63.5), math.radians(2.9)
    h = total * math.cos(incl)
    return (h * math.cos(decl), h * math.sin(decl), total * math.sin(incl))


@dataclass
class SensorConfig:
    """Rates (Hz), noise standard deviations and constant biases of the simulated sensors."""

    imu_rate_hz: float = 250.0
    mag_rate_hz: float = 50.0
    baro_rate_hz: float = 50.0
    gps_rate_hz: float = 10.0
    accel_noise_m_s2: float = 0.02
    gyro_noise_rad_s: float = 0.002
    mag_noise_gauss: float = 0.0005
    baro_noise_hpa: float = 0.005
    gps_noise_m: float = 0.0
    accel_bias_m_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gyro_bias_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mag_ned_gauss: tuple[float, float, float] = field(default_factory=default_mag_ned_gauss)
    seed: int = 0


def isa_pressure_hpa(alt_amsl_m: float) -> float:
    """ISA static pressure (hPa) at an AMSL altitude (troposphere)."""
    return 1013.25 * (1.0 - 2.25577e-5 * alt_amsl_m) ** 5.25588


def isa_temperature_c(alt_amsl_m: float) -> float:
    return 15.0 - 0.0065 * alt_amsl_m


class SensorModel:
    """Turns plant states into the HIL messages PX4 reads.

    Notes
    -----
    Units as PX4 reads them (``src/modules/simulation/simulator_mavlink/SimulatorMavlink.cpp``,
    ``update_sensors`` / ``handle_message_hil_gps`` / ``handle_message_hil_state_quaternion``):
    accelerometer = specific force in m/s^2 body FRD (about (0, 0, -9.81) at rest), gyro rad/s FRD,
    magnetometer gauss FRD, abs_pressure hPa (PX4 multiplies by 100), temperature degC, pressure_alt m;
    HIL_GPS lat/lon degE7, alt mm AMSL, eph/epv cm, vel/vn/ve/vd cm/s, cog cdeg (65535 unknown);
    HIL_STATE_QUATERNION velocities cm/s, accelerations mG. ``fields_updated`` must carry every bit of
    a group for PX4 to use it (``SimulatorMavlink.hpp`` SensorSource: ACCEL 0x7, GYRO 0x38, MAG 0x1C0,
    BARO 0x1A00).

    Noise is white Gaussian per sample (standard deviations in :class:`SensorConfig`), biases constant; both seeded.
    Baro: ISA troposphere. Magnetic field: a constant NED vector (default: the field at PX4's default
    home, Zurich, WMM: total 0.483 G, inclination 63.5 deg, declination 2.9 deg).
    """

    def __init__(self, config: SensorConfig, home: Home) -> None:
        self.cfg = config
        self.home = home
        self.rng = np.random.default_rng(config.seed)
        self._next_mag_s = 0.0
        self._next_baro_s = 0.0
        self._next_gps_s = 0.0

    def restart_noise(self) -> None:
        """Start the noise sequence again from its seed (the HIL bridge does so when lockstep
        begins, so the samples after it do not depend on how many were streamed while PX4
        booted on the wall clock)."""
        self.rng = np.random.default_rng(self.cfg.seed)

    def hil_sensor(self, mav: mavlink2.MAVLink, t_s: float, position_ned_m: np.ndarray,
                   quaternion_wxyz: np.ndarray, rates_frd_rad_s: np.ndarray,
                   specific_force_frd_m_s2: np.ndarray):
        """HIL_SENSOR at time ``t_s`` (s of simulated time); mag/baro groups at their rates."""
        cfg = self.cfg
        acc = (np.asarray(specific_force_frd_m_s2, float) + cfg.accel_bias_m_s2
               + self.rng.normal(0.0, cfg.accel_noise_m_s2, 3))
        gyro = (np.asarray(rates_frd_rad_s, float) + cfg.gyro_bias_rad_s
                + self.rng.normal(0.0, cfg.gyro_noise_rad_s, 3))
        bits = ACCEL_BITS | GYRO_BITS
        rot = quaternion_to_rotation(quaternion_wxyz)
        mag = rot.T @ np.asarray(cfg.mag_ned_gauss) + self.rng.normal(0.0, cfg.mag_noise_gauss, 3)
        if t_s + 1e-9 >= self._next_mag_s:
            bits |= MAG_BITS
            self._next_mag_s = t_s + 1.0 / cfg.mag_rate_hz
        alt = self.home.alt_m - float(position_ned_m[2])
        pressure = isa_pressure_hpa(alt) + self.rng.normal(0.0, cfg.baro_noise_hpa)
        if t_s + 1e-9 >= self._next_baro_s:
            bits |= BARO_BITS
            self._next_baro_s = t_s + 1.0 / cfg.baro_rate_hz
        return mav.hil_sensor_encode(
            int(round(t_s * 1e6)), *(float(v) for v in acc), *(float(v) for v in gyro),
            *(float(v) for v in mag), float(pressure), 0.0, float(alt),
            float(isa_temperature_c(alt)), bits, 0)

    def gps_due(self, t_s: float) -> bool:
        if t_s + 1e-9 >= self._next_gps_s:
            self._next_gps_s = t_s + 1.0 / self.cfg.gps_rate_hz
            return True
        return False

    def hil_gps(self, mav: mavlink2.MAVLink, t_s: float, position_ned_m: np.ndarray,
                velocity_ned_m_s: np.ndarray):
        noise = self.rng.normal(0.0, self.cfg.gps_noise_m, 3) if self.cfg.gps_noise_m else 0.0
        pos = np.asarray(position_ned_m, float) + noise
        lat, lon = self.home.to_lat_lon(float(pos[0]), float(pos[1]))
        alt = self.home.alt_m - float(pos[2])
        vel = np.asarray(velocity_ned_m_s, float)
        ground = math.hypot(vel[0], vel[1])
        cog = 65535 if ground < 0.05 else round(math.degrees(math.atan2(vel[1], vel[0])) % 360
                                                * 100) % 36000
        return mav.hil_gps_encode(
            int(round(t_s * 1e6)), 3, round(lat * 1e7), round(lon * 1e7), round(alt * 1000),
            30, 40, round(ground * 100), *(int(round(float(v) * 100)) for v in vel), cog, 12, 0, 0)

    def hil_state_quaternion(self, mav: mavlink2.MAVLink, t_s: float, position_ned_m: np.ndarray,
                             velocity_ned_m_s: np.ndarray, quaternion_wxyz: np.ndarray,
                             rates_frd_rad_s: np.ndarray, accel_ned_m_s2: np.ndarray):
        """Ground truth (PX4 publishes it as *_groundtruth topics only)."""
        lat, lon = self.home.to_lat_lon(float(position_ned_m[0]), float(position_ned_m[1]))
        alt = self.home.alt_m - float(position_ned_m[2])
        vel = np.asarray(velocity_ned_m_s, float)
        acc_mg = np.asarray(accel_ned_m_s2, float) / GRAVITY_M_S2 * 1000.0
        speed = int(round(float(np.linalg.norm(vel)) * 100))
        return mav.hil_state_quaternion_encode(
            int(round(t_s * 1e6)), [float(v) for v in quaternion_wxyz],
            *(float(v) for v in rates_frd_rad_s), round(lat * 1e7), round(lon * 1e7),
            round(alt * 1000), *(int(round(float(v) * 100)) for v in vel), speed, speed,
            *(min(max(round(float(a)), -32767), 32767) for a in acc_mg))
