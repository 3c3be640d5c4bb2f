"""What a report needs from a plan's ``task``, ``constraints`` and ``vehicle``, read in one place.

Frames: the plan's own local NED, metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from flatuav.geodesy import Home
    from flatuav.planning.plan_io import Plan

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


def grasp_facts(plan: Plan) -> GraspFacts:
    """Read the grasp's facts from ``plan``.

    Sources: ``task.grip_point_ned_m``, ``task.grip_time_s``, ``task.grip_tolerance_m``; the floor
    from ``constraints["min_height"].limit`` (what the planner certified); the arm length from
    ``vehicle.arm_length_m``, else :data:`DEFAULT_ARM_LENGTH_M`.
    """
    task = plan.task
    grip = task.grip_point_ned_m
    floor_check = plan.constraints.get("min_height")
    arm = None if plan.vehicle is None else _number(plan.vehicle.arm_length_m)
    return GraspFacts(
        grip_point_ned_m=None if grip is None else (float(grip[0]), float(grip[1]), float(grip[2])),
        grip_time_s=_number(task.grip_time_s),
        grip_tolerance_m=_number(task.grip_tolerance_m),
        floor_m=None if floor_check is None else _number(floor_check.limit),
        arm_length_m=arm if arm is not None else DEFAULT_ARM_LENGTH_M,
        arm_length_source="PLAN.json vehicle.arm_length_m" if arm is not None
        else f"default {DEFAULT_ARM_LENGTH_M} m (the plan has no vehicle.arm_length_m)",
    )


def plan_home(plan: Plan) -> Home | None:
    """The plan's ``task.home`` (WGS-84 point of its NED origin), or None."""
    return plan.task.home
