"""Mission building, decimation bound, projection difference and limit/fence checks of the exporter."""

from __future__ import annotations

import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

sys.path.insert(0, str(Path(__file__).parent))
from export_plan_factory import HOME, grasp_plan, zigzag_plan  # noqa: E402

from flatuav.errors import InputError  # noqa: E402
from flatuav.firmware_bridge.decimate import max_deviation_m, point_segment_distance_m, rdp_indices  # noqa: E402
from flatuav.firmware_bridge.mission import (  # noqa: E402
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_DO_GRIPPER,
    MAV_CMD_DO_SET_SERVO,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MissionOptions,
    build_mission,
    check_mission_items,
    items_match,
)
from flatuav.firmware_bridge.mission_fence import Circle, Fence, Polygon, fence_violation  # noqa: E402
from flatuav.firmware_bridge.mission_limits import check_plan_limits  # noqa: E402
from flatuav.geodesy import Home, geodetic_to_ned, ned_to_geodetic, projection_difference_m  # noqa: E402
from flatuav.planning.spec import Obstacle  # noqa: E402
from flatuav.planning.vehicle import load_vehicle  # noqa: E402

H = Home(**HOME)


def test_difference_to_px4_projection_at_plan_scale() -> None:
    plan = grasp_plan()
    diff = projection_difference_m(plan.position_ned_m, H)
    # ~0.3 % of the distance from home (sphere radius vs WGS-84 radii of curvature): mm at 6 m.
    reach = float(np.max(np.linalg.norm(plan.position_ned_m[:, :2], axis=1)))
    assert 0.0005 * reach < diff < 0.004 * reach
    assert projection_difference_m(np.array([[0.0, 100.0, 0.0]]), H) > projection_difference_m(np.array([[0.0, 10.0, 0.0]]), H)
    build = build_mission(plan, MissionOptions(projection="px4"))
    assert build.projection_difference_m == 0.0


def _brute_force_deviation(points: np.ndarray, vertices: np.ndarray) -> float:
    """Distance of each point to the nearest of ALL segments (independent of the bracketing)."""
    dist = np.full(len(points), np.inf)
    for a, b in zip(vertices[:-1], vertices[1:], strict=True):
        dist = np.minimum(dist, point_segment_distance_m(points, a, b))
    return float(dist.max())


@pytest.mark.parametrize("tolerance", [0.01, 0.03, 0.1, 0.5])
def test_rdp_bound_holds_and_is_measured(tolerance: float) -> None:
    pts = grasp_plan().position_ned_m
    kept = rdp_indices(pts, tolerance)
    measured = max_deviation_m(pts, kept)
    assert measured <= tolerance
    assert _brute_force_deviation(pts, pts[kept]) <= measured + 1e-12
    assert kept[0] == 0 and kept[-1] == len(pts) - 1 and np.all(np.diff(kept) > 0)


def test_rdp_keeps_corners_and_forced_points_and_fewer_with_looser_tolerance() -> None:
    plan = zigzag_plan(corners=10)
    pts = plan.position_ned_m
    kept = rdp_indices(pts, 0.05, keep=[7])
    corners = np.flatnonzero(np.linalg.norm(np.diff(np.sign(np.diff(pts[:, 1]))[:, None], axis=1), axis=1)) + 1
    assert 7 in kept
    for c in corners:  # each corner sample (or its neighbour, the corner lies between samples) is kept
        assert np.min(np.abs(kept - c)) <= 1
    counts = [len(rdp_indices(grasp_plan().position_ned_m, tol)) for tol in (0.01, 0.05, 0.2)]
    assert counts[0] > counts[1] > counts[2] >= 2


def test_mission_layout_of_a_grasp_plan() -> None:
    plan = grasp_plan()
    build = build_mission(plan, MissionOptions(tolerance_m=0.05, acceptance_radius_m=0.25))
    items = build.items
    check_mission_items(items)
    assert [it.seq for it in items] == list(range(len(items)))
    assert sum(it.current for it in items) == 1 and items[0].current == 1
    assert items[0].command == MAV_CMD_NAV_TAKEOFF and items[-1].command == MAV_CMD_NAV_LAND
    assert build.max_deviation_m <= 0.05
    nav = [it for it in items if it.has_position]
    assert all(it.frame == 3 for it in nav) and all(it.frame == 2 for it in items if not it.has_position)
    wps = [it for it in items if it.command == MAV_CMD_NAV_WAYPOINT]
    assert len(wps) == len(build.waypoint_indices) - 1
    assert all(it.param2 == 0.25 for it in wps)
    # waypoints sit on the plan's samples: back to NED within the 1e-7 deg grid
    back = geodetic_to_ned(np.array([w.lat_deg for w in wps]), np.array([w.lon_deg for w in wps]),
                           np.array([w.z for w in wps]) + H.alt_m, H)  # fmt: skip
    np.testing.assert_allclose(back, plan.position_ned_m[build.waypoint_indices[1:]], atol=0.01)
    # yaw in degrees from the plan
    np.testing.assert_allclose([w.param4 for w in wps], np.degrees(plan.samples["yaw"][build.waypoint_indices[1:]]), atol=1e-3)
    # the gripper closes right after the waypoint at the grip sample, which is the grip point
    grip = [k for k, it in enumerate(items) if it.command == MAV_CMD_DO_GRIPPER]
    assert len(grip) == 1 and items[grip[0]].param2 == 1.0
    grip_wp = items[grip[0] - 1]
    assert grip_wp.command == MAV_CMD_NAV_WAYPOINT
    grip_ned = geodetic_to_ned(grip_wp.lat_deg, grip_wp.lon_deg, grip_wp.z + H.alt_m, H)
    np.testing.assert_allclose(grip_ned, plan.task.grip_point_ned_m, atol=0.01)


