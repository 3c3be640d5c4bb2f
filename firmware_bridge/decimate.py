"""Waypoint decimation of a dense 3-D path with a bound on cross-track deviation.
Frame: whatever the points are in (the exporter uses local NED, metres).
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np


def point_segment_distance_m(points: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Distance (m) of each of ``points`` (N, 3) to the segment ``start``-``end`` (3,)."""
    seg = end - start
    seg_len_sq = float(seg @ seg)
    rel = points - start
    if seg_len_sq == 0.0:
        return np.linalg.norm(rel, axis=1)
    frac = np.clip(rel @ seg / seg_len_sq, 0.0, 1.0)
    return np.linalg.norm(rel - frac[:, None] * seg, axis=1)


def rdp_indices(points: np.ndarray, tolerance_m: float, keep: Iterable[int] = ()) -> np.ndarray:
    """Indices of the samples Ramer-Douglas-Peucker keeps.

    Parameters
    ----------
    points:
        (N, 3) dense path, metres.
    tolerance_m:
        Largest allowed distance of a dropped sample to its segment, metres (>= 0).
    keep:
        Indices that must survive (first and last always do).

    Returns
    -------
    numpy.ndarray
        Sorted unique int indices, starting with 0 and ending with N - 1.

    Notes
    -----
    Frame: whatever the points are in (the exporter uses local NED, metres). The bound is on the
    distance from every dense sample to the polyline through the kept samples, measured to the
    *segment* between the two kept samples that bracket it (not to the infinite line), which is what a
    vehicle flying straight legs between waypoints deviates by.

    Algorithm: Ramer-Douglas-Peucker in 3-D (iterative, no recursion limit), run separately on the
    pieces between indices that must be kept (start, end, grip point, gripper changes). RDP keeps a
    sample whenever some sample of its span lies farther than ``tolerance_m`` from the span's chord, so
    after it every dense sample is within ``tolerance_m`` of its segment; :func:`max_deviation_m`
    measures the bound actually achieved.
    """
    pts = np.asarray(points, dtype=float)
    n = len(pts)
    if n == 0:
        return np.zeros(0, dtype=int)
    forced = sorted({0, n - 1, *(int(i) for i in keep if 0 <= int(i) < n)})
    kept = np.zeros(n, dtype=bool)
    kept[forced] = True
    stack = list(zip(forced[:-1], forced[1:], strict=True))
    while stack:
        lo, hi = stack.pop()
        if hi - lo < 2:
            continue
        dist = point_segment_distance_m(pts[lo + 1 : hi], pts[lo], pts[hi])
        worst = int(np.argmax(dist))
        if dist[worst] > tolerance_m:
            mid = lo + 1 + worst
            kept[mid] = True
            stack.append((lo, mid))
            stack.append((mid, hi))
    return np.flatnonzero(kept)


def max_deviation_m(points: np.ndarray, kept: np.ndarray, vertices: np.ndarray | None = None) -> float:
    """Measured bound: largest distance of a dense sample to its segment of the polyline.

    Parameters
    ----------
    points:
        (N, 3) dense path.
    kept:
        Sorted indices of the polyline's vertices in ``points`` (from :func:`rdp_indices`).
    vertices:
        Optional (len(kept), 3) vertex positions to measure against instead of ``points[kept]``
        (e.g. the waypoints after rounding to 1e-7 deg and back), so the figure includes that
        quantisation too.
    """
    pts = np.asarray(points, dtype=float)
    kept = np.asarray(kept, dtype=int)
    verts = pts[kept] if vertices is None else np.asarray(vertices, dtype=float)
    worst = 0.0
    for k in range(len(kept) - 1):
        lo, hi = kept[k], kept[k + 1]
        span = pts[lo : hi + 1]
        worst = max(worst, float(np.max(point_segment_distance_m(span, verts[k], verts[k + 1]))))
    if len(kept) == 1:
        worst = float(np.max(np.linalg.norm(pts - verts[0], axis=1)))
    return worst
