"""Differential-flatness map of the quadrotor: flat outputs -> thrust, attitude, body rates, F1..F4.
Frames: world PX4 local NED (gravity ``+g e3``), body FRD; quaternions Hamilton, w-first, body FRD ->
NED; Euler angles ZYX.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flatuav.frames import GRAVITY_M_S2

from .constraints import ConstraintCheck, worst_sample_entry
from .vehicle import VehicleParams

__all__ = [
    "FlatnessResult",
    "flatness_map",
    "mix_forces",
    "quaternion_from_rotation",
    "unmix_forces",
]


def quaternion_from_rotation(rot: np.ndarray) -> np.ndarray:
    """Hamilton quaternions ``(n, 4)`` w-first (``w >= 0``) from rotation matrices ``(n, 3, 3)``."""
    m = np.asarray(rot, dtype=float)
    tr = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    cand = np.stack(
        [
            1.0 + tr,
            1.0 + m[:, 0, 0] - m[:, 1, 1] - m[:, 2, 2],
            1.0 - m[:, 0, 0] + m[:, 1, 1] - m[:, 2, 2],
            1.0 - m[:, 0, 0] - m[:, 1, 1] + m[:, 2, 2],
        ],
        axis=1,
    )
    k = np.argmax(cand, axis=1)  # the best-conditioned component (Shepperd's method)
    s = 2.0 * np.sqrt(np.maximum(cand[np.arange(len(m)), k], 1e-300))
    q = np.empty((len(m), 4))
    a, b, c = m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0], m[:, 1, 0] - m[:, 0, 1]
    d, e, f = m[:, 0, 1] + m[:, 1, 0], m[:, 0, 2] + m[:, 2, 0], m[:, 1, 2] + m[:, 2, 1]
    rows = {
        0: (0.25 * s, a / s, b / s, c / s),
        1: (a / s, 0.25 * s, d / s, e / s),
        2: (b / s, d / s, 0.25 * s, f / s),
        3: (c / s, e / s, f / s, 0.25 * s),
    }
    for idx, comps in rows.items():
        sel = k == idx
        for j in range(4):
            q[sel, j] = comps[j][sel]
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def unmix_forces(
    thrust_n: np.ndarray, torque_frd_n_m: np.ndarray, vehicle: VehicleParams
) -> np.ndarray:
    """Rotor forces F1..F4 (N), ``(n, 4)``, from thrust and body torques by inverting eq. 4."""
    u1 = np.asarray(thrust_n, dtype=float)
    tau = np.atleast_2d(np.asarray(torque_frd_n_m, dtype=float))
    arm = vehicle.rotor_arm_length_m
    u2, u3, u4 = tau[:, 0] / arm, tau[:, 1] / arm, tau[:, 2]
    yaw_k = vehicle.yaw_moment_ratio_m
    pair13 = 0.25 * (u1 + u4 / yaw_k)
    pair24 = 0.25 * (u1 - u4 / yaw_k)
    return np.column_stack(
        [pair13 + 0.5 * u3, pair24 + 0.5 * u2, pair13 - 0.5 * u3, pair24 - 0.5 * u2]
    )


def mix_forces(rotor_forces_n: np.ndarray, vehicle: VehicleParams) -> np.ndarray:
    """Eq. 4: ``(n, 4)`` U1..U4 from F1..F4 (U1 N, U2/U3 N, U4 N m)."""
    f = np.atleast_2d(np.asarray(rotor_forces_n, dtype=float))
    k = vehicle.yaw_moment_ratio_m
    return np.column_stack(
        [
            f.sum(axis=1),
            f[:, 1] - f[:, 3],
            f[:, 0] - f[:, 2],
            k * (f[:, 0] - f[:, 1] + f[:, 2] - f[:, 3]),
        ]
    )


@dataclass(frozen=True)
class FlatnessResult:
    """Per-sample outputs of :func:`flatness_map` (arrays of length ``n``; SI, NED/FRD)."""

    t_s: np.ndarray
    thrust_n: np.ndarray
    quaternion_wxyz: np.ndarray  # (n, 4) body FRD -> NED
    rotation: np.ndarray  # (n, 3, 3) columns x_b, y_b, z_b in NED
    roll_rad: np.ndarray
    pitch_rad: np.ndarray
    yaw_rad: np.ndarray
    tilt_rad: np.ndarray
    body_rates_frd_rad_s: np.ndarray  # (n, 3) p, q, r
    angular_accel_frd_rad_s2: np.ndarray  # (n, 3)
    torque_frd_n_m: np.ndarray  # (n, 3) required from the rotors
    rotor_forces_n: np.ndarray  # (n, 4) F1..F4
    flags: dict[str, np.ndarray]  # per-sample feasibility (True = fine)
    limits: dict[str, float]

    @property
    def feasible(self) -> np.ndarray:
        """Per-sample AND of every flag."""
        out = np.ones(len(self.thrust_n), dtype=bool)
        for flag in self.flags.values():
            out &= flag
        return out

    def columns(self) -> dict[str, np.ndarray]:
        """The PLAN.json flatness columns (:data:`flatuav.planning.plan_io.FLATNESS_COLUMNS`)."""
        q = self.quaternion_wxyz
        w = self.body_rates_frd_rad_s
        out = {
            "thrust_n": self.thrust_n,
            "qw": q[:, 0],
            "qx": q[:, 1],
            "qy": q[:, 2],
            "qz": q[:, 3],
            "roll": self.roll_rad,
            "pitch": self.pitch_rad,
            "p": w[:, 0],
            "q": w[:, 1],
            "r": w[:, 2],
        }
        for i in range(4):
            out[f"rotor_force_{i + 1}_n"] = self.rotor_forces_n[:, i]
        return out

    def summary(self) -> dict[str, ConstraintCheck]:
        """Per-constraint entries for PLAN.json ``constraints`` (same schema as
        :func:`flatuav.planning.certify.certify_timing`; ``max`` is the worst value, i.e. the minimum for
        lower bounds)."""
        t = self.t_s
        f = self.rotor_forces_n
        lim = self.limits
        method = f"flatness map at the {len(t)} plan samples"
        entry = worst_sample_entry
        return {
            "thrust_min": entry("lower", 0.0, self.thrust_n, t, "N", method, strict=True),
            "thrust_max": entry("upper", lim["thrust_max_n"], self.thrust_n, t, "N", method),
            "rotor_force_max": entry(
                "upper", lim["rotor_force_max_n"], f.max(axis=1), t, "N", method
            ),
            "rotor_force_min": entry(
                "lower", lim["rotor_force_min_n"], f.min(axis=1), t, "N", method
            ),
            "tilt": entry("upper", lim["max_tilt_rad"], self.tilt_rad, t, "rad", method),
        }


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.cross(a, b, axis=1)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)


def flatness_map(
    acceleration_ned_m_s2: np.ndarray,
    jerk_ned_m_s3: np.ndarray,
    yaw_rad: np.ndarray,
    yaw_rate_rad_s: np.ndarray,
    vehicle: VehicleParams,
    *,
    t_s: np.ndarray | None = None,
    arm_angle_rad: np.ndarray | None = None,
) -> FlatnessResult:
    """Thrust, attitude, body rates and rotor forces from the flat outputs (see Notes).

    Parameters
    ----------
    acceleration_ned_m_s2, jerk_ned_m_s3:
        ``(n, 3)`` kinematic acceleration and jerk in NED.
    yaw_rad, yaw_rate_rad_s:
        ``(n,)`` planned yaw (ZYX, from north, clockwise seen from above) and its rate.
    vehicle:
        Masses, inertias, rotor geometry and limits (:func:`flatuav.planning.vehicle.load_vehicle`).
    t_s:
        ``(n,)`` increasing sample times, s; needed for the angular acceleration (without it, or
        with fewer than 3 samples, ``dw/dt`` is taken as 0).
    arm_angle_rad:
        ``(n,)`` arm angle alpha; ``None`` = 0 (arm straight down, no moment).

    Returns
    -------
    FlatnessResult
        Per-sample values and feasibility flags ``thrust_positive``, ``thrust_within``,
        ``rotor_force_within`` (every F_i in [min, max]), ``tilt_within``.

    Notes
    -----
    Frames: world = PX4 local NED (z down, gravity ``+g e3``), body = FRD. Quaternions are Hamilton,
    w-first, rotating body FRD -> NED (PX4's ``vehicle_attitude.q``). Euler angles are ZYX
    (yaw-pitch-roll) as in PX4.

    The map (Mellinger & Kumar 2011, written for NED/FRD and PX4's yaw convention):

    * thrust: ``m a = m g e3 - T z_b`` so ``T z_b = m f`` with ``f = g e3 - a``; ``T = m |f|`` and the
      body z axis is ``z_b = f / |f|``. ``m = m1 + m2``: the arm is carried as part of the vehicle.
    * attitude: with ``y_c = (-sin yaw, cos yaw, 0)``, ``x_b = (y_c x z_b)/|.|`` and ``y_b = z_b x x_b``
      (exactly PX4's ``ControlMath::bodyzToAttitude``, src/modules/mc_pos_control/PositionControl/
      ControlMath.cpp), so the ZYX yaw of ``R = [x_b y_b z_b]`` equals the planned yaw.
    * body rates: ``dz_b/dt = R (omega x e3) = q x_b - p y_b`` and ``dz_b/dt = (df - z_b (z_b . df))/|f|``
      with ``df = -jerk``, so ``q = x_b . dz_b``, ``p = -y_b . dz_b``; ``r`` from the ZYX kinematics
      ``yaw_rate = (q sin(roll) + r cos(roll)) / cos(pitch)``.
    * torques: ``tau = I dw/dt + w x I w`` with ``I = diag(Ix, Iy, Iz)``. The angular acceleration
      ``dw/dt`` is the numerical time derivative of the body rates (``numpy.gradient``, second order,
      over the given sample times; no snap is needed). The arm's reaction is treated as the static
      moment of its centre-of-mass offset in the accelerated frame: the arm mass m2 at
      ``R_arm (sin alpha, 0, cos alpha)`` (body) feels the specific force ``|f|`` along body z, a
      pitching moment ``-m2 |f| R_arm sin alpha`` that the rotors must cancel (eq. 2's
      ``g m2 R (...)`` terms, with gravity replaced by ``f``). The arm's own angular acceleration and
      the shift of the system's centre of mass are ignored.
    * rotor forces: the inverse of eq. 4's mixing, ``U1 = T``, ``U2 = tau_x / L``, ``U3 = tau_y / L``,
      ``U4 = tau_z``: ``F1 = (U1 + U4/K)/4 + U3/2``, ``F2 = (U1 - U4/K)/4 + U2/2``,
      ``F3 = (U1 + U4/K)/4 - U3/2``, ``F4 = (U1 - U4/K)/4 - U2/2``, ``K = C_Q / C_T``.
    """
    acc = np.atleast_2d(np.asarray(acceleration_ned_m_s2, dtype=float))
    jerk = np.atleast_2d(np.asarray(jerk_ned_m_s3, dtype=float))
    n = len(acc)
    yaw = np.broadcast_to(np.asarray(yaw_rad, dtype=float), (n,))
    yaw_rate = np.broadcast_to(np.asarray(yaw_rate_rad_s, dtype=float), (n,))
    alpha = (
        np.zeros(n)
        if arm_angle_rad is None
        else np.broadcast_to(np.asarray(arm_angle_rad, float), (n,))
    )
    t = np.arange(n, dtype=float) if t_s is None else np.asarray(t_s, dtype=float)

    mass = vehicle.total_mass_kg
    f = -acc
    f[:, 2] += GRAVITY_M_S2
    f_norm = np.linalg.norm(f, axis=1)
    thrust = mass * f_norm
    z_b = _unit(f)
    y_c = np.column_stack([-np.sin(yaw), np.cos(yaw), np.zeros(n)])
    x_b = _unit(_cross(y_c, z_b))
    y_b = _cross(z_b, x_b)
    rot = np.stack([x_b, y_b, z_b], axis=2)

    df = -jerk
    dz_b = (df - z_b * np.sum(z_b * df, axis=1, keepdims=True)) / np.maximum(f_norm, 1e-12)[:, None]
    q_rate = np.sum(x_b * dz_b, axis=1)
    p_rate = -np.sum(y_b * dz_b, axis=1)
    roll = np.arctan2(y_b[:, 2], z_b[:, 2])
    pitch = np.arcsin(np.clip(-x_b[:, 2], -1.0, 1.0))
    r_rate = (yaw_rate * np.cos(pitch) - q_rate * np.sin(roll)) / np.cos(roll)
    rates = np.column_stack([p_rate, q_rate, r_rate])

    if t_s is not None and n >= 3:
        ang_acc = np.gradient(rates, t, axis=0, edge_order=2)
    else:
        ang_acc = np.zeros_like(rates)
    inertia = np.array([vehicle.ix_kg_m2, vehicle.iy_kg_m2, vehicle.iz_kg_m2])
    torque = ang_acc * inertia + _cross(rates, rates * inertia)
    torque[:, 1] += vehicle.arm_mass_kg * f_norm * vehicle.arm_com_distance_m * np.sin(alpha)
    forces = unmix_forces(thrust, torque, vehicle)

    tilt = np.arccos(np.clip(z_b[:, 2], -1.0, 1.0))
    f_max, f_min = vehicle.max_rotor_force_n, vehicle.min_rotor_force_n
    tol = 1e-9 * max(f_max, 1.0)
    flags = {
        "thrust_positive": thrust > 0,
        "thrust_within": thrust <= 4.0 * f_max + tol,
        "rotor_force_within": np.all((forces >= f_min - tol) & (forces <= f_max + tol), axis=1),
        "tilt_within": tilt <= vehicle.max_tilt_rad + 1e-12,
    }
    limits = {
        "thrust_max_n": 4.0 * f_max,
        "rotor_force_max_n": f_max,
        "rotor_force_min_n": f_min,
        "max_tilt_rad": vehicle.max_tilt_rad,
    }
    return FlatnessResult(
        t_s=t,
        thrust_n=thrust,
        quaternion_wxyz=quaternion_from_rotation(rot),
        rotation=rot,
        roll_rad=roll,
        pitch_rad=pitch,
        yaw_rad=np.array(yaw),
        tilt_rad=tilt,
        body_rates_frd_rad_s=rates,
        angular_accel_frd_rad_s2=ang_acc,
        torque_frd_n_m=torque,
        rotor_forces_n=forces,
        flags=flags,
        limits=limits,
    )
