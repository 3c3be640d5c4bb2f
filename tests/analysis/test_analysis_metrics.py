"""Metrics on synthetic data: Euler angles, phases, tracking, attitude and velocity verdicts."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from flatuav.analysis.attitude import tilt_angle
from flatuav.analysis.metrics_attitude import attitude_metrics
from flatuav.analysis.metrics_tracking import cross_track_distance, manoeuvre_start, track_plan
from flatuav.analysis.metrics_velocity import velocity_limits, velocity_metrics
from flatuav.analysis.phases import armed_intervals, phases_from_status
from flatuav.frames import euler_to_quaternion, quaternion_to_euler
from flatuav.logs.flight_modes import px4_nav_state
from flatuav.planning.constraints import constraint_entry
from flatuav.planning.plan_io import PlanLimits

RNG = np.random.default_rng(7)


def test_euler_matches_scipy_zyx_and_round_trips():
    rpy = np.column_stack([RNG.uniform(-3, 3, 200), RNG.uniform(-1.5, 1.5, 200),
                           RNG.uniform(-3, 3, 200)])
    q = euler_to_quaternion(rpy[:, 0], rpy[:, 1], rpy[:, 2])
    # scipy: scalar-last; intrinsic "ZYX" returns yaw, pitch, roll
    ypr = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_euler("ZYX")
    np.testing.assert_allclose(quaternion_to_euler(q), ypr[:, ::-1], atol=1e-9)
    np.testing.assert_allclose(quaternion_to_euler(q), rpy, atol=1e-9)
    r33 = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()[:, 2, 2]
    np.testing.assert_allclose(tilt_angle(3.0 * q), np.arccos(r33), atol=1e-7)  # unnormalised ok


def _status(times, nav, arm):
    return pd.DataFrame({"nav_state": nav, "arming_state": arm}, index=pd.Index(times, dtype=float))


def test_phases_and_manoeuvre_start():
    st = _status([0, 5, 10, 30, 40, 50], [4, 4, 3, 14, 18, 18], [1, 2, 2, 2, 2, 1])
    phases = phases_from_status(st, end_s=60)
    assert [(p.name, p.armed) for p in phases] == [
        ("Hold", False), ("Hold", True), ("Mission", True), ("Offboard", True), ("Land", True),
        ("Land", False)]
    assert phases[-1].end_s == 60
    assert armed_intervals(phases) == [(5.0, 50.0)]
    assert manoeuvre_start(phases) == (30.0, "start of Offboard (vehicle_status.nav_state)")
    assert manoeuvre_start(phases, offset_s=12.5)[0] == 12.5
    no_offboard = phases_from_status(_status([0, 5, 10], [4, 4, 3], [1, 2, 2]), 20)
    assert manoeuvre_start(no_offboard)[0] == 10.0
    assert manoeuvre_start([], log_start_s=3.0)[0] == 3.0


def test_cross_track_matches_dense_sampling():
    path = np.cumsum(RNG.normal(size=(12, 3)), axis=0)
    pts = path[3] + RNG.normal(scale=2.0, size=(300, 3))
    dense = np.concatenate([a + np.linspace(0, 1, 801)[:, None] * (b - a)
                            for a, b in zip(path[:-1], path[1:], strict=True)])
    brute = np.min(np.linalg.norm(pts[:, None] - dense[None], axis=2), axis=1)
    got = cross_track_distance(pts, path, chunk=64)
    assert np.all(got <= brute + 1e-12)
    np.testing.assert_allclose(got, brute, atol=1e-2)


def test_track_plan_recovers_known_offset_and_lag():
    plan_t = np.linspace(0, 10, 501)
    plan_xyz = np.column_stack([plan_t * 1.0, np.sin(plan_t), -5 - 0.1 * plan_t])
    t0 = 100.0
    log_t = np.arange(95, 115, 0.01)
    rel = log_t - t0
    flown = np.column_stack([np.interp(rel, plan_t, plan_xyz[:, k]) for k in range(3)])
    flown[:, 2] += 0.25  # 25 cm low (NED z down)
    pos = pd.DataFrame(flown, columns=["x", "y", "z"], index=log_t)
    st = _status([90, 100, 105], [4, 14, 14], [2, 2, 2])
    res = track_plan(pos, plan_t, plan_xyz, t0, "test", phases_from_status(st, 115))
    assert res.window_s == (100.0, 110.0)
    assert res.time_aligned.rms_m == pytest.approx(0.25, abs=1e-6)
    assert res.per_axis_rms_m[2] == pytest.approx(0.25, abs=1e-6)
    assert res.cross_track.max_m <= 0.25 + 1e-9
    assert [name for name, _, _ in res.per_phase] == ["Offboard"]
    # a lagged flight: on the path (small cross-track) but late (large time-aligned error)
    lag = pd.DataFrame(np.column_stack([np.interp(rel - 1.0, plan_t, plan_xyz[:, k])
                                        for k in range(3)]), columns=["x", "y", "z"], index=log_t)
    lagged = track_plan(lag, plan_t, plan_xyz, t0)
    assert lagged.time_aligned.max_m > 0.9
    assert lagged.cross_track.max_m < 0.05
    assert track_plan(pos, plan_t, plan_xyz, 1e6) is None  # no overlap


def _attitude(t, roll, pitch, yaw):
    q = euler_to_quaternion(roll, pitch, yaw)
    rpy = quaternion_to_euler(q)
    return pd.DataFrame({"roll": rpy[:, 0], "pitch": rpy[:, 1], "yaw": rpy[:, 2],
                         "tilt": tilt_angle(q)}, index=t)


def test_attitude_verdicts_against_setpoint_with_yaw_wrap():
    t = np.arange(0, 20, 0.01)
    sp_t = np.arange(0, 20, 0.1)
    yaw_sp = np.full(len(sp_t), np.radians(179.0))
    sp = pd.DataFrame({"roll": np.zeros(len(sp_t)), "pitch": np.full(len(sp_t), 0.1),
                       "yaw": yaw_sp}, index=sp_t)
    roll = np.radians(0.6) * np.sin(t)
    pitch = 0.1 + np.radians(0.8) * np.cos(3 * t)
    yaw = np.full(len(t), np.radians(-178.0))  # 3 deg past +-180 from the setpoint
    res = attitude_metrics(_attitude(t, roll, pitch, yaw), (2.0, 18.0), sp)
    assert res.reference.startswith("logged setpoint")
    assert res.max_dev_deg["roll"] == pytest.approx(0.6, abs=0.01)
    assert res.max_dev_deg["pitch"] == pytest.approx(0.8, abs=0.02)
    assert res.max_dev_deg["yaw"] == pytest.approx(3.0, abs=0.01)
    assert [v.label for v in res.verdicts] == ["PASS", "PASS", "PASS"]
    bad = attitude_metrics(_attitude(t, 3 * roll, pitch, yaw + np.radians(2)), (2.0, 18.0), sp)
    assert [v.label for v in bad.verdicts] == ["FAIL", "PASS", "FAIL"]
    nosp = attitude_metrics(_attitude(t, roll, pitch, yaw), (2.0, 18.0), None)
    assert nosp.reference.startswith("zero roll/pitch")
    assert nosp.verdicts[1].passed is False  # 0.1 rad pitch from zero
    assert attitude_metrics(_attitude(t, roll, pitch, yaw), (50.0, 60.0)) is None


def test_velocity_limits_from_plan_and_verdicts():
    lim = velocity_limits(PlanLimits(speed_m_s=2.0, climb_rate_m_s=1.0, descent_rate_m_s=0.5,
                                     vx_max_m_s=1.2))
    assert (lim.vx_m_s, lim.vy_m_s, lim.speed_m_s, lim.climb_m_s, lim.descent_m_s) == (
        1.2, 1.5, 2.0, 1.0, 0.5)
    assert lim.sources["vx"] == "PLAN.json task.limits.vx_max_m_s"
    assert lim.sources["vy"] == "paper §5.2"
    lim2 = velocity_limits(PlanLimits(), {"climb_rate_m_s": constraint_entry("upper", 0.8, 0.7, 1.0, "m/s", "test")})
    assert lim2.climb_m_s == 0.8 and lim2.descent_m_s is None and lim2.speed_m_s is None
    t = np.arange(0, 10, 0.02)
    pos = pd.DataFrame({"x": 0 * t, "y": 0 * t, "z": 0 * t, "vx": 1.4 * np.sin(t),
                        "vy": 1.6 * np.cos(t), "vz": -0.9 * np.sin(2 * t)}, index=t)
    res = velocity_metrics(pos, (0, 10), lim2)
    assert res.max_climb == pytest.approx(0.9, abs=1e-3)
    assert res.max_descent == pytest.approx(0.9, abs=1e-3)
    assert {v.name: v.label for v in res.verdicts} == {"|vx|": "PASS", "|vy|": "FAIL",
                                                       "climb rate (-vz)": "FAIL"}
    res2 = velocity_metrics(pos, (0, 10), lim)
    assert {v.name: v.label for v in res2.verdicts}["speed |v|"] == "PASS"  # max |v| 1.86 <= 2
    assert velocity_metrics(pos[["x", "y", "z"]], (0, 10), lim) is None


def test_nav_state_from_px4_custom_mode():
    # px4_custom_mode.h: main_mode << 16 | sub_mode << 24
    modes = [4 << 16 | 3 << 24, 4 << 16 | 4 << 24, 6 << 16, 4 << 16 | 6 << 24, 3 << 16,
             3 << 16 | 1 << 24, 99 << 16]
    assert px4_nav_state(np.array(modes)).tolist() == [4, 3, 14, 18, 2, 21, -1]


def _plan(frame="NED", home=None):
    from flatuav.planning.plan_io import REQUIRED_COLUMNS, Plan

    t = np.linspace(0, 2, 11)
    samples = {c: np.zeros(len(t)) for c in REQUIRED_COLUMNS}
    samples.update(t=t, x=t, y=2 * t, z=-3 - t)
    task = {"grip_point": [1.0, 2.0, -4.0], "home": home} if home else {"grip_point": [1.0, 2.0, -4.0]}
    return Plan(samples=samples, frame=frame, task=task)


def test_align_plan_frames_and_home_shift():
    from flatuav.analysis.plan_align import align_plan

    ned = align_plan(_plan(), 10.0, "test")
    assert ned.window_s == (10.0, 12.0)
    np.testing.assert_allclose(ned.position_ned_m[-1], [2.0, 4.0, -5.0])
    enu = align_plan(_plan("ENU"), 0.0, "test")  # x east, y north, z up
    np.testing.assert_allclose(enu.position_ned_m[-1], [4.0, 2.0, 5.0])
    np.testing.assert_allclose(enu.grip_point_ned_m, [2.0, 1.0, 4.0])
    assert align_plan(_plan("FLU"), 0.0, "test") is None
    origin = (47.0, 8.0, 500.0)
    north_10m = {"lat_deg": 47.0 + 10.0 / 111_200.0, "lon_deg": 8.0, "alt_m": 498.0}
    shifted = align_plan(_plan(home=north_10m), 0.0, "test", origin)
    np.testing.assert_allclose(shifted.shift_ned_m, [10.0, 0.0, 2.0], atol=0.05)
    np.testing.assert_allclose(shifted.position_ned_m[0], [10.0, 0.0, -1.0], atol=0.05)
    far = {"lat_deg": 45.0, "lon_deg": -73.0, "alt_m": 30.0}
    other_site = align_plan(_plan(home=far), 0.0, "test", origin)
    assert np.all(other_site.shift_ned_m == 0) and "another site" in other_site.notes[0]
