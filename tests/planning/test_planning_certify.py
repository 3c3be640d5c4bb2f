"""Certification: dense 1 kHz checks, convex-hull bounds, violations and eq. 18 clearance (NED)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flatuav.planning.bspline import BSplineCurve
from flatuav.planning.certify import (
    all_hold,
    certify_dynamics,
    certify_timing,
    hull_span_bounds,
    violations,
)
from flatuav.planning.limits import Limits
from flatuav.planning.spec import Obstacle
from flatuav.planning.timing import Timing, flat_output_derivatives, time_optimal, uniform_scaling
from flatuav.planning.vehicle import load_vehicle


def stretched(timing: Timing, factor: float) -> Timing:
    """Uniform timing ``factor`` times longer (``< 1``: faster than allowed)."""
    return uniform_scaling_with_duration(timing.duration_s * factor)


def uniform_scaling_with_duration(duration: float) -> Timing:
    from scipy.interpolate import PPoly

    poly = PPoly(np.array([[1.0 / duration], [0.0]]), np.array([0.0, duration]))
    return Timing(
        duration,
        np.array([0.0, 1.0]),
        np.full(2, 1 / duration),
        np.array([0.0, duration]),
        "uniform",
        poly,
    )


def test_topp_plan_certifies_and_the_binding_bounds_have_no_slack(paper_path: BSplineCurve) -> None:
    limits = Limits()
    timing = time_optimal(paper_path, limits)
    c = certify_timing(paper_path, timing, limits)
    assert set(c) == {"speed", "climb_rate", "descent_rate", "accel"}
    assert all_hold(c) and violations(c) == []
    for name in ("speed", "accel"):
        assert 0 <= c[name].margin < 1e-3 * c[name].limit
    assert c["descent_rate"].margin > 0.1
    for entry in c.values():
        assert "1000 Hz" in entry.method
        # the hull bound is rigorous: never below the sampled maximum
        assert entry.hull_bound >= entry.worst - 1e-9
        assert 0.0 <= entry.where_s <= timing.duration_s


def test_uniform_timing_hull_bound_is_exact_in_time(paper_path: BSplineCurve) -> None:
    limits = Limits()
    timing = uniform_scaling(paper_path, limits)
    c = certify_timing(paper_path, timing, limits)
    assert all_hold(c)
    q1 = paper_path.derivative_curve(1).control_points
    q2 = paper_path.derivative_curve(2).control_points
    T = timing.duration_s
    assert c["speed"].hull_bound == pytest.approx(np.linalg.norm(q1[:, :3], axis=1).max() / T)
    assert c["accel"].hull_bound == pytest.approx(np.linalg.norm(q2[:, :3], axis=1).max() / T**2)
    # a clamped curve starts on its first derivative control point: the hull is tight there
    assert c["speed"].hull_holds is True
    assert c["speed"].hull_bound == pytest.approx(c["speed"].worst, rel=1e-9)


def test_too_fast_timing_is_reported_with_where_and_by_how_much(paper_path: BSplineCurve) -> None:
    limits = Limits()
    fast = stretched(uniform_scaling(paper_path, limits), 0.8)
    c = certify_timing(paper_path, fast, limits)
    assert not c["speed"].holds
    assert c["speed"].worst == pytest.approx(4.0 / 0.8, rel=1e-6)
    assert c["speed"].margin == pytest.approx(4.0 - 5.0, rel=1e-5)
    assert c["speed"].where_s in (0.0, fast.duration_s)
    assert c["speed"].hull_holds is False
    lines = violations(c)
    assert any(line.startswith("speed = 5") and "above its bound 4" in line for line in lines)


def test_hull_span_bounds_dominate_the_curve_on_every_interval() -> None:
    rng = np.random.default_rng(11)
    for degree in (2, 3, 4):
        n = 9
        knots = np.r_[np.zeros(degree), np.sort(rng.uniform(0, 1, n - degree + 1)), np.ones(degree)]
        knots[degree], knots[n] = 0.0, 1.0
        curve = BSplineCurve(degree, knots, rng.normal(size=(n, 3)))
        edges = np.linspace(0, 1, 41)
        bound = hull_span_bounds(
            curve, edges[:-1], edges[1:], np.linalg.norm(curve.control_points, axis=1)
        )
        for i in range(40):
            u = np.linspace(edges[i], edges[i + 1], 50)
            assert np.linalg.norm(curve.evaluate(u), axis=1).max() <= bound[i] + 1e-12
        # and it is local: a short interval never needs every control point
        assert bound.min() < np.linalg.norm(curve.control_points, axis=1).max()


def test_obstacle_clearance_eq18() -> None:
    # straight line north at height 2 m (z = -2); a sphere 1.5 m east of its middle, radius 0.5
    cp = np.zeros((5, 5))
    cp[:, 0] = np.linspace(0, 10, 5)
    cp[:, 2] = -2.0
    path = BSplineCurve.clamped(3, cp)
    limits = Limits()
    timing = time_optimal(path, limits, n_grid=300)
    near = Obstacle("sphere", (5.0, 1.5, -2.0), 0.5)
    pole = Obstacle("cylinder", (8.0, -0.3, 0.0), 0.1, z_min_m=-5.0, z_max_m=0.0)
    c = certify_timing(path, timing, limits, obstacles=[near, pole], clearance_m=0.4)
    assert c["clearance_0"].worst == pytest.approx(1.0, abs=1e-6)  # 1.5 - 0.5
    assert c["clearance_0"].holds and c["clearance_0"].margin == pytest.approx(0.6, abs=1e-6)
    assert c["clearance_0"].hull_bound <= c["clearance_0"].worst
    d = flat_output_derivatives(path, timing, np.array([c["clearance_0"].where_s]))
    assert d["position"][0, 0] == pytest.approx(5.0, abs=0.01)
    assert c["clearance_1"].worst == pytest.approx(0.2, abs=1e-5)
    assert not c["clearance_1"].holds
    assert not all_hold(c)
    assert c["clearance_1"].obstacle["kind"] == "cylinder"


def test_jerk_entry_only_with_a_jerk_bound_and_the_rate_below_1khz_is_refused(paper_path: BSplineCurve) -> None:
    limits = Limits(jerk_m_s3=25.0)
    timing = time_optimal(paper_path, limits, n_grid=400)
    c = certify_timing(paper_path, timing, limits)
    assert c["jerk"].holds and c["jerk"].worst <= 25.0
    assert "not rigorous" in c["jerk"].method
    with pytest.raises(ValueError, match="1000 Hz"):
        certify_timing(paper_path, timing, limits, rate_hz=500.0)


def test_dynamics_of_slow_uniform_plan_are_feasible(paper_path: BSplineCurve) -> None:
    timing = uniform_scaling(paper_path, Limits())
    dyn = certify_dynamics(paper_path, timing, load_vehicle())
    assert set(dyn) == {"thrust_min", "thrust_max", "rotor_force_max", "rotor_force_min", "tilt"}
    assert all(e.holds for e in dyn.values())
    assert dyn["tilt"].worst < math.radians(5)