def test_speed_items_follow_the_plan_speed() -> None:
    plan = grasp_plan()
    build = build_mission(plan, MissionOptions(tolerance_m=0.05, speed_step_m_s=0.1))
    items = build.items
    assert items[1].command == MAV_CMD_DO_CHANGE_SPEED  # speed set before the first leg
    # the speed in force on each leg is within the step of the leg's mean plan speed
    speed_now, leg = math.nan, 0
    t, pos = plan.samples["t"], plan.position_ned_m
    kept = build.waypoint_indices
    for it in items:
        if it.command == MAV_CMD_DO_CHANGE_SPEED:
            assert it.param1 == 1.0 and it.param3 == -1.0
            speed_now = it.param2
        elif it.command == MAV_CMD_NAV_WAYPOINT:
            a, b = kept[leg], kept[leg + 1]
            mean = np.sum(np.linalg.norm(np.diff(pos[a : b + 1], axis=0), axis=1)) / (t[b] - t[a])
            assert abs(max(mean, 0.2) - speed_now) <= 0.1 + 0.006
            leg += 1
    assert len({it.param2 for it in items if it.command == MAV_CMD_DO_CHANGE_SPEED}) >= 2


def test_servo_action_and_rtl_end() -> None:
    plan = grasp_plan()
    build = build_mission(plan, MissionOptions(gripper_action="servo", servo_number=10, servo_closed_us=1850, end="rtl"))
    servo = [it for it in build.items if it.command == MAV_CMD_DO_SET_SERVO]
    grip_idx = build.gripper_events[0][0]
    arm_pulse = 1500 + plan.samples["arm_angle"][grip_idx] / (math.pi / 2) * 500
    assert [it.param1 for it in servo] == [1.0, 10.0]
    assert servo[0].param2 == pytest.approx(arm_pulse, abs=0.05) and servo[0].param2 > 1500
    assert servo[1].param2 == 1850.0
    assert build.items[-1].command == MAV_CMD_NAV_RETURN_TO_LAUNCH
    act = [it for it in build_mission(plan, MissionOptions(gripper_action="actuator")).items if it.command == 187]
    assert len(act) == 1 and act[0].param3 == 1.0 and math.isnan(act[0].param2)
    assert act[0].param1 == pytest.approx(plan.samples["arm_angle"][grip_idx] / (math.pi / 2), abs=1e-4)
    none = build_mission(grasp_plan(), MissionOptions(gripper_action="none"))
    assert not any(it.command in (MAV_CMD_DO_SET_SERVO, MAV_CMD_DO_GRIPPER) for it in none.items)


def test_bad_options_are_input_errors() -> None:
    for opts in (MissionOptions(tolerance_m=0.001), MissionOptions(gripper_action="claw"),
                 MissionOptions(end="crash"), MissionOptions(servo_open_us=300), MissionOptions(projection="utm")):  # fmt: skip
        with pytest.raises(InputError):
            build_mission(grasp_plan(), opts)
    plan = grasp_plan()
    plan.task = replace(plan.task, home=None)
    with pytest.raises(InputError, match="task.home"):
        build_mission(plan)


def test_items_match_reports_each_difference() -> None:
    build = build_mission(grasp_plan())
    assert items_match(build.items, build.items) == []
    other = [type(it)(**vars(it)) for it in build.items]
    other[2].x += 1
    other[3].param2 += 0.5
    other[2].frame = 6  # INT twin of 3: not a difference
    diffs = items_match(build.items, other[:-1])
    assert any("item count" in d for d in diffs)
    assert any("item 2: lat/lon" in d for d in diffs) and any("item 3: param2" in d for d in diffs)
    assert not any("frame" in d for d in diffs)


def test_limits_pass_for_a_gentle_plan_and_name_what_a_fast_one_breaks() -> None:
    vehicle = load_vehicle()
    assert check_plan_limits(grasp_plan(), vehicle) == []
    broken = {v.what.split(" (")[0] for v in check_plan_limits(grasp_plan(duration_s=3.0), vehicle)}
    assert {"plan speed |v|", "acceleration |a|", "tilt"} <= broken
    slow_autopilot = check_plan_limits(grasp_plan(), vehicle, autopilot_params={"MPC_XY_VEL_MAX": 0.5})
    assert [v.what for v in slow_autopilot] == ["horizontal speed (m/s, autopilot MPC_XY_VEL_MAX)"]
    assert slow_autopilot[0].value > 0.5


