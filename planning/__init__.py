"""Constrained B-spline trajectory planning on the flat outputs (x, y, z, yaw, arm angle), in PX4
local NED: task specs in, time-optimal ``Plan`` (PLAN.json v1) out."""

from typing import TYPE_CHECKING

from flatuav.lazy import attach

__all__ = [
    "Plan", "PlanResult", "TaskSpec", "VehicleParams", "load_plan", "load_task", "load_vehicle",
    "plan_file", "plan_task", "save_plan",
]
__getattr__, __dir__ = attach(__name__, __file__)

if TYPE_CHECKING:
    from .plan_io import Plan, load_plan, save_plan
    from .planner import PlanResult, plan_file, plan_task
    from .spec import TaskSpec, load_task
    from .vehicle import VehicleParams, load_vehicle
