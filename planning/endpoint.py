"""Endpoint conditions of the flat outputs through the Lambda matrix of equations 15–17.
Values in the frame of the curve's columns (PX4 local NED, m, rad for the planner).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from flatuav.errors import InputError

from .bspline import basis_matrix

ORDER_NAMES = ("position", "velocity", "acceleration", "jerk", "snap")


@dataclass(frozen=True)
class Condition:
    """One row block of eq. 15: ``y^{(order)}(at) = value``.

    Parameters
    ----------
    at:
        ``"t0"``, ``"tf"``, or a name for an interior point (then ``u`` is required).
    order:
        0 position, 1 velocity, 2 acceleration, ...
    value:
        One value per curve column (``dim``), in the frame and units of the columns.
    u:
        Curve parameter of an interior condition; ``None`` for ``t0``/``tf``.
    """

    at: str
    order: int
    value: tuple[float, ...]
    u: float | None = None

    @property
    def label(self) -> str:
        """Human name, e.g. ``"acceleration at tf"``."""
        name = (
            ORDER_NAMES[self.order] if self.order < len(ORDER_NAMES) else f"derivative {self.order}"
        )
        return f"{name} at {self.at}"


def rest_conditions(
    start: Sequence[float], end: Sequence[float], *, max_order: int = 1
) -> list[Condition]:
    """Position at both ends plus zero derivatives up to ``max_order`` (rest at t0 and tf)."""
    dim = len(start)
    conds = [Condition("t0", 0, tuple(map(float, start)))]
    conds += [Condition("t0", k, (0.0,) * dim) for k in range(1, max_order + 1)]
    conds += [Condition("tf", 0, tuple(map(float, end)))]
    conds += [Condition("tf", k, (0.0,) * dim) for k in range(1, max_order + 1)]
    return conds


def _parameter(cond: Condition, knots: np.ndarray, degree: int) -> float:
    n_ctrl = len(knots) - degree - 1
    if cond.at == "t0":
        return float(knots[degree])
    if cond.at == "tf":
        return float(knots[n_ctrl])
    if cond.u is None:
        raise ValueError(f"interior condition {cond.label!r} needs its parameter u")
    return float(cond.u)


def lambda_matrix(
    knots: np.ndarray,
    degree: int,
    conditions: Sequence[Condition],
    time_scale_s: float | None = None,
) -> np.ndarray:
    """Lambda of eq. 17: one row ``lambda_j^{(k)}(tau)`` per condition, ``(n_cond, n_ctrl)``.

    Parameters
    ----------
    knots, degree:
        The B-spline basis (see :mod:`flatuav.planning.bspline`).
    conditions:
        Rows in order.
    time_scale_s:
        Duration ``T`` of the uniform timing (derivatives per second); ``None``: per unit ``u``.
    """
    t = np.asarray(knots, dtype=float)
    n_ctrl = len(t) - degree - 1
    u0, u1 = t[degree], t[n_ctrl]
    rows = np.zeros((len(conditions), n_ctrl))
    for i, cond in enumerate(conditions):
        row = basis_matrix(t, degree, [_parameter(cond, t, degree)], cond.order)[0]
        if time_scale_s is not None:
            row = row * ((u1 - u0) / time_scale_s) ** cond.order
        rows[i] = row
    return rows


def check_rank(
    lam: np.ndarray,
    conditions: Sequence[Condition],
    degree: int,
    source: str = "endpoint conditions",
    rtol: float = 1e-10,
) -> None:
    """Raise :class:`InputError` unless Lambda has full row rank (every condition independent).

    The message names the first condition that is a combination of earlier ones and those it
    depends on, e.g. ``"acceleration at tf is not independent of position at t0, ... with 5
    control points of degree 3"``.

    Notes
    -----
    The paper states that Lambda must be full rank; :func:`check_rank` says which condition breaks
    that and which earlier conditions it depends on.
    """
    n_cond, n_ctrl = lam.shape
    scale = max(1.0, float(np.max(np.abs(lam)))) if lam.size else 1.0
    tol = rtol * scale * max(n_cond, n_ctrl)
    kept: list[int] = []
    for i in range(n_cond):
        if np.linalg.norm(lam[i]) <= tol:
            raise InputError(
                f"{source}: {conditions[i].label} is identically zero for any control points "
                f"of degree {degree} (derivative order above the degree)"
            )
        if kept:
            prev = lam[kept]
            coef, *_ = np.linalg.lstsq(prev.T, lam[i], rcond=None)
            residual = np.linalg.norm(prev.T @ coef - lam[i])
            if residual <= tol:
                deps = [conditions[kept[j]].label for j, c in enumerate(coef) if abs(c) > 1e-9]
                hint = (
                    f"{n_cond} conditions need at least {n_cond} control points"
                    if n_cond > n_ctrl
                    else "drop it or move the conditions apart"
                )
                raise InputError(
                    f"{source}: {conditions[i].label} is not independent of {', '.join(deps)} "
                    f"with {n_ctrl} control points of degree {degree} (Lambda of eq. 17 is not "
                    f"full rank; {hint})"
                )
        kept.append(i)


@dataclass(frozen=True)
class EndpointSolution:
    """All control-point arrays meeting the conditions: ``P = particular + null_space @ free``.

    Attributes
    ----------
    particular:
        ``(n_ctrl, dim)`` control points meeting every condition (closest to the reference).
    null_space:
        ``(n_ctrl, n_free)`` orthonormal basis of Lambda's null space (same for every column).
    lam:
        The Lambda matrix used.
    """

    particular: np.ndarray
    null_space: np.ndarray
    lam: np.ndarray

    @property
    def n_free(self) -> int:
        """Number of free coefficients per curve column."""
        return int(self.null_space.shape[1])

    def control_points(self, free: np.ndarray) -> np.ndarray:
        """Control points for free coefficients ``free`` of shape ``(n_free, dim)``."""
        return self.particular + self.null_space @ np.asarray(free, dtype=float).reshape(
            self.n_free, -1
        )

    def free_of(self, control_points: np.ndarray) -> np.ndarray:
        """The free coefficients of the member of the family closest to ``control_points``."""
        return self.null_space.T @ (np.asarray(control_points, dtype=float) - self.particular)


def solve_endpoints(
    knots: np.ndarray,
    degree: int,
    conditions: Sequence[Condition],
    *,
    reference: np.ndarray | None = None,
    time_scale_s: float | None = None,
    source: str = "endpoint conditions",
    require: Sequence[str] = ("position at t0", "position at tf"),
) -> EndpointSolution:
    """Solve ``Lambda A = y~`` (eq. 17) for the coefficients, leaving the rest free.

    Parameters
    ----------
    knots, degree:
        The basis.
    conditions:
        Conditions (all with the same number of values ``dim``).
    reference:
        ``(n_ctrl, dim)`` control points to stay closest to (least-squares); zeros if ``None``.
    time_scale_s:
        See :func:`lambda_matrix`.
    source:
        Prefix of error messages (file and field).
    require:
        Condition labels that must be present (a missing one is reported by name).

    Raises
    ------
    flatuav.errors.InputError
        A required condition is missing, conditions disagree in dimension, or Lambda is not full
        rank (see :func:`check_rank`).

    Notes
    -----
    A flat output ``y(t) = sum_j A_j lambda_j(t)`` (eq. 14) with B-spline basis functions
    ``lambda_j = N_{j,p}`` must meet conditions on its value and derivatives at the start ``t0`` and
    the end ``tf`` (eq. 15). Stacking the rows ``Lambda(t0)`` and ``Lambda(tf)`` of basis derivatives
    gives ``Lambda A = y~`` (eqs. 16–17). When there are more coefficients than conditions the
    solution is an affine family ``A = A_p + N z``: ``A_p`` meets every condition, the columns of ``N``
    span the null space of ``Lambda``, and ``z`` are the free coefficients left to the optimiser.

    Time: the basis is a function of the curve parameter ``u``. With the paper's uniform timing
    ``t = t0 + T (u - u0) / (u1 - u0)`` a time derivative of order ``k`` is
    ``((u1 - u0) / T)^k`` times the ``u`` derivative; give ``time_scale_s = T`` to state conditions in
    seconds, or leave it ``None`` to state them per unit of ``u`` (zero conditions — rest — do not
    depend on ``T``). Conditions may also sit at an interior parameter (e.g. the grip point). Values
    are in the frame of the curve's columns (PX4 local NED, m, rad for the planner).
    """
    labels = [c.label for c in conditions]
    for need in require:
        if need not in labels:
            raise InputError(f"{source}: {need} is missing (needed to pin the path)")
    dims = {len(c.value) for c in conditions}
    if len(dims) != 1:
        raise InputError(f"{source}: conditions have different numbers of values {sorted(dims)}")
    dim = dims.pop()
    lam = lambda_matrix(knots, degree, conditions, time_scale_s)
    check_rank(lam, conditions, degree, source)
    n_ctrl = lam.shape[1]
    values = np.array([c.value for c in conditions], dtype=float)
    ref = np.zeros((n_ctrl, dim)) if reference is None else np.asarray(reference, dtype=float)
    if ref.shape != (n_ctrl, dim):
        raise ValueError(f"reference must be ({n_ctrl}, {dim}), got {ref.shape}")
    correction, *_ = np.linalg.lstsq(lam, values - lam @ ref, rcond=None)
    particular = ref + correction
    _, sing, vt = np.linalg.svd(lam)
    rank = int(np.sum(sing > 1e-12 * max(1.0, sing[0])))
    null_space = vt[rank:].T
    return EndpointSolution(particular=particular, null_space=null_space, lam=lam)
