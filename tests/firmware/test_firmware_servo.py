"""Servo schedule and calibration: pulse ranges, limits, slew, CSV round trip, bad calibrations."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from flatuav.errors import InputError
from flatuav.firmware_bridge.servo import (
    DEFAULT_CALIBRATION_PATH,
    calibration_from_dict,
    load_calibration,
    read_schedule_csv,
    schedule_from_arrays,
    servo_schedule,
    write_schedule_csv,
)
from flatuav.planning.plan_io import REQUIRED_COLUMNS, Plan, load_plan, save_plan


def _default_doc() -> dict:
    return tomllib.loads(DEFAULT_CALIBRATION_PATH.read_text())


def _plan(t: np.ndarray, alpha: np.ndarray, grip: np.ndarray, **extra: np.ndarray) -> Plan:
    samples = {c: np.zeros_like(t) for c in REQUIRED_COLUMNS}
    samples.update(t=t, arm_angle=alpha, gripper=grip, **extra)
    return Plan(samples=samples)


def test_default_calibration_maps_neutral_and_limits() -> None:
    cal = load_calibration(None)
    assert cal.arm_tilt.pulse_us(0.0) == pytest.approx(1500.0)
    assert cal.arm_tilt.pulse_us(math.pi / 4) == pytest.approx(1975.0, abs=0.01)
    assert 500 <= cal.arm_tilt.pulse_us(cal.arm_tilt.max_angle_rad) <= 2500
    assert cal.safe_pose_us == (1500, 1500, 2000)


def test_schedule_from_saved_plan_is_50hz_and_follows_alpha(tmp_path) -> None:
    t = np.linspace(0.0, 2.0, 37)  # not on the 50 Hz grid on purpose
    alpha = 0.5 * np.sin(t)
    grip = (t >= 1.0).astype(float)
    path = save_plan(_plan(t, alpha, grip), tmp_path / "PLAN.json")
    cal = load_calibration(None)
    sched = servo_schedule(load_plan(path), cal)
    assert len(sched) == 101
    assert np.allclose(np.diff(sched.t_s), 0.02)
    assert sched.pulses_us.dtype == np.uint16 and sched.pulses_us.shape == (101, 3)
    expect = np.rint(cal.arm_tilt.pulse_us(np.interp(sched.t_s, t, alpha)))
    assert np.max(np.abs(sched.pulses_us[:, 0] - expect)) <= 1
    assert np.all(sched.pulses_us[:, 1] == 1500)  # no arm_yaw column: neutral
    # gripper: open (1000) before 1 s, then slews at 20000 us/s (400 us per frame) to closed (2000)
    k = int(np.flatnonzero(sched.t_s >= 1.0 - 1e-9)[0])
    assert np.all(sched.pulses_us[:k, 2] == 1000)
    assert list(sched.pulses_us[k : k + 3, 2]) == [1400, 1800, 2000]
    assert sched.limited["gripper"] == 2


def test_arm_yaw_column_drives_the_yaw_servo_with_direction() -> None:
    doc = _default_doc()
    doc["servos"]["arm_yaw"]["direction"] = -1
    cal = calibration_from_dict(doc, "test")
    t = np.arange(0, 1.0, 0.02)
    sched = servo_schedule(_plan(t, 0 * t, 0 * t, arm_yaw=np.full_like(t, 0.3)), cal)
    assert np.all(sched.pulses_us[:, 1] == round(1500 - 0.3 * 950 / (math.pi / 2)))


def test_mechanical_limit_and_slew_limit() -> None:
    cal = load_calibration(None)
    t = np.arange(0, 1.0, 0.02)
    alpha = np.where(t < 0.5, 0.0, 10.0)  # a step far beyond the limit
    sched = servo_schedule(_plan(t, alpha, 0 * t), cal)
    tilt = sched.pulses_us[:, 0].astype(float)
    max_step_us = cal.arm_tilt.max_slew_rad_s / 50 * abs(cal.arm_tilt.us_per_rad)
    assert np.max(np.abs(np.diff(tilt))) <= max_step_us + 1
    assert tilt[-1] == round(float(cal.arm_tilt.pulse_us(cal.arm_tilt.max_angle_rad)))


def test_csv_round_trip(tmp_path) -> None:
    t = np.arange(0, 0.5, 0.02)
    sched = servo_schedule(_plan(t, 0.2 * t, (t > 0.2).astype(float)), None)
    back = read_schedule_csv(write_schedule_csv(sched, tmp_path / "s.csv"))
    assert np.array_equal(back.pulses_us, sched.pulses_us)
    assert np.allclose(back.t_s, sched.t_s, atol=1e-3)


@pytest.mark.parametrize(
    ("servo", "key", "value", "fragment"),
    [
        ("arm_tilt", "pulse_1_us", 400, "pulse_1_us must be >= 500"),
        ("arm_tilt", "direction", 2, "direction must be 1 or -1"),
        ("arm_tilt", "max_angle_rad", 3.0, "max_angle_rad gives"),
        ("arm_tilt", "angle_2_rad", -0.785398, "must differ"),
        ("arm_tilt", "max_slew_rad_s", 0.0, "max_slew_rad_s must be > 0"),
        ("arm_tilt", "min_angle_rad", float("nan"), "must be finite"),
        ("arm_yaw", "safe_angle_rad", 2.0, "safe_angle_rad"),
        ("arm_yaw", "pulse_2_us", "fast", "must be a number"),
        ("gripper", "closed_us", 2600, "closed_us must be <= 2500"),
        ("gripper", "safe", "limp", "must be one of"),
        ("gripper", "colour", 1, "unknown field"),
    ],
)
def test_bad_calibration_rejected(servo, key, value, fragment) -> None:
    doc = _default_doc()
    doc["servos"][servo][key] = value
    with pytest.raises(InputError, match=fragment):
        calibration_from_dict(doc, "cal.toml")


def test_missing_servo_table_and_file(tmp_path) -> None:
    doc = _default_doc()
    del doc["servos"]["gripper"]
    with pytest.raises(InputError, match=r"cal.toml: missing table \[servos.gripper\]"):
        calibration_from_dict(doc, "cal.toml")
    with pytest.raises(InputError, match="no such file"):
        load_calibration(tmp_path / "none.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[servos\n")
    with pytest.raises(InputError, match="malformed TOML"):
        load_calibration(bad)


def test_bad_schedule_csv(tmp_path) -> None:
    path = tmp_path / "s.csv"
    path.write_text("t_s,arm_tilt_us,arm_yaw_us,gripper_us\n0.000,1500,1500,3000\n")
    with pytest.raises(InputError, match="gripper 3000 us outside"):
        read_schedule_csv(path)
    path.write_text("a,b\n")
    with pytest.raises(InputError, match="header"):
        read_schedule_csv(path)


any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    n=st.integers(1, 60),
    data=st.data(),
)
def test_pulses_always_in_range_for_arbitrary_inputs(n, data) -> None:
    t = data.draw(hnp.arrays(float, n, elements=st.floats(-1e3, 1e3) | any_float))
    alpha = data.draw(hnp.arrays(float, n, elements=any_float))
    yaw = data.draw(st.none() | hnp.arrays(float, n, elements=any_float))
    grip = data.draw(hnp.arrays(float, n, elements=any_float))
    cal = load_calibration(None)
    try:
        sched = schedule_from_arrays(t, alpha, grip, cal, arm_yaw_rad=yaw)
    except InputError:
        assert not (np.all(np.isfinite(t)) and (n == 1 or np.all(np.diff(t) > 0)) and t[-1] - t[0] < 3600)
        return
    assert sched.pulses_us.dtype == np.uint16
    assert sched.pulses_us.min() >= 500 and sched.pulses_us.max() <= 2500
    assert len(sched) == sched.t_s.size >= 1


joint_field = st.sampled_from(
    ["angle_1_rad", "pulse_1_us", "angle_2_rad", "pulse_2_us", "direction", "neutral_rad",
     "min_angle_rad", "max_angle_rad", "max_slew_rad_s", "safe_angle_rad"]
)  # fmt: skip


@settings(max_examples=300, deadline=None)
@given(
    edits=st.lists(st.tuples(st.sampled_from(["arm_tilt", "arm_yaw"]), joint_field, any_float | st.integers(-10**6, 10**6)), min_size=1, max_size=4),
    angles=hnp.arrays(float, 20, elements=any_float),
)
def test_arbitrary_calibration_is_rejected_or_keeps_pulses_in_range(edits, angles) -> None:
    doc = _default_doc()
    for servo, key, value in edits:
        doc["servos"][servo][key] = value
    try:
        cal = calibration_from_dict(doc, "cal.toml")
    except InputError:
        return
    t = np.arange(20) * 0.02
    sched = schedule_from_arrays(t, angles, angles, cal, arm_yaw_rad=angles[::-1].copy())
    assert sched.pulses_us.min() >= 500 and sched.pulses_us.max() <= 2500
    for servo in (cal.arm_tilt, cal.arm_yaw):  # every reachable command is within range
        ends = servo.pulse_us(np.array([servo.min_angle_rad, servo.max_angle_rad]))
        assert np.all((ends >= 499.5) & (ends <= 2500.5))
