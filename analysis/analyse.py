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
from .manoeuvre import Alignment, choose_alignment
from .metrics_attitude import AttitudeResult, attitude_metrics
from .metrics_grasp import (
    GraspOutcome,
    LowestHeight,
    grasp_outcome,
    lowest_height,
    takeoff_down_m,
)
from .metrics_tracking import TrackingResult, track_geometry, track_plan
from .metrics_velocity import (
    VelocityLimits,
    VelocityResult,
    velocity_limits,
    velocity_metrics,
)
from .phases import NAV_STATE_MISSION, NAV_STATE_OFFBOARD
from .plan_align import AlignedPlan, align_plan
from .plan_facts import grasp_facts, plan_home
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
    alignment: Alignment | None = None
    grasp: GraspOutcome | None = None
    lowest: LowestHeight | None = None

    @property
    def verdicts(self):
        """All verdicts: attitude, velocity, then the grasp and the plan's floor."""
        out = []
        if self.attitude is not None:
            out += self.attitude.verdicts
        if self.velocity is not None:
            out += self.velocity.verdicts
        if self.grasp is not None:
            out += self.grasp.verdicts
        if self.lowest is not None and self.lowest.verdict is not None:
            out.append(self.lowest.verdict)
        return out


def is_mission(fd: FlightData) -> bool:
    """True when the log has an armed Mission phase (vehicle_status.nav_state 3)."""
    return any(p.nav_state == NAV_STATE_MISSION and p.armed for p in fd.phases)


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
            plan_name: str = "plan", align: str | None = None) -> Analysis:
    """Run every metric on ``fd`` (and ``plan``); never raises for missing data.

    Parameters
    ----------
    offset_s:
        Log time (s since boot) of plan t = 0; default: detected
        (:func:`flatuav.analysis.manoeuvre.choose_alignment`).
    align:
        "time", "geometry" or None (decided from the log's flight modes).
    """
    notes = list(fd.notes)
    aligned = None
    alignment = None
    above_takeoff = False  # a mission's heights are taken above the take-off point
    limits = velocity_limits()
    if plan is not None:
        limits = velocity_limits(plan.task.limits, plan.constraints)
        aligned = align_plan(plan, 0.0, "", fd.local_origin)  # the plan in the log's frame
        if aligned is not None:
            alignment = choose_alignment(fd, aligned.position_ned_m, offset_s, align,
                                         aligned.t_rel_s)
            notes += [f"{plan_name}: {n}" for n in alignment.notes]
            scale, home_down = 1.0, None
            m = alignment.manoeuvre
            if alignment.mode == "geometry" and m is not None and plan.duration_s > 0:
                scale = max(m.duration_s, 1e-6) / (plan.duration_s - float(plan.samples["t"][0]))
                # a mission (built from a plan with a home) flies heights above the vehicle's home
                if is_mission(fd) and plan_home(plan) is not None:
                    home_down = takeoff_down_m(fd)
                    above_takeoff = home_down is not None
            aligned = align_plan(plan, alignment.t0_s, alignment.t0_reason, fd.local_origin, scale,
                                 home_down)
        if aligned is None:
            notes.append(f"{plan_name}: frame {plan.frame!r} is neither NED nor ENU; plan not "
                         "compared (tracking, plan overlays skipped)")
        else:
            notes += [f"{plan_name}: {n}" for n in aligned.notes]
            a, b = aligned.window_s
            if b < fd.start_s or a > fd.end_s:
                notes.append(f"{plan_name}: plan window {a:.1f}–{b:.1f} s (t0 from {aligned.t0_reason}) does "
                             f"not overlap the flight ({fd.start_s:.1f}–{fd.end_s:.1f} s); "
                             "tracking not computed")
    window, window_reason = grasp_window(fd, aligned)
    geometry = alignment is not None and alignment.mode == "geometry"
    if geometry:
        window_reason = "flown manoeuvre (geometry alignment)"
    result = Analysis(fd, summarise(fd), aligned, window, window_reason, limits, notes=notes,
                      alignment=alignment)
    if aligned is not None and fd.position is not None:
        if geometry:
            result.tracking = track_geometry(fd.position, aligned.t_rel_s, aligned.position_ned_m,
                                             aligned.window_s, aligned.t0_reason, fd.phases)
        else:
            result.tracking = track_plan(fd.position, aligned.t_rel_s, aligned.position_ned_m,
                                         aligned.t0_s, aligned.t0_reason, fd.phases)
        if result.tracking is None and not any("does not overlap" in n for n in notes):
            notes.append(f"{plan_name}: no position sample inside the plan window; tracking not "
                         "computed")
    if plan is not None and aligned is not None and window is not None and result.tracking:
        facts = grasp_facts(plan)
        result.grasp, grasp_notes = grasp_outcome(fd, aligned, facts, window,
                                                  alignment.mode if alignment else "time",
                                                  truth_frame(fd, plan, aligned, above_takeoff))
        notes += [f"{plan_name}: {n}" for n in grasp_notes]
        ground = takeoff_down_m(fd)
        result.lowest = lowest_height(fd.position, window, ground, facts.floor_m,
                                      aligned.grip_point_ned_m)
        if ground is not None and abs(float(aligned.shift_ned_m[2]) - ground) > 0.1:
            notes.append(f"{plan_name}: the plan's origin is {ground - aligned.shift_ned_m[2]:.2f} m "
                         "above the take-off point in the log's frame (plan home altitude vs the "
                         "estimator's origin); heights are measured above the take-off point")
    if window is not None and fd.attitude is not None:
        plan_rpy = None
        if geometry:
            pass  # the plan's attitude on a stretched clock is no reference for a mission flight
        elif aligned is not None and all(c in aligned.frame for c in ("roll", "pitch", "yaw")):
            plan_rpy = aligned.frame[["roll", "pitch", "yaw"]]
        result.attitude = attitude_metrics(fd.attitude, window, fd.attitude_sp, plan_rpy)
    if window is not None and fd.position is not None:
        result.velocity = velocity_metrics(fd.position, window, limits)
    return result


