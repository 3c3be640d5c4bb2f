"""Replay a flight log (and optionally its plan) in Rerun, columnar (``send_columns``), NED world.

Entities (frames: world = PX4 local NED, ``rr.ViewCoordinates.RIGHT_HAND_Z_DOWN``; body FRD):

* ``world/vehicle``: Transform3D, translation from ``vehicle_local_position`` (x, y, z m) and
  rotation from ``vehicle_attitude.q`` (PX4 w, x, y, z reordered to Rerun's x, y, z, w), each at its
  own timestamps; ``world/vehicle/body`` a box and the rotor arms, ``world/vehicle/arm`` the
  manipulator (rotation about body y by ``arm_state.alpha_rad``, 0 = pointing down body z);
* ``world/trail``: the flown path; ``world/plan/path`` and ``world/plan/position`` (over time) when
  a PLAN.json is given;
* ``plots/attitude/{roll,pitch,yaw}[_sp]`` (deg, ZYX Euler of q and of the setpoint q_d),
  ``plots/velocity/{vx,vy,vz}`` (m/s NED), ``plots/tracking_error/{ex,ey,ez,norm}`` (m, flown minus
  plan, else minus ``trajectory_setpoint``), ``plots/motors/m<i>`` (actuator_motors control, else
  actuator_outputs), ``plots/arm/{alpha,alpha_sp}`` (deg);
* ``log``: PX4's logged messages as a TextLog.

Time: timeline ``time`` = seconds since boot (the log's timestamps). A plan's ``t`` (s from the
start of the manoeuvre) is placed at ``plan_start_s``: given, else the first time the vehicle is in
OFFBOARD (``vehicle_status.nav_state`` 14), else the first ``trajectory_setpoint``, else the log
start.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from flatuav.frames import quaternion_to_euler

from .reader import FlightLog

NAV_STATE_OFFBOARD = 14


@dataclass
class ReplaySummary:
    """What a replay logged: entity paths and sample counts."""

    entities: dict[str, int] = field(default_factory=dict)
    plan_start_s: float | None = None


def _times(frame) -> rr.TimeColumn:
    return rr.TimeColumn("time", duration=frame.index.to_numpy(dtype=np.float64))


def _scalars(rec: rr.RecordingStream, path: str, times: np.ndarray, values: np.ndarray,
             summary: ReplaySummary) -> None:
    good = np.isfinite(values)
    if not good.any():
        return
    rec.send_columns(path, indexes=[rr.TimeColumn("time", duration=times[good])],
                     columns=rr.Scalars.columns(scalars=values[good].astype(np.float64)))
    summary.entities[path] = int(good.sum())


def _columns(frame, names: list[str]) -> np.ndarray:
    return frame[names].to_numpy(dtype=np.float64)


def plan_start_time(log: FlightLog) -> float:
    """Seconds since boot at which a plan's t = 0 is placed (see module docstring)."""
    if log.has("vehicle_status"):
        status = log.frame("vehicle_status")
        if "nav_state" in status:
            offboard = status.index[status["nav_state"].to_numpy() == NAV_STATE_OFFBOARD]
            if len(offboard):
                return float(offboard[0])
    if log.has("trajectory_setpoint"):
        return float(log.frame("trajectory_setpoint").index[0])
    starts = [log.frame(t.name, t.instance).index[0] for t in log.topics[:1]]
    return float(starts[0]) if starts else 0.0


