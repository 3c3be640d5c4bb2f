"""Aerodynamic drag of the quadrotor: rotor drag (H-force and induced inflow) and parasitic drag.
Frames: body FRD (forces, airspeeds), world PX4 local NED (wind); SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flatuav.frames import GRAVITY_M_S2
from flatuav.planning.vehicle import VehicleParams

from . import model as ref

__all__ = ["AeroCoefficients", "aero_coefficients", "aero_generalized_force", "expected_drag_acceleration_ned",
           "ROTOR_POSITIONS_FRD"]

#: Dimensionless rotor-drag ratios ``k R / k_F`` of rotorpy's AscTec Hummingbird parameters
#: (``rotorpy/vehicles/hummingbird_params.py``: k_d = 1.19e-4 and k_z = 2.32e-4 N/(rad/s)/(m/s),
#: k_eta = 5.57e-6 N/(rad/s)^2, rotor radius 0.10 m). Rotor drag on one rotor is
#: ``-k Omega v_air`` (Mahony, Kumar and Corke 2012, IEEE RAM 19(3), blade flapping and induced
#: drag: drag / thrust grows with the advance ratio v / (Omega R)), so ``k = ratio * k_F / R``
#: carries the Hummingbird's measured drag-to-thrust behaviour over to our rotor size.
H_FORCE_RATIO = 1.19e-4 * 0.10 / 5.57e-6  # 2.14
INFLOW_RATIO = 2.32e-4 * 0.10 / 5.57e-6  # 4.17
#: Parasitic (frame) drag of the Hummingbird, N/(m/s)^2 (c_Dx, c_Dy, c_Dz), for its 0.17 m arms,
#: scaled by frontal area (arm length squared) to ours.
HUMMINGBIRD_PARASITIC = (0.5e-2, 0.5e-2, 1e-2)
HUMMINGBIRD_ARM_M = 0.17

#: Rotor hubs of the "+" layout (eq. 4 numbering: 1 front, 2 left, 3 back, 4 right), in units of L.
ROTOR_POSITIONS_FRD = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


@dataclass(frozen=True)
class AeroCoefficients:
    """Drag coefficients of one vehicle.

    Attributes
    ----------
    rotor_drag : float
        k_d, in-plane rotor drag (H-force) per rotor speed and airspeed, N/((rad/s)(m/s)).
    rotor_inflow : float
        k_z, axial (induced inflow) drag per rotor speed and airspeed, N/((rad/s)(m/s)).
    parasitic : tuple of float
        (c_Dx, c_Dy, c_Dz), frame drag ``-c_D |v| v`` per body axis, N/(m/s)^2.
    """

    rotor_drag: float
    rotor_inflow: float
    parasitic: tuple[float, float, float]

    def hover_linear_drag(self, vehicle: VehicleParams) -> float:
        """Horizontal drag per unit airspeed at hover, N/(m/s): ``4 k_d Omega_hover``."""
        omega = math.sqrt(vehicle.total_mass_kg * GRAVITY_M_S2 / 4.0 / vehicle.rotor_force_per_speed_sq)
        return 4.0 * self.rotor_drag * omega


def aero_coefficients(vehicle: VehicleParams) -> AeroCoefficients:
    """The drag coefficients of ``vehicle`` (see :data:`H_FORCE_RATIO`, :data:`HUMMINGBIRD_PARASITIC`).

    For the default vehicle (10-inch rotors, k_F = 5.66e-6 N/(rad/s)^2): k_d = 9.5e-5 and
    k_z = 1.86e-4 N/((rad/s)(m/s)); at hover (858 rad/s) 0.33 N per m/s of horizontal airspeed,
    0.19 1/s per kg, against 0.45 1/s for the Hummingbird and 1 1/s of PX4 SIH's default
    ``SIH_KDV`` for its 1 kg quadrotor.
    """
    k_f, radius = vehicle.rotor_force_per_speed_sq, vehicle.rotor_radius_m
    area = (vehicle.rotor_arm_length_m / HUMMINGBIRD_ARM_M) ** 2
    return AeroCoefficients(
        rotor_drag=H_FORCE_RATIO * k_f / radius,
        rotor_inflow=INFLOW_RATIO * k_f / radius,
        parasitic=tuple(c * area for c in HUMMINGBIRD_PARASITIC),
    )


def aero_generalized_force(state: np.ndarray, wind_ned_m_s: np.ndarray, coeffs: AeroCoefficients,
                           arm_length_m: float) -> np.ndarray:
    """Drag as a generalized force on the pseudo-velocities (7, added to Q of eq. 1).

    Parameters
    ----------
    state : (18,) array
        Plant state (:mod:`flatuav.hil.model` layout; rotor speeds in ``state[14:18]``).
    wind_ned_m_s : (3,) array
        The air's velocity at the vehicle, NED, m/s.
    coeffs : AeroCoefficients
        From :func:`aero_coefficients`.
    arm_length_m : float
        L, B to each rotor hub, m.

    Returns
    -------
    (7,) array
        (body torques N m, body FRD forces N, 0 on the arm joint).

    Notes
    -----
    Each rotor hub at ``r_i`` sees the airspeed ``v_i = v + w x r_i - R^T wind`` (body FRD) and
    feels ``-Omega_i (k_d v_i,x, k_d v_i,y, k_z v_i,z)`` there (rotorpy's ``compute_body_wrench``
    model: H-force in the rotor plane, induced inflow along the axis); the frame feels
    ``-c_D |v_a| v_a`` at B with ``v_a = v - R^T wind``. A force F at ``r`` acts on the
    pseudo-velocities as ``(r x F, F, 0)``. Blade-flapping moments, translational lift and the
    arm's own drag are not modelled.
    """
    rot = ref.rotation_body_to_ned(state[0], state[1], state[2])
    wind_body = rot.T @ np.asarray(wind_ned_m_s, dtype=float)
    ax, ay, az = (float(state[10 + i] - wind_body[i]) for i in range(3))  # frame airspeed, FRD
    wx, wy, wz = float(state[7]), float(state[8]), float(state[9])
    k_d, k_z = coeffs.rotor_drag, coeffs.rotor_inflow
    fx = fy = fz = tx = ty = tz = 0.0
    for (px, py, _), omega in zip(ROTOR_POSITIONS_FRD, state[14:18], strict=True):
        rx, ry = arm_length_m * px, arm_length_m * py  # hub in the rotor plane (z = 0)
        # the hub's airspeed: frame airspeed + w x r (r_z = 0)
        vx, vy, vz = ax - wz * ry, ay + wz * rx, az + wx * ry - wy * rx
        hx, hy, hz = -omega * k_d * vx, -omega * k_d * vy, -omega * k_z * vz
        fx, fy, fz = fx + hx, fy + hy, fz + hz
        tx, ty, tz = tx + ry * hz, ty - rx * hz, tz + rx * hy - ry * hx  # r x F
    speed = math.sqrt(ax * ax + ay * ay + az * az)
    cx, cy, cz = coeffs.parasitic
    return np.array([tx, ty, tz, fx - cx * speed * ax, fy - cy * speed * ay, fz - cz * speed * az, 0.0])


def expected_drag_acceleration_ned(velocity_ned_m_s: np.ndarray, acceleration_ned_m_s2: np.ndarray,
                                   vehicle: VehicleParams, yaw_rad: np.ndarray | float = 0.0,
                                   wind_ned_m_s: np.ndarray | None = None,
                                   iterations: int = 8) -> np.ndarray:
    """The drag acceleration the vehicle model predicts along a trajectory (what drag does to the
    vehicle per unit mass, NED m/s^2), vectorised over its samples.

    The same model as :func:`aero_generalized_force` (rotor H-force and induced inflow,
    ``-Omega (k_d v_x, k_d v_y, k_z v_z)`` per rotor in body FRD, and frame drag ``-c_D |v_a| v_a``
    per body axis), evaluated where the vehicle flies the trajectory exactly: each sample's attitude
    and rotor speed are those that produce ``acceleration_ned_m_s2`` *with* the drag acting, found
    by fixed-point iteration from the drag-free ones (the differential-flatness thrust direction,
    :func:`flatuav.planning.flatness.flatness_map`).

    Parameters
    ----------
    velocity_ned_m_s : (N, 3) array
        The vehicle centre's velocity, PX4 local NED, m/s.
    acceleration_ned_m_s2 : (N, 3) array
        Its kinematic acceleration, PX4 local NED, m/s^2 (gravity not included).
    vehicle : VehicleParams
        Mass (``total_mass_kg``: quadrotor + arm), rotor constant and sizes (:func:`aero_coefficients`).
    yaw_rad : (N,) array or float
        Heading, rad (north = 0, clockwise); it matters only when ``c_Dx != c_Dy`` (not for the
        default coefficients, whose drag is the same about body z).
    wind_ned_m_s : (3,) or (N, 3) array, optional
        The air's velocity, NED m/s; default still air (what a pilot that does not know the wind
        assumes).
    iterations : int
        Fixed-point iterations. Each shrinks the error about tenfold (drag is a few % of the
        thrust): at speeds to 4 m/s and accelerations to 3 m/s^2, 4 leave 5e-5 m/s^2, 8 leave 3e-9.

    Returns
    -------
    (N, 3) array
        Drag force / ``vehicle.total_mass_kg``, NED m/s^2 (opposite to the airspeed).
        An autopilot asked for ``acceleration - drag`` (kinematic, NED) makes its thrust carry
        the drag, as its thrust model (thrust = m (a - g)) knows no drag.

    Notes
    -----
    Per sample: the specific force of the thrust is ``f = g e3 - a + d`` (NED, ``e3`` down,
    ``d`` the drag acceleration), the body z axis ``z_b = f / |f|`` and x axis from the yaw as
    PX4's ``ControlMath::bodyzToAttitude``; every rotor turns at ``Omega = sqrt(m |f| / (4 k_F))``
    (equal thrusts: the rotor torques of the manoeuvre are neglected, they change the summed
    ``Omega`` to second order only). With ``v_a = R^T (v - wind)`` (body FRD),
    ``d = R (-4 Omega (k_d v_a,x, k_d v_a,y, k_z v_a,z) - c_D |v_a| v_a) / m``. Not included (as in
    the plant, :func:`aero_generalized_force`, or because they are small on a plan): the rotors'
    ``omega x r_i`` airspeeds (they cancel in the sum over the symmetric "+" layout when the rotor
    speeds are equal), motor lag, the arm's and a payload's own drag.
    """
    vel = np.atleast_2d(np.asarray(velocity_ned_m_s, dtype=float))
    acc = np.atleast_2d(np.asarray(acceleration_ned_m_s2, dtype=float))
    if vel.shape != acc.shape or vel.shape[-1] != 3:
        raise ValueError(f"velocity {vel.shape} and acceleration {acc.shape} must both be (N, 3)")
    n = len(vel)
    air = vel if wind_ned_m_s is None else vel - np.broadcast_to(np.asarray(wind_ned_m_s, float), (n, 3))
    yaw = np.broadcast_to(np.asarray(yaw_rad, dtype=float), (n,))
    coeffs = aero_coefficients(vehicle)
    mass, k_f = vehicle.total_mass_kg, vehicle.rotor_force_per_speed_sq
    axis_rotor = np.array([coeffs.rotor_drag, coeffs.rotor_drag, coeffs.rotor_inflow])
    parasitic = np.asarray(coeffs.parasitic, dtype=float)
    y_c = np.column_stack([-np.sin(yaw), np.cos(yaw), np.zeros(n)])
    speed = np.linalg.norm(air, axis=1, keepdims=True)
    drag = np.zeros((n, 3))
    for _ in range(max(1, int(iterations))):
        f = -acc + drag
        f[:, 2] += GRAVITY_M_S2
        f_norm = np.linalg.norm(f, axis=1, keepdims=True)
        z_b = f / np.maximum(f_norm, 1e-9)
        x_b = np.cross(y_c, z_b)
        x_b /= np.maximum(np.linalg.norm(x_b, axis=1, keepdims=True), 1e-9)
        rot = np.stack([x_b, np.cross(z_b, x_b), z_b], axis=2)  # body FRD -> NED, per sample
        air_body = np.einsum("nji,nj->ni", rot, air)  # R^T v_a
        omega = np.sqrt(mass * f_norm / (4.0 * k_f))
        force_body = -4.0 * omega * axis_rotor * air_body - parasitic * speed * air_body
        drag = np.einsum("nij,nj->ni", rot, force_body) / mass
    return drag
