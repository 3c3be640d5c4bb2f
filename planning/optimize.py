"""Mode (b): the path as a small nonlinear program (equation 18) solved with scipy SLSQP.
Frame: PX4 local NED, metres; the curve parameter ``u`` runs over [0, 1].
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize
from threadpoolctl import ThreadpoolController

from flatuav.errors import InputError

from .bspline import (
    BSplineCurve,
    basis_matrix,
    bending_energy_matrix,
    clamped_uniform_knots,
)
from .endpoint import rest_conditions, solve_endpoints
from .paper_path import closest_parameter, curve_from_polygon
from .spec import Obstacle, TaskSpec, n_control_points

DENSE_SAMPLES = 4001
MAX_ROUNDS = 4
#: The NLP aims inside each target's tolerance (the grip point's planning tolerance, a waypoint's
#: tolerance) by this factor, so round-off never breaks it.
TOLERANCE_SAFETY = 0.9
#: The NLP keeps this much more than the required clearance (and floor height), m: between
#: collocation points a path pulled tight around an obstacle sags inwards by ~h^2 / (8 R).
CLEARANCE_SAFETY_M = 0.02


@dataclass(frozen=True)
class OptimizeResult:
    """Outcome of :func:`optimize_path`.

    Attributes
    ----------
    curve:
        Position B-spline (NED, m, 3 columns) over u in [0, 1].
    u_grip:
        Parameter of the point closest to the grip point.
    grip_distance_m:
        Closest distance from the curve to the grip point, m.
    u_waypoints, waypoint_distances_m:
        The same for each waypoint.
    length_m:
        Path length (dense polyline), m.
    min_obstacle_gap_m:
        Smallest (distance to an obstacle surface - required clearance) on the dense grid, m;
        ``None`` without obstacles. Positive means eq. 18 holds.
    iterations, rounds, solve_time_s:
        SLSQP iterations (all rounds), NLP rounds, wall time of the solve.
    """

    curve: BSplineCurve
    u_grip: float
    grip_distance_m: float
    u_waypoints: tuple[float, ...]
    waypoint_distances_m: tuple[float, ...]
    length_m: float
    min_obstacle_gap_m: float | None
    iterations: int
    rounds: int
    solve_time_s: float


@functools.cache
def _blas_controller() -> ThreadpoolController:
    return ThreadpoolController()


def single_blas_thread():
    """Context manager running BLAS/LAPACK single-threaded (the NLP's matrices are tiny; on a
    loaded machine OpenBLAS threads made SLSQP several times slower)."""
    return _blas_controller().limit(limits=1)


def _obstacle_distance_and_gradient(
    obs: Obstacle, pts: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Distance to the surface (negative inside) and its gradient w.r.t. the points, ``(m, 3)``."""
    if obs.kind == "sphere":
        diff = pts - np.asarray(obs.center_ned_m)
        norm = np.maximum(np.linalg.norm(diff, axis=1), 1e-12)
        return norm - obs.radius_m, diff / norm[:, None]
    dxy = pts[:, :2] - np.asarray(obs.center_ned_m)
    rho = np.maximum(np.linalg.norm(dxy, axis=1), 1e-12)
    dr = rho - obs.radius_m
    above, below = obs.z_min_m - pts[:, 2], pts[:, 2] - obs.z_max_m
    dz = np.maximum(above, below)
    sz = np.where(above >= below, -1.0, 1.0)  # d(dz)/dz
    grad_r = np.column_stack([dxy / rho[:, None], np.zeros(len(pts))])
    grad_z = np.column_stack([np.zeros((len(pts), 2)), sz])
    pr, pz = np.maximum(dr, 0.0), np.maximum(dz, 0.0)
    outside = (dr > 0) | (dz > 0)
    out_dist = np.hypot(pr, pz)
    safe = np.maximum(out_dist, 1e-12)
    grad_out = (pr / safe)[:, None] * grad_r + (pz / safe)[:, None] * grad_z
    grad_in = np.where((dr >= dz)[:, None], grad_r, grad_z)
    dist = np.where(outside, out_dist, np.maximum(dr, dz))
    grad = np.where(outside[:, None], grad_out, grad_in)
    return dist, grad


