"""The replay's 3D scene: vehicle model, pose columns, gripper tip, plan path, grip point, obstacles.
Frames: world = PX4 local NED (m), body FRD; the arm is rotated about body y by +alpha (tip at
L (sin alpha, 0, cos alpha) in FRD, as the plant: hil/MODEL.md, paper eq. 1).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import rerun as rr

from flatuav.frames import quaternion_to_rotation

#: Arm length (hinge to gripper tip, m) when no plan says otherwise: planning's default vehicle.
DEFAULT_ARM_LENGTH_M = 0.30
TIMELINE = "time"


@dataclass
class PlanTask:
    """What the 3D scene needs from a plan's ``task`` and ``vehicle`` (NED m, s from plan t=0)."""

    grip_point: list[float] | None = None
    grip_tip: list[float] | None = None
    grip_time_s: float | None = None
    duration_s: float | None = None
    obstacles: list[dict] = field(default_factory=list)
    clearance_m: float = 0.0
    arm_length_m: float = DEFAULT_ARM_LENGTH_M


def plan_task(plan) -> PlanTask:
    """Read the grip point, obstacles and eq. 18 clearance of a plan (the one place that reads
    ``plan.task``; obstacles as dicts ``kind`` sphere|cylinder, ``center``, ``radius_m``,
    cylinders ``z_min``/``z_max``)."""
    task = plan.task
    arm_length = plan.vehicle.arm_length_m if plan.vehicle is not None else DEFAULT_ARM_LENGTH_M
    grip, grip_time = task.grip_point_ned_m, task.grip_time_s
    return PlanTask(
        grip_point=None if grip is None else [float(v) for v in grip],
        grip_tip=None if grip_time is None else planned_tip(plan, float(grip_time), arm_length),
        grip_time_s=None if grip_time is None else float(grip_time),
        duration_s=float(plan.duration_s),
        obstacles=[o.to_dict() for o in task.obstacles],
        clearance_m=float(task.clearance_m or 0.0),
        arm_length_m=float(arm_length),
    )


def planned_tip(plan, t_s: float, arm_length_m: float) -> list[float]:
    """Where the plan puts the gripper tip at ``t_s`` (s from plan t=0), NED m: the grip point is
    the vehicle's centre (planning/spec.py), the tip hangs L (sin alpha, 0, cos alpha) from it in
    body FRD, rotated by the planned attitude (``qw..qz``, else yaw only)."""
    s = plan.samples
    t = np.asarray(s["t"], dtype=float)

    def at(name: str) -> float:
        return float(np.interp(t_s, t, np.asarray(s[name], dtype=float)))

    if all(k in s for k in ("qw", "qx", "qy", "qz")):
        q = np.array([[at("qw"), at("qx"), at("qy"), at("qz")]])
    else:
        yaw = at("yaw")
        q = np.array([[np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]])
    alpha = at("arm_angle")
    tip = quaternion_to_rotation(q)[0] @ (arm_length_m * np.array([np.sin(alpha), 0.0, np.cos(alpha)]))
    return [at("x") + tip[0], at("y") + tip[1], at("z") + tip[2]]


def hold(t_src: np.ndarray, values: np.ndarray, t_query: np.ndarray) -> np.ndarray:
    """Latest-at (zero-order hold) of ``values`` sampled at sorted ``t_src``, at ``t_query``
    (queries before the first sample take the first), as the viewer resolves a time."""
    index = np.searchsorted(t_src, t_query, side="right") - 1
    return values[np.clip(index, 0, len(t_src) - 1)]


def pose_columns(pos_t, pos, att_t, att) -> tuple[np.ndarray, np.ndarray | None,
                                                  np.ndarray | None]:
    """Times (s), translations (N, 3) and quaternions (N, 4, Rerun x, y, z, w) of one transform
    per time of the union of both topics' timestamps, from the later of their first samples."""
    have_pos = pos is not None and len(pos) > 0
    have_att = att is not None and len(att) > 0
    if have_pos and have_att:
        times = np.union1d(pos_t, att_t)
        times = times[times >= max(pos_t[0], att_t[0])]
    elif have_pos or have_att:
        times = np.unique(pos_t if have_pos else att_t)
    else:
        return np.zeros(0), None, None
    translation = hold(pos_t, pos, times) if have_pos else None
    quat = hold(att_t, att, times)[:, [1, 2, 3, 0]] if have_att else None
    return times, translation, quat


def tip_positions(times, pos_t, pos, att_t, att, arm_t, alpha, arm_length_m: float) -> np.ndarray:
    """(N, 3) NED gripper-tip positions at ``times``: p + R(q) L (sin alpha, 0, cos alpha), each
    input held at its latest sample (eq. 1's arm geometry)."""
    a = hold(arm_t, alpha, times)
    tip_body = arm_length_m * np.column_stack([np.sin(a), np.zeros_like(a), np.cos(a)])
    rot = quaternion_to_rotation(hold(att_t, att, times))
    return hold(pos_t, pos, times) + np.einsum("nij,nj->ni", rot, tip_body)


