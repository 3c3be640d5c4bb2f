"""Everything a report states about one flight: summary, plan alignment, tracking, attitude and
velocity verdicts, with the notes on what could not be computed. Frames: local NED (see the
metric modules). The figures are made from the same :class:`Analysis` by :mod:`flatuav.analysis.report`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from flatuav.planning.plan_io import Plan

from .flight_data import FlightData
from .metrics_attitude import AttitudeResult, attitude_metrics
from .metrics_tracking import TrackingResult, manoeuvre_start, track_plan
from .metrics_velocity import (
    VelocityLimits,
    VelocityResult,
    velocity_limits,
    velocity_metrics,
)
from .phases import NAV_STATE_MISSION, NAV_STATE_OFFBOARD
from .plan_align import AlignedPlan, align_plan
from .summary import FlightSummary, in_air_intervals, summarise


@dataclass
class Analysis:
    """Results for one flight (attributes None where not computable; see ``notes``)."""

    flight: FlightData
    summary: FlightSummary
    plan: AlignedPlan | None
    window_s: tuple[float, float] | None
    window_reason: str
    limits: VelocityLimits
    tracking: TrackingResult | None = None
    attitude: AttitudeResult | None = None
    velocity: VelocityResult | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def verdicts(self):
        """All verdicts: attitude then velocity."""
        out = []
        if self.attitude is not None:
            out += self.attitude.verdicts
        if self.velocity is not None:
            out += self.velocity.verdicts
        return out


def grasp_window(fd: FlightData, plan: AlignedPlan | None) -> tuple[tuple[float, float] | None, str]:
    """The window the §5.2 checks cover: the plan's (if it overlaps the log), else the first
    armed Offboard phase, else the first Mission phase, else the time in the air."""
    if plan is not None:
        a, b = plan.window_s
        if b >= fd.start_s and a <= fd.end_s:
            return (max(a, fd.start_s), min(b, fd.end_s)), "plan window"
    for state, name in ((NAV_STATE_OFFBOARD, "Offboard phase"), (NAV_STATE_MISSION, "Mission phase")):
        for p in fd.phases:
            if p.nav_state == state and p.armed:
                return (p.start_s, p.end_s), name
    air, _ = in_air_intervals(fd)
    if air:
        return (air[0][0], air[-1][1]), "time in the air"
    if fd.end_s > fd.start_s:
        return (fd.start_s, fd.end_s), "whole log"
    return None, "no data"


def analyse(fd: FlightData, plan: Plan | None = None, offset_s: float | None = None,
            plan_name: str = "plan") -> Analysis:
    """Run every metric on ``fd`` (and ``plan``); never raises for missing data.

    Parameters
    ----------
    offset_s:
        Log time (s since boot) of plan t = 0; default: detected (:func:`manoeuvre_start`).
    """
    notes = list(fd.notes)
    aligned = None
    limits = velocity_limits()
    if plan is not None:
        limits = velocity_limits(plan.task.limits, plan.constraints)
        t0, reason = manoeuvre_start(fd.phases, offset_s, fd.start_s)
        aligned = align_plan(plan, t0, reason, fd.local_origin)
        if aligned is None:
            notes.append(f"{plan_name}: frame {plan.frame!r} is neither NED nor ENU; plan not "
                         "compared (tracking, plan overlays skipped)")
        else:
            notes += [f"{plan_name}: {n}" for n in aligned.notes]
            a, b = aligned.window_s
            if b < fd.start_s or a > fd.end_s:
                notes.append(f"{plan_name}: plan window {a:.1f}–{b:.1f} s (t0 from {reason}) does "
                             f"not overlap the flight ({fd.start_s:.1f}–{fd.end_s:.1f} s); "
                             "tracking not computed")
    window, window_reason = grasp_window(fd, aligned)
    result = Analysis(fd, summarise(fd), aligned, window, window_reason, limits, notes=notes)
    if aligned is not None and fd.position is not None:
        result.tracking = track_plan(fd.position, aligned.t_rel_s, aligned.position_ned_m,
                                     aligned.t0_s, aligned.t0_reason, fd.phases)
        if result.tracking is None and not any("does not overlap" in n for n in notes):
            notes.append(f"{plan_name}: no position sample inside the plan window; tracking not "
                         "computed")
    if window is not None and fd.attitude is not None:
        plan_rpy = None
        if aligned is not None and all(c in aligned.frame for c in ("roll", "pitch", "yaw")):
            plan_rpy = aligned.frame[["roll", "pitch", "yaw"]]
        result.attitude = attitude_metrics(fd.attitude, window, fd.attitude_sp, plan_rpy)
    if window is not None and fd.position is not None:
        result.velocity = velocity_metrics(fd.position, window, limits)
    return result


def _clean(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def summary_json(an: Analysis) -> dict[str, Any]:
    """SUMMARY.json document: header numbers, window, tracking stats, verdicts, notes."""
    doc: dict[str, Any] = {
        "format": "flatuav-report-summary", "version": 1, "log": an.flight.source,
        "summary": an.summary.to_json(),
        "phases": [{"name": p.name, "nav_state": p.nav_state, "armed": p.armed,
                    "start_s": p.start_s, "end_s": p.end_s} for p in an.flight.phases],
        "window_s": list(an.window_s) if an.window_s else None, "window_reason": an.window_reason,
        "tracking": None, "attitude": None, "velocity": None,
        "verdicts": [v.to_json() for v in an.verdicts], "notes": an.notes,
    }
    if an.plan is not None:
        doc["plan"] = {"t0_s": an.plan.t0_s, "t0_reason": an.plan.t0_reason,
                       "window_s": list(an.plan.window_s), "shift_ned_m": an.plan.shift_ned_m.tolist()}
    tr = an.tracking
    if tr is not None:
        doc["tracking"] = {
            "time_aligned_rms_m": tr.time_aligned.rms_m, "time_aligned_max_m": tr.time_aligned.max_m,
            "cross_track_rms_m": tr.cross_track.rms_m, "cross_track_max_m": tr.cross_track.max_m,
            "per_axis_rms_m": list(tr.per_axis_rms_m), "samples": tr.time_aligned.samples,
            "per_phase": [{"phase": n, "time_aligned_rms_m": a.rms_m, "time_aligned_max_m": a.max_m,
                           "cross_track_rms_m": c.rms_m, "cross_track_max_m": c.max_m}
                          for n, a, c in tr.per_phase],
        }
    if an.attitude is not None:
        at = an.attitude
        doc["attitude"] = {"reference": at.reference, "max_abs_deg": at.max_abs_deg,
                           "max_dev_deg": at.max_dev_deg, "rms_dev_deg": at.rms_dev_deg,
                           "max_tilt_deg": at.max_tilt_deg}
    if an.velocity is not None:
        v = an.velocity
        doc["velocity"] = {"max_abs_vx_m_s": v.max_abs_vx, "max_abs_vy_m_s": v.max_abs_vy,
                           "max_climb_m_s": v.max_climb, "max_descent_m_s": v.max_descent,
                           "max_horizontal_m_s": v.max_horizontal}
    return _clean(doc)