def truth_frame(fd: FlightData, plan: Plan, aligned: AlignedPlan,
                above_takeoff: bool = False) -> AlignedPlan | None:
    """The plan in the frame of the log's ground truth when that has its own local origin (PX4
    SITL's ``*_groundtruth`` topics, a ``--truth`` log), on the same clock as ``aligned``; None
    when the truth is in the estimate's frame (or the log has none). A plan without a home is in
    the estimate's frame, so it is moved by the estimate origin's offset in the truth's frame
    (PX4 SIH: its ground truth is about the SIH_LOC_* site, EKF2's origin ~0.5 m away).
    ``above_takeoff``: heights are taken above the take-off point (a mission), here the truth's
    own."""
    truth = fd.truth
    if truth is None or truth.position is fd.position or truth.local_origin is None:
        return None
    if plan_home(plan) is None and fd.local_origin is not None:
        # a plan without a home lives in the log's estimate frame: its origin is the EKF's
        from dataclasses import replace

        from flatuav.geodesy import Home

        plan = replace(plan, task=replace(plan.task, home=Home(*fd.local_origin)))
    home_down = None
    if above_takeoff:
        t = truth.position.index.to_numpy(float)
        armed = [p.start_s for p in fd.phases if p.armed]
        k = int(np.searchsorted(t, armed[0])) if armed else 0
        home_down = float(truth.position["z"].iloc[min(k, len(t) - 1)])
    return align_plan(plan, aligned.t0_s, aligned.t0_reason, truth.local_origin,
                      aligned.time_scale, home_down)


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
        "vehicle_choice": an.flight.vehicle_choice or None,
    }
    if an.plan is not None:
        doc["plan"] = {"t0_s": an.plan.t0_s, "t0_reason": an.plan.t0_reason,
                       "window_s": list(an.plan.window_s), "shift_ned_m": an.plan.shift_ned_m.tolist(),
                       "time_scale": an.plan.time_scale}
    al = an.alignment
    doc["alignment"] = None if al is None else {
        "mode": al.mode, "reason": al.reason, "t0_s": al.t0_s, "t0_reason": al.t0_reason,
        "manoeuvre": None if al.manoeuvre is None else {
            "start_s": al.manoeuvre.start_s, "end_s": al.manoeuvre.end_s,
            "duration_s": al.manoeuvre.duration_s, "source": al.manoeuvre.source,
            "phase": al.manoeuvre.phase}}
    doc["grasp"] = grasp_json(an)
    lo = an.lowest
    doc["lowest_height"] = None if lo is None else {
        "frame": "height = -z above the take-off point (first armed sample), local NED, m",
        "height_m": lo.height_m, "t_s": lo.t_s, "position_ned_m": lo.position_ned_m.tolist(),
        "floor_m": lo.floor_m, "grip_horizontal_distance_m": lo.grip_horizontal_distance_m,
        "verdict": None if lo.verdict is None else lo.verdict.label}
    tr = an.tracking
    if tr is not None:
        doc["tracking"] = {
            "time_aligned_rms_m": tr.time_aligned.rms_m, "time_aligned_max_m": tr.time_aligned.max_m,
            "cross_track_rms_m": tr.cross_track.rms_m, "cross_track_max_m": tr.cross_track.max_m,
            "per_axis_rms_m": list(tr.per_axis_rms_m), "samples": len(tr.t_s),
            "alignment": tr.alignment, "window_s": list(tr.window_s),
            "planned_duration_s": tr.planned_duration_s, "flown_duration_s": tr.flown_duration_s,
            "time_stretch": tr.time_stretch,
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


def grasp_json(an: Analysis) -> dict[str, Any] | None:
    """The grasp's outcome for SUMMARY.json (local NED, m; times s since boot), or None.

    The top-level numbers are those of the source the verdict was taken on (``source``: "ground
    truth" or "estimate"); ``decision`` is the rule's verdict
    (:meth:`flatuav.analysis.grasp_verdict.GraspVerdict.to_json`); ``measures`` has every
    source's numbers, the deciding one first.
    """
    g = an.grasp
    if g is None:
        return None

    def approach(a) -> dict[str, Any] | None:
        return None if a is None else {"distance_m": a.distance_m, "t_s": a.t_s,
                                       "position_ned_m": a.position_ned_m.tolist()}

    def measure(m) -> dict[str, Any]:
        return {"source": m.source, "source_detail": m.source_detail,
                "grip_point_ned_m": m.grip_point_ned_m.tolist(),
                "object_ned_m": m.object_ned_m.tolist(), "arm_source": m.arm_source,
                "centre_closest": approach(m.centre), "gripper_closest": approach(m.tip),
                "grip_time_s": m.grip_time_s, "grip_time_how": m.grip_time_how,
                "centre_at_grip_time_m": m.centre_at_grip_m,
                "gripper_at_grip_time_m": m.tip_at_grip_m}

    return {
        "frame": "PX4 local NED, m; times s since boot",
        **{k: v for k, v in measure(g.decided_by).items()},
        "tolerance_m": g.tolerance_m, "arm_length_m": g.arm_length_m,
        "arm_length_source": g.arm_length_source, "window_s": list(g.window_s),
        "verdict": g.verdict.label, "decision": g.verdict.to_json(),
        "measures": [measure(m) for m in g.measures],
    }
