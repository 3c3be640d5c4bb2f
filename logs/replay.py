"""Replay a flight log (and optionally its plan) in Rerun, columnar (``send_columns``), NED world.
Frames: world = PX4 local NED (``RIGHT_HAND_Z_DOWN``), body FRD; timeline ``time`` s since boot.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rerun as rr

from .flight_log import FlightLog, TopicColumns, fields_with_timestamp
from .replay_layout import replay_blueprint
from .replay_plots import log_plots, log_series_styles
from .replay_scene import (
    PlanTask,
    log_plan_scene,
    log_vehicle_model,
    plan_task,
    pose_columns,
    tip_positions,
)

__all__ = ["ReplaySummary", "log_replay", "plan_start_time", "replay"]

NAV_STATE_OFFBOARD = 14
TIMELINE = "time"

#: Topics of the vehicle's pose, best first (a HIL log has only the simulator's ground truth).
POSITION_TOPICS = ("vehicle_local_position", "vehicle_local_position_groundtruth")
ATTITUDE_TOPICS = ("vehicle_attitude", "vehicle_attitude_groundtruth")


@dataclass
class ReplaySummary:
    """What a replay logged: entity paths and sample counts, and the times that matter (s)."""

    entities: dict[str, int] = field(default_factory=dict)
    plan_start_s: float | None = None
    grip_time_s: float | None = None
    grip_miss_m: float | None = None
    time_range_s: tuple[float, float] | None = None
    has_arm: bool = False
    has_plan: bool = False
    scene_bounds: tuple[list[float], list[float]] | None = None


def first_topic(log, names: tuple[str, ...]) -> str | None:
    """The first of ``names`` the log has (instance 0), else None."""
    return next((n for n in names if log.has(n)), None)


def plan_start_time(log: FlightLog) -> float:
    """Seconds since boot at which a plan's t = 0 is placed (see :func:`log_replay`, Notes)."""
    if log.has("vehicle_status"):
        status = log.columns("vehicle_status")
        if "nav_state" in status:
            offboard = status.time_s[np.asarray(status["nav_state"]) == NAV_STATE_OFFBOARD]
            if len(offboard):
                return float(offboard[0])
    if log.has("trajectory_setpoint"):
        return float(log.columns("trajectory_setpoint").time_s[0])
    starts = [log.columns(t.name, t.instance).time_s[0] for t in log.topics[:1]]
    return float(starts[0]) if starts else 0.0


def vehicle_pose(log) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None,
                                np.ndarray | None]:
    """(position times s, (N, 3) NED m, attitude times s, (M, 4) q w, x, y, z), finite rows only;
    None for what the log lacks."""
    pos_t = pos = att_t = att = None
    topic = first_topic(log, POSITION_TOPICS)
    if topic is not None:
        columns = log.columns(topic, fields=["x", "y", "z"])
        xyz = columns.stack(["x", "y", "z"])
        good = np.all(np.isfinite(xyz), axis=1)
        pos_t, pos = columns.time_s[good], xyz[good]
    topic = first_topic(log, ATTITUDE_TOPICS)
    if topic is not None:
        names = [f"q[{i}]" for i in range(4)]
        columns = log.columns(topic, fields=names)
        q = columns.stack(names)
        good = np.all(np.isfinite(q), axis=1) & (np.linalg.norm(q, axis=1) > 0.5)
        att_t, att = columns.time_s[good], q[good]
    return pos_t, pos, att_t, att


class _DecodedOnce:
    """A log whose :meth:`columns` decodes each topic instance once: the replay reads the pose
    topics three times (pose, plots, time range). Everything else is the wrapped log's."""

    def __init__(self, log) -> None:
        self.log = log
        self.decoded: dict[tuple[str, int], TopicColumns] = {}

    def __getattr__(self, name: str):
        return getattr(self.log, name)

    def columns(self, topic: str, instance: int = 0,
                fields: list[str] | None = None) -> TopicColumns:
        """As :meth:`FlightLog.columns` (the same errors)."""
        whole = self.decoded.get((topic, instance))
        if whole is None:
            whole = self.decoded[(topic, instance)] = self.log.columns(topic, instance)
        if fields is None:
            return whole
        if not all(f in whole for f in fields):
            return self.log.columns(topic, instance, fields)  # raises the missing fields
        return TopicColumns(whole.time_s, fields_with_timestamp(whole.fields, fields))


def log_pose(rec: rr.RecordingStream, pos_t, pos, att_t, att, summary: ReplaySummary,
             trail: bool = True) -> None:
    """``world/vehicle`` transforms (translation and rotation in every row) and the (static)
    trail."""
    times, translation, quat_xyzw = pose_columns(pos_t, pos, att_t, att)
    if not len(times):
        return
    columns = {"translation": translation} if translation is not None else {}
    if quat_xyzw is not None:
        columns["quaternion"] = quat_xyzw
    rec.send_columns("world/vehicle", indexes=[rr.TimeColumn(TIMELINE, duration=times)],
                     columns=rr.Transform3D.columns(**columns))
    summary.entities["world/vehicle"] = len(times)
    if trail and pos is not None and len(pos):
        rec.log("world/trail", rr.LineStrips3D([pos], colors=[[0, 200, 120]], radii=0.03,
                                               labels=["flown"]), static=True)
        summary.entities["world/trail"] = len(pos)