def _push_out_of_obstacles(cps: np.ndarray, spec: TaskSpec, clearance_m: float) -> np.ndarray:
    """Move interior control points of the initial guess out of every obstacle's clearance zone,
    sideways to the start-end chord. A guess straight through an obstacle's centre is a saddle
    of the NLP (the clearance gradient points along the path), so the solver needs a side."""
    out = np.array(cps, dtype=float)
    chord = np.subtract(spec.end_ned_m, spec.start_ned_m)
    for obs in spec.obstacles:
        # spheres: work in 3-D; vertical cylinders: in the horizontal plane (z is kept)
        dims = 3 if obs.kind == "sphere" else 2
        along = chord[:dims] / max(float(np.linalg.norm(chord[:dims])), 1e-12)
        side = np.cross(chord, [0.0, 0.0, 1.0])[:dims]
        if np.linalg.norm(side) < 1e-9:  # vertical chord
            side = np.array([0.0, 1.0, 0.0])[:dims]
        side = side / np.linalg.norm(side)
        centre = np.asarray(obs.center_ned_m, dtype=float)[:dims]
        need = obs.radius_m + clearance_m + CLEARANCE_SAFETY_M
        for i in range(1, len(out) - 1):
            if obs.distance_m(out[i])[0] > clearance_m + CLEARANCE_SAFETY_M:
                continue
            d = out[i, :dims] - centre
            perp = d - (d @ along) * along
            norm = float(np.linalg.norm(perp))
            direction = perp / norm if norm > 1e-6 else side
            out[i, :dims] = centre + (d @ along) * along + direction * need
    return out


def _initial_polygon(spec: TaskSpec) -> np.ndarray:
    if spec.path.control_points_ned_m:
        return spec.control_polygon_ned_m()
    return np.array([spec.start_ned_m, spec.grip_ned_m, spec.end_ned_m])


@dataclass(frozen=True)
class PathNLP:
    """The path NLP of a task: decision vector ``x = (z, u_targets)`` and its functions.

    Attributes
    ----------
    knots, degree:
        The basis of the position curve.
    x0:
        Initial decision vector (free coefficients ``z`` flattened, then one parameter per target).
    n_coefficients:
        Length of the ``z`` part of ``x``.
    targets:
        ``(point, tolerance, field name)`` for the grip point and each waypoint.
    control_points:
        ``x -> (n_ctrl, 3)`` control points (NED, m), meeting the Lambda conditions for every x.
    objective:
        ``x -> (value, gradient)``: length + smoothing x bending energy.
    target_constraints:
        ``x -> (values, jacobian)``, each value ``1 - |C(u_w) - w|^2 / (0.9 tol)^2 >= 0``.
    path_constraints:
        ``(u_points, x) -> scipy constraint dict`` for clearance and floor at the points of
        ``u_points`` near their bound at ``x`` (or ``None``).
    bounds:
        SLSQP bounds of ``x``.
    """

    knots: np.ndarray
    degree: int
    x0: np.ndarray
    n_coefficients: int
    targets: list
    control_points: Callable[[np.ndarray], np.ndarray]
    objective: Callable[[np.ndarray], tuple[float, np.ndarray]]
    target_constraints: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
    path_constraints: Callable[[np.ndarray, np.ndarray], dict | None]
    bounds: list
    initial_u: np.ndarray


