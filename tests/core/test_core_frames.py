"""Rotations and axis conventions (flatuav.frames): known values, ZYX order, round trips, gimbal lock."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from flatuav.frames import (
    enu_to_ned,
    euler_to_quaternion,
    frd_to_flu,
    ned_to_enu,
    quaternion_to_euler,
    quaternion_to_rotation,
    rotation_to_quaternion,
)

C45 = math.cos(math.radians(45.0))
RNG = np.random.default_rng(13)


@pytest.mark.parametrize("rpy_deg, q_wxyz", [
    ((0, 0, 0), (1, 0, 0, 0)),
    ((0, 0, 90), (C45, 0, 0, C45)),     # yaw 90°: nose east
    ((90, 0, 0), (C45, C45, 0, 0)),     # roll 90°: right wing down
    ((0, 90, 0), (C45, 0, C45, 0)),     # pitch 90°: nose up
    ((0, 0, 180), (0, 0, 0, 1)),
])  # fmt: skip
def test_known_quaternions(rpy_deg, q_wxyz) -> None:
    q = euler_to_quaternion(*np.radians(rpy_deg))
    np.testing.assert_allclose(q, q_wxyz, atol=1e-12)
    assert q.shape == (4,)


def test_single_axis_rotations_give_their_angle() -> None:
    half = np.deg2rad([10.0, -20.0, 30.0]) / 2
    roll = [np.cos(half[0]), np.sin(half[0]), 0, 0]
    pitch = [np.cos(half[1]), 0, np.sin(half[1]), 0]
    yaw = [np.cos(half[2]), 0, 0, np.sin(half[2])]
    np.testing.assert_allclose(np.rad2deg(quaternion_to_euler(np.array([roll, pitch, yaw]))),
                               [[10, 0, 0], [0, -20, 0], [0, 0, 30]], atol=1e-12)


def test_zyx_order_yaw_first_then_pitch_then_roll() -> None:
    # R = Rz(yaw) Ry(pitch) Rx(roll): body x after yaw 90° and pitch 30° points east and up
    rot = quaternion_to_rotation(euler_to_quaternion(0.4, math.radians(30), math.radians(90)))
    np.testing.assert_allclose(rot[:, 0], [0.0, math.cos(math.radians(30)), -0.5], atol=1e-12)
    want = Rotation.from_euler("ZYX", [math.radians(90), math.radians(30), 0.4]).as_matrix()
    np.testing.assert_allclose(rot, want, atol=1e-12)


def test_rotation_maps_body_frd_to_ned() -> None:
    rot = quaternion_to_rotation(euler_to_quaternion(0.0, 0.0, math.pi / 2))
    np.testing.assert_allclose(rot @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)  # nose east
    np.testing.assert_allclose(rot @ [0.0, 0.0, 1.0], [0.0, 0.0, 1.0], atol=1e-12)  # belly down


@pytest.mark.parametrize("pitch_limit", [1.5, math.pi / 2 - 1e-4])
def test_round_trip_euler_quaternion_euler(pitch_limit: float) -> None:
    rpy = np.column_stack([RNG.uniform(-3.1, 3.1, 300), RNG.uniform(-pitch_limit, pitch_limit, 300),
                           RNG.uniform(-3.1, 3.1, 300)])  # fmt: skip
    q = euler_to_quaternion(rpy[:, 0], rpy[:, 1], rpy[:, 2])
    assert q.shape == (300, 4)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    # near gimbal lock roll and yaw share one axis: compare the rotations, not the angles
    back = euler_to_quaternion(*quaternion_to_euler(q).T)
    np.testing.assert_allclose(quaternion_to_rotation(back), quaternion_to_rotation(q), atol=1e-6)
    if pitch_limit < 1.51:
        np.testing.assert_allclose(quaternion_to_euler(q), rpy, atol=1e-9)


def test_one_quaternion_and_many_give_the_same_angles() -> None:
    q = euler_to_quaternion(RNG.uniform(-3, 3, 20), RNG.uniform(-1.5, 1.5, 20), RNG.uniform(-3, 3, 20))
    many = quaternion_to_euler(q)
    one = np.array([quaternion_to_euler(row) for row in q])
    np.testing.assert_allclose(one, many, atol=1e-14)
    np.testing.assert_allclose(euler_to_quaternion(*many[3]), q[3], atol=1e-14)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_gimbal_lock_pitch_is_plus_minus_90_not_nan(sign: float) -> None:
    q = euler_to_quaternion(0.0, sign * math.pi / 2, 0.3)
    q_over = q * (1 + 1e-12)  # rounding may push sin(pitch) past 1
    for quat in (q, q_over, np.array([q, q_over])):
        rpy = quaternion_to_euler(quat)
        assert np.all(np.isfinite(rpy))
        np.testing.assert_allclose(rpy[..., 1], sign * math.pi / 2, atol=1e-6)


def test_unnormalised_and_zero_quaternions() -> None:
    q = euler_to_quaternion(0.1, -0.2, 0.3)
    np.testing.assert_allclose(quaternion_to_euler(3.0 * q), [0.1, -0.2, 0.3], atol=1e-12)
    np.testing.assert_allclose(quaternion_to_euler(np.array([3.0 * q])), [[0.1, -0.2, 0.3]], atol=1e-12)
    assert np.all(np.isnan(quaternion_to_euler(np.zeros(4))))
    assert np.all(np.isnan(quaternion_to_euler(np.zeros((2, 4)))))


def test_rotation_to_quaternion_round_trips_including_half_turns() -> None:
    q = Rotation.random(200, random_state=5).as_quat()[:, [3, 0, 1, 2]]
    q[:4] = [[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [0, C45, C45, 0]]  # 180° turns: w = 0
    back = rotation_to_quaternion(quaternion_to_rotation(q))
    assert back.shape == (200, 4) and np.all(back[:, 0] >= 0)
    np.testing.assert_allclose(np.abs(np.sum(back * q, axis=1)), 1.0, atol=1e-12)  # same up to sign
    np.testing.assert_allclose(rotation_to_quaternion(np.eye(3)), [1, 0, 0, 0], atol=1e-15)


def test_axis_swaps() -> None:
    v = np.array([[1.0, 2.0, 3.0], [-4.0, 5.0, -6.0]])
    np.testing.assert_array_equal(ned_to_enu(v), [[2.0, 1.0, -3.0], [5.0, -4.0, 6.0]])
    np.testing.assert_array_equal(enu_to_ned(ned_to_enu(v)), v)
    np.testing.assert_array_equal(frd_to_flu(v[0]), [1.0, -2.0, -3.0])
    np.testing.assert_array_equal(frd_to_flu(frd_to_flu(v)), v)