def log_arm(rec: rr.RecordingStream, log, summary: ReplaySummary) -> tuple | None:
    """``world/vehicle/arm`` rotation about body y by +alpha; returns (times s, alpha rad)."""
    if not log.has("arm_state"):
        return None
    arm = log.columns("arm_state", fields=["alpha_rad"])
    times = arm.time_s
    alpha = np.asarray(arm["alpha_rad"], dtype=np.float64)
    good = np.isfinite(alpha)
    if not good.any():
        return None
    times, alpha = times[good], alpha[good]
    rec.send_columns("world/vehicle/arm", indexes=[rr.TimeColumn(TIMELINE, duration=times)],
                     columns=rr.Transform3D.columns(quaternion=np.column_stack([
                         np.zeros_like(alpha), np.sin(alpha / 2), np.zeros_like(alpha),
                         np.cos(alpha / 2)])))  # about body y by +alpha, Rerun x, y, z, w
    summary.entities["world/vehicle/arm"] = len(times)
    summary.has_arm = True
    return times, alpha


def log_grip_miss(rec: rr.RecordingStream, task: PlanTask, plan_start: float, pose, arm,
                  summary: ReplaySummary) -> None:
    """The flown gripper tip's distance to where the plan puts the tip at the grip time (the
    object): a line and a plot over the plan's span."""
    pos_t, pos, att_t, att = pose
    if task.grip_tip is None or pos is None or att is None or arm is None:
        return
    t0, t1 = plan_start, plan_start + (task.duration_s or 0.0)
    times = np.union1d(pos_t, att_t)
    times = times[(times >= max(t0, pos_t[0], att_t[0])) & (times <= t1)]
    if not len(times):
        return
    tips = tip_positions(times, pos_t, pos, att_t, att, arm[0], arm[1], task.arm_length_m)
    grip = np.asarray(task.grip_tip, dtype=np.float64)
    dist = np.linalg.norm(tips - grip, axis=1)
    strips = np.stack([tips, np.broadcast_to(grip, tips.shape)], axis=1)
    rec.send_columns("world/grip/miss", indexes=[rr.TimeColumn(TIMELINE, duration=times)],
                     columns=rr.LineStrips3D.columns(strips=list(strips),
                                                     labels=[f"{d * 100:.1f} cm" for d in dist]))
    rec.send_columns("plots/grip/miss", indexes=[rr.TimeColumn(TIMELINE, duration=times)],
                     columns=rr.Scalars.columns(scalars=dist))
    summary.entities["world/grip/miss"] = summary.entities["plots/grip/miss"] = len(times)
    if task.grip_time_s is not None:
        summary.grip_time_s = plan_start + task.grip_time_s
        k = int(np.clip(np.searchsorted(times, summary.grip_time_s), 0, len(times) - 1))
        summary.grip_miss_m = float(dist[k])


