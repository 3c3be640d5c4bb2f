"""Tracking error of a flight against its plan (PLAN.json), time-aligned and along the path.

Frames: PX4 local NED, metres. The plan's ``t`` is seconds from the start of the manoeuvre; the log
is in seconds since boot. :func:`manoeuvre_start` finds the log time of plan ``t = 0``; the plan
is then compared over the window [t0, t0 + plan duration].

Two errors (the paper's Fig. 19 compares the planned and flown paths; it gives no formula):

- time-aligned error ``|p_flown(t) - p_plan(t - t0)|``, the plan linearly interpolated at the log
  times — what the controller was asked to do at that instant;
- cross-track error: the distance from each flown point to the nearest point of the planned
  polyline, independent of timing (a late but on-path flight scores well).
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


def cross_track_distance(points: np.ndarray, path: np.ndarray, chunk: int = 2048) -> np.ndarray:
    """Distance (m) from each of ``points`` (N, 3) to the polyline ``path`` (M, 3).

    Exact point-to-segment distance, vectorised over segments, in chunks of points to bound memory.
    """
    points = np.asarray(points, dtype=float)
    path = np.asarray(path, dtype=float)
    if len(path) == 1:
        return np.linalg.norm(points - path[0], axis=1)
    a = path[:-1]
    ab = path[1:] - a
    ab2 = np.einsum("ij,ij->i", ab, ab)
    ab2[ab2 == 0] = 1.0
    out = np.empty(len(points))
    for s in range(0, len(points), chunk):
        p = points[s:s + chunk, None, :]
        u = np.clip(np.einsum("nmk,mk->nm", p - a[None], ab) / ab2[None], 0.0, 1.0)
        closest = a[None] + u[..., None] * ab[None]
        out[s:s + chunk] = np.sqrt(np.min(np.sum((p - closest) ** 2, axis=2), axis=1))
    return out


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
