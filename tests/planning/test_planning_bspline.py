"""B-spline basis (eq. 19), curves and derivative curves against scipy.interpolate.BSpline."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import BSpline

from flatuav.errors import InputError
from flatuav.planning.bspline import (
    BSplineCurve,
    basis_matrix,
    clamped_knots,
    clamped_uniform_knots,
    validate_knots,
)


def _random_clamped(rng: np.random.Generator, degree: int, n_ctrl: int) -> np.ndarray:
    interior = np.sort(rng.uniform(0.0, 1.0, n_ctrl - degree - 1))
    return np.concatenate([np.zeros(degree + 1), interior, np.ones(degree + 1)])


def _params(knots: np.ndarray, degree: int, n_ctrl: int) -> np.ndarray:
    u0, u1 = knots[degree], knots[n_ctrl]
    # dense grid plus every knot in the domain (span boundaries) and both ends
    inside = knots[(knots >= u0) & (knots <= u1)]
    return np.unique(np.concatenate([np.linspace(u0, u1, 301), inside]))


@pytest.mark.parametrize("degree", [0, 1, 2, 3, 4, 5])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_values_and_derivatives_match_scipy_on_random_clamped_knots(degree: int, seed: int) -> None:
    rng = np.random.default_rng(seed * 10 + degree)
    n_ctrl = degree + 1 + int(rng.integers(1, 8))
    knots = _random_clamped(rng, degree, n_ctrl)
    cp = rng.normal(size=(n_ctrl, 3))
    curve = BSplineCurve(degree, knots, cp)
    ref = BSpline(knots, cp, degree, extrapolate=False)
    u = _params(knots, degree, n_ctrl)
    for k in range(degree + 2):
        want = ref(u, nu=k) if k <= degree else np.zeros((len(u), 3))
        got = curve.evaluate(u, derivative=k)
        assert got.shape == (len(u), 3)
        scale = max(1.0, float(np.max(np.abs(want))))
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * scale)


@pytest.mark.parametrize("degree", [1, 2, 3, 4])
def test_unclamped_knots_match_scipy_on_the_base_interval(degree: int) -> None:
    rng = np.random.default_rng(100 + degree)
    n_ctrl = degree + 5
    knots = np.sort(rng.uniform(-1.0, 2.0, n_ctrl + degree + 1))
    cp = rng.normal(size=(n_ctrl, 2))
    curve = BSplineCurve(degree, knots, cp)
    assert not curve.is_clamped
    assert curve.domain == (knots[degree], knots[n_ctrl])
    ref = BSpline(knots, cp, degree, extrapolate=False)
    u = _params(knots, degree, n_ctrl)
    for k in range(degree + 1):
        want = ref(u, nu=k)
        scale = max(1.0, float(np.max(np.abs(want))))
        np.testing.assert_allclose(curve.evaluate(u, k), want, rtol=0, atol=1e-12 * scale)


@pytest.mark.parametrize("degree", [2, 3])
def test_interior_knot_of_multiplicity_degree_matches_scipy(degree: int) -> None:
    knots = clamped_knots([0.3] * degree + [0.7], degree)
    n_ctrl = len(knots) - degree - 1
    cp = np.arange(n_ctrl * 2, dtype=float).reshape(n_ctrl, 2) ** 1.5
    u = _params(knots, degree, n_ctrl)
    ref = BSpline(knots, cp, degree, extrapolate=False)
    for k in range(degree + 1):
        np.testing.assert_allclose(
            BSplineCurve(degree, knots, cp).evaluate(u, k), ref(u, nu=k), atol=1e-10
        )


@pytest.mark.parametrize("degree", [0, 1, 3, 5])
def test_basis_is_a_partition_of_unity_and_derivatives_sum_to_zero(degree: int) -> None:
    knots = clamped_uniform_knots(degree + 6, degree)
    u = np.linspace(0.0, 1.0, 97)
    np.testing.assert_allclose(basis_matrix(knots, degree, u).sum(axis=1), 1.0, atol=1e-14)
    if degree >= 1:
        np.testing.assert_allclose(basis_matrix(knots, degree, u, 1).sum(axis=1), 0.0, atol=1e-9)


@pytest.mark.parametrize("degree", [1, 2, 3, 4])
@pytest.mark.parametrize("order", [1, 2, 3])
def test_derivative_curve_equals_evaluated_derivative(degree: int, order: int) -> None:
    rng = np.random.default_rng(7 * degree + order)
    n_ctrl = degree + 4
    knots = _random_clamped(rng, degree, n_ctrl)
    curve = BSplineCurve(degree, knots, rng.normal(size=(n_ctrl, 2)))
    dcurve = curve.derivative_curve(order)
    assert dcurve.degree == max(degree - order, 0)
    u = np.linspace(0.0, 1.0, 211)
    np.testing.assert_allclose(dcurve.evaluate(u), curve.evaluate(u, order), atol=1e-10)
    # convex hull: each derivative component stays within its control-point range
    vals = curve.evaluate(u, order)
    assert np.all(vals <= dcurve.control_points.max(axis=0) + 1e-9)
    assert np.all(vals >= dcurve.control_points.min(axis=0) - 1e-9)


def test_clamped_curve_interpolates_its_end_points() -> None:
    cp = np.array([[0.0, 10.0], [2.0, 5.3], [4.0, 2.0], [6.0, 0.6], [8.0, 0.6], [14.0, 10.0]])
    curve = BSplineCurve.clamped(3, cp)
    np.testing.assert_allclose(curve.evaluate([0.0, 1.0]), cp[[0, -1]], atol=1e-15)
    assert curve.is_clamped and curve.domain == (0.0, 1.0)


def test_scalar_and_one_dimensional_inputs() -> None:
    curve = BSplineCurve.clamped(2, np.array([0.0, 1.0, 3.0]))
    assert curve.dim == 1
    assert curve.evaluate(0.5).shape == (1, 1)


@pytest.mark.parametrize(
    ("knots", "degree", "n_ctrl", "message"),
    [
        ([0, 0, 0, 0.6, 0.4, 1, 1, 1], 2, 5, "non-decreasing"),
        ([0, 0, 0, 0.5, 1, 1, 1], 2, 5, "need 8 knots"),
        ([0, 0, 0, float("nan"), 1, 1, 1, 1], 2, 5, "not finite"),
        ([0, 0, 0, 0.5, 0.5, 0.5, 1, 1, 1], 2, 6, "repeated 3 times"),
        ([0, 0, 0, 0, 1, 1, 1], 2, 4, "repeated 4 times"),
        ([1, 1, 1, 1, 1, 1], 2, 3, "repeated 6 times"),
    ],
)
def test_bad_knot_vectors_raise_input_error_naming_the_rule(knots, degree, n_ctrl, message) -> None:
    with pytest.raises(InputError, match=message):
        validate_knots(knots, degree, n_ctrl, source="spec.toml: [spline].knots")


@pytest.mark.parametrize(("n_ctrl", "degree"), [(3, 3), (0, 0), (2, -1)])
def test_too_few_control_points_or_bad_degree(n_ctrl: int, degree: int) -> None:
    with pytest.raises(InputError):
        clamped_uniform_knots(n_ctrl, degree)


def test_evaluation_outside_the_domain_is_refused() -> None:
    curve = BSplineCurve.clamped(3, np.zeros((5, 2)))
    with pytest.raises(ValueError, match="domain"):
        curve.evaluate([1.1])


@pytest.mark.parametrize("degree", [2, 3, 4])
def test_bending_energy_matrix_integrates_the_squared_second_derivative(degree: int) -> None:
    from scipy.integrate import quad

    from flatuav.planning.bspline import bending_energy_matrix

    rng = np.random.default_rng(degree)
    knots = _random_clamped(rng, degree, degree + 5)
    coef = rng.normal(size=degree + 5)
    ref = BSpline(knots, coef, degree).derivative(2)
    breaks = np.unique(knots)
    want = sum(
        quad(lambda x: float(ref(x)) ** 2, a, b)[0]
        for a, b in zip(breaks[:-1], breaks[1:], strict=True)
    )
    got = coef @ bending_energy_matrix(knots, degree) @ coef
    assert got == pytest.approx(want, rel=1e-9)
