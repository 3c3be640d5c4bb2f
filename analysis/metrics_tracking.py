"""Tracking error of a flight against its plan (PLAN.json): time-aligned, or by geometry only.
Frames: PX4 local NED, metres; log time s since boot, plan ``t`` s from the manoeuvre start.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from .phases import (
    NAV_STATE_MISSION,
    NAV_STATE_OFFBOARD,
    Phase,
    armed_intervals,
    first_phase_start,
)


@dataclass
class ErrorStats:
    """RMS and max of an error series (m), and how many samples it covers."""

    rms_m: float
    max_m: float
    samples: int

    @classmethod
    def of(cls, error_m: np.ndarray) -> ErrorStats:
        """Stats of the finite values of ``error_m`` (NaN if there are none)."""
        e = np.asarray(error_m, dtype=float)
        e = e[np.isfinite(e)]
        if e.size == 0:
            return cls(float("nan"), float("nan"), 0)
        return cls(float(np.sqrt(np.mean(e * e))), float(np.max(e)), int(e.size))


@dataclass
class TrackingResult:
    """Tracking of the plan over the aligned window."""

    t0_s: float
    t0_reason: str
    window_s: tuple[float, float]
    t_s: np.ndarray  # log times in the window
    error_ned_m: np.ndarray  # (N, 3) flown - planned, NED
    cross_track_m: np.ndarray  # (N,)
    time_aligned: ErrorStats
    cross_track: ErrorStats
    per_axis_rms_m: tuple[float, float, float]
    per_phase: list[tuple[str, ErrorStats, ErrorStats]] = field(default_factory=list)
    alignment: str = "time"  # "time" (equal times) or "geometry" (path only, own timing)
    planned_duration_s: float | None = None
    flown_duration_s: float | None = None

    @property
    def time_stretch(self) -> float | None:
        """Flown duration / planned duration of the manoeuvre (geometry alignment), else None."""
        if not self.planned_duration_s or self.flown_duration_s is None:
            return None
        return self.flown_duration_s / self.planned_duration_s


def manoeuvre_start(phases: list[Phase], offset_s: float | None = None,
                    log_start_s: float = 0.0) -> tuple[float, str]:
    """Log time (s since boot) of plan t = 0, and how it was chosen.

    Order: the user's ``offset_s``; the first armed Offboard phase; the first armed Mission phase;
    the first arming; the log start.
    """
    if offset_s is not None:
        return float(offset_s), f"given offset {offset_s:g} s"
    for state, name in ((NAV_STATE_OFFBOARD, "Offboard"), (NAV_STATE_MISSION, "Mission")):
        t = first_phase_start(phases, state)
        if t is not None:
            return t, f"start of {name} (vehicle_status.nav_state)"
    armed = armed_intervals(phases)
    if armed:
        return armed[0][0], "arming (no Offboard or Mission phase)"
    return float(log_start_s), "log start (no vehicle_status phases)"


def interpolate_plan(plan_t_s: np.ndarray, plan_xyz: np.ndarray, t_rel_s: np.ndarray) -> np.ndarray:
    """Plan positions (N, 3) at times ``t_rel_s`` from manoeuvre start (linear, NaN outside)."""
    out = np.empty((len(t_rel_s), plan_xyz.shape[1]))
    for k in range(plan_xyz.shape[1]):
        out[:, k] = np.interp(t_rel_s, plan_t_s, plan_xyz[:, k], left=np.nan, right=np.nan)
    return out


def project_on_polyline(points: np.ndarray, path: np.ndarray, chunk: int = 2048
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest point of the polyline ``path`` (M, 3) to each of ``points`` (N, 3).

    Exact point-to-segment distance, vectorised over segments, in chunks of points to bound memory.

    Returns
    -------
    distance_m, closest, along_m
        (N,) distances (m), (N, 3) nearest points on the path, (N,) their arc length from the
        path's first point (m).
    """
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    path = np.asarray(path, dtype=float).reshape(-1, 3)
    if len(path) == 1:
        return (np.linalg.norm(points - path[0], axis=1), np.repeat(path, len(points), axis=0),
                np.zeros(len(points)))
    a = path[:-1]
    ab = path[1:] - a
    seg_len = np.linalg.norm(ab, axis=1)
    seg_start = np.concatenate([[0.0], np.cumsum(seg_len)[:-1]])
    ab2 = np.einsum("ij,ij->i", ab, ab)
    ab2[ab2 == 0] = 1.0
    dist = np.empty(len(points))
    closest = np.empty((len(points), 3))
    along = np.empty(len(points))
    for s in range(0, len(points), chunk):
        p = points[s:s + chunk, None, :]
        u = np.clip(np.einsum("nmk,mk->nm", p - a[None], ab) / ab2[None], 0.0, 1.0)
        near = a[None] + u[..., None] * ab[None]
        d2 = np.sum((p - near) ** 2, axis=2)
        k = np.argmin(d2, axis=1)
        rows = np.arange(len(k))
        dist[s:s + chunk] = np.sqrt(d2[rows, k])
        closest[s:s + chunk] = near[rows, k]
        along[s:s + chunk] = seg_start[k] + u[rows, k] * seg_len[k]
    return dist, closest, along


