"""Mode (b) path NLP (eq. 18), mode (a) paper curve, and the yaw/arm profile."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import BSpline

from flatuav.errors import InputError
from flatuav.planning.optimize import _obstacle_distance_and_gradient, optimize_path
from flatuav.planning.paper_path import grip_miss, paper_control_polygon_ned, paper_curve
from flatuav.planning.planner import geometry
from flatuav.planning.profile import flat_output_curve
from flatuav.planning.spec import Obstacle, Waypoint, clearance_m, load_task

REPO = Path(__file__).resolve().parents[2]
ARM_M = 0.30  # default vehicle's arm length


@pytest.fixture(scope="module")
def paper_spec():
    return load_task(REPO / "examples" / "paper_grasp.toml")


def test_paper_curve_misses_its_grip_point_from_above() -> None:
    # independent evaluation with scipy: clamped open-uniform cubic on the paper's 8 points
    poly = paper_control_polygon_ned()
    knots = np.r_[[0.0] * 4, [0.2, 0.4, 0.6, 0.8], [1.0] * 4]
    ref = BSpline(knots, poly, 3)
    u = np.linspace(0.0, 1.0, 200001)
    lowest = float(np.max(ref(u)[:, 2]))  # NED: largest z = lowest point
    miss = grip_miss(paper_curve(), np.array([7.0, 0.0, -0.5]))
    assert miss.distance_m == pytest.approx(-0.5 - lowest, abs=1e-9)
    assert miss.height_above_m == pytest.approx(miss.distance_m, abs=1e-9)
    assert miss.distance_m > 0.05  # it does not pass within the example's tolerance


def test_optimised_path_passes_the_grip_point_and_is_shorter(paper_spec) -> None:
    res = optimize_path(paper_spec, clearance_m(paper_spec, ARM_M))
    assert res.grip_distance_m <= paper_spec.planning_tolerance_m
    ends = res.curve.evaluate([0.0, 1.0])
    np.testing.assert_allclose(ends, [paper_spec.start_ned_m, paper_spec.end_ned_m], atol=1e-9)
    u = np.linspace(0.0, 1.0, 4001)
    paper_pts = paper_curve().evaluate(u)
    paper_length = np.sum(np.linalg.norm(np.diff(paper_pts, axis=0), axis=1))
    assert res.length_m < paper_length
    assert np.min(-res.curve.evaluate(u)[:, 2]) >= paper_spec.min_height_m - 1e-6


@pytest.mark.parametrize("rest", [1, 2])
def test_rest_conditions_through_lambda_zero_the_end_derivatives(paper_spec, rest: int) -> None:
    spec = dataclasses.replace(
        paper_spec, path=dataclasses.replace(paper_spec.path, rest_derivatives=rest)
    )
    res = optimize_path(spec, clearance_m(spec, ARM_M))
    for order in range(1, rest + 1):
        np.testing.assert_allclose(res.curve.evaluate([0.0, 1.0], order), 0.0, atol=1e-8)
    assert res.grip_distance_m <= spec.planning_tolerance_m


def test_obstacles_and_waypoint_hold_on_a_dense_grid() -> None:
    spec = load_task(REPO / "examples" / "obstacle_grasp.toml")
    need = clearance_m(spec, ARM_M)
    res = optimize_path(spec, need)
    pts = res.curve.evaluate(np.linspace(0.0, 1.0, 20001))
    for obs in spec.obstacles:
        assert np.min(obs.distance_m(pts)) > need
    assert res.waypoint_distances_m[0] <= spec.waypoints[0].tolerance_m
    assert res.grip_distance_m <= spec.planning_tolerance_m


def test_a_sphere_on_the_straight_path_is_avoided(paper_spec) -> None:
    ball = Obstacle("sphere", (3.5, 0.0, -5.0), 1.0)
    spec = dataclasses.replace(paper_spec, obstacles=(ball,))
    need = clearance_m(spec, ARM_M)
    free = optimize_path(paper_spec, need)
    assert (
        np.min(ball.distance_m(free.curve.evaluate(np.linspace(0, 1, 2001)))) < need
    )  # it was in the way
    res = optimize_path(spec, need)
    assert np.min(ball.distance_m(res.curve.evaluate(np.linspace(0, 1, 20001)))) > need
    assert res.length_m > free.length_m


def test_requirements_that_cannot_all_hold_raise_one_line(paper_spec) -> None:
    # a single cubic segment cannot pass four scattered points within 1 cm
    far = [(3.0, 4.0, -2.0), (5.0, -4.0, -8.0), (9.0, 4.0, -3.0), (11.0, -4.0, -9.0)]
    spec = dataclasses.replace(
        paper_spec,
        path=dataclasses.replace(paper_spec.path, n_control_points=4, control_points_ned_m=()),
        waypoints=tuple(Waypoint(p, 0.01, f"w{i}") for i, p in enumerate(far)),
        min_height_m=None,
    )
    with pytest.raises(InputError, match="cannot be reached together with the other bounds") as err:
        optimize_path(spec, 0.4)
    assert "\n" not in str(err.value)


def test_paper_mode_refuses_a_grip_tolerance_its_curve_cannot_meet(paper_spec) -> None:
    spec = dataclasses.replace(paper_spec, mode="paper")
    with pytest.raises(InputError, match=r"\[task\].grip is 0.158 m from the fixed path"):
        geometry(spec, 0.4)
    curve, u_grip, info = geometry(dataclasses.replace(spec, grip_tolerance_m=0.2), 0.4)
    assert info["mode"] == "paper" and u_grip == pytest.approx(0.5, abs=1e-6)
    np.testing.assert_allclose(curve.control_points, paper_control_polygon_ned())


@pytest.mark.parametrize(
    "obstacle",
    [
        Obstacle("sphere", (1.0, -2.0, -3.0), 0.7),
        Obstacle("cylinder", (1.0, -2.0), 0.7, z_min_m=-4.0, z_max_m=-1.0),
    ],
    ids=["sphere", "cylinder"],
)
def test_obstacle_distance_gradient_matches_finite_differences(obstacle: Obstacle) -> None:
    rng = np.random.default_rng(3)
    pts = np.array([1.0, -2.0, -2.5]) + rng.uniform(-3, 3, size=(40, 3))
    dist, grad = _obstacle_distance_and_gradient(obstacle, pts)
    np.testing.assert_allclose(dist, obstacle.distance_m(pts), atol=1e-12)
    h = 1e-6
    for k in range(3):
        step = np.zeros(3)
        step[k] = h
        fd = (obstacle.distance_m(pts + step) - obstacle.distance_m(pts - step)) / (2 * h)
        np.testing.assert_allclose(grad[:, k], fd, atol=1e-5)


def test_arm_profile_reaches_the_grip_angle_at_rest_and_is_stowed_at_the_ends(paper_spec) -> None:
    curve = flat_output_curve(paper_curve(), paper_spec.profile, 0.5)
    assert curve.dim == 5
    stowed, grip = paper_spec.profile.arm_stowed_rad, paper_spec.profile.arm_grip_rad
    np.testing.assert_allclose(curve.evaluate([0.0, 1.0])[:, 4], stowed, atol=1e-9)
    assert curve.evaluate([0.5])[0, 4] == pytest.approx(grip, abs=1e-9)
    np.testing.assert_allclose(curve.evaluate([0.0, 0.5, 1.0], 1)[:, 4], 0.0, atol=1e-8)
    np.testing.assert_allclose(
        curve.evaluate(np.linspace(0, 1, 50))[:, 3], paper_spec.profile.yaw_start_rad
    )
    np.testing.assert_allclose(
        curve.evaluate(np.linspace(0, 1, 50))[:, :3], paper_curve().evaluate(np.linspace(0, 1, 50))
    )


def test_time_objective_is_no_slower_than_the_default_length_objective(paper_spec) -> None:
    from flatuav.planning.planner import plan_task

    length = plan_task(paper_spec)
    timed = plan_task(
        dataclasses.replace(paper_spec, path=dataclasses.replace(paper_spec.path, objective="time"))
    )
    tried = timed.optimizer["smoothing_tried"]
    assert len(tried) >= 3 and timed.optimizer["smoothing"] in [t["smoothing"] for t in tried]
    assert timed.timing.duration_s <= length.timing.duration_s * 1.005
    assert timed.grip_miss.distance_m <= paper_spec.planning_tolerance_m


@pytest.mark.parametrize("example", ["paper_grasp.toml", "obstacle_grasp.toml"])
def test_nlp_gradients_match_finite_differences(example: str) -> None:
    from flatuav.planning.optimize import build_nlp

    spec = load_task(REPO / "examples" / example)
    nlp = build_nlp(spec, clearance_m(spec, ARM_M))
    rng = np.random.default_rng(5)
    x = (
        nlp.x0
        + np.r_[rng.normal(0, 0.3, nlp.n_coefficients), rng.normal(0, 0.01, len(nlp.targets))]
    )
    h = 1e-6

    def fd(fun, x):
        cols = []
        for i in range(len(x)):
            e = np.zeros_like(x)
            e[i] = h
            cols.append((np.atleast_1d(fun(x + e)) - np.atleast_1d(fun(x - e))) / (2 * h))
        return np.array(cols).T

    value, grad = nlp.objective(x)
    np.testing.assert_allclose(grad, fd(lambda y: nlp.objective(y)[0], x)[0], rtol=1e-5, atol=1e-5)
    vals, jac = nlp.target_constraints(x)
    np.testing.assert_allclose(
        jac, fd(lambda y: nlp.target_constraints(y)[0], x), rtol=1e-5, atol=1e-4
    )
    cons = nlp.path_constraints(nlp.initial_u, x)
    assert cons is not None
    np.testing.assert_allclose(cons["jac"](x), fd(cons["fun"], x), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("kind", ["sphere", "cylinder"])
def test_obstacle_centred_on_a_straight_path_is_passed_on_one_side(
    tmp_path: Path, kind: str
) -> None:
    # symmetric: the straight guess goes through the obstacle's centre (a saddle of the NLP)
    obstacle = (
        '[[obstacles]]\nkind = "sphere"\ncenter = [2.5, 0.0, -5.0]\nradius_m = 0.5\n'
        if kind == "sphere"
        else '[[obstacles]]\nkind = "cylinder"\ncenter = [2.5, 0.0]\nradius_m = 0.5\nz_min_m = -8.0\nz_max_m = 0.0\n'
    )
    path = tmp_path / "straight.toml"
    path.write_text(
        '[task]\nmode = "optimize"\nstart = [0.0, 0.0, -5.0]\ngrip = [5.0, 0.0, -5.0]\n'
        "end = [10.0, 0.0, -5.0]\n" + obstacle
    )
    spec = load_task(path)
    need = clearance_m(spec, ARM_M)
    res = optimize_path(spec, need)
    pts = res.curve.evaluate(np.linspace(0.0, 1.0, 20001))
    assert np.min(spec.obstacles[0].distance_m(pts)) > need
    assert res.grip_distance_m <= spec.planning_tolerance_m