def log_replay(log: FlightLog, rec: rr.RecordingStream, plan=None,
               plan_start_s: float | None = None) -> ReplaySummary:
    """Send a flight log (and plan) to a Rerun recording; returns what was logged."""
    summary = ReplaySummary()
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_DOWN, static=True)
    rec.log("world/vehicle/body", rr.Boxes3D(half_sizes=[[0.12, 0.12, 0.04]],
                                             colors=[[80, 160, 255]]), static=True)
    arms = [[[0.0, 0.0, 0.0], [0.18 * np.cos(a), 0.18 * np.sin(a), 0.0]]
            for a in np.deg2rad([0, 90, 180, 270])]
    rec.log("world/vehicle/body/rotor_arms", rr.LineStrips3D(arms, colors=[[200, 200, 200]]),
            static=True)
    rec.log("world/vehicle/arm/link", rr.LineStrips3D([[[0, 0, 0], [0, 0, 0.3]]],
                                                      colors=[[255, 140, 0]], radii=0.01),
            static=True)
    position = None
    if log.has("vehicle_local_position"):
        lpos = log.frame("vehicle_local_position", fields=["x", "y", "z", "vx", "vy", "vz"])
        position = lpos
        xyz = _columns(lpos, ["x", "y", "z"])
        good = np.all(np.isfinite(xyz), axis=1)
        rec.send_columns("world/vehicle", indexes=[rr.TimeColumn(
            "time", duration=lpos.index.to_numpy()[good])],
            columns=rr.Transform3D.columns(translation=xyz[good]))
        summary.entities["world/vehicle:translation"] = int(good.sum())
        rec.log("world/trail", rr.LineStrips3D([xyz[good]], colors=[[0, 200, 120]], radii=0.02),
                static=True)
        summary.entities["world/trail"] = int(good.sum())
        times = lpos.index.to_numpy()
        for axis in ("vx", "vy", "vz"):
            _scalars(rec, f"plots/velocity/{axis}", times, lpos[axis].to_numpy(float), summary)
    if log.has("vehicle_attitude"):
        att = log.frame("vehicle_attitude", fields=[f"q[{i}]" for i in range(4)])
        q = _columns(att, [f"q[{i}]" for i in range(4)])
        good = np.all(np.isfinite(q), axis=1) & (np.linalg.norm(q, axis=1) > 0.5)
        rec.send_columns("world/vehicle", indexes=[rr.TimeColumn(
            "time", duration=att.index.to_numpy()[good])],
            columns=rr.Transform3D.columns(quaternion=q[good][:, [1, 2, 3, 0]]))  # -> x, y, z, w
        summary.entities["world/vehicle:rotation"] = int(good.sum())
        euler = np.rad2deg(quaternion_to_euler(q))
        for index, name in enumerate(("roll", "pitch", "yaw")):
            _scalars(rec, f"plots/attitude/{name}", att.index.to_numpy(), euler[:, index],
                     summary)
    if log.has("vehicle_attitude_setpoint"):
        sp = log.frame("vehicle_attitude_setpoint")
        if all(f"q_d[{i}]" in sp for i in range(4)):
            euler = np.rad2deg(quaternion_to_euler(_columns(sp, [f"q_d[{i}]"
                                                                     for i in range(4)])))
            for index, name in enumerate(("roll", "pitch", "yaw")):
                _scalars(rec, f"plots/attitude/{name}_sp", sp.index.to_numpy(), euler[:, index],
                         summary)
    _log_motors(log, rec, summary)
    if log.has("arm_state"):
        arm = log.frame("arm_state")
        times = arm.index.to_numpy()
        alpha = arm["alpha_rad"].to_numpy(float)
        good = np.isfinite(alpha)
        rec.send_columns("world/vehicle/arm", indexes=[rr.TimeColumn("time",
                                                                     duration=times[good])],
                         columns=rr.Transform3D.columns(rotation_axis_angle=[
                             rr.RotationAxisAngle(axis=[0, 1, 0], radians=float(a))
                             for a in -alpha[good]]))
        summary.entities["world/vehicle/arm"] = int(good.sum())
        _scalars(rec, "plots/arm/alpha", times, np.rad2deg(alpha), summary)
        if "alpha_setpoint_rad" in arm:
            _scalars(rec, "plots/arm/alpha_sp", times,
                     np.rad2deg(arm["alpha_setpoint_rad"].to_numpy(float)), summary)
    reference = _reference(log, plan, plan_start_s, rec, summary)
    if reference is not None and position is not None:
        ref_t, ref_xyz = reference
        times = position.index.to_numpy()
        inside = (times >= ref_t[0]) & (times <= ref_t[-1])
        flown = _columns(position, ["x", "y", "z"])[inside]
        wanted = np.column_stack([np.interp(times[inside], ref_t, ref_xyz[:, k])
                                  for k in range(3)])
        error = flown - wanted
        for index, name in enumerate(("ex", "ey", "ez")):
            _scalars(rec, f"plots/tracking_error/{name}", times[inside], error[:, index], summary)
        _scalars(rec, "plots/tracking_error/norm", times[inside], np.linalg.norm(error, axis=1),
                 summary)
    if len(log.messages):
        messages = log.messages
        rec.send_columns("log", indexes=[rr.TimeColumn("time", duration=messages["time_s"]
                                                        .to_numpy(float))],
                         columns=rr.TextLog.columns(text=[str(t) for t in messages["text"]],
                                                    level=[str(v) for v in messages["level"]]))
        summary.entities["log"] = len(messages)
    return summary


