"""The one table of what a campaign can vary: names, units, valid ranges, where each value goes,
and which backend can vary it. Frames: body FRD for offsets, wind direction from north, clockwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["PARAMETERS", "Parameter", "lookup", "parameter_names"]

#: Where a parameter's value goes (``Parameter.target``):
#: ``conditions``: a field of :class:`flatuav.hil.conditions.FlightConditions` (the true vehicle,
#: air and sensors differ from what the controller assumes); ``gains``: a controller gain
#: (:data:`flatuav.hil.controllers.gains.GAIN_NAMES`); ``model``: a field of the vehicle file
#: (:class:`flatuav.planning.vehicle.VehicleParams`: the vehicle itself is another one, and the
#: controller and the planner know it); ``limits``: a bound of the task's ``[limits]`` (the plan is
#: made again for each run); ``px4``: a PX4 parameter set before take-off.
TARGETS = ("conditions", "gains", "model", "limits", "px4")


@dataclass(frozen=True)
class Parameter:
    """One thing a campaign can vary.

    Attributes
    ----------
    name:
        Its name in ``[vary]`` (e.g. ``"wind.mean_m_s"``).
    unit:
        SI unit ("" for a factor).
    description:
        What it is, with its frame.
    target, field:
        Where the value goes (:data:`TARGETS`) and the field there (for ``com_offset_frd_m`` the
        field and an index, ``"com_offset_frd_m[0]"``).
    low, high:
        The valid range, inclusive (``None``: unbounded). A distribution whose support leaves it is
        refused before anything starts (``min``/``max`` bound a normal).
    low_open:
        True when ``low`` itself is invalid (a mass scale of 0).
    integer:
        Whole numbers only.
    """

    name: str
    unit: str
    description: str
    target: str
    field: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    integer: bool = False

    def check(self, value: float) -> str | None:
        """Why ``value`` is not valid for this parameter, or None."""
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            return f"{value!r} is not a finite number"
        if self.integer and float(value) != int(value):
            return f"{value!r} is not a whole number"
        if self.low is not None and (value < self.low or (self.low_open and value == self.low)):
            return f"{value:g} is {'at or ' if self.low_open else ''}below {self.low:g}{self.unit_text}"
        if self.high is not None and value > self.high:
            return f"{value:g} is above {self.high:g}{self.unit_text}"
        return None

    @property
    def unit_text(self) -> str:
        return f" {self.unit}" if self.unit else ""

    @property
    def range_text(self) -> str:
        """The valid range as text: ``[0, inf) m/s``."""
        lo = "-inf" if self.low is None else f"{self.low:g}"
        hi = "inf" if self.high is None else f"{self.high:g}"
        left = "(" if self.low is None or self.low_open else "["
        right = ")" if self.high is None else "]"
        return f"{left}{lo}, {hi}{right}{self.unit_text}"


def _conditions() -> list[Parameter]:
    c = "conditions"
    return [
        Parameter("vehicle.mass_scale", "", "factor on the quadrotor body's true mass m1 "
                  "(the controller keeps the nominal one)", c, "mass_scale", 0.1, 10.0),
        Parameter("vehicle.inertia_scale", "", "factor on the body's true moments of inertia "
                  "Ix, Iy, Iz", c, "inertia_scale", 0.1, 10.0),
        Parameter("vehicle.arm_mass_kg", "kg", "the arm's true mass m2", c, "arm_mass_kg", 0.0),
        Parameter("vehicle.payload_mass_kg", "kg", "mass picked up at the grip, hanging at the "
                  "gripper tip from the moment the gripper closes", c, "payload_mass_kg", 0.0),
        Parameter("vehicle.com_offset_x_m", "m", "centre-of-mass offset from the rotor centroid, "
                  "body FRD x (forward)", c, "com_offset_frd_m[0]", -0.5, 0.5),
        Parameter("vehicle.com_offset_y_m", "m", "centre-of-mass offset, body FRD y (right)", c,
                  "com_offset_frd_m[1]", -0.5, 0.5),
        Parameter("vehicle.com_offset_z_m", "m", "centre-of-mass offset, body FRD z (down)", c,
                  "com_offset_frd_m[2]", -0.5, 0.5),
        Parameter("wind.mean_m_s", "m/s", "mean horizontal wind speed", c, "wind_mean_m_s", 0.0),
        Parameter("wind.from_deg", "deg", "direction the mean wind blows from, clockwise from "
                  "north", c, "wind_from_deg", -360.0, 720.0),
        Parameter("wind.turbulence_m_s", "m/s", "Dryden turbulence intensity sigma_w "
                  "(MIL-F-8785C low-altitude scale lengths; airspeed = the vehicle's speed "
                  "through the mean wind)", c, "turbulence_m_s", 0.0),
        Parameter("arm.servo_latency_s", "s", "delay between a servo command and the arm "
                  "following it", c, "servo_latency_s", 0.0, 1.0),
        Parameter("arm.timing_offset_s", "s", "shift of the whole arm schedule against the "
                  "flight (positive: late)", c, "arm_timing_offset_s", -2.0, 2.0),
        Parameter("sensors.imu_noise_scale", "", "factor on the simulated IMU's noise "
                  "(1 = PX4's default sensor noise)", c, "imu_noise_scale", 0.0, 100.0),
        Parameter("sensors.imu_delay_s", "s", "age of the IMU samples PX4 receives", c,
                  "imu_delay_s", 0.0, 0.5),
        Parameter("sensors.gps_noise_m", "m", "GPS position noise standard deviation", c,
                  "gps_noise_m", 0.0, 50.0),
        Parameter("sensors.gps_delay_s", "s", "age of the GPS fixes PX4 receives", c,
                  "gps_delay_s", 0.0, 2.0),
    ]


#: Plan limits a campaign may vary (the task's ``[limits]`` keys; each run is planned anew).
LIMIT_PARAMETERS = (
    ("speed_m_s", "m/s", "bound on the 3-D speed |v|"),
    ("climb_rate_m_s", "m/s", "bound on the climb rate -vz"),
    ("descent_rate_m_s", "m/s", "bound on the descent rate +vz"),
    ("accel_m_s2", "m/s^2", "bound on |a|"),
    ("jerk_m_s3", "m/s^3", "bound on |j|"),
)

#: Vehicle-file fields a campaign may vary (``model.*``: the vehicle is another one, and the
#: controller and the planner are told).
MODEL_PARAMETERS = (
    ("quadrotor_mass_kg", "kg", "the vehicle file's quadrotor mass m1", 0.05, 50.0),
    ("arm_mass_kg", "kg", "the vehicle file's arm mass m2", 0.0, 10.0),
    ("ix_kg_m2", "kg m^2", "the vehicle file's Ix", 1e-6, 10.0),
    ("iy_kg_m2", "kg m^2", "the vehicle file's Iy", 1e-6, 10.0),
    ("iz_kg_m2", "kg m^2", "the vehicle file's Iz", 1e-6, 10.0),
    ("motor_time_constant_s", "s", "the vehicle file's motor time constant", 0.0, 1.0),
)


def _gain_parameters() -> list[Parameter]:
    # the names live in hil.controllers.gains; repeated here as text so that reading the table
    # imports nothing heavy (tests/campaign check they agree)
    names = ("pos_kp", "pos_ki", "pos_kd", "pos_i_max", "max_tilt_rad", "arm_kp", "arm_ki",
             "arm_kd", "arm_i_max", "sm_epsilon", "sm_k", "sm_phi", "sm_i_max", "sm_alt_d",
             "sm_alt_c", "sm_roll_d", "sm_roll_c", "sm_pitch_d", "sm_pitch_c", "sm_yaw_d",
             "sm_yaw_c", "pid_i_max", "pid_alt_kp", "pid_alt_ki", "pid_alt_kd", "pid_roll_kp",
             "pid_roll_ki", "pid_roll_kd", "pid_pitch_kp", "pid_pitch_ki", "pid_pitch_kd",
             "pid_yaw_kp", "pid_yaw_ki", "pid_yaw_kd", "pos_dob_bw", "pos_dob_max")
    units = {"max_tilt_rad": "rad", "pos_dob_bw": "rad/s", "pos_dob_max": "m/s^2"}
    out = []
    for name in names:
        unit = units.get(name, "")
        high = math.pi / 2 if name == "max_tilt_rad" else None
        out.append(Parameter(f"gains.{name}", unit, f"controller gain {name} "
                             "(hil/data/default_gains.toml)", "gains", name, 0.0, high,
                             low_open=name == "max_tilt_rad"))
    return out


def _build() -> dict[str, Parameter]:
    table = _conditions()
    table += [Parameter(f"plan.{key}", unit, f"{text} (the task's [limits].{key}; each run is "
                        "planned anew: the task must be a TOML)", "limits", key, 0.0,
                        low_open=True) for key, unit, text in LIMIT_PARAMETERS]
    table += [Parameter(f"model.{key}", unit, f"{text} (the controller and planner use it too)",
                        "model", key, lo, hi, low_open=lo > 0)
              for key, unit, text, lo, hi in MODEL_PARAMETERS]
    table += _gain_parameters()
    return {p.name: p for p in table}


#: Every fixed-name parameter, by name. ``px4.NAME`` (any PX4 parameter of the build) is added by
#: :func:`lookup`.
PARAMETERS: dict[str, Parameter] = _build()


def lookup(name: str) -> Parameter | None:
    """The parameter called ``name`` (``px4.NAME`` for PX4's own), or None."""
    if name in PARAMETERS:
        return PARAMETERS[name]
    if name.startswith("px4.") and len(name) > 4:
        param = name[4:]
        if param.replace("_", "").isalnum() and param.upper() == param and len(param) <= 16:
            return Parameter(name, "", f"PX4 parameter {param} (checked against the build's "
                             "parameter list)", "px4", param)
    return None


def parameter_names() -> list[str]:
    """The names of :data:`PARAMETERS` in table order."""
    return list(PARAMETERS)
