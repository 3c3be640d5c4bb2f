"""The grasp's outcome: closest approaches of the vehicle centre to the grip point and of the gripper
tip to the object (truth and estimate), distances at the grip time, verdict, lowest height.
Frames: PX4 local NED (m), the plan already shifted into it; body FRD.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from .flight_data import FlightData
from .grasp_verdict import ESTIMATE, TRUTH, GraspVerdict, grasp_verdict
from .metrics_tracking import arc_length, project_on_polyline
from .plan_align import AlignedPlan
from .plan_facts import GraspFacts, grasp_facts
from .verdicts import Verdict

if TYPE_CHECKING:
    from flatuav.planning.plan_io import Plan

#: Consecutive position samples farther apart than this are not joined into a segment, s.
MAX_SEGMENT_GAP_S = 0.5


def body_to_ned(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices body FRD → NED from ZYX Euler angles (rad)."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    return np.stack([
        np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], axis=-1),
        np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], axis=-1),
        np.stack([-sp, cp * sr, cp * cr], axis=-1),
    ], axis=-2)


def tip_offset_ned(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray, alpha: np.ndarray,
                   arm_length_m: float) -> np.ndarray:
    """(N, 3) gripper tip minus vehicle centre in NED, m, for attitudes and arm angles (rad)."""
    alpha = np.asarray(alpha, dtype=float)
    body = arm_length_m * np.stack([np.sin(alpha), np.zeros_like(alpha), np.cos(alpha)], axis=-1)
    rot = body_to_ned(np.asarray(roll, float), np.asarray(pitch, float), np.asarray(yaw, float))
    return np.einsum("nij,nj->ni", rot, body.reshape(-1, 3))


@dataclass
class Approach:
    """Closest approach of a path to a target: distance (m), when (s since boot), where (NED m)."""

    distance_m: float
    t_s: float
    position_ned_m: np.ndarray


def closest_approach(t: np.ndarray, xyz: np.ndarray, target: np.ndarray,
                     max_gap_s: float = MAX_SEGMENT_GAP_S) -> Approach | None:
    """Closest approach of the sampled path (t, xyz) to ``target``, between samples too.

    The path is taken as straight segments between consecutive samples (at 50 Hz and 3 m/s the
    samples are 6 cm apart, more than a 5 cm tolerance); gaps longer than ``max_gap_s`` are not
    bridged. None for fewer than one sample.
    """
    t = np.asarray(t, dtype=float)
    xyz = np.asarray(xyz, dtype=float)
    target = np.asarray(target, dtype=float)
    good = np.all(np.isfinite(xyz), axis=1)
    t, xyz = t[good], xyz[good]
    if len(t) == 0:
        return None
    if len(t) == 1:
        return Approach(float(np.linalg.norm(xyz[0] - target)), float(t[0]), xyz[0])
    a, ab = xyz[:-1], np.diff(xyz, axis=0)
    ab2 = np.einsum("ij,ij->i", ab, ab)
    u = np.clip(np.einsum("ij,ij->i", target - a, ab) / np.where(ab2 > 0, ab2, 1.0), 0.0, 1.0)
    u[np.diff(t) > max_gap_s] = 0.0  # a gap: only its first sample counts
    near = a + u[:, None] * ab
    d = np.linalg.norm(near - target, axis=1)
    k = int(np.argmin(d))
    last = float(np.linalg.norm(xyz[-1] - target))
    if last < d[k]:
        return Approach(last, float(t[-1]), xyz[-1])
    return Approach(float(d[k]), float(t[k] + u[k] * (t[k + 1] - t[k])), near[k])


def takeoff_down_m(fd: FlightData) -> float | None:
    """z (NED, m) of the take-off point: the position at the first armed sample, else the first.

    Heights are measured from here: the vehicle's home is where it armed, and flatuav flies the
    plan's heights above that home (mission altitudes are relative to home).
    """
    if fd.position is None or len(fd.position) == 0:
        return None
    t = fd.position.index.to_numpy(float)
    armed = [p.start_s for p in fd.phases if p.armed]
    i = 0
    if armed:
        after = np.flatnonzero(t >= armed[0])
        i = int(after[0]) if after.size else 0
    return float(fd.position["z"].iloc[i])


@dataclass
class LowestHeight:
    """Lowest height over a window against the plan's floor (height = −z above the take-off point)."""

    height_m: float
    t_s: float
    position_ned_m: np.ndarray
    floor_m: float | None
    grip_horizontal_distance_m: float | None
    verdict: Verdict | None


