"""Arming, mode switching and the MAVLink command protocol (COMMAND_LONG / COMMAND_INT), as PX4's
commander (``src/modules/commander/Commander.cpp``, ``handle_command``). Frame: local NED.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from .control import VehicleControl
from .px4_modes import FlightMode
from .status import ON_GROUND

M = mavlink2
ACCEPTED = M.MAV_RESULT_ACCEPTED
DENIED = M.MAV_RESULT_DENIED
REJECTED = M.MAV_RESULT_TEMPORARILY_REJECTED
UNSUPPORTED = M.MAV_RESULT_UNSUPPORTED
FORCE_MAGIC = 21196.0


def _nan(x: float) -> bool:
    return not math.isfinite(x)


def addressed_to_us(msg: mavlink2.MAVLink_message) -> bool:
    """A COMMAND_LONG/COMMAND_INT for system 1 (or 0, broadcast), component 1 (or 0)."""
    return msg.target_system in (0, 1) and msg.target_component in (0, 1)


def command_params(msg: mavlink2.MAVLink_message) -> list[float]:
    """params 1-7 of a COMMAND_LONG, or of a COMMAND_INT (x, y in deg for a global frame)."""
    p = [msg.param1, msg.param2, msg.param3, msg.param4]
    if msg.get_type() == "COMMAND_INT":
        glob = msg.frame in (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT,
                             M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                             M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
        p += [msg.x * 1e-7 if glob else float(msg.x),
              msg.y * 1e-7 if glob else float(msg.y), msg.z]
    else:
        p += [msg.param5, msg.param6, msg.param7]
    return [float(x) for x in p]


class Commander:
    """Decides on commands and mode switches; the vehicle applies them.

    Every command addressed to us (system 1 or 0, component 1 or 0) gets one MAV_RESULT: an
    unknown command is MAV_RESULT_UNSUPPORTED, a parameter that must be set but is NaN gives
    MAV_RESULT_DENIED, a mode change the state forbids gives MAV_RESULT_TEMPORARILY_REJECTED (as
    PX4's ``main_state_transition`` denial). Takeoff (22) and land (21) arrive with all-NaN params
    from MAVSDK; the takeoff altitude then comes from MIS_TAKEOFF_ALT. Modes change through
    DO_SET_MODE (176: p1 with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, p2 main, p3 sub). OFFBOARD is
    refused unless setpoints already stream (younger than COM_OF_LOSS_T). The stream commands
    (SET_MESSAGE_INTERVAL, REQUEST_MESSAGE) belong to the MAVLink endpoint, as in PX4's mavlink
    module.
    """

    def __init__(self, vehicle: VehicleControl) -> None:
        self.v = vehicle

    # -- arming and modes ------------------------------------------------------------------
    def arm(self) -> int:
        st = self.v.status
        if st.armed:
            return ACCEPTED
        if st.mode in (FlightMode.AUTO_RTL, FlightMode.AUTO_LAND):
            self.v.statustext("Arming denied: switch to a manual or hold mode", M.MAV_SEVERITY_CRITICAL)
            return REJECTED
        if st.landed_state != ON_GROUND:
            return REJECTED
        self.v.arm()
        return ACCEPTED

    def disarm(self, force: bool = False) -> int:
        st = self.v.status
        if not st.armed:
            return ACCEPTED
        if st.landed_state != ON_GROUND and not force:
            self.v.statustext("Disarming denied: not landed", M.MAV_SEVERITY_CRITICAL)
            return REJECTED
        self.v.disarm("Disarmed by external command")
        return ACCEPTED

    def set_mode(self, mode: FlightMode) -> int:
        st = self.v.status
        if mode == FlightMode.OFFBOARD and not self.v.offboard_stream_ok():
            self.v.statustext("Switching to Offboard is currently not available",
                              M.MAV_SEVERITY_CRITICAL)
            return REJECTED
        if mode == FlightMode.AUTO_MISSION and not self.v.mission_count():
            self.v.statustext("Mission rejected: no mission", M.MAV_SEVERITY_CRITICAL)
            return REJECTED
        if mode in (FlightMode.AUTO_RTL, FlightMode.AUTO_LAND) and st.landed_state == ON_GROUND \
                and not st.armed:
            return REJECTED
        if mode == FlightMode.AUTO_MISSION and st.mission_finished:
            self.v.set_mission_current(0)
        self.v.switch_mode(mode)
        return ACCEPTED

    # -- commands --------------------------------------------------------------------------
    def handle(self, msg: mavlink2.MAVLink_message) -> int | None:
        """The MAV_RESULT for a COMMAND_LONG/COMMAND_INT, or None if not addressed to us."""
        if not addressed_to_us(msg):
            return None
        cmd = int(msg.command)
        p = command_params(msg)
        handler = getattr(self, f"_cmd_{cmd}", None)
        if handler is None:
            return UNSUPPORTED
        return handler(p, msg)

    def _cmd_400(self, p, msg) -> int:  # COMPONENT_ARM_DISARM
        if _nan(p[0]) or p[0] not in (0.0, 1.0):
            return DENIED
        return self.arm() if p[0] == 1.0 else self.disarm(force=p[1] == FORCE_MAGIC)

    def _cmd_176(self, p, msg) -> int:  # DO_SET_MODE
        if _nan(p[0]) or _nan(p[1]):
            return DENIED
        if not int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return DENIED
        mode = FlightMode.from_main_sub(int(p[1]), 0 if _nan(p[2]) else int(p[2]))
        if mode is None:
            return DENIED
        return self.set_mode(mode)

    def _cmd_22(self, p, msg) -> int:  # NAV_TAKEOFF
        st = self.v.status
        if st.flying:
            return REJECTED
        if not _nan(p[6]):
            rel = p[6] - self.v.home.alt_m
            if not 0.5 <= rel <= 1000.0:
                return DENIED
            self.v.set_takeoff_altitude(rel)
        self.v.switch_mode(FlightMode.AUTO_TAKEOFF)
        return ACCEPTED

    def _cmd_21(self, p, msg) -> int:  # NAV_LAND
        return self.set_mode(FlightMode.AUTO_LAND)

    def _cmd_20(self, p, msg) -> int:  # NAV_RETURN_TO_LAUNCH
        return self.set_mode(FlightMode.AUTO_RTL)

    def _cmd_17(self, p, msg) -> int:  # NAV_LOITER_UNLIM: hold
        return self.set_mode(FlightMode.AUTO_LOITER)

    def _cmd_300(self, p, msg) -> int:  # MISSION_START
        if not _nan(p[0]) and p[0] >= 0:
            if not self.v.set_mission_current(int(p[0])):
                return DENIED
        return self.set_mode(FlightMode.AUTO_MISSION)

    def _cmd_224(self, p, msg) -> int:  # DO_SET_MISSION_CURRENT
        if _nan(p[0]) or not self.v.jump_to_mission_item(int(p[0])):
            return DENIED
        return ACCEPTED

    def _cmd_192(self, p, msg) -> int:  # DO_REPOSITION (lat p5, lon p6, AMSL alt p7, yaw p4)
        st = self.v.status
        if not st.flying:
            return REJECTED
        pos, yaw = self.v.position_yaw()
        target = np.array(pos, dtype=float)
        if not (_nan(p[4]) or _nan(p[5])):
            if abs(p[4]) > 90 or abs(p[5]) > 180:
                return DENIED
            target[0], target[1] = self.v.home.to_ned(p[4], p[5])
        if not _nan(p[6]):
            target[2] = self.v.home.alt_m - p[6]
        self.v.reposition(target, None if _nan(p[3]) else math.radians(p[3]))
        return ACCEPTED

    def _do(self, cmd: int, p) -> int:
        return ACCEPTED if self.v.apply_do_command(cmd, (p[0], p[1], p[2])) else DENIED

    def _cmd_178(self, p, msg) -> int:  # DO_CHANGE_SPEED
        return self._do(M.MAV_CMD_DO_CHANGE_SPEED, p)

    def _cmd_183(self, p, msg) -> int:  # DO_SET_SERVO
        return self._do(M.MAV_CMD_DO_SET_SERVO, p)

    def _cmd_211(self, p, msg) -> int:  # DO_GRIPPER
        return self._do(M.MAV_CMD_DO_GRIPPER, p)