def test_fence_check() -> None:
    plan = grasp_plan()
    t, pos = plan.samples["t"], plan.position_ned_m
    lat, lon, _ = ned_to_geodetic(np.array([[-20, -20, 0], [-20, 20, 0], [20, 20, 0], [20, -20, 0]]), H)
    box = Polygon(list(zip(lat.tolist(), lon.tolist(), strict=True)), inclusion=True)
    assert fence_violation(t, pos, Fence(polygons=[box]), H) is None
    assert fence_violation(t, pos, Fence(circles=[Circle((H.lat_deg, H.lon_deg), 30.0)]), H) is None
    small = fence_violation(t, pos, Fence(circles=[Circle((H.lat_deg, H.lon_deg), 3.0)]), H)
    assert small and "outside every inclusion zone" in small
    # an exclusion circle around the grip point
    glat, glon, _ = ned_to_geodetic(np.array(plan.task.grip_point_ned_m), H)
    hit = fence_violation(t, pos, Fence(polygons=[box], circles=[Circle((float(glat), float(glon)), 0.5, inclusion=False)]), H)
    assert hit and "exclusion circle 0" in hit
    first = float(hit.split("t = ")[1].split(" s")[0])
    assert first < plan.task.grip_time_s


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(2, 300),
    step=st.floats(0.001, 2.0),
    tolerance=st.floats(0.001, 1.0),
)
def test_rdp_bound_holds_for_arbitrary_paths(seed: int, n: int, step: float, tolerance: float) -> None:
    rng = np.random.default_rng(seed)
    pts = np.cumsum(rng.normal(scale=step, size=(n, 3)), axis=0)
    if n > 3:
        pts[n // 2] = pts[n // 2 - 1]  # a repeated sample (zero-length segment)
    kept = rdp_indices(pts, tolerance, keep=[n // 3])
    assert kept[0] == 0 and kept[-1] == n - 1 and n // 3 in kept
    assert max_deviation_m(pts, kept) <= tolerance + 1e-12


def test_plan_starting_on_the_ground_takes_off_to_the_minimum_height() -> None:
    plan = grasp_plan()
    plan.samples["z"] = plan.samples["z"] - plan.samples["z"][0]  # start at home height (z = 0)
    plan.samples["z"] = np.minimum(plan.samples["z"], 0.0)
    build = build_mission(plan, MissionOptions(min_takeoff_alt_m=1.5))
    takeoff = build.items[0]
    assert takeoff.command == MAV_CMD_NAV_TAKEOFF and takeoff.z == pytest.approx(1.5)
    # decimation is unaffected (few waypoints), but the raised takeoff point is 1.5 m off the plan
    # and the measured bound says so
    assert len(build.waypoint_indices) < 30
    assert 0.2 < build.max_deviation_m <= 1.5


def test_obstacle_distance_of_plan_and_mission_legs() -> None:
    from flatuav.firmware_bridge.mission_fence import obstacle_distance_m, polyline_points

    sphere = {"kind": "sphere", "center": [0.0, 0.0, -2.0], "radius_m": 0.5}
    cylinder = {"kind": "cylinder", "center": [3.0, 0.0], "radius_m": 0.2, "z_min": -5.0, "z_max": 0.0}
    assert obstacle_distance_m(np.array([[2.0, 0.0, -2.0]]), [sphere]) == pytest.approx(1.5)
    assert obstacle_distance_m(np.array([[3.0, 1.0, -2.0]]), [cylinder]) == pytest.approx(0.8)
    assert obstacle_distance_m(np.array([[3.0, 0.0, -8.0]]), [cylinder]) == pytest.approx(3.0)  # below
    assert obstacle_distance_m(np.array([[3.1, 0.0, -1.0]]), [cylinder]) < 0  # inside
    legs = polyline_points(np.array([[0.0, -2.0, -2.0], [0.0, 2.0, -2.0]]), 0.01)
    assert obstacle_distance_m(legs, [sphere]) == pytest.approx(-0.5, abs=1e-9)  # the leg goes through
    plan = grasp_plan()
    plan.task = replace(plan.task, obstacles=(Obstacle("sphere", (1.5, 1.0, -2.05), 0.2),))  # inside the bend
    tight, loose = (build_mission(plan, MissionOptions(tolerance_m=t)) for t in (0.02, 0.5))
    assert tight.plan_obstacle_distance_m == loose.plan_obstacle_distance_m
    assert abs(tight.legs_obstacle_distance_m - tight.plan_obstacle_distance_m) <= 0.02 + 1e-9
    assert loose.legs_obstacle_distance_m < tight.legs_obstacle_distance_m
