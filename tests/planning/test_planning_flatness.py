"""Flatness map (NED / body FRD): hover, constant acceleration, yaw, the inverse of eq. 4's mixing,
body rates against finite differences of the attitude, the arm moment and feasibility flags."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flatuav.frames import GRAVITY_M_S2
from flatuav.planning.flatness import (
    flatness_map,
    mix_forces,
    quaternion_from_rotation,
    unmix_forces,
)
from flatuav.planning.vehicle import load_vehicle

VEHICLE = load_vehicle()


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (n, 4) w-first quaternions."""
    w1, x1, y1, z1 = a.T
    w2, x2, y2, z2 = b.T
    return np.column_stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate body vectors v (n, 3) to NED with q (n, 4)."""
    qv = np.column_stack([np.zeros(len(v)), v])
    conj = q * np.array([1, -1, -1, -1])
    return quat_mul(quat_mul(q, qv), conj)[:, 1:]


def test_hover_gives_weight_identity_attitude_and_equal_forces() -> None:
    n = 5
    res = flatness_map(
        np.zeros((n, 3)),
        np.zeros((n, 3)),
        np.zeros(n),
        np.zeros(n),
        VEHICLE,
        t_s=np.arange(n) * 0.02,
    )
    weight = (VEHICLE.quadrotor_mass_kg + VEHICLE.arm_mass_kg) * GRAVITY_M_S2
    np.testing.assert_allclose(res.thrust_n, weight)
    np.testing.assert_allclose(res.quaternion_wxyz, np.tile([1.0, 0, 0, 0], (n, 1)), atol=1e-15)
    np.testing.assert_allclose(res.rotor_forces_n, weight / 4.0)
    np.testing.assert_allclose(res.body_rates_frd_rad_s, 0.0, atol=1e-15)
    assert res.feasible.all()


@pytest.mark.parametrize("a_north", [1.0, 3.0, -2.0])
def test_constant_north_acceleration_pitches_by_atan_a_over_g(a_north: float) -> None:
    acc = np.tile([a_north, 0.0, 0.0], (3, 1))
    res = flatness_map(acc, np.zeros((3, 3)), np.zeros(3), np.zeros(3), VEHICLE)
    tilt = math.atan(abs(a_north) / GRAVITY_M_S2)
    np.testing.assert_allclose(res.tilt_rad, tilt)
    # FRD: accelerating north needs the nose down, i.e. negative pitch
    np.testing.assert_allclose(res.pitch_rad, -math.atan(a_north / GRAVITY_M_S2))
    np.testing.assert_allclose(res.roll_rad, 0.0, atol=1e-15)
    np.testing.assert_allclose(
        res.thrust_n, VEHICLE.total_mass_kg * math.hypot(a_north, GRAVITY_M_S2)
    )
    # the thrust (along -z body) rotated to NED balances m (a - g e3)
    thrust_ned = rotate(res.quaternion_wxyz, np.tile([0, 0, -1.0], (3, 1))) * res.thrust_n[:, None]
    gravity = np.array([0, 0, VEHICLE.total_mass_kg * GRAVITY_M_S2])
    np.testing.assert_allclose(thrust_ned + gravity, VEHICLE.total_mass_kg * acc, atol=1e-12)


def test_constant_east_acceleration_rolls_right() -> None:
    res = flatness_map(np.array([[0.0, 2.0, 0.0]]), np.zeros((1, 3)), [0.0], [0.0], VEHICLE)
    assert res.roll_rad[0] == pytest.approx(math.atan(2.0 / GRAVITY_M_S2))
    assert res.pitch_rad[0] == pytest.approx(0.0, abs=1e-15)


def test_yaw_is_reproduced_in_the_quaternion() -> None:
    yaw = np.array([-2.5, -0.3, 0.0, 1.0, 3.0])
    acc = np.tile([1.0, -0.5, -1.0], (5, 1))
    res = flatness_map(acc, np.zeros((5, 3)), yaw, np.zeros(5), VEHICLE)
    w, x, y, z = res.quaternion_wxyz.T
    yaw_back = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))  # ZYX yaw (PX4 Eulerf)
    np.testing.assert_allclose(yaw_back, yaw, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(res.quaternion_wxyz, axis=1), 1.0)


def test_quaternion_from_rotation_round_trip() -> None:
    rng = np.random.default_rng(3)
    q = rng.normal(size=(200, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q *= np.sign(q[:, :1])
    cols = [rotate(q, np.tile(e, (200, 1))) for e in np.eye(3)]
    rot = np.stack(cols, axis=2)
    np.testing.assert_allclose(quaternion_from_rotation(rot), q, atol=1e-12)


def test_mixing_round_trip_forces_to_u_to_forces() -> None:
    rng = np.random.default_rng(7)
    forces = rng.uniform(0.5, 9.0, size=(50, 4))
    u = mix_forces(forces, VEHICLE)
    torque = np.column_stack(
        [VEHICLE.rotor_arm_length_m * u[:, 1], VEHICLE.rotor_arm_length_m * u[:, 2], u[:, 3]]
    )
    np.testing.assert_allclose(unmix_forces(u[:, 0], torque, VEHICLE), forces, rtol=1e-12)
    np.testing.assert_allclose(u[:, 0], forces.sum(axis=1))
    np.testing.assert_allclose(u[:, 1], forces[:, 1] - forces[:, 3])


def _smooth_trajectory(t: np.ndarray) -> tuple[np.ndarray, ...]:
    """Analytic position derivatives and yaw for a tilted figure-eight (NED)."""
    w = 1.3
    s1, c1, s2, c2 = np.sin(w * t), np.cos(w * t), np.sin(2 * w * t), np.cos(2 * w * t)
    acc = np.column_stack([-3 * w**2 * s1, -4 * 1.5 * w**2 * s2, -0.8 * w**2 * c1])
    jerk = np.column_stack([-3 * w**3 * c1, -8 * 1.5 * w**3 * c2, 0.8 * w**3 * s1])
    yaw = 0.7 * np.sin(0.9 * t) + 0.2 * t
    yaw_rate = 0.63 * np.cos(0.9 * t) + 0.2
    return acc, jerk, yaw, yaw_rate


def test_body_rates_match_finite_differences_of_the_quaternion() -> None:
    t = np.linspace(0.0, 6.0, 6001)
    acc, jerk, yaw, yaw_rate = _smooth_trajectory(t)
    res = flatness_map(acc, jerk, yaw, yaw_rate, VEHICLE, t_s=t)
    q = res.quaternion_wxyz
    dq = np.gradient(q, t, axis=0, edge_order=2)
    conj = q * np.array([1, -1, -1, -1])
    omega_fd = 2.0 * quat_mul(conj, dq)[:, 1:]  # body rates: q_dot = 1/2 q (0, w)
    assert np.abs(res.body_rates_frd_rad_s).max() > 0.5  # the test exercises real rotation
    np.testing.assert_allclose(res.body_rates_frd_rad_s[5:-5], omega_fd[5:-5], atol=2e-5)


def test_angular_acceleration_needs_torque_and_splits_the_forces() -> None:
    t = np.linspace(0.0, 6.0, 3001)
    acc, jerk, yaw, yaw_rate = _smooth_trajectory(t)
    res = flatness_map(acc, jerk, yaw, yaw_rate, VEHICLE, t_s=t)
    u = mix_forces(res.rotor_forces_n, VEHICLE)
    L = VEHICLE.rotor_arm_length_m
    np.testing.assert_allclose(u[:, 0], res.thrust_n, rtol=1e-12)
    np.testing.assert_allclose(L * u[:, 1], res.torque_frd_n_m[:, 0], atol=1e-12)
    np.testing.assert_allclose(L * u[:, 2], res.torque_frd_n_m[:, 1], atol=1e-12)
    inertia = np.array([VEHICLE.ix_kg_m2, VEHICLE.iy_kg_m2, VEHICLE.iz_kg_m2])
    w = res.body_rates_frd_rad_s
    dw = np.gradient(w, t, axis=0)
    expected = dw * inertia + np.cross(w, w * inertia)
    np.testing.assert_allclose(res.torque_frd_n_m[2:-2], expected[2:-2], atol=1e-4)


def test_arm_offset_adds_a_pitch_moment() -> None:
    alpha = 0.6
    res = flatness_map(
        np.zeros((3, 3)),
        np.zeros((3, 3)),
        np.zeros(3),
        np.zeros(3),
        VEHICLE,
        t_s=np.arange(3.0),
        arm_angle_rad=np.full(3, alpha),
    )
    moment = VEHICLE.arm_mass_kg * GRAVITY_M_S2 * VEHICLE.arm_com_distance_m * math.sin(alpha)
    f = res.rotor_forces_n
    np.testing.assert_allclose(VEHICLE.rotor_arm_length_m * (f[:, 0] - f[:, 2]), moment)
    np.testing.assert_allclose(f.sum(axis=1), VEHICLE.total_mass_kg * GRAVITY_M_S2)


def test_feasibility_flags_catch_tilt_and_thrust() -> None:
    acc = np.array([[0.0, 0.0, 0.0], [12.0, 0.0, 0.0], [0.0, 0.0, -20.0], [0.0, 0.0, 9.9]])
    res = flatness_map(acc, np.zeros((4, 3)), np.zeros(4), np.zeros(4), VEHICLE)
    # falling faster than g (last row) asks for thrust pointing down: upside down, tilt = 180 deg
    assert res.flags["tilt_within"].tolist() == [True, False, True, False]
    assert res.tilt_rad[3] == pytest.approx(math.pi)
    # 20 m/s^2 upward needs m (g + 20) = 47 N > 4 x 9.56 N
    assert res.flags["thrust_within"].tolist() == [True, True, False, True]
    assert res.flags["rotor_force_within"].tolist() == [True, True, False, True]
    summary = res.summary()
    assert summary["tilt"].holds is False and summary["tilt"].where_s == 3.0
    assert summary["thrust_max"].holds is False