def lowest_height(position: pd.DataFrame, window_s: tuple[float, float], origin_down_m: float,
                  floor_m: float | None, grip_ned_m: np.ndarray | None) -> LowestHeight | None:
    """Lowest height of the flown path in ``window_s``.

    Parameters
    ----------
    origin_down_m:
        z (NED, m) of the ground reference in the log's frame (:func:`takeoff_down_m`); height
        is ``origin_down_m - z``.
    floor_m:
        The plan's floor (``constraints.min_height.limit``), or None.
    """
    t = position.index.to_numpy(float)
    sel = (t >= window_s[0]) & (t <= window_s[1])
    if not np.any(sel):
        return None
    xyz = position[["x", "y", "z"]].to_numpy(float)[sel]
    height = origin_down_m - xyz[:, 2]
    k = int(np.nanargmin(height))
    grip_d = None if grip_ned_m is None else float(np.hypot(*(xyz[k, :2] - grip_ned_m[:2])))
    verdict = None
    if floor_m is not None:
        where = f"at {t[sel][k]:.2f} s, N {xyz[k, 0]:.2f} E {xyz[k, 1]:.2f} m"
        if grip_d is not None:
            where += f", {grip_d:.2f} m horizontally from the grip point"
        verdict = Verdict.at_least("lowest height (plan's floor)", float(height[k]), floor_m, "m",
                                   "PLAN.json constraints.min_height.limit", where)
    return LowestHeight(float(height[k]), float(t[sel][k]), xyz[k], floor_m, grip_d, verdict)


@dataclass
class GraspMeasure:
    """The grasp as one source of states saw it (local NED m in that source's frame, s since boot).

    Attributes
    ----------
    source, source_detail:
        :data:`~flatuav.analysis.grasp_verdict.TRUTH` or
        :data:`~flatuav.analysis.grasp_verdict.ESTIMATE`, and which topics of which file.
    grip_point_ned_m, object_ned_m:
        The grip point and the object (the plan's gripper tip at the grip) in this source's frame.
    plan_offset_ned_m:
        What to add to the analysis' aligned plan (in the log's estimate frame) to put it in this
        source's frame (zero unless the truth has another local origin), m.
    centre, tip:
        Closest approach of the vehicle centre to the grip point and of the gripper tip to the
        object (between samples).
    grip_time_s, grip_time_how:
        Log time taken as the planned grip time, and how it was matched.
    centre_at_grip_m, tip_at_grip_m:
        The distances at that time.
    flown_centre, flown_tip:
        (N, 3) flown positions in the window, for the picture.
    arm_source:
        Where the attitude and arm angle of the tip came from.
    """

    source: str
    source_detail: str
    grip_point_ned_m: np.ndarray
    object_ned_m: np.ndarray
    plan_offset_ned_m: np.ndarray
    centre: Approach | None
    tip: Approach | None
    grip_time_s: float | None
    grip_time_how: str
    centre_at_grip_m: float | None
    tip_at_grip_m: float | None
    flown_centre: np.ndarray
    flown_tip: np.ndarray | None
    arm_source: str


@dataclass
class GraspOutcome:
    """The grasp as flown, against the plan's grip point (NED m, s since boot).

    ``measures`` holds one :class:`GraspMeasure` per source of states the log has, the one that
    decides first (the plant's ground truth where the log has it, else the autopilot's estimate);
    ``verdict`` is :func:`flatuav.analysis.grasp_verdict.grasp_verdict` of its gripper tip. The
    attributes below ``measures`` are the deciding measure's.
    """

    tolerance_m: float | None
    arm_length_m: float
    arm_length_source: str
    window_s: tuple[float, float]
    measures: list[GraspMeasure]
    verdict: GraspVerdict
    verdicts: list[Verdict] = field(default_factory=list)

    @property
    def decided_by(self) -> GraspMeasure:
        """The measure the verdict was taken on."""
        return self.measures[0]

    @property
    def source(self) -> str:
        """"ground truth" or "estimate": what the verdict was taken on."""
        return self.verdict.source

    @property
    def passed(self) -> bool | None:
        """The verdict: True, False, or None when it cannot be given."""
        return self.verdict.passed

    def measure(self, source: str) -> GraspMeasure | None:
        """The measure of ``source`` ("ground truth" / "estimate"), or None."""
        return next((m for m in self.measures if m.source == source), None)

    grip_point_ned_m = property(lambda self: self.decided_by.grip_point_ned_m)
    object_ned_m = property(lambda self: self.decided_by.object_ned_m)
    centre = property(lambda self: self.decided_by.centre)
    tip = property(lambda self: self.decided_by.tip)
    grip_time_s = property(lambda self: self.decided_by.grip_time_s)
    grip_time_how = property(lambda self: self.decided_by.grip_time_how)
    centre_at_grip_m = property(lambda self: self.decided_by.centre_at_grip_m)
    tip_at_grip_m = property(lambda self: self.decided_by.tip_at_grip_m)
    flown_centre = property(lambda self: self.decided_by.flown_centre)
    flown_tip = property(lambda self: self.decided_by.flown_tip)
    arm_source = property(lambda self: self.decided_by.arm_source)


