"""PLAN.json to the autopilot (frames: local NED, WGS-84 for missions): PX4 missions, offboard
streams, QGroundControl files, MAVSDK upload and flight, and the arm servo MCU."""

from typing import TYPE_CHECKING

from flatuav.lazy import attach

__all__ = [
    "Fence", "MissionOptions", "build_mission", "fly_plan", "load_fence", "offboard_stream",
    "servo_schedule",
]
__getattr__, __dir__ = attach(__name__, __file__)

if TYPE_CHECKING:
    from .mission import MissionOptions, build_mission
    from .mission_fence import Fence, load_fence
    from .offboard import offboard_stream
    from .servo import servo_schedule
    from .upload import fly_plan