def log_replay(log: FlightLog, rec: rr.RecordingStream, plan=None,
               plan_start_s: float | None = None) -> ReplaySummary:
    """Send a flight log (and plan) to a Rerun recording; returns what was logged.

    Notes
    -----
    Entities (frames: world = PX4 local NED, ``rr.ViewCoordinates.RIGHT_HAND_Z_DOWN``; body FRD):

    * ``world/vehicle``: one Transform3D per time of the union of ``vehicle_local_position`` and
      ``vehicle_attitude`` timestamps (``*_groundtruth`` when the log has only those, as a HIL log),
      each row carrying both the translation (x, y, z m) and the rotation (``q``, PX4 w, x, y, z
      reordered to Rerun's x, y, z, w), each held from its topic's latest sample at or before that
      time: what a viewer resolves at time t is exactly the log's latest position and attitude at t (a
      Transform3D write replaces the whole transform, so translation and rotation cannot go in
      separate writes);
    * ``world/vehicle/body`` the frame (drawn enlarged by :attr:`SceneGeometry.body_scale`, with FRD
      axes), ``world/vehicle/arm`` the manipulator: rotation about body y by **+alpha**
      (``arm_state.alpha_rad``, the plant's convention, hil/MODEL.md and eq. 1: tip at
      L (sin alpha, 0, cos alpha) in FRD, 0 = pointing down body z, > 0 swung forward),
      ``world/vehicle/arm/tip`` the gripper tip;
    * ``world/trail`` the flown path, ``world/plan/*`` the plan (path, position over time, grip point,
      obstacles with their eq. 18 clearance shells), ``world/grip/miss`` the line from the gripper tip
      to the grip point with the distance (see :mod:`.replay_scene`);
    * ``plots/*`` time series (:mod:`.replay_plots`); ``log`` PX4's logged messages as a TextLog.

    Time: timeline ``time`` = seconds since boot (the log's timestamps). A plan's ``t`` (s from the
    start of the manoeuvre) is placed at ``plan_start_s``: given, else the first time the vehicle is in
    OFFBOARD (``vehicle_status.nav_state`` 14), else the first ``trajectory_setpoint``, else the log
    start.
    """
    summary = ReplaySummary()
    log = _DecodedOnce(log)
    task = plan_task(plan) if plan is not None else None
    pose = vehicle_pose(log)
    pos = pose[1]
    scene = pos if pos is not None and len(pos) else np.zeros((1, 3))
    if plan is not None:
        scene = np.vstack([scene, plan.position_ned_m.astype(float)])
    summary.scene_bounds = (np.nanmin(scene, axis=0).tolist(), np.nanmax(scene, axis=0).tolist())
    log_vehicle_model(rec, task, pos if pos is not None else np.zeros((1, 3)),
                      plan.position_ned_m if plan is not None else None)
    log_pose(rec, *pose, summary)
    arm = log_arm(rec, log, summary)
    reference = None
    if plan is not None:
        start = plan_start_time(log) if plan_start_s is None else plan_start_s
        summary.plan_start_s, summary.has_plan = start, True
        log_plan_scene(rec, plan, task, start, summary.entities)
        reference = (start + np.asarray(plan.samples["t"], dtype=float), plan)
        log_grip_miss(rec, task, start, pose, arm, summary)
        if task.grip_point is not None:
            rec.log("world/plan/grip_point", rr.Points3D(
                [task.grip_point], radii=0.07, colors=[[255, 220, 0]],
                labels=["grip point"], show_labels=True), static=True)
        if task.grip_tip is not None:
            label = "object (planned tip)"
            rec.log("world/plan/grip_tip", rr.Points3D([task.grip_tip], radii=0.09,
                                                       colors=[[255, 0, 220]], labels=[label],
                                                       show_labels=True), static=True)
    log_plots(rec, log, reference, summary.entities)
    log_series_styles(rec, summary.entities)
    _log_messages(rec, log, summary)
    spans = [log.columns(t.name, t.instance).time_s for t in log.topics if t.count and
             t.name in (*POSITION_TOPICS, *ATTITUDE_TOPICS, "vehicle_status")]
    spans = [s for s in spans if len(s)]
    if spans:
        summary.time_range_s = (float(min(s[0] for s in spans)), float(max(s[-1] for s in spans)))
    elif log.duration_s:
        summary.time_range_s = (0.0, float(log.duration_s))
    return summary


def _log_messages(rec: rr.RecordingStream, log, summary: ReplaySummary) -> None:
    messages = log.logged_messages
    if len(messages):
        times = np.array([m.time_s for m in messages], dtype=np.float64)
        rec.send_columns("log", indexes=[rr.TimeColumn(TIMELINE, duration=times)],
                         columns=rr.TextLog.columns(text=[str(m.text) for m in messages],
                                                    level=[str(m.level) for m in messages]))
        summary.entities["log"] = len(messages)


def spawn_viewer(rec: rr.RecordingStream) -> None:
    """``rec.spawn()``, with a missing viewer as one line (InputError) instead of Rerun's page.

    Raises
    ------
    flatuav.errors.InputError
        No ``rerun`` viewer executable on ``PATH`` (or it could not start).
    """
    from flatuav.errors import InputError

    try:
        rec.spawn()
    except RuntimeError as exc:
        first = (str(exc).strip().splitlines() or ["cannot start it"])[0]
        raise InputError(f"--spawn: no Rerun viewer ({first}); install the viewer (pip install "
                         f"rerun-sdk=={rr.__version__}) or use --save OUT.rrd") from None


def replay(log: FlightLog, save: Path | None = None, spawn: bool = False, plan=None,
           plan_start_s: float | None = None, blueprint_out: Path | None = None,
           follow: bool = False) -> ReplaySummary:
    """Replay to an ``.rrd`` file (``save``) or a spawned viewer (``spawn``).

    The layout (:func:`~.replay_layout.replay_blueprint`) is made from what the log holds, so it
    is sent after the data: it goes into the ``.rrd`` (and to ``blueprint_out``, an ``.rbl``).
    """
    from contextlib import nullcontext

    from flatuav.outputs import through_pipe

    rec = rr.RecordingStream("flatuav_replay")
    # Rerun's files are written through a pipe by this process (outputs.through_pipe): a full
    # disk is one error naming the file, not Rerun's stderr lines or a blueprint save that hangs
    with through_pipe(save) if save is not None else nullcontext() as save_path:
        if save_path is not None:
            rec.save(save_path)
        elif spawn:
            spawn_viewer(rec)
        summary = log_replay(log, rec, plan, plan_start_s)
        blueprint = replay_blueprint(summary, follow=follow)
        if save is not None or spawn:
            rec.send_blueprint(blueprint, make_active=True, make_default=True)
        if blueprint_out is not None:
            with through_pipe(blueprint_out) as blueprint_path:
                blueprint.save("flatuav_replay", blueprint_path)
        rec.flush()
        rec.disconnect()
    return summary