def body_scale(points: np.ndarray) -> float:
    """How much larger than life the frame is drawn so it reads in a scene of this extent."""
    finite = points[np.all(np.isfinite(points), axis=1)]
    extent = float(np.ptp(finite, axis=0).max()) if len(finite) > 1 else 0.0
    return float(np.clip(extent / 8.0, 2.0, 12.0))


def log_vehicle_model(rec: rr.RecordingStream, task: PlanTask | None, flown: np.ndarray,
                      planned: np.ndarray | None) -> float:
    """Static world frame, vehicle frame (X quad, FRD axes) and arm; returns the body scale."""
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_DOWN, static=True)
    scene = flown if planned is None else np.vstack([flown, planned])
    scale = body_scale(scene)
    rec.log("world/vehicle/body", rr.Transform3D(scale=scale), static=True)
    rec.log("world/vehicle/body/frame", rr.Boxes3D(half_sizes=[[0.06, 0.06, 0.03]],
                                                   colors=[[80, 160, 255]],
                                                   fill_mode="solid"), static=True)
    ends = [0.225 * np.array([np.cos(a), np.sin(a), 0.0]) for a in np.deg2rad([45, 135, 225, 315])]
    rec.log("world/vehicle/body/rotor_arms", rr.LineStrips3D(
        [[[0.0, 0.0, 0.0], e] for e in ends], radii=0.012,
        colors=[[255, 80, 80], [200, 200, 200], [200, 200, 200], [255, 80, 80]]), static=True)
    ring = np.linspace(0, 2 * np.pi, 25)
    rec.log("world/vehicle/body/rotors", rr.LineStrips3D(
        [np.column_stack([e[0] + 0.127 * np.cos(ring), e[1] + 0.127 * np.sin(ring),
                          np.full_like(ring, -0.02)]) for e in ends],
        radii=0.008, colors=[[255, 80, 80], [200, 200, 200], [200, 200, 200], [255, 80, 80]]),
        static=True)
    rec.log("world/vehicle/body/axes", rr.Arrows3D(
        vectors=[[0.35, 0, 0], [0, 0.2, 0], [0, 0, 0.2]],
        colors=[[255, 60, 60], [60, 220, 60], [80, 120, 255]], radii=0.012), static=True)
    length = task.arm_length_m if task is not None else DEFAULT_ARM_LENGTH_M
    rec.log("world/vehicle/arm/link", rr.LineStrips3D([[[0, 0, 0], [0, 0, length]]],
                                                      colors=[[255, 140, 0]], radii=0.02),
            static=True)
    rec.log("world/vehicle/arm/tip", rr.Points3D([[0, 0, length]], radii=0.05,
                                                 colors=[[255, 140, 0]]), static=True)
    return scale


def log_plan_scene(rec: rr.RecordingStream, plan, task: PlanTask, start_s: float,
                   entities: dict[str, int]) -> None:
    """Planned path and position over time, obstacles with their eq. 18 clearance shells."""
    t = start_s + np.asarray(plan.samples["t"], dtype=float)
    xyz = plan.position_ned_m.astype(float)
    rec.log("world/plan/path", rr.LineStrips3D([xyz], colors=[[255, 60, 60]], radii=0.025,
                                               labels=["plan"]), static=True)
    rec.send_columns("world/plan/position", indexes=[rr.TimeColumn(TIMELINE, duration=t)],
                     columns=rr.Points3D.columns(positions=xyz, radii=np.full(len(t), 0.06)))
    entities["world/plan/path"] = 1
    entities["world/plan/position"] = len(t)
    for i, obs in enumerate(task.obstacles):
        radius, c = float(obs["radius_m"]), task.clearance_m
        label = f"obstacle {i}: r {radius:.2f} m, clearance {c:.2f} m (eq. 18)"
        if obs.get("kind") == "cylinder":
            z0, z1 = float(obs.get("z_min", -1.0)), float(obs.get("z_max", 0.0))
            centre = [float(obs["center"][0]), float(obs["center"][1]), (z0 + z1) / 2]
            rec.log(f"world/plan/obstacles/{i}/body", rr.Cylinders3D(
                lengths=[z1 - z0], radii=[radius], centers=[centre], colors=[[150, 150, 160]],
                fill_mode="solid", labels=[label]), static=True)
            rec.log(f"world/plan/obstacles/{i}/clearance", rr.Cylinders3D(
                lengths=[z1 - z0 + 2 * c], radii=[radius + c], centers=[centre],
                colors=[[255, 170, 0, 140]], line_radii=0.01), static=True)
        else:
            centre = [float(v) for v in obs["center"]]
            rec.log(f"world/plan/obstacles/{i}/body", rr.Ellipsoids3D(
                half_sizes=[[radius] * 3], centers=[centre], colors=[[150, 150, 160]],
                fill_mode="solid", labels=[label]), static=True)
            rec.log(f"world/plan/obstacles/{i}/clearance", rr.Ellipsoids3D(
                half_sizes=[[radius + c] * 3], centers=[centre], colors=[[255, 170, 0, 140]],
                line_radii=0.01), static=True)
        entities[f"world/plan/obstacles/{i}"] = 1
