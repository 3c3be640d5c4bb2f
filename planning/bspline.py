"""B-spline curves: the Cox–de Boor basis of equation 19 with analytic derivatives.
Frame-free (parameter ``u`` dimensionless); the planner's flat outputs of eq. 14 are PX4 local NED (m, rad).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from flatuav.errors import InputError

__all__ = [
    "BSplineCurve",
    "basis_matrix",
    "bending_energy_matrix",
    "find_spans",
    "local_basis",
    "clamped_uniform_knots",
    "clamped_knots",
    "validate_knots",
]


def clamped_uniform_knots(
    n_ctrl: int, degree: int, domain: tuple[float, float] = (0.0, 1.0)
) -> np.ndarray:
    """Open-uniform (clamped) knot vector: ``degree + 1`` repeated end knots, uniform interior.

    Parameters
    ----------
    n_ctrl:
        Number of control points (must be ``> degree``).
    degree:
        Polynomial degree ``p`` (``>= 0``).
    domain:
        ``(u0, u1)`` with ``u0 < u1``.

    Returns
    -------
    numpy.ndarray
        ``n_ctrl + degree + 1`` knots.
    """
    if degree < 0:
        raise InputError(f"B-spline degree must be >= 0, got {degree}")
    if n_ctrl <= degree:
        raise InputError(
            f"a degree-{degree} B-spline needs at least {degree + 1} control points, got {n_ctrl}"
        )
    u0, u1 = float(domain[0]), float(domain[1])
    if not (np.isfinite(u0) and np.isfinite(u1) and u1 > u0):
        raise InputError(f"B-spline domain must be finite with u0 < u1, got ({u0}, {u1})")
    n_interior = n_ctrl - degree - 1
    interior = np.linspace(u0, u1, n_interior + 2)[1:-1]
    return np.concatenate([np.full(degree + 1, u0), interior, np.full(degree + 1, u1)])


def clamped_knots(
    interior: Sequence[float], degree: int, domain: tuple[float, float] = (0.0, 1.0)
) -> np.ndarray:
    """Clamped knot vector with user interior knots (validated, see :func:`validate_knots`)."""
    u0, u1 = float(domain[0]), float(domain[1])
    knots = np.concatenate(
        [np.full(degree + 1, u0), np.asarray(interior, dtype=float), np.full(degree + 1, u1)]
    )
    validate_knots(knots, degree, len(knots) - degree - 1)
    return knots


def validate_knots(
    knots: Sequence[float] | np.ndarray, degree: int, n_ctrl: int, source: str = "knots"
) -> np.ndarray:
    """Check a knot vector and return it as a float array.

    Rules: finite; non-decreasing; length ``n_ctrl + degree + 1``; no interior knot repeated more
    than ``max(degree, 1)`` times (the curve would break apart) and no end knot more than ``degree + 1``
    times; a non-empty domain ``knots[degree] < knots[n_ctrl]``.

    Raises
    ------
    flatuav.errors.InputError
        Naming ``source`` and the first violated rule (with the knot index).
    """
    if degree < 0:
        raise InputError(f"{source}: degree must be >= 0, got {degree}")
    t = np.asarray(knots, dtype=float)
    if t.ndim != 1:
        raise InputError(f"{source}: knots must be a flat list of numbers")
    want = n_ctrl + degree + 1
    if len(t) != want:
        raise InputError(
            f"{source}: {n_ctrl} control points of degree {degree} need {want} knots, got {len(t)}"
        )
    if not np.all(np.isfinite(t)):
        bad = int(np.flatnonzero(~np.isfinite(t))[0])
        raise InputError(f"{source}: knot {bad} is not finite ({t[bad]})")
    steps = np.diff(t)
    if np.any(steps < 0):
        bad = int(np.flatnonzero(steps < 0)[0])
        raise InputError(
            f"{source}: knots must be non-decreasing, knot {bad + 1} ({t[bad + 1]:g}) < knot {bad} ({t[bad]:g})"
        )
    values, starts, counts = np.unique(t, return_index=True, return_counts=True)
    for value, start, count in zip(values, starts, counts, strict=True):
        at_end = start == 0 or start + count == len(t)
        limit = degree + 1 if at_end else max(degree, 1)
        if count > limit:
            kind = "end" if at_end else "interior"
            raise InputError(
                f"{source}: {kind} knot {value:g} (index {start}) repeated {count} times, "
                f"at most {limit} allowed for degree {degree}"
            )
    if not t[degree] < t[n_ctrl]:
        raise InputError(f"{source}: empty domain, knot {degree} == knot {n_ctrl} ({t[degree]:g})")
    return t


def _safe_inverse(den: np.ndarray) -> np.ndarray:
    """1/den with 0 where den == 0 (the 0/0 := 0 convention of Cox–de Boor)."""
    out = np.zeros_like(den)
    nz = den != 0
    out[nz] = 1.0 / den[nz]
    return out


def find_spans(knots: np.ndarray, degree: int, u: np.ndarray) -> np.ndarray:
    """Index ``s`` of the knot span ``[u_s, u_{s+1})`` holding each ``u`` (``degree <= s <
    n_ctrl``, non-empty; the right end of the domain belongs to the last non-empty span)."""
    n_ctrl = len(knots) - degree - 1
    span = np.searchsorted(knots, u, side="right") - 1
    last = int(np.flatnonzero(knots[:n_ctrl] < knots[n_ctrl])[-1])
    first = int(np.flatnonzero(knots[degree:] > knots[degree])[0]) + degree - 1
    return np.clip(span, first, last)


def _checked_parameters(knots: np.ndarray, degree: int, u: Any) -> np.ndarray:
    uu = np.atleast_1d(np.asarray(u, dtype=float)).ravel()
    n_ctrl = len(knots) - degree - 1
    u0, u1 = knots[degree], knots[n_ctrl]
    tol = 1e-12 * (u1 - u0)
    if np.any(uu < u0 - tol) or np.any(uu > u1 + tol) or not np.all(np.isfinite(uu)):
        raise ValueError(f"parameter values must lie in the domain [{u0:g}, {u1:g}]")
    return np.clip(uu, u0, u1)


def local_basis(
    knots: np.ndarray, degree: int, u: np.ndarray | Sequence[float] | float, derivative: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """The ``degree + 1`` basis functions (or derivatives) that are non-zero at each ``u``.

    On span ``s`` only ``N_{s-p,p} .. N_{s,p}`` differ from zero. They are built from the
    degree-0 indicator of the span by the Cox–de Boor recursion of equation 19,
    ``N_{i,q} = (u - u_i) / (u_{i+q} - u_i) N_{i,q-1} + (u_{i+q+1} - u) / (u_{i+q+1} - u_{i+1})
    N_{i+1,q-1}``, up to degree ``p - k``, then ``k`` times by the derivative recursion
    ``N^{(k)}_{i,q} = q (N^{(k-1)}_{i,q-1} / (u_{i+q} - u_i) - N^{(k-1)}_{i+1,q-1} /
    (u_{i+q+1} - u_{i+1}))`` (0/0 := 0 in both).

    Returns
    -------
    spans, values:
        ``(m,)`` span indices and ``(m, p + 1)`` values; column ``j`` belongs to basis function
        ``spans - p + j``.

    Notes
    -----
    Paper note (eq. 19): the printed degree-0 basis reads ``N_{i,0}(u) = 0`` on ``u_i <= u < u_{i+1}``
    and 1 otherwise — the cases are swapped. We implement the standard definition (1 on the half-open
    span, 0 elsewhere), with the last non-empty span closed on the right so that the curve is defined
    at the end of its domain, as :class:`scipy.interpolate.BSpline` does.

    Everything is vectorised over the parameter values: for ``m`` parameters the ``p + 1`` non-zero
    basis functions of each are built degree by degree as one ``(m, p + 1)`` array
    (:func:`local_basis`), then scattered into the ``(m, n_ctrl)`` basis matrix or contracted with the
    control points.
    """
    t = np.asarray(knots, dtype=float)
    uu = _checked_parameters(t, degree, u)
    if derivative < 0:
        raise ValueError(f"derivative order must be >= 0, got {derivative}")
    span = find_spans(t, degree, uu)
    m = len(uu)
    if derivative > degree:
        return span, np.zeros((m, degree + 1))
    col = uu[:, None]
    vals = np.ones((m, 1))  # N_{s,0} = 1 on its span (eq. 19 with the cases the right way round)
    for q in range(1, degree + 1):
        i = span[:, None] - q + np.arange(q + 1)  # basis indices s-q .. s
        lower = np.zeros((m, q + 1))  # N_{i,q-1}
        lower[:, 1:] = vals
        upper = np.zeros((m, q + 1))  # N_{i+1,q-1}
        upper[:, :q] = vals
        ti, tiq, ti1, tiq1 = t[i], t[i + q], t[i + 1], t[i + q + 1]
        if q <= degree - derivative:
            vals = (col - ti) * _safe_inverse(tiq - ti) * lower + (tiq1 - col) * _safe_inverse(
                tiq1 - ti1
            ) * upper
        else:
            vals = q * (_safe_inverse(tiq - ti) * lower - _safe_inverse(tiq1 - ti1) * upper)
    return span, vals


def basis_matrix(
    knots: np.ndarray, degree: int, u: np.ndarray | Sequence[float] | float, derivative: int = 0
) -> np.ndarray:
    """Matrix of B-spline basis functions (or their derivatives) at many parameters.

    Equation 19 with analytic derivatives, see :func:`local_basis` (this scatters its
    ``degree + 1`` non-zero values per row into the full matrix).

    Parameters
    ----------
    knots:
        Valid knot vector (see :func:`validate_knots`), length ``n_ctrl + degree + 1``.
    degree:
        Degree ``p``.
    u:
        Parameter values inside the domain ``[knots[p], knots[n_ctrl]]`` (values outside by less
        than 1e-12 of the domain length are clamped; further out raises ``ValueError``).
    derivative:
        Order ``k >= 0`` of the derivative with respect to ``u``; ``k > p`` gives zeros.

    Returns
    -------
    numpy.ndarray
        ``(len(u), n_ctrl)``; row ``j`` holds ``N^{(k)}_{i,p}(u_j)`` for every ``i``.
    """
    t = np.asarray(knots, dtype=float)
    span, vals = local_basis(t, degree, u, derivative)
    n_ctrl = len(t) - degree - 1
    out = np.zeros((len(span), n_ctrl))
    cols = span[:, None] - degree + np.arange(degree + 1)
    out[np.arange(len(span))[:, None], cols] = vals
    return out


def bending_energy_matrix(knots: np.ndarray, degree: int, order: int = 2) -> np.ndarray:
    """Gram matrix ``Q`` with ``a^T Q a = integral (sum_i a_i N^{(order)}_{i,p}(u))^2 du``.

    Exact: Gauss–Legendre quadrature with ``degree`` nodes on every non-empty knot span (the
    integrand is a polynomial of degree ``2 (p - order)`` there). ``order`` is capped at ``p``.
    """
    t = np.asarray(knots, dtype=float)
    order = min(order, degree)
    nodes, weights = np.polynomial.legendre.leggauss(max(degree, 1))
    lo, hi = t[:-1], t[1:]
    n_ctrl = len(t) - degree - 1
    keep = (hi > lo) & (np.arange(len(lo)) >= degree) & (np.arange(len(lo)) < n_ctrl)
    lo, hi = lo[keep], hi[keep]
    u = (0.5 * (hi - lo)[:, None] * (nodes[None, :] + 1.0) + lo[:, None]).ravel()
    w = (0.5 * (hi - lo)[:, None] * weights[None, :]).ravel()
    b = basis_matrix(t, degree, u, order)
    return b.T @ (b * w[:, None])


@dataclass(frozen=True)
class BSplineCurve:
    """A B-spline curve ``C(u) = sum_i N_{i,p}(u) P_i`` (eq. 14 with ``lambda_i = N_{i,p}``).

    Parameters
    ----------
    degree:
        Polynomial degree ``p`` (3 = cubic, the paper's choice).
    knots:
        Knot vector, ``n_ctrl + degree + 1`` values, validated on construction.
    control_points:
        ``(n_ctrl, dim)`` control points (a 1-D array is taken as ``dim = 1``); for the planner's
        flat outputs the columns are x, y, z (NED, m), yaw (rad), arm angle (rad).

    Notes
    -----
    Frame-free: a :class:`BSplineCurve` maps a parameter ``u`` (dimensionless, the curve's
    :attr:`~BSplineCurve.domain`, usually [0, 1]) to points of any dimension. The planner uses it for
    the flat outputs ``(x, y, z, yaw, arm_angle)`` of equation 14 in PX4 local NED (metres, rad).
    """

    degree: int
    knots: np.ndarray
    control_points: np.ndarray

    def __post_init__(self) -> None:
        cp = np.asarray(self.control_points, dtype=float)
        if cp.ndim == 1:
            cp = cp[:, None]
        if cp.ndim != 2 or cp.shape[0] == 0:
            raise InputError("control_points must be an (n, dim) array with n >= 1")
        if not np.all(np.isfinite(cp)):
            raise InputError("control_points must be finite")
        if not isinstance(self.degree, int | np.integer) or self.degree < 0:
            raise InputError(f"degree must be a non-negative integer, got {self.degree!r}")
        knots = validate_knots(self.knots, int(self.degree), cp.shape[0])
        object.__setattr__(self, "degree", int(self.degree))
        object.__setattr__(self, "control_points", cp)
        object.__setattr__(self, "knots", knots)

    @classmethod
    def clamped(
        cls, degree: int, control_points: np.ndarray, domain: tuple[float, float] = (0.0, 1.0)
    ) -> BSplineCurve:
        """Curve on an open-uniform clamped knot vector (passes through the end control points)."""
        cp = np.asarray(control_points, dtype=float)
        return cls(degree, clamped_uniform_knots(len(cp), degree, domain), cp)

    @property
    def n_ctrl(self) -> int:
        """Number of control points."""
        return int(self.control_points.shape[0])

    @property
    def dim(self) -> int:
        """Dimension of the points."""
        return int(self.control_points.shape[1])

    @property
    def domain(self) -> tuple[float, float]:
        """``(u0, u1) = (knots[p], knots[n_ctrl])``."""
        return float(self.knots[self.degree]), float(self.knots[self.n_ctrl])

    @property
    def is_clamped(self) -> bool:
        """True when both end knots have multiplicity ``degree + 1``."""
        p = self.degree
        return bool(
            np.all(self.knots[: p + 1] == self.knots[0])
            and np.all(self.knots[-p - 1 :] == self.knots[-1])
        )

    def basis_matrix(
        self, u: np.ndarray | Sequence[float] | float, derivative: int = 0
    ) -> np.ndarray:
        """``(len(u), n_ctrl)`` basis (derivative) matrix, see :func:`basis_matrix`."""
        return basis_matrix(self.knots, self.degree, u, derivative)

    def evaluate(self, u: np.ndarray | Sequence[float] | float, derivative: int = 0) -> np.ndarray:
        """Points (or ``derivative``-th derivatives w.r.t. ``u``) at ``u``: ``(len(u), dim)``."""
        span, vals = local_basis(self.knots, self.degree, u, derivative)
        idx = span[:, None] - self.degree + np.arange(self.degree + 1)
        return np.einsum("mj,mjd->md", vals, self.control_points[idx])

    def derivative_curve(self, order: int = 1) -> BSplineCurve:
        """The derivative as a B-spline of degree ``p - order`` on the knots trimmed at both ends.

        Control points ``Q_i = p (P_{i+1} - P_i) / (u_{i+p+1} - u_{i+1})`` applied ``order`` times.
        By the convex-hull property the derivative lies inside the hull of these ``Q_i``, which is
        what certification bounds. ``order > degree`` gives a zero degree-0 curve.
        """
        if order < 0:
            raise ValueError(f"derivative order must be >= 0, got {order}")
        curve = self
        for _ in range(order):
            p = curve.degree
            if p == 0:
                zero = np.zeros((1, curve.dim))
                u0, u1 = curve.domain
                return BSplineCurve(0, np.array([u0, u1]), zero)
            t = curve.knots
            den = t[p + 1 : p + curve.n_ctrl] - t[1 : curve.n_ctrl]
            q = p * np.diff(curve.control_points, axis=0) * _safe_inverse(den)[:, None]
            curve = BSplineCurve(p - 1, t[1:-1], q)
        return curve

    def to_dict(self) -> dict:
        """JSON-ready ``{"degree", "knots", "control_points"}`` (for PLAN.json's ``spline``)."""
        return {
            "degree": self.degree,
            "knots": self.knots.tolist(),
            "control_points": self.control_points.tolist(),
        }
