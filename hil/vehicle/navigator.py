"""What the vehicle flies in each mode: takeoff, hold, mission, RTL, land, offboard.

Frame: local NED with home at the origin; AMSL altitude = home altitude - z.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from flatuav.geodesy import Home

from . import mission_items as mi
from .offboard import OffboardSetpoint
from .params import ParamStore
from .px4_modes import FlightMode
from .reference import ReferenceMover
from .status import IN_AIR, LANDING, ON_GROUND, TAKEOFF, Status, Target

M = mavlink2
GROUND_Z_M = 0.0  # the ground is the home altitude (flat field)


@dataclass
class NavEvents:
    """Callbacks to the MAVLink side."""

    item_reached: Callable[[int], None]
    current_changed: Callable[[int], None]
    statustext: Callable[[str, int], None]
    mission_finished: Callable[[], None]


def pwm_to_arm_angle(pwm_us: float, lo_rad: float, hi_rad: float) -> float:
    """The flatuav arm servo mapping: 1500 us = 0, +-500 us = +-90 deg, clipped to [lo, hi]."""
    return float(np.clip((pwm_us - 1500.0) / 500.0 * (math.pi / 2.0), lo_rad, hi_rad))


class Navigator:
    """Per-mode setpoint generation and mission execution.

    PX4's navigator (``src/modules/navigator``) runs the AUTO modes; this is a compact equivalent for
    a multicopter. Mission items are executed in order from the current seq: NAV items set a target
    (reached within the acceptance radius, param2 or NAV_ACC_RAD, and NAV_MC_ALT_RAD vertically, then
    held for param1 seconds), DO items act at once (DO_CHANGE_SPEED: param2 m/s, -1 = default;
    DO_SET_SERVO / DO_GRIPPER move the arm and gripper of the plant). A mission started on the ground
    without a takeoff item first climbs to MIS_TAKEOFF_ALT, as PX4 does. Frame: local NED with home at
    the origin; AMSL altitude = home altitude - z.

    Arm mapping (flatuav): DO_SET_SERVO on instance FLAT_ARM_SERVO sets the arm angle
    ``alpha = (pwm - 1500) / 500 * pi/2`` rad (1000..2000 us = -90..+90 deg, clipped to the vehicle's
    arm limits); on FLAT_GRIP_SERVO, pwm >= 1500 closes the gripper. DO_GRIPPER grab/release closes
    or opens it.
    """

    def __init__(self, params: ParamStore, home: Home, events: NavEvents,
                 arm_limits_rad: tuple[float, float] = (-math.pi / 2, math.pi / 2)) -> None:
        self.params = params
        self.home = home
        self.events = events
        self.arm_limits = arm_limits_rad
        self.ref = ReferenceMover(np.zeros(3))
        self.mission: list[mi.StoredItem] = []
        self.seq = 0
        self.hold_target = np.zeros(3)
        self.yaw_target = 0.0
        self.offboard: OffboardSetpoint | None = None
        self._item_phase = "start"  # start | going | holding
        self._hold_until = 0.0
        self._takeoff_alt_m = 2.5
        self._rtl_phase = "climb"
        self._mission_takeoff_done = False

    # -- helpers ---------------------------------------------------------------------------
    def _speeds(self, status: Status) -> tuple[float, float, float]:
        cruise = status.cruise_speed_m_s or float(self.params.get("MPC_XY_CRUISE"))
        cruise = min(cruise, float(self.params.get("MPC_XY_VEL_MAX")))
        return cruise, float(self.params.get("MPC_Z_VEL_MAX_UP")), float(
            self.params.get("MPC_Z_VEL_MAX_DN"))

    def item_target_ned(self, item: mi.StoredItem, current_ned: np.ndarray) -> np.ndarray:
        """Local NED of a position item; NaN/0 lat-lon keeps the current horizontal position."""
        target = np.array(current_ned, dtype=float)
        if item.frame in mi.GLOBAL_FRAMES and not (item.x == 0 and item.y == 0):
            target[0], target[1] = self.home.to_ned(item.lat_deg, item.lon_deg)
        if math.isfinite(item.z):
            if item.frame in mi.RELATIVE_ALT_FRAMES:
                target[2] = -item.z
            else:
                target[2] = self.home.alt_m - item.z
        return target

    def set_mission(self, items: list[mi.StoredItem], current_seq: int) -> None:
        self.mission = list(items)
        self.seq = current_seq
        self._item_phase = "start"

    def set_current(self, seq: int) -> None:
        self.seq = seq
        self._item_phase = "start"

    # -- mode entry ------------------------------------------------------------------------
    def enter(self, mode: FlightMode, status: Status, position: np.ndarray, yaw: float) -> None:
        """Prepare for ``mode`` given the vehicle's position (NED, m) and yaw (rad)."""
        if mode in (FlightMode.AUTO_LOITER, FlightMode.POSCTL, FlightMode.ALTCTL,
                    FlightMode.MANUAL, FlightMode.STABILIZED, FlightMode.AUTO_READY):
            self.hold_target = np.array(position, dtype=float)
            if status.landed_state == ON_GROUND:
                self.hold_target[2] = GROUND_Z_M
            self.yaw_target = yaw
        elif mode == FlightMode.AUTO_TAKEOFF:
            alt = float(self.params.get("MIS_TAKEOFF_ALT"))
            self.hold_target = np.array([position[0], position[1], -alt])
            self.yaw_target = yaw
        elif mode == FlightMode.AUTO_RTL:
            self._rtl_phase = "climb"
        elif mode == FlightMode.AUTO_LAND:
            self.hold_target = np.array([position[0], position[1], GROUND_Z_M])
        elif mode == FlightMode.AUTO_MISSION:
            self._item_phase = "start"
            self._mission_takeoff_done = status.landed_state != ON_GROUND
            status.mission_finished = False
        if status.landed_state != ON_GROUND or not status.armed:
            return
        self.ref.reset(position)

    # -- per tick --------------------------------------------------------------------------
    def update(self, t_s: float, dt_s: float, status: Status, position: np.ndarray,
               velocity: np.ndarray, yaw: float) -> Target:
        """The setpoint for this tick; may change ``status`` (mode after takeoff, landing)."""
        mode = status.mode
        goal = self.hold_target
        land_descent = False
        if mode == FlightMode.OFFBOARD and self.offboard is not None:
            return self._offboard_target(dt_s, status, position, yaw)
        if mode == FlightMode.AUTO_TAKEOFF:
            goal = self.hold_target
            if abs(position[2] - goal[2]) < float(self.params.get("NAV_MC_ALT_RAD")):
                status.landed_state = IN_AIR
                status.mode = FlightMode.AUTO_LOITER
                self.enter(FlightMode.AUTO_LOITER, status, goal, self.yaw_target)
        elif mode == FlightMode.AUTO_MISSION:
            goal, land_descent = self._mission_goal(t_s, status, position)
        elif mode == FlightMode.AUTO_RTL:
            goal, land_descent = self._rtl_goal(position)
        elif mode == FlightMode.AUTO_LAND:
            goal, land_descent = self.hold_target, True
        if status.armed and status.landed_state == ON_GROUND and goal[2] < GROUND_Z_M - 0.05:
            status.landed_state = TAKEOFF
            self.ref.reset(position)
        cruise, up, down = self._speeds(status)
        if land_descent:
            down = float(self.params.get("MPC_LAND_SPEED"))
            if status.landed_state == IN_AIR:
                status.landed_state = LANDING
        if status.landed_state == TAKEOFF:
            up = min(up, float(self.params.get("MPC_TKO_SPEED")))
            if position[2] < -1.0:
                status.landed_state = IN_AIR
        self.ref.step(goal, dt_s, cruise, up, down)
        return Target(self.ref.position.copy(), self.ref.velocity.copy(),
                      self.ref.acceleration.copy(), self.yaw_target,
                      status.arm_angle_setpoint_rad, status.gripper)

    def _offboard_target(self, dt_s, status, position, yaw) -> Target:
        sp = self.offboard
        assert sp is not None
        if sp.position is not None:
            pos = sp.position.copy()
            vel = sp.velocity.copy() if sp.velocity is not None else np.zeros(3)
        else:
            vel = sp.velocity.copy() if sp.velocity is not None else np.zeros(3)
            pos = self.ref.position + vel * dt_s
        acc = sp.acceleration.copy() if sp.acceleration is not None else np.zeros(3)
        if sp.yaw_rad is not None:
            self.yaw_target = sp.yaw_rad
        elif sp.yaw_rate_rad_s is not None:
            self.yaw_target = self.yaw_target + sp.yaw_rate_rad_s * dt_s
        pos[2] = min(pos[2], GROUND_Z_M)
        if status.armed and status.landed_state == ON_GROUND and pos[2] < GROUND_Z_M - 0.05:
            status.landed_state = IN_AIR
        self.ref.position = pos
        self.ref.velocity = vel
        self.ref.acceleration = acc
        return Target(pos, vel, acc, self.yaw_target, status.arm_angle_setpoint_rad,
                      status.gripper)

    def _rtl_goal(self, position: np.ndarray) -> tuple[np.ndarray, bool]:
        return_alt = float(self.params.get("RTL_RETURN_ALT"))
        cruise_z = min(position[2], -return_alt) if self._rtl_phase == "climb" else position[2]
        if self._rtl_phase == "climb":
            goal = np.array([position[0], position[1], cruise_z])
            self.hold_target = goal
            if abs(position[2] - cruise_z) < 0.8 or position[2] <= -return_alt:
                self._rtl_phase = "return"
                self.hold_target = np.array([0.0, 0.0, min(position[2], -return_alt)])
            return self.hold_target, False
        if self._rtl_phase == "return":
            if math.hypot(position[0], position[1]) < 1.0:
                self._rtl_phase = "land"
                self.hold_target = np.array([0.0, 0.0, GROUND_Z_M])
            return self.hold_target, False
        return np.array([0.0, 0.0, GROUND_Z_M]), True

    # -- mission ---------------------------------------------------------------------------
    def _mission_goal(self, t_s: float, status: Status, position: np.ndarray):
        if not self._mission_takeoff_done:
            first = self.mission[self.seq] if self.seq < len(self.mission) else None
            if first is not None and first.command == M.MAV_CMD_NAV_TAKEOFF:
                self._mission_takeoff_done = True
            else:
                alt = float(self.params.get("MIS_TAKEOFF_ALT"))
                goal = np.array([position[0], position[1], -alt])
                if abs(position[2] + alt) < float(self.params.get("NAV_MC_ALT_RAD")):
                    self._mission_takeoff_done = True
                self.hold_target = goal
                return goal, False
        for _ in range(len(self.mission) + 1):  # DO items run in the same tick
            if self.seq >= len(self.mission):
                return self.hold_target, False
            item = self.mission[self.seq]
            if item.command in mi.NAV_POSITION_COMMANDS or item.command in (
                M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_NAV_DELAY
            ):
                result = self._nav_item(t_s, item, status, position)
                if result is not None:
                    return result
            else:
                self._do_item(item, status)
                self._advance(status)
        return self.hold_target, False

    def _nav_item(self, t_s, item, status, position):
        """Fly a NAV item; return (goal, land) while busy, None once done and advanced."""
        cmd = item.command
        if self._item_phase == "start":
            if cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                self.hold_target = np.array([0.0, 0.0, position[2]])
            elif cmd == M.MAV_CMD_NAV_DELAY:
                self.hold_target = np.array(position, dtype=float)
            else:
                target = self.item_target_ned(item, self.hold_target if status.flying
                                              else position)
                if cmd == M.MAV_CMD_NAV_LAND:
                    target[2] = self.hold_target[2] if status.flying else position[2]
                if cmd == M.MAV_CMD_NAV_TAKEOFF:
                    target[:2] = position[:2]
                self.hold_target = target
                if math.isfinite(item.param4) and cmd != M.MAV_CMD_NAV_TAKEOFF:
                    self.yaw_target = math.radians(item.param4)
                elif cmd == M.MAV_CMD_NAV_WAYPOINT:
                    d = target[:2] - position[:2]
                    if math.hypot(*d) > 1.0:
                        self.yaw_target = math.atan2(d[1], d[0])
            self._item_phase = "going"
            self.events.current_changed(self.seq)
        if self._item_phase == "going":
            if cmd == M.MAV_CMD_NAV_LAND:
                if math.hypot(*(self.hold_target[:2] - position[:2])) < 0.5:
                    self._item_phase = "landing"
                    self.hold_target = np.array([self.hold_target[0], self.hold_target[1],
                                                 GROUND_Z_M])
                return self.hold_target, False
            if cmd == M.MAV_CMD_NAV_DELAY:
                delay = item.param1 if math.isfinite(item.param1) else 0.0
                self._hold_until = t_s + max(0.0, delay)
                self._item_phase = "holding"
            elif cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                if math.hypot(position[0], position[1]) < 1.0:
                    self.hold_target = np.array([0.0, 0.0, GROUND_Z_M])
                    self._item_phase = "landing"
                return self.hold_target, False
            elif self._reached(item, position):
                hold = item.param1 if cmd in (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME) \
                    else 0.0
                self._hold_until = t_s + (hold if math.isfinite(hold) else 0.0)
                self._item_phase = "holding"
            else:
                return self.hold_target, False
        if self._item_phase == "landing":
            if status.landed_state == ON_GROUND:
                self._item_done(status)
                return None
            return self.hold_target, True
        if self._item_phase == "holding":
            if cmd == M.MAV_CMD_NAV_LOITER_UNLIM or t_s < self._hold_until:
                return self.hold_target, False
            if not item.autocontinue:
                self.events.item_reached(self.seq)
                self._item_phase = "stopped"
                return self.hold_target, False
            self._item_done(status)
            return None
        return self.hold_target, False  # stopped (autocontinue = 0)

    def _reached(self, item, position) -> bool:
        radius = item.param2 if (item.command == M.MAV_CMD_NAV_WAYPOINT
                                 and math.isfinite(item.param2) and item.param2 > 0) \
            else float(self.params.get("NAV_ACC_RAD"))
        alt_rad = float(self.params.get("NAV_MC_ALT_RAD"))
        horizontal = math.hypot(*(self.hold_target[:2] - position[:2]))
        vertical = abs(self.hold_target[2] - position[2])
        if item.command == M.MAV_CMD_NAV_TAKEOFF:
            return vertical < alt_rad
        return horizontal < radius and vertical < alt_rad

    def _item_done(self, status: Status) -> None:
        self.events.item_reached(self.seq)
        self._advance(status)

    def _advance(self, status: Status) -> None:
        self._item_phase = "start"
        if self.seq + 1 >= len(self.mission):
            self.seq = len(self.mission)
            status.mission_finished = True
            self.events.mission_finished()
            return
        self.seq += 1
        self.events.current_changed(self.seq)

    def _do_item(self, item: mi.StoredItem, status: Status) -> None:
        apply_do_command(item.command, (item.param1, item.param2, item.param3), status,
                         self.params, self.arm_limits)


