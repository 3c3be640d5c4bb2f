"""Mode (a): the paper's fixed control points (section 3.2) as a clamped cubic B-spline.
Frame: PX4 local NED metres; x north = the paper's x, y = 0, z = -height.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .bspline import BSplineCurve, clamped_uniform_knots

#: Section 3.2, in the paper's (x, height) plane, metres.
PAPER_START_XH = (0.0, 10.0)
PAPER_CONTROL_POINTS_XH = ((2.0, 5.3), (4.0, 2.0), (6.0, 0.6), (8.0, 0.6), (10.0, 2.0), (12.0, 5.3))
PAPER_END_XH = (14.0, 10.0)
PAPER_GRIP_XH = (7.0, 0.5)


def xh_to_ned(points_xh: np.ndarray) -> np.ndarray:
    """Paper (x, height) points to NED ``(n, 3)``: ``(x, 0, -height)``."""
    pts = np.atleast_2d(np.asarray(points_xh, dtype=float))
    return np.column_stack([pts[:, 0], np.zeros(len(pts)), -pts[:, 1]])


def paper_control_polygon_ned() -> np.ndarray:
    """``(8, 3)`` NED control polygon of section 3.2: start, six control points, end."""
    return xh_to_ned(np.array([PAPER_START_XH, *PAPER_CONTROL_POINTS_XH, PAPER_END_XH]))


def curve_from_polygon(
    polygon_ned_m: np.ndarray, degree: int = 3, knots: np.ndarray | None = None
) -> BSplineCurve:
    """Clamped B-spline on the given control polygon (open-uniform knots unless ``knots``)."""
    poly = np.asarray(polygon_ned_m, dtype=float)
    if knots is None:
        knots = clamped_uniform_knots(len(poly), degree)
    return BSplineCurve(degree, np.asarray(knots, dtype=float), poly)


def paper_curve() -> BSplineCurve:
    """The paper's clamped cubic through its fixed control points (NED, u in [0, 1]).

    Notes
    -----
    Frame: PX4 local NED metres. The paper draws the grasp in an x–height plane; here x north is the
    paper's x, y = 0 and z = -height.

    The paper lists start (0, 10), six control points (2, 5.3), (4, 2), (6, 0.6), (8, 0.6), (10, 2),
    (12, 5.3), end (14, 10) and the grip point (7, 0.5). It does not give the knot vector; we use the
    open-uniform clamped one (the curve starts and ends at the end points, as Figure 5(b) shows). That
    curve does not pass its own grip point: by symmetry its lowest point is at u = 0.5, x = 7, height
    0.6583 m, i.e. 0.158 m above (7, 0.5) — see :func:`grip_miss`.
    """
    return curve_from_polygon(paper_control_polygon_ned(), 3)


@dataclass(frozen=True)
class GripMiss:
    """Closest approach of a curve to a point.

    Attributes
    ----------
    u:
        Curve parameter of the closest point.
    distance_m:
        Euclidean distance, m.
    closest_ned_m:
        The closest curve point (NED, m).
    height_above_m:
        How far the closest point is above the target (``target_z - closest_z``; NED z is down).
    """

    u: float
    distance_m: float
    closest_ned_m: tuple[float, float, float]
    height_above_m: float


def closest_parameter(
    curve: BSplineCurve, point: np.ndarray, samples: int = 2001, columns: slice = slice(0, 3)
) -> tuple[float, float]:
    """Parameter and distance of the curve point closest to ``point`` (global: dense grid, then
    Newton steps on ``d/du |C(u) - p|^2 = 0`` kept inside the bracketing grid cell)."""
    target = np.asarray(point, dtype=float)
    u0, u1 = curve.domain
    grid = np.linspace(u0, u1, samples)
    pts = curve.evaluate(grid)[:, columns]
    dist = np.linalg.norm(pts - target, axis=1)
    k = int(np.argmin(dist))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, samples - 1)]
    u = grid[k]
    for _ in range(20):
        c = curve.evaluate([u])[0, columns] - target
        d1 = curve.evaluate([u], 1)[0, columns]
        d2 = curve.evaluate([u], 2)[0, columns]
        g = 2.0 * c @ d1
        h = 2.0 * (d1 @ d1 + c @ d2)
        if h <= 0:
            break
        step = g / h
        u_new = min(max(u - step, lo), hi)
        if abs(u_new - u) < 1e-15:
            break
        u = u_new
    best = float(np.linalg.norm(curve.evaluate([u])[0, columns] - target))
    if best > dist[k]:
        u, best = float(grid[k]), float(dist[k])
    return float(u), best


def grip_miss(curve: BSplineCurve, grip_ned_m: np.ndarray) -> GripMiss:
    """How far the curve's position columns (x, y, z) pass from the grip point."""
    u, dist = closest_parameter(curve, grip_ned_m)
    closest = curve.evaluate([u])[0, :3]
    return GripMiss(
        u=u,
        distance_m=dist,
        closest_ned_m=(float(closest[0]), float(closest[1]), float(closest[2])),
        height_above_m=float(grip_ned_m[2] - closest[2]),
    )
