"""The conditions one flight is flown under: vehicle uncertainty, wind, arm timing, sensor errors.
Frames: world PX4 local NED, body FRD; SI units (kg, m, m/s, s); wind direction from north, clockwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from flatuav.errors import InputError

__all__ = ["BACKENDS", "CONDITION_INFO", "ConditionInfo", "FlightConditions"]

#: The campaign backends (issue 19): the in-process plant + SM-PID, the built-in MAVLink vehicle
#: (the same plant and controller behind MAVLink) and real PX4 SITL through ``flatuav hil``.
BACKENDS = ("closed-loop", "builtin", "px4")
_ALL = BACKENDS
_PX4 = ("px4",)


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
    aero_drag : bool or None
        Aerodynamic drag (rotor drag and frame drag, :mod:`flatuav.hil.aero`) on the vehicle's
        motion through the air. ``None`` (default): on when the air moves (``wind_mean_m_s`` or
        ``turbulence_m_s`` > 0), off in calm air, so that the nominal flight is the paper's model
        (no drag) bit for bit; ``True``/``False`` force it.

    Notes
    -----
    The models behind each field, their sources and what each backend can vary:
    ``docs/concepts/flight-conditions.md`` and :data:`CONDITION_INFO`.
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
    aero_drag: bool | None = None

    def __post_init__(self) -> None:
        if self.aero_drag is not None and not isinstance(self.aero_drag, bool):
            raise InputError(f"flight conditions: aero_drag = {self.aero_drag!r} is not true, false or unset")
        for spec in fields(self):
            if spec.name == "aero_drag":
                continue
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

    @property
    def air_moves(self) -> bool:
        """True with a mean wind or turbulence."""
        return self.wind_mean_m_s > 0.0 or self.turbulence_m_s > 0.0

    @property
    def drag_on(self) -> bool:
        """Whether the plant applies aerodynamic drag (see ``aero_drag``)."""
        return self.air_moves if self.aero_drag is None else self.aero_drag

    @property
    def arm_delay_s(self) -> float:
        """How late the arm follows its schedule: ``servo_latency_s + arm_timing_offset_s``, s
        (negative: early)."""
        return self.servo_latency_s + self.arm_timing_offset_s


@dataclass(frozen=True)
class ConditionInfo:
    """What one :class:`FlightConditions` field is: its unit and the backends that can vary it."""

    unit: str
    backends: tuple[str, ...]
    meaning: str


#: Every field of :class:`FlightConditions` (``seed`` aside): unit, backends, one-line meaning.
#: ``builtin`` flies the closed-loop plant behind MAVLink and reports its state as telemetry
#: (no simulated sensors), so the sensor errors are PX4's only.
CONDITION_INFO: dict[str, ConditionInfo] = {
    "mass_scale": ConditionInfo("", _ALL, "factor on the quadrotor body's mass m1"),
    "inertia_scale": ConditionInfo("", _ALL, "factor on the body's Ix, Iy, Iz"),
    "arm_mass_kg": ConditionInfo("kg", _ALL, "the arm's mass m2 (its J_y scales with it)"),
    "payload_mass_kg": ConditionInfo("kg", _ALL, "point mass held at the gripper tip once it closes"),
    "com_offset_frd_m": ConditionInfo("m", _ALL, "body centre of mass from B, body FRD"),
    "wind_mean_m_s": ConditionInfo("m/s", _ALL, "mean horizontal wind speed"),
    "wind_from_deg": ConditionInfo("deg", _ALL, "where the mean wind blows from, clockwise from north"),
    "turbulence_m_s": ConditionInfo("m/s", _ALL, "Dryden vertical intensity sigma_w (MIL-F-8785C)"),
    "servo_latency_s": ConditionInfo("s", _ALL, "arm servo dead time after each command"),
    "arm_timing_offset_s": ConditionInfo("s", _ALL, "shift of the arm schedule against the flight"),
    "imu_noise_scale": ConditionInfo("", _PX4, "factor on the IMU's white noise"),
    "imu_delay_s": ConditionInfo("s", _PX4, "age of the IMU samples PX4 receives"),
    "gps_noise_m": ConditionInfo("m", _PX4, "GPS position white noise, per axis"),
    "gps_delay_s": ConditionInfo("s", _PX4, "age of the GPS fixes PX4 receives"),
    "aero_drag": ConditionInfo("", _ALL, "drag on or off (default: on when the air moves)"),
}
