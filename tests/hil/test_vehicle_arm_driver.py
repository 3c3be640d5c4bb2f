"""The arm MCU's output drives the plant's arm from the first OFFBOARD entry (plan t = 0)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from flatuav.errors import InputError
from flatuav.hil.vehicle.arm_driver import ArmDriver, ArmTrajectory
from flatuav.hil.vehicle.px4_modes import FlightMode
from flatuav.hil.vehicle.status import Target
from flatuav.hil.vehicle.testing import connected_vehicle, wait_until


def test_trajectory_interpolates_holds_ends_and_fills_missing_frames() -> None:
    traj = ArmTrajectory(np.array([0.0, 1.0, 2.0]), np.array([0.0, np.nan, 1.0]),
                         np.array([0.0, 0.0, 1.0]))  # fmt: skip
    assert traj.at(-1.0) == (0.0, 0.0)
    assert traj.at(0.5) == pytest.approx((0.0, 0.0))  # the missing frame held its predecessor
    assert traj.at(1.5)[0] == pytest.approx(0.5)
    assert traj.at(5.0) == (1.0, 1.0)


@pytest.mark.parametrize(
    "t, a, g",
    [([0.0, 0.0], [0.0, 1.0], [0.0, 0.0]), ([0.0, 1.0], [0.0], [0.0, 0.0]),
     ([0.0, 1.0], [np.nan, np.nan], [0.0, 0.0])],
)  # fmt: skip
def test_bad_trajectory_is_an_input_error(t, a, g) -> None:
    with pytest.raises(InputError):
        ArmTrajectory(np.array(t), np.array(a), np.array(g))


def test_driver_leaves_the_target_alone_until_started() -> None:
    target = Target(np.zeros(3), np.zeros(3), np.zeros(3), 0.0, 0.3, 0.0)
    driver = ArmDriver(ArmTrajectory(np.array([0.0, 1.0]), np.array([1.0, 1.0]), np.ones(2)))
    assert driver.apply(5.0, target) is target
    driver.start(5.0)
    driver.start(9.0)  # only the first start counts
    moved = driver.apply(5.5, target)
    assert (moved.arm_angle_rad, moved.gripper) == (1.0, 1.0)


def test_plant_arm_follows_the_trajectory_after_offboard_entry() -> None:
    # arm swings from 0 to 0.8 rad over 2 s of plan time and the gripper closes at 1 s
    t = np.arange(0.0, 2.0 + 1e-9, 0.02)
    traj = ArmTrajectory(t, 0.4 * t, (t >= 1.0).astype(float))
    with connected_vehicle(speed=4.0, arm_trajectory=traj) as (vehicle, client):
        nan = math.nan
        assert client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        assert client.command(M.MAV_CMD_NAV_TAKEOFF, *[nan] * 7).result == M.MAV_RESULT_ACCEPTED
        assert wait_until(lambda: vehicle.status.mode == FlightMode.AUTO_LOITER, 10.0)
        arm_before = vehicle.state.arm_angle_rad

        def setpoint():
            client.send(client.mav.set_position_target_local_ned_encode(
                0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0x09F8, 0.0, 0.0, -2.5, 0, 0, 0, 0, 0, 0, 0.0, 0))

        for _ in range(5):
            setpoint()
            time.sleep(0.02)
        assert client.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0).result == M.MAV_RESULT_ACCEPTED
        started = vehicle.arm_driver.started_at_s
        assert started is not None
        for _ in range(150):  # 3 s wall = 12 s simulated: well past the trajectory's end
            setpoint()
            time.sleep(0.02)
        assert vehicle.status.mode == FlightMode.OFFBOARD
        assert vehicle.target.arm_angle_rad == pytest.approx(0.8)
        assert vehicle.target.gripper == 1.0
        assert vehicle.state.arm_angle_rad == pytest.approx(0.8, abs=0.05)  # the plant's arm
        assert abs(arm_before - 0.8) > 0.3
    assert vehicle.error is None and vehicle.handler_errors == []