def cross_track_distance(points: np.ndarray, path: np.ndarray, chunk: int = 2048) -> np.ndarray:
    """Distance (m) from each of ``points`` (N, 3) to the polyline ``path`` (M, 3)."""
    return project_on_polyline(points, path, chunk)[0]


def arc_length(path: np.ndarray) -> np.ndarray:
    """(M,) cumulative arc length (m) along a (M, 3) polyline, 0 at its first point."""
    steps = np.linalg.norm(np.diff(np.asarray(path, dtype=float), axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def track_geometry(position: pd.DataFrame, plan_t_s: np.ndarray, plan_xyz: np.ndarray,
                   window_s: tuple[float, float], reason: str = "",
                   phases: list[Phase] | None = None) -> TrackingResult | None:
    """Compare the flown path over the manoeuvre ``window_s`` with the planned path, by geometry.

    Cross-track error of every flown sample in the window (distance to the planned polyline,
    NED m) and the time stretch: flown duration / planned duration. No time-aligned error (the
    flight kept its own timing); ``error_ned_m`` is flown minus the nearest planned point.
    """
    t = position.index.to_numpy(dtype=float)
    inside = (t >= window_s[0]) & (t <= window_s[1])
    if not np.any(inside):
        return None
    t_in = t[inside]
    flown = position[["x", "y", "z"]].to_numpy(dtype=float)[inside]
    xte, nearest, _ = project_on_polyline(flown, plan_xyz)
    err = flown - nearest
    per_axis = tuple(float(np.sqrt(np.nanmean(err[:, k] ** 2))) for k in range(3))
    nan = ErrorStats(float("nan"), float("nan"), 0)
    per_phase = []
    for p in phases or []:
        sel = (t_in >= p.start_s) & (t_in < p.end_s)
        if np.any(sel):
            per_phase.append((p.name, nan, ErrorStats.of(xte[sel])))
    planned = float(plan_t_s[-1] - plan_t_s[0])
    flown_s = float(window_s[1] - window_s[0])
    return TrackingResult(window_s[0], reason, window_s, t_in, err, xte, nan, ErrorStats.of(xte),
                          per_axis, per_phase, alignment="geometry",  # type: ignore[arg-type]
                          planned_duration_s=planned, flown_duration_s=flown_s)


def track_plan(position: pd.DataFrame, plan_t_s: np.ndarray, plan_xyz: np.ndarray, t0_s: float,
               t0_reason: str = "", phases: list[Phase] | None = None) -> TrackingResult | None:
    """Compare flown positions with the plan over [t0, t0 + plan duration].

    Parameters
    ----------
    position:
        Flown positions, columns ``x y z`` (NED m), index s since boot.
    plan_t_s, plan_xyz:
        Plan times (s from manoeuvre start) and (M, 3) NED positions.
    t0_s:
        Log time of plan t = 0 (:func:`manoeuvre_start`).
    phases:
        Flight phases, for the per-phase breakdown.

    Returns
    -------
    TrackingResult or None
        None when no flown sample falls into the plan's window.

    Notes
    -----
    Frames: PX4 local NED, metres. The plan's ``t`` is seconds from the start of the manoeuvre; the log
    is in seconds since boot. :func:`manoeuvre_start` finds the log time of plan ``t = 0``; the plan
    is then compared over the window [t0, t0 + plan duration].

    Two errors (the paper's Fig. 19 compares the planned and flown paths; it gives no formula):

    - time-aligned error ``|p_flown(t) - p_plan(t - t0)|``, the plan linearly interpolated at the log
      times — what the controller was asked to do at that instant;
    - cross-track error: the distance from each flown point to the nearest point of the planned
      polyline, independent of timing (a late but on-path flight scores well).

    A mission flight keeps PX4's own timing: :func:`track_geometry` gives only the cross-track error
    over the manoeuvre found in the log (:mod:`flatuav.analysis.manoeuvre`) and the time stretch.
    """
    t = position.index.to_numpy(dtype=float)
    window = (t0_s + float(plan_t_s[0]), t0_s + float(plan_t_s[-1]))
    inside = (t >= window[0]) & (t <= window[1])
    if not np.any(inside):
        return None
    t_in = t[inside]
    flown = position[["x", "y", "z"]].to_numpy(dtype=float)[inside]
    planned = interpolate_plan(plan_t_s, plan_xyz, t_in - t0_s)
    err = flown - planned
    dist = np.linalg.norm(err, axis=1)
    xte = cross_track_distance(flown, plan_xyz)
    per_axis = tuple(float(np.sqrt(np.nanmean(err[:, k] ** 2))) for k in range(3))
    per_phase = []
    for p in phases or []:
        sel = (t_in >= p.start_s) & (t_in < p.end_s)
        if np.any(sel):
            per_phase.append((p.name, ErrorStats.of(dist[sel]), ErrorStats.of(xte[sel])))
    return TrackingResult(t0_s, t0_reason, window, t_in, err, xte, ErrorStats.of(dist),
                          ErrorStats.of(xte), per_axis, per_phase)  # type: ignore[arg-type]
