"""Geofences and obstacles: read fences (QGC ``.plan`` geoFence, or a vehicle's fence items),
check a plan against them, and measure how close the flown legs pass the plan's obstacles.
Frames: zones in WGS-84 (degrees), checked in the plan's local NED about ``task.home``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flatuav.errors import InputError
from flatuav.geodesy import Home, geodetic_to_ned
from flatuav.validate import CEILINGS, check_ceiling

FENCE_POLYGON_INCLUSION = 5001
FENCE_POLYGON_EXCLUSION = 5002
FENCE_CIRCLE_INCLUSION = 5003
FENCE_CIRCLE_EXCLUSION = 5004


@dataclass
class Polygon:
    """A fence polygon: vertices as (lat_deg, lon_deg) pairs, inclusion or exclusion."""

    vertices_deg: list[tuple[float, float]]
    inclusion: bool = True


@dataclass
class Circle:
    """A fence circle: centre (lat_deg, lon_deg), radius m, inclusion or exclusion."""

    center_deg: tuple[float, float]
    radius_m: float
    inclusion: bool = True


@dataclass
class Fence:
    """A set of fence zones (empty = no fence)."""

    polygons: list[Polygon] = field(default_factory=list)
    circles: list[Circle] = field(default_factory=list)

    @property
    def empty(self) -> bool:
        """True when there is no zone."""
        return not self.polygons and not self.circles

    def to_qgc(self) -> dict[str, Any]:
        """The QGroundControl ``geoFence`` object (version 2)."""
        return {
            "version": 2,
            "polygons": [
                {"inclusion": p.inclusion, "polygon": [list(v) for v in p.vertices_deg], "version": 1}
                for p in self.polygons
            ],
            "circles": [
                {"circle": {"center": list(c.center_deg), "radius": c.radius_m}, "inclusion": c.inclusion, "version": 1}
                for c in self.circles
            ],
        }


def load_fence(path: str | Path) -> Fence:
    """Read the ``geoFence`` of a QGroundControl ``.plan`` (or a bare geoFence JSON object).

    Raises
    ------
    flatuav.errors.InputError
        Not JSON, no geoFence, a polygon with fewer than 3 vertices, a non-positive radius.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such fence file")
    try:
        doc = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: fence file is not JSON ({exc})") from None
    geo = doc.get("geoFence", doc) if isinstance(doc, dict) else None
    if not isinstance(geo, dict) or not ({"polygons", "circles"} & set(geo)):
        raise InputError(f"{path}: no geoFence object with polygons/circles")
    fence = Fence()
    try:
        for k, poly in enumerate(geo.get("polygons", [])):
            verts = [(float(a), float(b)) for a, b in poly["polygon"]]
            if len(verts) < 3:
                raise InputError(f"{path}: geoFence.polygons[{k}] needs >= 3 vertices, has {len(verts)}")
            fence.polygons.append(Polygon(verts, bool(poly.get("inclusion", True))))
        for k, circ in enumerate(geo.get("circles", [])):
            lat, lon = (float(v) for v in circ["circle"]["center"])
            radius = float(circ["circle"]["radius"])
            if not radius > 0:
                raise InputError(f"{path}: geoFence.circles[{k}].circle.radius must be > 0, got {radius}")
            fence.circles.append(Circle((lat, lon), radius, bool(circ.get("inclusion", True))))
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{path}: malformed geoFence ({type(exc).__name__}: {exc})") from None
    return fence


def fence_from_items(items: list[Any]) -> Fence:
    """Build a fence from MAVLink fence items (objects with command, param1, x, y in degE7).

    Notes
    -----
    MAVLink fence items: ``MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION`` (5001) /
    ``_EXCLUSION`` (5002) with param1 = vertex count, ``MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION`` (5003) /
    ``_EXCLUSION`` (5004) with param1 = radius m.
    """
    fence = Fence()
    i = 0
    while i < len(items):
        it = items[i]
        if it.command in (FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION):
            count = max(int(round(it.param1)), 1)
            verts = [(v.x / 1e7, v.y / 1e7) for v in items[i : i + count]]
            fence.polygons.append(Polygon(verts, it.command == FENCE_POLYGON_INCLUSION))
            i += count
            continue
        if it.command in (FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION):
            fence.circles.append(Circle((it.x / 1e7, it.y / 1e7), float(it.param1), it.command == FENCE_CIRCLE_INCLUSION))
        i += 1
    return fence