def apply_do_command(command: int, p: tuple[float, float, float], status: Status,
                     params: ParamStore, arm_limits: tuple[float, float]) -> bool:
    """DO_CHANGE_SPEED / DO_SET_SERVO / DO_GRIPPER from a mission item or a COMMAND_LONG."""
    if command == M.MAV_CMD_DO_CHANGE_SPEED:
        speed = p[1]
        if not math.isfinite(speed) or speed > 100.0:
            return False
        status.cruise_speed_m_s = None if speed < 0 else max(0.1, speed)
        return True
    if command == M.MAV_CMD_DO_SET_SERVO:
        if not (math.isfinite(p[0]) and math.isfinite(p[1])) or not 1 <= p[0] <= 16:
            return False
        instance, pwm = int(p[0]), float(p[1])
        if 1 <= instance <= 3:
            status.servo_pulse_us[instance - 1] = pwm
        if instance == int(params.get("FLAT_ARM_SERVO")):
            status.arm_angle_setpoint_rad = pwm_to_arm_angle(pwm, *arm_limits)
        if instance == int(params.get("FLAT_GRIP_SERVO")):
            status.gripper = 1.0 if pwm >= 1500.0 else 0.0
        return True
    if command == M.MAV_CMD_DO_GRIPPER:
        if p[1] == M.GRIPPER_ACTION_GRAB:
            status.gripper = 1.0
        elif p[1] == M.GRIPPER_ACTION_RELEASE:
            status.gripper = 0.0
        else:
            return False
        return True
    return True  # gimbal/mount items: accepted, nothing to move
