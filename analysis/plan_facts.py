"""What a report needs from a plan's ``task``, ``constraints`` and ``vehicle`` blocks, read in one
place (those blocks are plain dicts in PLAN.json v1). Frames: the plan's own local NED, metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

#: Arm length (pivot at the vehicle centre B to gripper tip) when the plan has no vehicle block, m:
#: the shipped default vehicle's ``arm_length_m``.
DEFAULT_ARM_LENGTH_M = 0.30


@dataclass(frozen=True)
class GraspFacts:
    """The grasp the plan asks for: all positions in the plan's NED frame (m), times in plan s.

    ``grip_point_ned_m`` is the vehicle centre's position when the gripper closes (see
    ``planning/spec.py``); ``floor_m`` the lowest height (−z) the plan allows, None if it set none.
    """

    grip_point_ned_m: tuple[float, float, float] | None
    grip_time_s: float | None
    grip_tolerance_m: float | None
    floor_m: float | None
    arm_length_m: float
    arm_length_source: str


def _number(value: Any) -> float | None:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _get(block: Any, key: str) -> Any:
    """``block[key]`` for a dict, ``block.key`` for a dataclass; None when absent."""
    if block is None:
        return None
    if isinstance(block, dict):
        return block.get(key)
    return getattr(block, key, None)


def grasp_facts(plan: Any) -> GraspFacts:
    """Read the grasp's facts from ``plan`` (a :class:`flatuav.planning.plan_io.Plan`).

    Sources: ``task.grip_point``, ``task.grip_time_s``, ``task.grip_tolerance_m``; the floor from
    ``constraints.min_height.limit`` (what the planner certified), else ``task.min_height_m``; the
    arm length from ``vehicle.arm_length_m``, else :data:`DEFAULT_ARM_LENGTH_M`.
    """
    task, constraints, vehicle = plan.task, plan.constraints, plan.vehicle
    grip = _get(task, "grip_point")
    grip_ned = None
    if grip is not None:
        try:
            vals = [float(v) for v in grip]
            grip_ned = (vals[0], vals[1], vals[2]) if len(vals) == 3 else None
        except (TypeError, ValueError):
            grip_ned = None
    floor = _number(_get(_get(constraints, "min_height"), "limit"))
    if floor is None:
        floor = _number(_get(task, "min_height_m"))
    arm = _number(_get(vehicle, "arm_length_m"))
    return GraspFacts(
        grip_point_ned_m=grip_ned,
        grip_time_s=_number(_get(task, "grip_time_s")),
        grip_tolerance_m=_number(_get(task, "grip_tolerance_m")),
        floor_m=floor,
        arm_length_m=arm if arm is not None else DEFAULT_ARM_LENGTH_M,
        arm_length_source="PLAN.json vehicle.arm_length_m" if arm is not None
        else f"default {DEFAULT_ARM_LENGTH_M} m (the plan has no vehicle.arm_length_m)",
    )


def plan_home(plan: Any) -> Any:
    """The plan's ``task.home`` (lat_deg, lon_deg, alt_m of its NED origin), or None."""
    return _get(plan.task, "home")