def _log_motors(log: FlightLog, rec: rr.RecordingStream, summary: ReplaySummary) -> None:
    for topic, prefix in (("actuator_motors", "control"), ("actuator_outputs", "output")):
        if not log.has(topic):
            continue
        frame = log.frame(topic)
        columns = [c for c in frame.columns if c.startswith(f"{prefix}[")][:8]
        values = frame[columns].to_numpy(float)
        used = [i for i in range(len(columns)) if np.isfinite(values[:, i]).any()
                and np.nanmax(np.abs(values[:, i])) > 0]
        for i in used[:8]:
            _scalars(rec, f"plots/motors/m{i + 1}", frame.index.to_numpy(), values[:, i], summary)
        if used:
            return


def _reference(log: FlightLog, plan, plan_start_s: float | None, rec: rr.RecordingStream,
               summary: ReplaySummary) -> tuple[np.ndarray, np.ndarray] | None:
    if plan is not None:
        start = plan_start_time(log) if plan_start_s is None else plan_start_s
        summary.plan_start_s = start
        t = start + np.asarray(plan.samples["t"], dtype=float)
        xyz = plan.position_ned_m.astype(float)
        rec.log("world/plan/path", rr.LineStrips3D([xyz], colors=[[255, 60, 60]], radii=0.015),
                static=True)
        rec.send_columns("world/plan/position", indexes=[rr.TimeColumn("time", duration=t)],
                         columns=rr.Points3D.columns(positions=xyz, radii=np.full(len(t), 0.05)))
        summary.entities["world/plan/position"] = len(t)
        return t, xyz
    if log.has("trajectory_setpoint"):
        sp = log.frame("trajectory_setpoint")
        names = [f"position[{i}]" for i in range(3)]
        if all(n in sp for n in names):
            xyz = _columns(sp, names)
            good = np.all(np.isfinite(xyz), axis=1)
            if good.sum() >= 2:
                return sp.index.to_numpy()[good], xyz[good]
    return None


def default_blueprint() -> rrb.Blueprint:
    """3D NED view beside attitude/velocity/error/motor/arm plots, log below."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(rrb.Spatial3DView(name="world (NED)", origin="world"),
                         rrb.TextLogView(name="PX4 log", origin="log"), row_shares=[3, 1]),
            rrb.Vertical(
                rrb.TimeSeriesView(name="attitude (deg)", origin="plots/attitude"),
                rrb.TimeSeriesView(name="velocity (m/s, NED)", origin="plots/velocity"),
                rrb.TimeSeriesView(name="tracking error (m)", origin="plots/tracking_error"),
                rrb.TimeSeriesView(name="motors", origin="plots/motors"),
                rrb.TimeSeriesView(name="arm angle (deg)", origin="plots/arm"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=False,
    )


def replay(log: FlightLog, save: Path | None = None, spawn: bool = False, plan=None,
           plan_start_s: float | None = None) -> ReplaySummary:
    """Replay to an ``.rrd`` file (``save``) or a spawned viewer (``spawn``)."""
    rec = rr.RecordingStream("flatuav_replay")
    blueprint = default_blueprint()
    if save is not None:
        rec.save(str(save), default_blueprint=blueprint)
    elif spawn:
        rec.spawn(default_blueprint=blueprint)
    summary = log_replay(log, rec, plan, plan_start_s)
    rec.flush()
    rec.disconnect()
    return summary
