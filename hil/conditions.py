"""The conditions one flight is flown under: vehicle uncertainty, wind, arm timing, sensor errors.
Frames: world PX4 local NED, body FRD; SI units (kg, m, m/s, s); wind direction from north, clockwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from flatuav.errors import InputError

__all__ = ["FlightConditions"]


@dataclass(frozen=True)
class FlightConditions:
    """What differs between one flight of a plan and the next (a campaign samples these).

    The nominal vehicle is the plan's (or ``--vehicle``) :class:`flatuav.planning.vehicle.VehicleParams`;
    the controllers keep assuming it, so every field here is a mismatch the controller has to
    reject. The defaults are the nominal flight: calm air, no payload, no delay, no extra noise.

    Parameters
    ----------
    mass_scale : float
        Factor on the quadrotor body's mass ``m1`` (1 = nominal).
    inertia_scale : float
        Factor on the body's moments of inertia ``I_x, I_y, I_z`` (1 = nominal).
    arm_mass_kg : float or None
        The arm's mass ``m2`` in kg (``None``: the vehicle's own).
    payload_mass_kg : float
        Mass picked up at the grip, kg: from the moment the gripper closes it hangs at the
        gripper tip (arm length from the pivot along the arm).
    com_offset_frd_m : tuple of float
        Offset of the body's centre of mass from the rotor centroid B, body FRD, m.
    wind_mean_m_s : float
        Mean horizontal wind speed, m/s.
    wind_from_deg : float
        Direction the mean wind blows *from*, degrees clockwise from north (meteorological).
    turbulence_m_s : float
        Dryden turbulence intensity: the standard deviation of the vertical gust component
        sigma_w, m/s (the along- and cross-wind ones follow MIL-F-8785C's low-altitude model).
    servo_latency_s : float
        Delay between a servo command and the arm starting to follow it, s.
    arm_timing_offset_s : float
        Shift of the whole arm schedule against the flight (positive: the arm moves late), s.
    imu_noise_scale : float
        Factor on the simulated IMU's white-noise standard deviations (PX4 HIL only; 1 = the
        bridge's defaults, which stand in for PX4's default sensor noise).
    imu_delay_s : float
        Age of the IMU samples PX4 receives, s (PX4 HIL only).
    gps_noise_m : float
        Standard deviation of the GPS position noise, m (PX4 HIL only).
    gps_delay_s : float
        Age of the GPS fixes PX4 receives, s (PX4 HIL only).
    seed : int
        Seeds the turbulence and the sensor noise of this flight (a flight is reproducible).
    """

    mass_scale: float = 1.0
    inertia_scale: float = 1.0
    arm_mass_kg: float | None = None
    payload_mass_kg: float = 0.0
    com_offset_frd_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    wind_mean_m_s: float = 0.0
    wind_from_deg: float = 0.0
    turbulence_m_s: float = 0.0
    servo_latency_s: float = 0.0
    arm_timing_offset_s: float = 0.0
    imu_noise_scale: float = 1.0
    imu_delay_s: float = 0.0
    gps_noise_m: float = 0.0
    gps_delay_s: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        for spec in fields(self):
            value = getattr(self, spec.name)
            values = value if isinstance(value, tuple) else (value,)
            for v in values:
                if v is None:
                    continue
                if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                    raise InputError(f"flight conditions: {spec.name} = {value!r} is not a finite number")
        if len(self.com_offset_frd_m) != 3:
            raise InputError(f"flight conditions: com_offset_frd_m = {self.com_offset_frd_m!r} "
                             "is not 3 values (body FRD, m)")
        positive = {"mass_scale": (0.1, 10.0), "inertia_scale": (0.1, 10.0)}
        for name, (lo, hi) in positive.items():
            v = getattr(self, name)
            if not lo <= v <= hi:
                raise InputError(f"flight conditions: {name} = {v} is outside [{lo}, {hi}]")
        non_negative = {"payload_mass_kg": "kg", "wind_mean_m_s": "m/s", "turbulence_m_s": "m/s",
                        "servo_latency_s": "s", "imu_noise_scale": "", "imu_delay_s": "s",
                        "gps_noise_m": "m", "gps_delay_s": "s"}
        for name, unit in non_negative.items():
            if getattr(self, name) < 0.0:
                raise InputError(f"flight conditions: {name} = {getattr(self, name)} {unit} "
                                 "is negative".replace("  ", " "))
        if self.arm_mass_kg is not None and self.arm_mass_kg < 0.0:
            raise InputError(f"flight conditions: arm_mass_kg = {self.arm_mass_kg} kg is negative")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise InputError(f"flight conditions: seed = {self.seed!r} is not a non-negative integer")

    @property
    def is_nominal(self) -> bool:
        """True when nothing differs from the nominal flight (the seed aside)."""
        return all(getattr(self, f.name) == f.default for f in fields(self) if f.name != "seed")
