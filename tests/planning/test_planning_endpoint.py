"""Endpoint conditions through Lambda (eqs. 15-17): solutions, free coefficients, rank check."""

from __future__ import annotations

import numpy as np
import pytest

from flatuav.errors import InputError
from flatuav.planning.bspline import BSplineCurve, clamped_uniform_knots
from flatuav.planning.endpoint import Condition, lambda_matrix, rest_conditions, solve_endpoints

START = (0.0, 0.0, -10.0)
END = (14.0, 0.0, -10.0)


@pytest.mark.parametrize(
    ("n_ctrl", "degree", "max_order"), [(6, 3, 1), (8, 3, 2), (9, 4, 2), (7, 5, 2)]
)
def test_every_member_of_the_family_meets_the_conditions(n_ctrl, degree, max_order) -> None:
    knots = clamped_uniform_knots(n_ctrl, degree)
    conds = rest_conditions(START, END, max_order=max_order)
    sol = solve_endpoints(knots, degree, conds)
    assert sol.n_free == n_ctrl - len(conds)
    rng = np.random.default_rng(n_ctrl)
    for _ in range(3):
        curve = BSplineCurve(degree, knots, sol.control_points(rng.normal(size=(sol.n_free, 3))))
        for cond in conds:
            u = 0.0 if cond.at == "t0" else 1.0
            np.testing.assert_allclose(curve.evaluate([u], cond.order)[0], cond.value, atol=1e-9)


def test_time_scaled_conditions_use_the_uniform_timing() -> None:
    knots = clamped_uniform_knots(7, 3)
    duration = 4.0
    conds = [
        Condition("t0", 0, (1.0,)),
        Condition("t0", 1, (2.0,)),  # 2 m/s at t0
        Condition("tf", 0, (5.0,)),
        Condition("tf", 2, (-1.5,)),  # -1.5 m/s^2 at tf
    ]
    sol = solve_endpoints(knots, 3, conds, time_scale_s=duration)
    curve = BSplineCurve(3, knots, sol.particular)
    assert curve.evaluate([0.0], 1)[0, 0] / duration == pytest.approx(2.0)
    assert curve.evaluate([1.0], 2)[0, 0] / duration**2 == pytest.approx(-1.5)


def test_interior_condition_and_reference_closest_member() -> None:
    knots = clamped_uniform_knots(8, 3)
    ref = np.linspace([0.0, -10.0], [14.0, -10.0], 8)
    conds = [
        Condition("t0", 0, (0.0, -10.0)),
        Condition("grip", 0, (7.0, -0.5), u=0.5),
        Condition("tf", 0, (14.0, -10.0)),
    ]
    sol = solve_endpoints(knots, 3, conds, reference=ref)
    curve = BSplineCurve(3, knots, sol.particular)
    np.testing.assert_allclose(curve.evaluate([0.5])[0], [7.0, -0.5], atol=1e-12)
    # the particular solution is the least-squares closest to the reference
    np.testing.assert_allclose(sol.null_space.T @ (sol.particular - ref), 0.0, atol=1e-9)
    np.testing.assert_allclose(sol.free_of(sol.particular), 0.0, atol=1e-12)


def test_rank_check_names_the_dependent_condition() -> None:
    knots = clamped_uniform_knots(5, 3)
    conds = rest_conditions(START, END, max_order=2)
    with pytest.raises(InputError) as err:
        solve_endpoints(knots, 3, conds, source="task.toml")
    msg = str(err.value)
    assert msg.startswith("task.toml: acceleration at tf is not independent of")
    assert "with 5 control points of degree 3" in msg
    assert "6 conditions need at least 6 control points" in msg
    assert "position at tf" in msg and "velocity at tf" in msg


def test_rank_check_finds_a_duplicate_even_with_enough_control_points() -> None:
    knots = clamped_uniform_knots(8, 3)
    conds = [
        Condition("t0", 0, (0.0,)),
        Condition("mid", 0, (1.0,), u=0.5),
        Condition("again", 0, (1.0,), u=0.5),
        Condition("tf", 0, (2.0,)),
    ]
    with pytest.raises(
        InputError, match=r"position at again is not independent of position at mid"
    ):
        solve_endpoints(knots, 3, conds)


@pytest.mark.parametrize("missing", ["position at t0", "position at tf"])
def test_a_missing_end_position_is_named(missing: str) -> None:
    conds = [c for c in rest_conditions(START, END) if c.label != missing]
    with pytest.raises(InputError, match=f"{missing} is missing"):
        solve_endpoints(clamped_uniform_knots(6, 3), 3, conds)


def test_derivative_above_the_degree_is_reported() -> None:
    conds = [Condition("t0", 0, (0.0,)), Condition("t0", 3, (0.0,)), Condition("tf", 0, (1.0,))]
    with pytest.raises(InputError, match="jerk at t0 is identically zero"):
        solve_endpoints(clamped_uniform_knots(6, 2), 2, conds)


def test_lambda_rows_are_basis_derivatives_at_the_ends() -> None:
    knots = clamped_uniform_knots(6, 3)
    lam = lambda_matrix(knots, 3, rest_conditions((0.0,), (1.0,), max_order=1))
    # clamped cubic: C(0) = P0, C'(0) = 3 (P1 - P0) / knots[4]
    np.testing.assert_allclose(lam[0], [1, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(lam[1, :2], np.array([-3, 3]) / knots[4])
    np.testing.assert_allclose(lam[2], [0, 0, 0, 0, 0, 1])
