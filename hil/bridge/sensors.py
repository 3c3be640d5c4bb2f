"""Simulated sensors for PX4's simulator_mavlink: HIL_SENSOR, HIL_GPS, HIL_STATE_QUATERNION.
Frames: body FRD, local NED; units as PX4 reads them (see :class:`SensorModel`).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from flatuav.frames import GRAVITY_M_S2, quaternion_to_rotation
from flatuav.geodesy import Home

from ..conditions import FlightConditions

ACCEL_BITS = 0x7
GYRO_BITS = 0x38
MAG_BITS = 0x1C0
BARO_BITS = 0x1A00  # abs_pressure 0x200 | pressure_alt 0x800 | temperature 0x1000
#: Standard normal samples drawn from the noise generator at a time (one numpy call per 100 steps).
NOISE_BLOCK = 1000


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

    A flight's :class:`flatuav.hil.conditions.FlightConditions` add to this: ``imu_noise_scale``
    multiplies the accelerometer's and gyro's noise, ``gps_noise_m`` is white position noise per
    fix and axis on top of the configured one (standard deviations add in quadrature; HIL_GPS's
    eph/epv add it to the receiver's 0.3 m / 0.4 m, as a receiver would report it), ``imu_delay_s`` / ``gps_delay_s`` make the
    accelerometer and gyro / the GPS fix report the truth of that long ago under the current
    timestamp (PX4 takes a sample as of its ``time_usec``: an unmodelled latency, unless
    ``EKF2_GPS_DELAY`` / ``EKF2_IMU_DELAY`` say it). Delays are whole sensor steps (4 ms at 250 Hz),
    rounded to the nearest; before a flight is that old, the oldest truth is used. The seed is the
    configured one, paired with the conditions' seed when that is not 0.
    """

    def __init__(self, config: SensorConfig, home: Home, conditions: FlightConditions | None = None) -> None:
        c = conditions if conditions is not None else FlightConditions()
        self.cfg = config
        self.home = home
        self.rng = np.random.default_rng(config.seed if c.seed == 0 else [config.seed, c.seed])
        self.accel_noise_m_s2 = config.accel_noise_m_s2 * c.imu_noise_scale
        self.gyro_noise_rad_s = config.gyro_noise_rad_s * c.imu_noise_scale
        self.gps_noise_m = math.hypot(config.gps_noise_m, c.gps_noise_m)
        # HIL_GPS's eph/epv (cm): the receiver's 0.3 m / 0.4 m, and the conditions' noise with them
        self.eph_epv_cm = (round(100 * math.hypot(0.3, c.gps_noise_m)), round(100 * math.hypot(0.4, c.gps_noise_m)))
        self.imu_delay_steps = int(round(c.imu_delay_s * config.imu_rate_hz))
        self.gps_delay_steps = int(round(c.gps_delay_s * config.imu_rate_hz))
        self._imu_truth: deque = deque(maxlen=self.imu_delay_steps + 1)
        self._gps_truth: deque = deque(maxlen=self.gps_delay_steps + 1)
        self._next_mag_s = 0.0
        self._next_baro_s = 0.0
        self._next_gps_s = 0.0
        self._normals: list[float] = []  # drawn from rng, used up to _normals_used (_standard_normals)
        self._normals_used = 0

    def restart_noise(self) -> None:
        """Start the noise sequence again from its seed (the HIL bridge does so when lockstep
        begins, so the samples after it do not depend on how many were streamed while PX4
        booted on the wall clock)."""
        self.rng = np.random.default_rng(self.cfg.seed)
        self._normals: list[float] = []
        self._normals_used = 0

    def _standard_normals(self, count: int) -> list[float]:
        """The next ``count`` standard normal samples of :attr:`rng`, drawn in blocks: the same
        numbers, in the same order, as ``count`` single draws (``rng.normal(loc, scale)`` is
        ``loc + scale * z`` of the next standard normal ``z``)."""
        start = self._normals_used
        if len(self._normals) - start < count:
            self._normals = [*self._normals[start:], *self.rng.standard_normal(NOISE_BLOCK).tolist()]
            start = 0
        self._normals_used = start + count
        return self._normals[start:start + count]

    def hil_sensor_values(self, t_s: float, altitude_down_m: float, rates_frd_rad_s: tuple,
                          specific_force_frd_m_s2: tuple, mag_frd_gauss: tuple) -> tuple:
        """The fields of HIL_SENSOR at time ``t_s`` (s of simulated time), in declaration order
        (``MAVLink.hil_sensor_encode``'s arguments); mag/baro groups at their rates.

        Parameters
        ----------
        t_s:
            Simulated time, s.
        altitude_down_m:
            The vehicle's NED down coordinate (m, home at 0).
        rates_frd_rad_s, specific_force_frd_m_s2:
            The truth of the gyro (rad/s) and the accelerometer (m/s^2), body FRD, 3 floats each.
        mag_frd_gauss:
            The configured NED magnetic field in body FRD axes (gauss), 3 floats.
        """
        cfg = self.cfg
        if self.imu_delay_steps:  # the IMU reports the truth of imu_delay_steps steps ago
            self._imu_truth.append((specific_force_frd_m_s2, rates_frd_rad_s))
            specific_force_frd_m_s2, rates_frd_rad_s = self._imu_truth[0]
        z = self._standard_normals(10)
        sa, sg, sm = self.accel_noise_m_s2, self.gyro_noise_rad_s, cfg.mag_noise_gauss
        ab, gb = cfg.accel_bias_m_s2, cfg.gyro_bias_rad_s
        f, w = specific_force_frd_m_s2, rates_frd_rad_s
        bits = ACCEL_BITS | GYRO_BITS
        if t_s + 1e-9 >= self._next_mag_s:
            bits |= MAG_BITS
            self._next_mag_s = t_s + 1.0 / cfg.mag_rate_hz
        alt = self.home.alt_m - altitude_down_m
        pressure = isa_pressure_hpa(alt) + (0.0 + cfg.baro_noise_hpa * z[9])
        if t_s + 1e-9 >= self._next_baro_s:
            bits |= BARO_BITS
            self._next_baro_s = t_s + 1.0 / cfg.baro_rate_hz
        return (int(round(t_s * 1e6)),
                f[0] + ab[0] + (0.0 + sa * z[0]), f[1] + ab[1] + (0.0 + sa * z[1]),
                f[2] + ab[2] + (0.0 + sa * z[2]),
                w[0] + gb[0] + (0.0 + sg * z[3]), w[1] + gb[1] + (0.0 + sg * z[4]),
                w[2] + gb[2] + (0.0 + sg * z[5]),
                mag_frd_gauss[0] + (0.0 + sm * z[6]), mag_frd_gauss[1] + (0.0 + sm * z[7]),
                mag_frd_gauss[2] + (0.0 + sm * z[8]),
                pressure, 0.0, alt, isa_temperature_c(alt), bits, 0)

    def hil_sensor(self, mav: mavlink2.MAVLink, t_s: float, position_ned_m: np.ndarray,
                   quaternion_wxyz: np.ndarray, rates_frd_rad_s: np.ndarray,
                   specific_force_frd_m_s2: np.ndarray):
        """HIL_SENSOR at time ``t_s`` (s of simulated time) as a pymavlink message
        (:meth:`hil_sensor_values` of the vehicle's quaternion, body FRD -> NED)."""
        rot = quaternion_to_rotation(quaternion_wxyz)
        mag = rot.T @ np.asarray(self.cfg.mag_ned_gauss, dtype=float)
        return mav.hil_sensor_encode(*self.hil_sensor_values(
            t_s, float(position_ned_m[2]), tuple(np.asarray(rates_frd_rad_s, float).tolist()),
            tuple(np.asarray(specific_force_frd_m_s2, float).tolist()), tuple(mag.tolist())))

    def observe(self, position_ned_m, velocity_ned_m_s) -> None:
        """The truth of this sensor step, for a delayed GPS (call once per step; no-op without)."""
        if self.gps_delay_steps:
            self._gps_truth.append((tuple(position_ned_m), tuple(velocity_ned_m_s)))

    def gps_due(self, t_s: float) -> bool:
        if t_s + 1e-9 >= self._next_gps_s:
            self._next_gps_s = t_s + 1.0 / self.cfg.gps_rate_hz
            return True
        return False

    def hil_gps_values(self, t_s: float, position_ned_m, velocity_ned_m_s) -> tuple:
        """The fields of HIL_GPS (``MAVLink.hil_gps_encode``'s arguments) of the truth (NED m,
        NED m/s; 3 floats each), or of the delayed truth :meth:`observe` kept."""
        if self.gps_delay_steps and self._gps_truth:  # the fix of gps_delay_steps steps ago
            position_ned_m, velocity_ned_m_s = self._gps_truth[0]
        north, east, down = (float(v) for v in position_ned_m)
        if self.gps_noise_m:
            z = self._standard_normals(3)
            s = self.gps_noise_m
            north, east, down = north + (0.0 + s * z[0]), east + (0.0 + s * z[1]), down + (0.0 + s * z[2])
        else:  # as numpy's array + 0.0
            north, east, down = north + 0.0, east + 0.0, down + 0.0
        lat, lon = self.home.to_lat_lon(north, east)
        alt = self.home.alt_m - down
        vn, ve, vd = (float(v) for v in velocity_ned_m_s)
        ground = math.hypot(vn, ve)
        cog = 65535 if ground < 0.05 else round(math.degrees(math.atan2(ve, vn)) % 360
                                                * 100) % 36000
        eph, epv = self.eph_epv_cm
        return (int(round(t_s * 1e6)), 3, round(lat * 1e7), round(lon * 1e7), round(alt * 1000),
                eph, epv, round(ground * 100), int(round(vn * 100)), int(round(ve * 100)),
                int(round(vd * 100)), cog, 12, 0, 0)

    def hil_gps(self, mav: mavlink2.MAVLink, t_s: float, position_ned_m: np.ndarray,
                velocity_ned_m_s: np.ndarray):
        """HIL_GPS as a pymavlink message (:meth:`hil_gps_values`)."""
        return mav.hil_gps_encode(*self.hil_gps_values(t_s, np.asarray(position_ned_m, float).tolist(),
                                                       np.asarray(velocity_ned_m_s, float).tolist()))

    def hil_state_quaternion_values(self, t_s: float, position_ned_m, velocity_ned_m_s,
                                    quaternion_wxyz, rates_frd_rad_s, accel_ned_m_s2) -> tuple:
        """The fields of HIL_STATE_QUATERNION (``MAVLink.hil_state_quaternion_encode``'s
        arguments) of the ground truth: NED m, NED m/s, quaternion w first (body FRD -> NED),
        body FRD rad/s, NED m/s^2 (3 or 4 floats each)."""
        lat, lon = self.home.to_lat_lon(position_ned_m[0], position_ned_m[1])
        alt = self.home.alt_m - position_ned_m[2]
        vn, ve, vd = velocity_ned_m_s
        speed = int(round(math.sqrt(vn * vn + ve * ve + vd * vd) * 100))
        acc_mg = [min(max(round(a / GRAVITY_M_S2 * 1000.0), -32767), 32767) for a in accel_ned_m_s2]
        return (int(round(t_s * 1e6)), list(quaternion_wxyz), *rates_frd_rad_s,
                round(lat * 1e7), round(lon * 1e7), round(alt * 1000),
                int(round(vn * 100)), int(round(ve * 100)), int(round(vd * 100)), speed, speed, *acc_mg)

    def hil_state_quaternion(self, mav: mavlink2.MAVLink, t_s: float, position_ned_m: np.ndarray,
                             velocity_ned_m_s: np.ndarray, quaternion_wxyz: np.ndarray,
                             rates_frd_rad_s: np.ndarray, accel_ned_m_s2: np.ndarray):
        """Ground truth (PX4 publishes it as *_groundtruth topics only) as a pymavlink message
        (:meth:`hil_state_quaternion_values`)."""
        return mav.hil_state_quaternion_encode(*self.hil_state_quaternion_values(
            t_s, *(np.asarray(v, float).tolist() for v in (position_ned_m, velocity_ned_m_s,
                                                           quaternion_wxyz, rates_frd_rad_s,
                                                           accel_ned_m_s2))))
