"""Vehicle parameters of the quadrotor with its arm, read from a TOML file.
Units SI; body frame FRD, world frame PX4's local NED.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from importlib import resources
from pathlib import Path

from flatuav.config import get_float, get_str, get_table, load_toml
from flatuav.errors import InputError

DEFAULT_VEHICLE_TOML = "default_vehicle.toml"


@dataclass(frozen=True)
class VehicleParams:
    """Physical parameters of the quadrotor + arm (SI units, body FRD).

    Notes
    -----
    The paper (section 2.1, Symbols) overloads ``R``: in equation 4 it is the rotor radius, in
    equations 2-3 the distance from the arm pivot to the arm's centre of mass. Here they are
    :attr:`VehicleParams.rotor_radius_m` and :attr:`VehicleParams.arm_com_distance_m`. Units are SI; the
    body frame is FRD and the world frame PX4's local NED.
    """

    name: str
    quadrotor_mass_kg: float  # m1
    arm_mass_kg: float  # m2
    rotor_arm_length_m: float  # L
    arm_com_distance_m: float  # R of eqs. 2-3
    arm_length_m: float  # pivot to gripper tip (clearance of eq. 18)
    ix_kg_m2: float
    iy_kg_m2: float
    iz_kg_m2: float
    arm_jy_kg_m2: float  # J_y
    thrust_coefficient: float  # C_T
    torque_coefficient: float  # C_Q
    rotor_radius_m: float  # R of eq. 4
    air_density_kg_m3: float
    min_rotor_speed_rad_s: float
    max_rotor_speed_rad_s: float
    motor_time_constant_s: float
    arm_min_angle_rad: float
    arm_max_angle_rad: float
    arm_max_rate_rad_s: float
    arm_max_torque_n_m: float
    max_tilt_rad: float

    @property
    def total_mass_kg(self) -> float:
        """m1 + m2."""
        return self.quadrotor_mass_kg + self.arm_mass_kg

    @property
    def rotor_force_per_speed_sq(self) -> float:
        """k_F in F = k_F Omega^2 with k_F = 1/2 rho A C_T R^2, A = pi R^2 (eq. 4), N s^2/rad^2."""
        area = math.pi * self.rotor_radius_m**2
        return 0.5 * self.air_density_kg_m3 * area * self.thrust_coefficient * self.rotor_radius_m**2

    @property
    def yaw_moment_ratio_m(self) -> float:
        """K = C_Q / C_T of eq. 4 (yaw torque per unit rotor force difference)."""
        return self.torque_coefficient / self.thrust_coefficient

    @property
    def max_rotor_force_n(self) -> float:
        """Largest force one rotor can give, N."""
        return self.rotor_force_per_speed_sq * self.max_rotor_speed_rad_s**2

    @property
    def min_rotor_force_n(self) -> float:
        """Smallest force one rotor gives while spinning, N."""
        return self.rotor_force_per_speed_sq * self.min_rotor_speed_rad_s**2

    def to_dict(self) -> dict:
        """Plain dict (for PLAN.json's ``vehicle`` block)."""
        return asdict(self)


def load_vehicle(path: str | Path | None = None) -> VehicleParams:
    """Read vehicle parameters from a TOML file (``None``: the shipped default).

    Raises
    ------
    flatuav.errors.InputError
        A missing or wrong-typed field, NaN/inf, or a non-positive mass, length or inertia.
    """
    if path is None:
        ref = resources.files("flatuav.planning.data").joinpath(DEFAULT_VEHICLE_TOML)
        with resources.as_file(ref) as real:
            return _parse(load_toml(real), "default_vehicle.toml")
    return _parse(load_toml(path), str(path))


def _parse(doc: dict, src: str) -> VehicleParams:
    vehicle = get_table(doc, "vehicle", src, required=False)
    mass = get_table(doc, "mass", src)
    geom = get_table(doc, "geometry", src)
    inertia = get_table(doc, "inertia", src)
    rotor = get_table(doc, "rotor", src)
    arm = get_table(doc, "arm", src, required=False)
    limits = get_table(doc, "limits", src, required=False)

    def pos(tbl: dict, key: str, table: str, default: float | None = None) -> float:
        return get_float(tbl, key, src, table, default=default, minimum=0.0, strict_min=True)

    params = VehicleParams(
        name=get_str(vehicle, "name", src, "vehicle", default="vehicle"),
        quadrotor_mass_kg=pos(mass, "quadrotor_kg", "mass"),
        arm_mass_kg=get_float(mass, "arm_kg", src, "mass", minimum=0.0),
        rotor_arm_length_m=pos(geom, "rotor_arm_length_m", "geometry"),
        arm_com_distance_m=get_float(geom, "arm_com_distance_m", src, "geometry", minimum=0.0),
        arm_length_m=get_float(geom, "arm_length_m", src, "geometry", minimum=0.0),
        ix_kg_m2=pos(inertia, "ix_kg_m2", "inertia"),
        iy_kg_m2=pos(inertia, "iy_kg_m2", "inertia"),
        iz_kg_m2=pos(inertia, "iz_kg_m2", "inertia"),
        arm_jy_kg_m2=get_float(inertia, "arm_jy_kg_m2", src, "inertia", minimum=0.0),
        thrust_coefficient=pos(rotor, "thrust_coefficient", "rotor"),
        torque_coefficient=pos(rotor, "torque_coefficient", "rotor"),
        rotor_radius_m=pos(rotor, "rotor_radius_m", "rotor"),
        air_density_kg_m3=pos(rotor, "air_density_kg_m3", "rotor", 1.225),
        min_rotor_speed_rad_s=get_float(rotor, "min_speed_rad_s", src, "rotor", default=0.0, minimum=0.0),
        max_rotor_speed_rad_s=pos(rotor, "max_speed_rad_s", "rotor"),
        motor_time_constant_s=get_float(rotor, "time_constant_s", src, "rotor", default=0.03, minimum=0.0),
        arm_min_angle_rad=get_float(arm, "min_angle_rad", src, "arm", default=-math.pi / 2),
        arm_max_angle_rad=get_float(arm, "max_angle_rad", src, "arm", default=math.pi / 2),
        arm_max_rate_rad_s=pos(arm, "max_rate_rad_s", "arm", 3.0),
        arm_max_torque_n_m=pos(arm, "max_torque_n_m", "arm", 1.0),
        max_tilt_rad=math.radians(
            get_float(limits, "max_tilt_deg", src, "limits", default=35.0, minimum=0.0, maximum=89.0, strict_min=True)
        ),
    )
    if params.min_rotor_speed_rad_s >= params.max_rotor_speed_rad_s:
        raise InputError(
            f"{src}: [rotor].min_speed_rad_s must be below max_speed_rad_s"
        )
    if params.arm_min_angle_rad >= params.arm_max_angle_rad:
        raise InputError(
            f"{src}: [arm].min_angle_rad must be below max_angle_rad"
        )
    return params