def build_nlp(spec: TaskSpec, clearance_m: float) -> PathNLP:
    """Set up the path NLP of the task (see :func:`optimize_path`, Notes); :func:`optimize_path` solves it."""
    src = spec.source
    degree = spec.path.degree
    n_ctrl = n_control_points(spec)
    knots = (
        np.asarray(spec.path.knots, dtype=float)
        if spec.path.knots is not None
        else clamped_uniform_knots(n_ctrl, degree)
    )
    # Initial guess: the given control polygon (e.g. the paper's) refitted on our basis.
    poly = _initial_polygon(spec)
    guess = curve_from_polygon(poly, min(degree, len(poly) - 1))
    u_fit = np.linspace(0.0, 1.0, 200)
    p_fit, *_ = np.linalg.lstsq(
        basis_matrix(knots, degree, u_fit), guess.evaluate(u_fit), rcond=None
    )
    p_fit = _push_out_of_obstacles(p_fit, spec, clearance_m)
    sol = solve_endpoints(
        knots,
        degree,
        rest_conditions(spec.start_ned_m, spec.end_ned_m, max_order=spec.path.rest_derivatives),
        reference=p_fit,
        source=f"{src}: [path]",
    )
    nz = sol.n_free * 3
    null = sol.null_space
    # the grip point within its planning tolerance (the task's tolerance is left for tracking)
    targets = [(spec.grip_ned_m, spec.planning_tolerance_m, "[task].grip")]
    targets += [
        (w.position_ned_m, w.tolerance_m, f"[waypoints[{i}]] {w.name!r}")
        for i, w in enumerate(spec.waypoints)
    ]
    guess_curve = BSplineCurve(degree, knots, sol.particular)
    u_targets0 = [closest_parameter(guess_curve, np.asarray(p))[0] for p, _, _ in targets]
    x0 = np.concatenate([np.zeros(nz), np.clip(u_targets0, 0.02, 0.98)])

    m = spec.path.collocation_points
    u_col = np.linspace(0.0, 1.0, m)
    b_col = basis_matrix(knots, degree, u_col)
    db = np.diff(b_col, axis=0)
    db_n = db @ null
    db_p = db @ sol.particular
    q = bending_energy_matrix(knots, degree)
    p0 = sol.particular
    length0 = float(np.sum(np.linalg.norm(db_p, axis=1)))
    energy0 = float(np.sum(p0 * (q @ p0)))
    # (floor: a straight initial guess has no bending energy to scale by)
    reg = spec.path.smoothing * length0 / max(energy0, 1e-3 * length0**2, 1e-9)

    def control_points(x: np.ndarray) -> np.ndarray:
        return sol.particular + null @ x[:nz].reshape(sol.n_free, 3)

    def objective(x: np.ndarray) -> tuple[float, np.ndarray]:
        cp = control_points(x)
        chords = db_p + db_n @ x[:nz].reshape(sol.n_free, 3)
        lengths = np.maximum(np.linalg.norm(chords, axis=1), 1e-12)
        unit = chords / lengths[:, None]
        value = float(lengths.sum()) + reg * float(np.sum(cp * (q @ cp)))
        grad_cp = 2.0 * reg * (q @ cp)
        grad = np.zeros_like(x)
        grad[:nz] = (db_n.T @ unit + null.T @ grad_cp).ravel()
        return value, grad

    target_points = np.array([p for p, _, _ in targets], dtype=float)
    target_tol2 = np.array([(TOLERANCE_SAFETY * tol) ** 2 for _, tol, _ in targets])
    rows = np.arange(len(targets))
    cache: dict[str, tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]] = {}

    def target_constraints(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # SLSQP asks for the values and the jacobian at the same x one after the other
        hit = cache.get("targets")
        if hit is not None and np.array_equal(hit[0], x):
            return hit[1]
        cp = control_points(x)
        u = x[nz:]
        b0 = basis_matrix(knots, degree, u)
        b1 = basis_matrix(knots, degree, u, 1)
        diff = b0 @ cp - target_points  # (n_targets, 3)
        vals = 1.0 - np.sum(diff * diff, axis=1) / target_tol2
        jac = np.zeros((len(targets), len(x)))
        jac[:, :nz] = (
            -2.0 / target_tol2[:, None, None] * np.einsum("kf,kd->kfd", b0 @ null, diff)
        ).reshape(len(targets), -1)
        jac[rows, nz + rows] = -2.0 / target_tol2 * np.sum(diff * (b1 @ cp), axis=1)
        cache["targets"] = (x.copy(), (vals, jac))
        return vals, jac

    chord = float(
        np.linalg.norm(np.subtract(spec.grip_ned_m, spec.start_ned_m))
        + np.linalg.norm(np.subtract(spec.end_ned_m, spec.grip_ned_m))
    )
    band = max(1.0, 0.15 * chord)  # only points this close to a bound enter the NLP

    def build_path_constraints(u_all: np.ndarray, x: np.ndarray):
        """Clearance / floor rows at the points of ``u_all`` within ``band`` of their bound at
        ``x`` (the dense check after the solve catches any point that moved in from further)."""
        b_all = basis_matrix(knots, degree, u_all)
        pts0 = b_all @ control_points(x)
        blocks = []  # (obstacle or None for the floor, basis rows)
        for o in spec.obstacles:
            keep = o.distance_m(pts0) - clearance_m < band
            if np.any(keep):
                blocks.append((o, b_all[keep]))
        if spec.min_height_m is not None:
            keep = -pts0[:, 2] - spec.min_height_m < band
            if np.any(keep):
                blocks.append((None, b_all[keep]))
        if not blocks:
            return None
        blocks_n = [(o, b, b @ null) for o, b in blocks]

        def fun(x: np.ndarray) -> np.ndarray:
            cp = control_points(x)
            out = []
            for o, b, _ in blocks_n:
                pts = b @ cp
                if o is None:
                    out.append(-pts[:, 2] - spec.min_height_m - CLEARANCE_SAFETY_M)
                else:
                    dist = _obstacle_distance_and_gradient(o, pts)[0]
                    out.append(dist - clearance_m - CLEARANCE_SAFETY_M)
            return np.concatenate(out)

        def jac(x: np.ndarray) -> np.ndarray:
            cp = control_points(x)
            rows = []
            for o, b, bn in blocks_n:
                if o is None:
                    g = np.zeros((len(b), sol.n_free, 3))
                    g[:, :, 2] = -bn
                    rows.append(g.reshape(len(b), -1))
                else:
                    grad = _obstacle_distance_and_gradient(o, b @ cp)[1]
                    rows.append(np.einsum("kf,kd->kfd", bn, grad).reshape(len(b), -1))
            full = np.vstack(rows)
            return np.hstack([full, np.zeros((full.shape[0], len(targets)))])

        return {"type": "ineq", "fun": fun, "jac": jac}

    return PathNLP(
        knots=knots,
        degree=degree,
        x0=x0,
        n_coefficients=nz,
        targets=targets,
        control_points=control_points,
        objective=objective,
        target_constraints=target_constraints,
        path_constraints=build_path_constraints,
        bounds=[(None, None)] * nz + [(0.01, 0.99)] * len(targets),
        initial_u=np.linspace(0.0, 1.0, 2 * m) if spec.obstacles else u_col,
    )


def optimize_path(spec: TaskSpec, clearance_m: float) -> OptimizeResult:
    """Solve the path NLP of the task (mode 'optimize').

    Parameters
    ----------
    spec:
        The task (start, grip, end, waypoints, obstacles, ``[path]`` settings), NED metres.
    clearance_m:
        Eq. 18 clearance (arm length + margin), m.

    Raises
    ------
    flatuav.errors.InputError
        The requirements cannot all hold (the message names the violated one and by how much).

    Notes
    -----
    Frame: PX4 local NED, metres; the curve parameter ``u`` runs over [0, 1].

    Decision variables: the free coefficients ``z`` of the control points left by the endpoint
    conditions (``P = P_p + N z``, Lambda of eqs. 15–17: position and rest at both ends), plus one curve
    parameter per point that must be passed (the grip point and every waypoint).

    Objective (eq. 18's penalty): the path length, summed over chords of a collocation grid, plus
    ``smoothing`` times ``integral |C''(u)|^2 du`` scaled so that, at the initial guess, it equals
    the length. The second term keeps the parametrisation regular (the length alone does not change
    when control points slide along the path) and rounds the turn at the grip point, which the
    time-optimal timing rewards: on the paper's task smoothing 0.01 / 0.1 / 1 / 10 gives paths of
    23.54 / 23.55 / 23.86 / 24.21 m flown in 7.45 / 7.39 / 7.13 / 7.03 s (default 1). Constraints, all with analytic gradients:

    * pass the grip point within its planning tolerance (``[task].grip_planning_tolerance_m``,
      by default a tenth of ``grip_tolerance_m`` and at most 5 mm, so the task's tolerance is left
      for tracking) and every waypoint within its own tolerance: ``|C(u_w) - w| <= tol``;
    * eq. 18 clearance on the collocation grid: distance from the vehicle centre to every obstacle's
      surface ``> arm length + margin`` — the paper writes ``d_i < sqrt(...) + L``; we read it as
      "distance to the obstacle exceeds its size plus the arm length" and add a user margin;
    * optionally a floor: height ``-z >= min_height_m``.

    The speed and acceleration bounds of eq. 18 are left to the timing (:mod:`flatuav.planning.timing`), which
    makes any geometric path respect them. After each solve the clearance is checked on a dense grid
    (4001 points); places where the curve dips between collocation points are added to the grid and
    the NLP re-solved (at most 4 rounds).
    """
    t_start = time.perf_counter()
    src = spec.source
    nlp = build_nlp(spec, clearance_m)
    knots, degree, targets = nlp.knots, nlp.degree, nlp.targets
    control_points, objective, target_constraints = (
        nlp.control_points,
        nlp.objective,
        nlp.target_constraints,
    )
    build_path_constraints = nlp.path_constraints
    path_u_sets = [nlp.initial_u]
    bounds = nlp.bounds
    x = nlp.x0
    iterations = 0
    rounds = 0
    dense_u = np.linspace(0.0, 1.0, DENSE_SAMPLES)
    b_dense = basis_matrix(knots, degree, dense_u)
    for rounds in range(1, MAX_ROUNDS + 1):
        constraints = [
            {
                "type": "ineq",
                "fun": lambda x: target_constraints(x)[0],
                "jac": lambda x: target_constraints(x)[1],
            }
        ]
        path_constraint = build_path_constraints(np.concatenate(path_u_sets), x)
        if path_constraint is not None:
            constraints.append(path_constraint)
        with single_blas_thread():  # tiny dense problems: BLAS threads only cost
            res = minimize(
                objective,
                x,
                jac=True,
                method="SLSQP",
                bounds=bounds,
                constraints=constraints,
                options={"maxiter": 150, "ftol": 1e-10},
            )
        iterations += int(res.nit)
        x = res.x
        pts = b_dense @ control_points(x)
        worst_u = _dense_violations(spec, pts, dense_u, clearance_m)
        if worst_u.size == 0 or rounds == MAX_ROUNDS or not res.success:
            break  # done, or the NLP itself failed: more collocation points will not help
        path_u_sets.append(worst_u)

    curve = BSplineCurve(degree, knots, control_points(x))
    pts = b_dense @ curve.control_points
    found = [closest_parameter(curve, np.asarray(p)) for p, _, _ in targets]
    for (point, tol, name), (_, dist) in zip(targets, found, strict=True):
        if dist > tol:
            raise InputError(
                f"{src}: {name} cannot be reached together with the other bounds: the best path "
                f"passes {dist:.3f} m from {list(point)}, tolerance {tol:g} m ({res.message})"
            )
    gap = None
    if spec.obstacles:
        gaps = [o.distance_m(pts) - clearance_m for o in spec.obstacles]
        gap = float(min(g.min() for g in gaps))
        if gap <= 0:
            k = int(np.argmin([g.min() for g in gaps]))
            raise InputError(
                f"{src}: [obstacles[{k}]] clearance (eq. 18, {clearance_m:.3g} m) cannot hold with "
                f"the grip point and waypoints: the best path comes {-gap:.3f} m too close"
            )
    if spec.min_height_m is not None and np.min(-pts[:, 2]) < spec.min_height_m - 1e-3:
        raise InputError(
            f"{src}: [task].min_height_m = {spec.min_height_m:g} cannot hold: the best path goes "
            f"down to height {np.min(-pts[:, 2]):.3f} m"
        )
    return OptimizeResult(
        curve=curve,
        u_grip=found[0][0],
        grip_distance_m=found[0][1],
        u_waypoints=tuple(f[0] for f in found[1:]),
        waypoint_distances_m=tuple(f[1] for f in found[1:]),
        length_m=float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1))),
        min_obstacle_gap_m=gap,
        iterations=iterations,
        rounds=rounds,
        solve_time_s=time.perf_counter() - t_start,
    )


def _dense_violations(
    spec: TaskSpec, pts: np.ndarray, dense_u: np.ndarray, clearance_m: float
) -> np.ndarray:
    """Parameters of local worst clearance violations on the dense grid (empty when all hold)."""
    bad: list[float] = []
    for obs in spec.obstacles:
        gap = obs.distance_m(pts) - clearance_m
        idx = np.flatnonzero(gap <= 1e-4)
        if idx.size:
            # one representative (the worst) per contiguous run
            runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
            bad += [float(dense_u[r[np.argmin(gap[r])]]) for r in runs]
    if spec.min_height_m is not None:
        idx = np.flatnonzero(-pts[:, 2] < spec.min_height_m - 1e-4)
        if idx.size:
            runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
            bad += [float(dense_u[r[np.argmax(pts[r, 2])]]) for r in runs]
    return np.array(sorted(bad))