def _inside_polygon(points_ne: np.ndarray, poly_ne: np.ndarray) -> np.ndarray:
    """Even-odd rule, vectorised over points: (N, 2) north/east in the (M, 2) polygon."""
    n, e = points_ne[:, 0][:, None], points_ne[:, 1][:, None]
    a, b = poly_ne, np.roll(poly_ne, -1, axis=0)
    crosses = (a[:, 1] > e) != (b[:, 1] > e)
    with np.errstate(divide="ignore", invalid="ignore"):
        n_at = a[:, 0] + (e - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
    return np.count_nonzero(crosses & (n < n_at), axis=1) % 2 == 1


def fence_violation(
    t_s: np.ndarray, ned_m: np.ndarray, fence: Fence, home: Home, projection: str = "pymap3d"
) -> str | None:
    """First sample breaking the fence, as a message; None when the whole path respects it.

    Notes
    -----
    Frames: zones are stored in WGS-84 (degrees); the check converts them to the plan's local NED
    about ``task.home`` (same projection as the mission) and tests every dense sample in the
    north/east plane.

    Semantics follow PX4's geofence (``src/modules/navigator/geofence.cpp``): when any inclusion zone
    exists the vehicle must be inside at least one of them, and it must be outside every exclusion
    zone.
    """
    if fence.empty:
        return None
    ne = np.asarray(ned_m, dtype=float)[:, :2]
    bad = np.zeros(len(ne), dtype=bool)
    why = np.full(len(ne), "", dtype=object)
    inclusions = np.zeros(len(ne), dtype=bool)
    any_inclusion = False

    def to_ne(lat: list[float], lon: list[float]) -> np.ndarray:
        return geodetic_to_ned(np.asarray(lat), np.asarray(lon), np.full(len(lat), home.alt_m), home, projection)[:, :2]

    # (zone name, inclusion, samples inside): polygons first, then circles (the reported reason
    # is the first zone a sample breaks in this order)
    zones: list[tuple[str, bool, np.ndarray]] = []
    for k, poly in enumerate(fence.polygons):
        verts = to_ne([v[0] for v in poly.vertices_deg], [v[1] for v in poly.vertices_deg])
        zones.append((f"polygon {k}", poly.inclusion, _inside_polygon(ne, verts)))
    for k, circ in enumerate(fence.circles):
        centre = to_ne([circ.center_deg[0]], [circ.center_deg[1]])[0]
        zones.append((f"circle {k}", circ.inclusion, np.hypot(*(ne - centre).T) <= circ.radius_m))
    for name, inclusion, inside in zones:
        if inclusion:
            any_inclusion = True
            inclusions |= inside
        else:
            why[inside & ~bad] = f"inside exclusion {name}"
            bad |= inside
    if any_inclusion:
        outside = ~inclusions
        why[outside & ~bad] = "outside every inclusion zone"
        bad |= outside
    if not bad.any():
        return None
    i = int(np.flatnonzero(bad)[0])
    n, e, d = np.asarray(ned_m)[i]
    return f"plan leaves the geofence at t = {t_s[i]:.2f} s (NED {n:.2f}, {e:.2f}, {d:.2f} m): {why[i]}"


def obstacle_distance_m(points_ned_m: np.ndarray, obstacles: list[dict[str, Any]]) -> float:
    """Smallest distance (m, negative inside) from any point to the surface of any obstacle.

    Obstacles as in PLAN.json ``task.obstacles``: ``{"kind": "sphere", "center": [x, y, z],
    "radius_m"}`` or ``{"kind": "cylinder", "center": [x, y], "radius_m", "z_min", "z_max"}``
    (vertical, NED, z_min < z_max). ``inf`` without obstacles.
    """
    pts = np.atleast_2d(np.asarray(points_ned_m, dtype=float))
    best = math.inf
    for obs in obstacles or []:
        centre = np.asarray(obs.get("center", []), dtype=float)
        radius = float(obs.get("radius_m", 0.0))
        if obs.get("kind") == "sphere" and centre.size == 3:
            dist = np.linalg.norm(pts - centre, axis=1) - radius
        elif obs.get("kind") == "cylinder" and centre.size >= 2:
            horiz = np.hypot(pts[:, 0] - centre[0], pts[:, 1] - centre[1]) - radius
            z_min, z_max = float(obs.get("z_min", -math.inf)), float(obs.get("z_max", math.inf))
            dz = np.maximum(np.maximum(z_min - pts[:, 2], pts[:, 2] - z_max), 0.0)
            outside = np.hypot(np.maximum(horiz, 0.0), dz)
            dist = np.where((horiz < 0) & (dz == 0), horiz, outside)
        else:
            continue
        best = min(best, float(dist.min()))
    return best


def polyline_points(vertices_ned_m: np.ndarray, step_m: float = 0.02) -> np.ndarray:
    """Points every ``step_m`` along the straight legs between vertices (the flown legs)."""
    verts = np.asarray(vertices_ned_m, dtype=float)
    with np.errstate(all="ignore"):
        counts = np.ceil(np.linalg.norm(np.diff(verts, axis=0), axis=1) / step_m)
    check_ceiling(f"the path polyline (legs every {step_m:g} m)", float(np.sum(counts)) + 1.0,
                  CEILINGS.polyline_points, "points")
    out = [verts[:1]]
    for a, b, count in zip(verts[:-1], verts[1:], counts, strict=True):
        n = max(int(count), 1)
        out.append(a + (b - a) * (np.arange(1, n + 1) / n)[:, None])
    return np.concatenate(out)
