"""Timing of flat-output paths: TOPP against analytic bang-bang times, bounds on a 1 kHz grid,
uniform scaling, jerk smoothing and the chain-rule sampler (NED frame)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flatuav.errors import InputError
from flatuav.planning.bspline import BSplineCurve
from flatuav.planning.limits import Limits
from flatuav.planning.timing import (
    flat_output_derivatives,
    sample_columns,
    time_optimal,
    uniform_scaling,
)
from flatuav.planning.timing.topp_kernel import passes, passes_py


def line_path(direction: np.ndarray, length: float, stations: list[float]) -> BSplineCurve:
    """A straight segment; ``stations`` (increasing fractions 0..1) set a non-uniform speed in u."""
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    cp = np.zeros((len(stations), 5))
    cp[:, :3] = np.outer(np.asarray(stations) * length, d)
    return BSplineCurve.clamped(3, cp)


def bang_bang_time(length: float, v_max: float, a_max: float) -> float:
    """Rest-to-rest minimum time on a line under |v| <= v_max, |a| <= a_max."""
    if length >= v_max**2 / a_max:
        return length / v_max + v_max / a_max
    return 2.0 * math.sqrt(length / a_max)


def dense(path: BSplineCurve, timing, rate_hz: float = 1000.0) -> dict[str, np.ndarray]:
    t = np.linspace(0.0, timing.duration_s, int(timing.duration_s * rate_hz) + 2)
    return flat_output_derivatives(path, timing, t)


@pytest.mark.parametrize(
    ("direction", "length", "stations", "v_bound"),
    [
        ((1, 0, 0), 20.0, [0, 0.25, 0.5, 0.75, 1.0], 4.0),  # north, cruises at 4 m/s
        ((0, 1, 0), 2.0, [0, 0.05, 0.2, 0.6, 1.0], 4.0),  # east, short: never reaches 4 m/s
        ((1, 1, 0), 15.0, [0, 0.02, 0.1, 0.5, 0.9, 1.0], 4.0),  # non-uniform parametrisation
        ((0, 0, 1), 12.0, [0, 0.3, 0.5, 0.7, 1.0], 4.0),  # straight down: descent bound
        ((0, 0, -1), 40.0, [0, 0.3, 0.5, 0.7, 1.0], 10.0),  # straight up: climb bound
    ],
)
def test_topp_on_a_straight_line_equals_the_bang_bang_time(
    direction, length, stations, v_bound
) -> None:
    limits = Limits(
        speed_m_s=20.0 if direction[2] else 4.0,
        climb_rate_m_s=10.0,
        descent_rate_m_s=4.0,
        accel_m_s2=5.0,
    )
    path = line_path(np.array(direction, float), length, stations)
    timing = time_optimal(path, limits, n_grid=1500)
    expected = bang_bang_time(length, v_bound, 5.0)
    # optimal up to the grid and the 3e-5 inner safety margin; never faster than the optimum
    assert expected * (1 - 1e-6) <= timing.duration_s <= expected * 1.003


def test_numba_and_python_passes_agree(paper_path: BSplineCurve) -> None:
    u = np.linspace(0, 1, 300)
    p1 = np.ascontiguousarray(paper_path.evaluate(u, 1)[:, :3])
    p2 = np.ascontiguousarray(paper_path.evaluate(u, 2)[:, :3])
    mvc = 16.0 / np.sum(p1**2, axis=1)
    axis = np.array([1e301, 1e301])
    x_jit = passes(u, mvc, p1, p2, 5.0, axis, 0.0, 0.0)
    x_py = passes_py(u, mvc, p1, p2, 5.0, axis, 0.0, 0.0)
    np.testing.assert_allclose(x_jit, x_py, rtol=1e-12, atol=1e-15)


def test_paper_path_bounds_hold_on_a_1khz_grid_and_are_reached(paper_path: BSplineCurve) -> None:
    limits = Limits()
    timing = time_optimal(paper_path, limits)
    d = dense(paper_path, timing)
    v, a = d["velocity"], d["acceleration"]
    speed = np.linalg.norm(v[:, :3], axis=1)
    accel = np.linalg.norm(a[:, :3], axis=1)
    assert speed.max() <= limits.speed_m_s
    assert accel.max() <= limits.accel_m_s2
    assert -v[:, 2].min() <= limits.climb_rate_m_s
    assert v[:, 2].max() <= limits.descent_rate_m_s
    # time-optimal: the binding bounds are touched (to the grid's accuracy)
    assert speed.max() > 0.999 * limits.speed_m_s
    assert accel.max() > 0.999 * limits.accel_m_s2
    # rest to rest, and u(t) covers the domain monotonically
    assert speed[0] < 1e-9 and speed[-1] < 1e-6
    assert np.all(np.diff(d["u"]) >= -1e-15)
    assert d["u"][0] == 0.0 and d["u"][-1] == pytest.approx(1.0, abs=1e-12)


def test_duration_is_monotone_in_the_bounds(paper_path: BSplineCurve) -> None:
    durations = [
        time_optimal(paper_path, Limits(accel_m_s2=acc), n_grid=400).duration_s for acc in (2, 3, 5, 8)
    ]
    assert all(b < a for a, b in zip(durations, durations[1:], strict=False))
    durations = [
        time_optimal(paper_path, Limits(speed_m_s=v), n_grid=400).duration_s for v in (2, 3, 4, 6)
    ]
    assert all(b < a for a, b in zip(durations, durations[1:], strict=False))


def test_finer_grids_converge(paper_path: BSplineCurve) -> None:
    d = [time_optimal(paper_path, Limits(), n_grid=n).duration_s for n in (250, 500, 1000, 2000)]
    steps = np.abs(np.diff(d))
    assert steps[2] < steps[0]
    assert steps[2] < 2e-3 * d[-1]


def test_uniform_scaling_is_slower_and_its_worst_bound_just_holds(paper_path: BSplineCurve) -> None:
    limits = Limits()
    uni = uniform_scaling(paper_path, limits)
    topp = time_optimal(paper_path, limits)
    assert uni.duration_s > topp.duration_s
    d = dense(paper_path, uni)
    speed = np.linalg.norm(d["velocity"][:, :3], axis=1)
    assert speed.max() == pytest.approx(limits.speed_m_s, rel=1e-6)  # speed binds for this path
    assert speed.max() <= limits.speed_m_s
    np.testing.assert_allclose(d["u_dot"], 1.0 / uni.duration_s)
    np.testing.assert_allclose(d["u_ddot"], 0.0, atol=1e-15)


def test_per_axis_and_rate_bounds_hold(paper_path: BSplineCurve) -> None:
    cp = paper_path.control_points.copy()
    cp[:, 1] = np.linspace(0, 3, len(cp))  # some east motion
    cp[:, 3] = np.linspace(0, 1.5, len(cp))  # yaw
    cp[:, 4] = np.sin(np.linspace(0, np.pi, len(cp)))  # arm
    path = BSplineCurve(3, paper_path.knots, cp)
    limits = Limits(
        vx_max_m_s=2.5,
        vy_max_m_s=0.5,
        ax_max_m_s2=2.0,
        ay_max_m_s2=1.0,
        yaw_rate_rad_s=0.3,
        arm_rate_rad_s=0.4,
    )
    timing = time_optimal(path, limits, n_grid=800)
    d = dense(path, timing)
    v, a = d["velocity"], d["acceleration"]
    for col, lim in ((0, 2.5), (1, 0.5), (3, 0.3), (4, 0.4)):
        assert np.abs(v[:, col]).max() <= lim
    assert np.abs(a[:, 0]).max() <= 2.0
    assert np.abs(a[:, 1]).max() <= 1.0
    assert np.linalg.norm(a[:, :3], axis=1).max() <= 5.0
    assert timing.duration_s > time_optimal(path, Limits(), n_grid=800).duration_s


def test_jerk_limited_timing_keeps_every_bound_and_is_slower(paper_path: BSplineCurve) -> None:
    limits = Limits(jerk_m_s3=20.0)
    timing = time_optimal(paper_path, limits, n_grid=500)
    assert timing.method == "topp-smoothed"
    d = dense(paper_path, timing)
    assert np.linalg.norm(d["jerk"][:, :3], axis=1).max() <= 20.0
    assert np.linalg.norm(d["acceleration"][:, :3], axis=1).max() <= 5.0
    assert np.linalg.norm(d["velocity"][:, :3], axis=1).max() <= 4.0
    assert timing.duration_s > time_optimal(paper_path, Limits(), n_grid=500).duration_s
    # u(t) is C3: u_ddot moves no more between samples than its derivative u_dddot explains
    dt = np.diff(np.linspace(0.0, timing.duration_s, len(d["u"])))[0]
    assert np.abs(np.diff(d["u_ddot"])).max() <= 1.01 * np.abs(d["u_dddot"]).max() * dt


def test_jerk_limited_timing_holds_at_its_own_nodes_where_the_jerk_has_kinks() -> None:
    """The smoothed timing's 4th derivative jumps at its nodes, so the jerk has kinks there and
    can peak between the slow-down check's 2 kHz samples: the paper's grasp planned through its
    grip point peaked 30.004 m/s^3 (bound 30) at a node before the check included the nodes."""
    from pathlib import Path

    from flatuav.planning.planner import plan_file

    result = plan_file(Path(__file__).resolve().parents[2] / "examples" / "paper_grasp.toml")
    timing, curve = result.timing, result.curve
    assert timing.method == "topp-smoothed"
    nodes = np.asarray(timing.t_grid)
    near = np.concatenate([nodes, nodes[1:-1] - 1e-6, nodes[1:-1] + 1e-6])
    jerk = np.linalg.norm(flat_output_derivatives(curve, timing, near)["jerk"][:, :3], axis=1)
    assert jerk.max() <= 30.0
    fine = np.linspace(0.0, timing.duration_s, 100_001)  # 13 kHz
    jerk = np.linalg.norm(flat_output_derivatives(curve, timing, fine)["jerk"][:, :3], axis=1)
    assert 29.9 < jerk.max() <= 30.0  # the bound binds and holds


def test_sampler_columns_are_consistent_derivatives(paper_path: BSplineCurve) -> None:
    # quintic path: its jerk is continuous (a cubic's jumps at the knots)
    path = BSplineCurve.clamped(5, paper_path.control_points)
    timing = time_optimal(path, Limits(jerk_m_s3=30.0), n_grid=400)
    cols = sample_columns(path, timing, rate_hz=50.0)
    t = cols["t"]
    assert t[0] == 0.0 and t[-1] == pytest.approx(timing.duration_s)
    assert np.allclose(np.diff(t)[:-1], 0.02)
    for name in ("x", "vx", "ax", "jx", "yaw", "yaw_rate", "arm_angle", "arm_rate"):
        assert len(cols[name]) == len(t)
    fine = sample_columns(path, timing, rate_hz=2000.0)
    for pos, vel in (
        ("x", "vx"),
        ("z", "vz"),
        ("vx", "ax"),
        ("vz", "az"),
        ("ax", "jx"),
        ("az", "jz"),
    ):
        fd = np.gradient(fine[pos], fine["t"])
        scale = np.abs(fine[vel]).max()
        assert np.abs(fd - fine[vel])[2:-2].max() < 2e-3 * scale + 1e-6, (pos, vel)


def test_limits_are_validated_with_the_field_named() -> None:
    with pytest.raises(InputError, match="accel_m_s2"):
        Limits(accel_m_s2=-1.0)
    with pytest.raises(InputError, match="speed_m_s"):
        Limits(speed_m_s=float("nan"))
    with pytest.raises(InputError, match="jerk_m_s3"):
        Limits(jerk_m_s3=0.0)
    with pytest.raises(InputError, match=r"\[limits\].speed"):
        Limits.from_table({"speed": 3.0}, "task.toml")
    with pytest.raises(InputError, match=r"\[limits\].climb_rate_m_s"):
        Limits.from_table({"climb_rate_m_s": "fast"}, "task.toml")
    lim = Limits.from_table({"speed_m_s": 3, "jerk_m_s3": 9.0}, "task.toml")
    assert lim.speed_m_s == 3.0 and lim.jerk_m_s3 == 9.0 and lim.accel_m_s2 == 5.0


def _lp_duration(
    path: BSplineCurve, u: np.ndarray, limits: Limits, radius_factor: float, k: int
) -> float:
    """Independent reference: the maximal ``x = u_dot^2`` profile by linear programming (HiGHS).

    The time-optimal profile is the pointwise-largest admissible one, so maximising ``sum x``
    under the same "both ends of every segment" discretisation gives it. The acceleration disc of
    the planar (x, z) path is replaced by a ``k``-gon whose facets lie at ``radius_factor * A``:
    1 circumscribes the disc (looser: a lower bound on the duration), ``cos(pi/k)`` is inscribed
    (stricter: an upper bound).
    """
    from scipy.optimize import linprog

    q1 = path.evaluate(u, 1)[:, [0, 2]]
    q2 = path.evaluate(u, 2)[:, [0, 2]]
    n = len(u)
    du = np.diff(u)
    ang = 2 * np.pi * np.arange(k) / k
    normals = np.column_stack([np.cos(ang), np.sin(ang)])
    rows, rhs = [], []
    for i in range(n - 1):
        inv = 1.0 / (2.0 * du[i])
        for end in (i, i + 1):  # a = q1 (x_{i+1} - x_i) / (2 du) + q2 x_end
            a1 = normals @ q1[end] * inv
            a2 = normals @ q2[end]
            row = np.zeros((k, n))
            row[:, i] -= a1
            row[:, i + 1] += a1
            row[:, end] += a2
            rows.append(row)
            rhs.append(np.full(k, radius_factor * limits.accel_m_s2))
    speed_sq = np.sum(path.evaluate(u, 1)[:, :3] ** 2, axis=1)
    descent = np.maximum(path.evaluate(u, 1)[:, 2], 1e-12)
    x_max = np.minimum(limits.speed_m_s**2 / speed_sq, (limits.descent_rate_m_s / descent) ** 2)
    bounds = [(0.0, float(v)) for v in x_max]
    bounds[0] = bounds[-1] = (0.0, 0.0)
    res = linprog(
        -np.ones(n), A_ub=np.vstack(rows), b_ub=np.concatenate(rhs), bounds=bounds, method="highs"
    )
    assert res.status == 0
    sd = np.sqrt(np.maximum(res.x, 0.0))
    return float(np.sum(2.0 * du / (sd[:-1] + sd[1:])))


def test_topp_duration_is_bracketed_by_independent_linear_programs(paper_path: BSplineCurve) -> None:
    limits = Limits(climb_rate_m_s=100.0)  # climb never binds: the LP omits it
    timing = time_optimal(paper_path, limits, n_grid=300)
    u = timing.grid_u
    k = 32
    looser = _lp_duration(paper_path, u, limits, 1.0, k)
    stricter = _lp_duration(paper_path, u, limits, math.cos(math.pi / k), k)
    assert looser < stricter
    assert looser * (1 - 1e-9) <= timing.duration_s <= stricter