def _plan_clock(aligned: AlignedPlan) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Plan time (s), positions (NED m) and arc length (m) of the aligned plan."""
    xyz = aligned.position_ned_m
    return aligned.t_rel_s, xyz, arc_length(xyz)


def plan_time_at(t_log: np.ndarray, aligned: AlignedPlan, mode: str,
                 flown_t: np.ndarray, flown_xyz: np.ndarray) -> np.ndarray:
    """Plan time (s) matching log times ``t_log``.

    Time alignment: ``(t - t0) / time_scale``. Geometry alignment: the plan time at the arc length
    of the flown position's nearest point on the planned path (``flown_t``, ``flown_xyz``: the
    flown samples of the manoeuvre window).
    """
    t_log = np.asarray(t_log, dtype=float)
    plan_t, plan_xyz, plan_s = _plan_clock(aligned)
    if mode != "geometry" or len(flown_t) < 2 or plan_s[-1] <= 0:
        return np.clip((t_log - aligned.t0_s) / aligned.time_scale, plan_t[0], plan_t[-1])
    along = project_on_polyline(flown_xyz, plan_xyz)[2]
    return _plan_time_of_arc(np.interp(t_log, flown_t, along), plan_s, plan_t)


def _plan_time_of_arc(s: np.ndarray, plan_s: np.ndarray, plan_t: np.ndarray) -> np.ndarray:
    """Plan time at arc length ``s`` (the plan's rests, where s stands still, give their start)."""
    keep = np.concatenate([[True], np.diff(plan_s) > 1e-9])
    return np.interp(s, plan_s[keep], plan_t[keep])


def flown_time_of_plan_time(plan_time_s: float, aligned: AlignedPlan, mode: str,
                            flown_t: np.ndarray, flown_xyz: np.ndarray) -> tuple[float, str]:
    """Log time (s since boot) matching one plan time, and how it was matched.

    Geometry alignment: the first time the flown position's nearest point on the planned path
    passes the arc length the plan has at ``plan_time_s``; if it never does, the same fraction
    of the flown path's own length.
    """
    plan_t, plan_xyz, plan_s = _plan_clock(aligned)
    if mode != "geometry" or len(flown_t) < 2 or plan_s[-1] <= 0:
        return (float(aligned.t0_s + plan_time_s * aligned.time_scale),
                f"plan t = {plan_time_s:.2f} s on the log clock")
    s_grip = float(np.interp(plan_time_s, plan_t, plan_s))
    along = project_on_polyline(flown_xyz, plan_xyz)[2]
    past = np.flatnonzero((along[1:] >= s_grip) & (along[:-1] < s_grip))
    if past.size:
        k = int(past[0])
        u = (s_grip - along[k]) / max(along[k + 1] - along[k], 1e-12)
        return (float(flown_t[k] + u * (flown_t[k + 1] - flown_t[k])),
                f"where the flight passes the planned grip's arc length {s_grip:.2f} m along the "
                f"planned path (plan t = {plan_time_s:.2f} s; the autopilot kept its own timing)")
    flown_s = arc_length(flown_xyz)
    frac = s_grip / plan_s[-1]
    return (float(np.interp(frac * flown_s[-1], flown_s, flown_t)),
            f"at the planned grip's fraction {frac:.2f} of the flown path's length (plan t = "
            f"{plan_time_s:.2f} s; the flight's projection never passed it)")


def _plan_columns_at(aligned: AlignedPlan, plan_time_s: np.ndarray, cols: tuple[str, ...],
                     default: float = 0.0) -> list[np.ndarray]:
    plan_t = aligned.t_rel_s
    out = []
    for c in cols:
        if c in aligned.frame:
            values = aligned.frame[c].to_numpy(float)
            if c in ("roll", "pitch", "yaw"):
                values = np.unwrap(values)
            out.append(np.interp(plan_time_s, plan_t, values))
        else:
            out.append(np.full(np.shape(plan_time_s), default))
    return out


def object_point(plan: Plan, facts: GraspFacts | None = None) -> np.ndarray:
    """The object, NED m in the plan's own frame: the plan's gripper tip at its grip time.

    The grip point is the vehicle centre's position when the gripper closes
    (``planning/spec.py``), so the gripper's target is the grip point plus the planned arm offset
    ``arm_length (sin alpha, 0, cos alpha)`` (body FRD) at the planned attitude (level where the
    plan has no ``roll``/``pitch`` columns) at ``task.grip_time_s`` (else the plan's closest sample
    to the grip point).
    """
    from .plan_align import align_plan

    facts = grasp_facts(plan) if facts is None else facts
    aligned = align_plan(plan, 0.0, "plan clock")
    if aligned is None or aligned.grip_point_ned_m is None:
        raise ValueError("the plan has no task.grip_point (or a frame other than NED/ENU)")
    return _object_of(aligned, facts)[1]


def _object_of(aligned: AlignedPlan, facts: GraspFacts) -> tuple[float, np.ndarray]:
    """(plan grip time s, object NED m in the aligned plan's frame)."""
    grip = np.asarray(aligned.grip_point_ned_m, dtype=float)
    plan_grip_t = facts.grip_time_s
    if plan_grip_t is None:  # the plan's own closest sample to its grip point
        plan_grip_t = float(aligned.t_rel_s[np.argmin(np.linalg.norm(
            aligned.position_ned_m - grip, axis=1))])
    roll_g, pitch_g, yaw_g, arm_g = _plan_columns_at(
        aligned, np.array([plan_grip_t]), ("roll", "pitch", "yaw", "arm_angle"))
    return plan_grip_t, grip + tip_offset_ned(roll_g, pitch_g, yaw_g, arm_g, facts.arm_length_m)[0]


def _measure(source: str, detail: str, position: pd.DataFrame, attitude: pd.DataFrame | None,
             attitude_source: str, arm_angle: pd.Series | None, aligned: AlignedPlan,
             facts: GraspFacts, window_s: tuple[float, float], mode: str,
             offset_ned_m: np.ndarray) -> tuple[GraspMeasure | None, list[str]]:
    """One source's closest approaches and distances at the grip time (see :func:`grasp_outcome`)."""
    notes: list[str] = []
    t_all = position.index.to_numpy(float)
    sel = (t_all >= window_s[0]) & (t_all <= window_s[1])
    if sel.sum() < 1:
        return None, [f"no {source} position sample in the grasp window"]
    t = t_all[sel]
    xyz = position[["x", "y", "z"]].to_numpy(float)[sel]
    grip = np.asarray(aligned.grip_point_ned_m, dtype=float)
    plan_grip_t, target = _object_of(aligned, facts)
    if facts.grip_time_s is None:
        notes.append("plan has no task.grip_time_s: the plan's closest sample to the grip point "
                     f"(t = {plan_grip_t:.2f} s) is taken as the grip time")
    L = facts.arm_length_m
    ta = t
    rpy = None
    if attitude is not None and len(attitude) > 1:
        t_att = attitude.index.to_numpy(float)
        att_sel = (t_att >= window_s[0] - 0.5) & (t_att <= window_s[1] + 0.5)
        if att_sel.sum() >= 2:
            ta = t_att[att_sel]
            rpy = attitude[["roll", "pitch", "yaw"]].to_numpy(float)[att_sel]
    if rpy is None:  # the plan's attitude at the matching point of the flight
        plan_t = plan_time_at(t, aligned, mode, t, xyz)
        rpy = np.column_stack(_plan_columns_at(aligned, plan_t, ("roll", "pitch", "yaw")))
        attitude_source = ("no attitude in the log: the plan's attitude at the matching "
                           + ("point of the planned path" if mode == "geometry" else "plan time"))
    if arm_angle is not None and len(arm_angle) > 1:
        alpha = np.interp(ta, arm_angle.index.to_numpy(float), arm_angle.to_numpy(float))
        arm_source = "arm angle logged (arm_state.alpha_rad)"
    else:
        plan_t_att = plan_time_at(ta, aligned, mode, t, xyz)
        alpha = _plan_columns_at(aligned, plan_t_att, ("arm_angle",))[0]
        arm_source = ("no arm angle in the log: the plan's arm_angle at the matching "
                      + ("point of the planned path (by arc length)" if mode == "geometry"
                         else "plan time"))
    offset = tip_offset_ned(rpy[:, 0], rpy[:, 1], rpy[:, 2], alpha, L)
    if len(ta) == len(t) and np.array_equal(ta, t):
        tip = xyz + offset
    else:
        tip = xyz + np.column_stack([np.interp(t, ta, offset[:, k]) for k in range(3)])
    centre = closest_approach(t, xyz, grip)
    tip_approach = closest_approach(t, tip, target)
    t_grip, how = flown_time_of_plan_time(plan_grip_t, aligned, mode, t, xyz)
    at_grip = tip_at = None
    if t[0] <= t_grip <= t[-1]:
        p_g = np.array([np.interp(t_grip, t, xyz[:, k]) for k in range(3)])
        at_grip = float(np.linalg.norm(p_g - grip))
        tip_g = np.array([np.interp(t_grip, t, tip[:, k]) for k in range(3)])
        tip_at = float(np.linalg.norm(tip_g - target))
    else:
        notes.append(f"planned grip time ({t_grip:.2f} s) is outside the flown window: distance "
                     f"at the grip time not computed ({source})")
    return GraspMeasure(source, detail, grip, target, np.asarray(offset_ned_m, float), centre,
                        tip_approach, t_grip, how, at_grip, tip_at, xyz, tip,
                        f"attitude: {attitude_source}; {arm_source}"), notes


def grasp_outcome(fd: FlightData, aligned: AlignedPlan, facts: GraspFacts,
                  window_s: tuple[float, float], mode: str,
                  truth_aligned: AlignedPlan | None = None
                  ) -> tuple[GraspOutcome | None, list[str]]:
    """The grasp's outcome over ``window_s`` (the plan window, or the flown manoeuvre).

    Parameters
    ----------
    mode:
        "time" or "geometry" (:mod:`flatuav.analysis.manoeuvre`): how the planned grip time and,
        without a logged arm angle, the plan's arm angle are matched to the flight.
    truth_aligned:
        The plan in the frame of ``fd.truth`` (its own local origin), when the log carries the
        plant's ground truth apart from the estimate; default: the same as ``aligned``.

    Returns
    -------
    (GraspOutcome or None, notes)

    Notes
    -----
    Frames: PX4 local NED (m), the plan already shifted into it (:mod:`flatuav.analysis.plan_align`);
    body FRD. The arm pivots at the vehicle centre B; the gripper tip is at
    ``arm_length (sin alpha, 0, cos alpha)`` in body FRD (alpha from body z towards body x, as
    ``arm_state.alpha_rad`` and the plan's ``arm_angle``; the paper's eqs. 2-3 use this angle).
    The grip point is the vehicle centre's position when the gripper closes (``planning/spec.py``),
    so the gripper's target, the object, is the planned gripper tip at the grip: the grip point plus
    the planned arm offset at the planned attitude.

    Sources: the plant's ground truth (``fd.truth``: a simulator's log) and the autopilot's
    estimate (``fd.position``, ``fd.attitude``) are measured alike; the verdict is
    :func:`flatuav.analysis.grasp_verdict.grasp_verdict` of the gripper tip on the ground truth
    where the log has it, else on the estimate. Without a logged attitude the tip takes the
    plan's attitude at the matching point (said in ``arm_source``).
    """
    notes: list[str] = []
    if aligned.grip_point_ned_m is None:
        return None, ["plan has no task.grip_point: grasp outcome not computed"]
    if fd.position is None:
        return None, ["no vehicle_local_position: grasp outcome not computed"]
    measures: list[GraspMeasure] = []
    truth = fd.truth
    if truth is not None:
        t_al = aligned if truth_aligned is None else truth_aligned
        offset = t_al.shift_ned_m - aligned.shift_ned_m
        att_src = truth.attitude_source
        measure, more = _measure(TRUTH, truth.source, truth.position, truth.attitude, att_src,
                                 truth.arm_angle, t_al, facts, window_s, mode, offset)
        notes += more
        if measure is not None:
            measures.append(measure)
        else:
            notes.append(f"the ground truth ({truth.source}) has no sample in the grasp window: "
                         "the grasp is judged on the estimate")
    if truth is None or truth.position is not fd.position:
        measure, more = _measure(ESTIMATE, estimate_detail(fd), fd.position, fd.attitude,
                                 "vehicle_attitude", fd.arm_angle, aligned, facts, window_s, mode,
                                 np.zeros(3))
        notes += [n for n in more if n not in notes]
        if measure is not None:
            measures.append(measure)
    if not measures:
        return None, notes + ["no position sample in the manoeuvre window: grasp outcome not "
                              "computed"]
    deciding = measures[0]
    tol = facts.grip_tolerance_m
    verdict = grasp_verdict(None if deciding.tip is None else deciding.tip.distance_m, tol,
                            deciding.source, deciding.source_detail)
    if tol is None:
        notes.append("plan has no task.grip_tolerance_m: grasp verdict not given")
    row = Verdict(f"grasp: gripper tip to object ({deciding.source})",
                  float("nan") if verdict.tip_closest_approach_m is None
                  else verdict.tip_closest_approach_m,
                  float("nan") if tol is None else tol, "m", verdict.passed,
                  "PLAN.json task.grip_tolerance_m",
                  f"closest approach at {deciding.tip.t_s:.2f} s on the {deciding.source} "
                  f"({deciding.source_detail}); {deciding.arm_source}"
                  if deciding.tip is not None else verdict.reason)
    return GraspOutcome(tol, facts.arm_length_m, facts.arm_length_source, window_s, measures,
                        verdict, [row]), notes


def grasp_verdict_of_states(t_s: np.ndarray, position_ned_m: np.ndarray,
                            roll_pitch_yaw_rad: np.ndarray, arm_angle_rad: np.ndarray,
                            plan: Plan, plan_t0_s: float = 0.0, source: str = TRUTH,
                            source_detail: str = "states in memory") -> GraspVerdict:
    """Judge a grasp from sampled states held in memory (an in-process simulation, a campaign run).

    Parameters
    ----------
    t_s:
        (N,) sample times, s, on the clock where the plan's t = 0 is ``plan_t0_s``.
    position_ned_m:
        (N, 3) vehicle centre B, local NED in the plan's own frame (about its ``task.home``), m.
    roll_pitch_yaw_rad:
        (N, 3) attitude, body FRD -> NED, ZYX Euler angles, rad.
    arm_angle_rad:
        (N,) arm angle alpha (from body z towards body x, as the plan's ``arm_angle``), rad.
    plan:
        The plan flown (:class:`flatuav.planning.plan_io.Plan`): grip point, grip time, tolerance,
        arm length (``vehicle.arm_length_m``).
    plan_t0_s:
        Time of plan t = 0 on the ``t_s`` clock, s.
    source:
        :data:`TRUTH` for a plant's state (the default), :data:`ESTIMATE` for an estimator's.

    Returns
    -------
    GraspVerdict
        :func:`flatuav.analysis.grasp_verdict.grasp_verdict` of the gripper tip's closest
        approach to the object (:func:`object_point`) over the plan window (``plan_t0_s`` to the
        end of the plan), between samples; ``source`` as given.
    """
    facts = grasp_facts(plan)
    if facts.grip_point_ned_m is None:
        return GraspVerdict(None, None, facts.grip_tolerance_m, source, source_detail,
                            "the plan has no task.grip_point")
    t = np.asarray(t_s, dtype=float)
    t_plan = np.asarray(plan.samples["t"], dtype=float)
    sel = (t >= plan_t0_s + t_plan[0]) & (t <= plan_t0_s + t_plan[-1])
    rpy = np.asarray(roll_pitch_yaw_rad, dtype=float).reshape(-1, 3)[sel]
    tip = (np.asarray(position_ned_m, dtype=float).reshape(-1, 3)[sel]
           + tip_offset_ned(rpy[:, 0], rpy[:, 1], rpy[:, 2],
                            np.asarray(arm_angle_rad, dtype=float)[sel], facts.arm_length_m))
    approach = closest_approach(t[sel], tip, object_point(plan, facts))
    return grasp_verdict(None if approach is None else approach.distance_m,
                         facts.grip_tolerance_m, source, source_detail)


def estimate_detail(fd: FlightData) -> str:
    """Which topics of which file the autopilot's estimate comes from."""
    topics = "vehicle_local_position" + (", vehicle_attitude" if fd.attitude is not None else "")
    return f"{topics} in {fd.source}" if fd.source else topics
