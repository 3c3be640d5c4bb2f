"""The commander's view of the vehicle (arming, mode, landed state, payload) and the
setpoint the navigator hands to the plant. Frame: local NED (home at the origin), metres."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from .px4_modes import FlightMode

ON_GROUND = mavlink2.MAV_LANDED_STATE_ON_GROUND
IN_AIR = mavlink2.MAV_LANDED_STATE_IN_AIR
TAKEOFF = mavlink2.MAV_LANDED_STATE_TAKEOFF
LANDING = mavlink2.MAV_LANDED_STATE_LANDING


@dataclass
class Status:
    """Mutable state owned by the commander and navigator."""

    armed: bool = False
    mode: FlightMode = FlightMode.AUTO_LOITER
    landed_state: int = ON_GROUND
    arm_angle_setpoint_rad: float = 0.0
    gripper: float = 0.0  # 0 open .. 1 closed
    servo_pulse_us: list[float] = field(default_factory=lambda: [1500.0, 1500.0, 1500.0])
    cruise_speed_m_s: float | None = None  # DO_CHANGE_SPEED override (None: MPC_XY_CRUISE)
    armed_since_s: float = 0.0
    landed_since_s: float = 0.0
    mission_finished: bool = False
    failsafe: str = ""

    @property
    def flying(self) -> bool:
        return self.armed and self.landed_state != ON_GROUND


@dataclass
class Target:
    """What the navigator asks of the position controller (local NED)."""

    position_ned_m: np.ndarray
    velocity_ned_m_s: np.ndarray
    acceleration_ned_m_s2: np.ndarray
    yaw_rad: float
    arm_angle_rad: float
    gripper: float
