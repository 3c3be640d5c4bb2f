"""Flight rules of the built-in vehicle: ground hold, landing detection, failsafes, battery.

A mixin of :class:`flatuav.hil.vehicle.core.BuiltinVehicle` (its methods share the vehicle's state, listed
below as annotations): holding the plant at rest on the ground while disarmed or landed, PX4-like
landing detection, the failsafes checked every tick (offboard signal lost -> hold,
``COM_DISARM_LAND`` auto-disarm after landing, ``COM_DISARM_PRFLT`` disarm without takeoff), the
mode switch and disarm hooks the commander calls, and the battery model (current from the
rotor forces, capacity :data:`BATTERY_CAPACITY_MAH`). Frames: local NED, home at the origin.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from ..closed_loop import ClosedLoop, VehicleState
from . import telemetry as tm
from .navigator import GROUND_Z_M
from .px4_modes import FlightMode
from .status import ON_GROUND, Status, Target

if TYPE_CHECKING:
    from .arm_driver import ArmDriver
    from .link import MavlinkLink
    from .navigator import Navigator
    from .params import ParamStore

M = mavlink2
BATTERY_CAPACITY_MAH = 5000.0
BATTERY_CELLS = 4


class FlightRules:
    """Ground hold, landing detection, failsafes, mode switch / disarm and battery (mixin)."""

    # state of the vehicle these methods read and write (set in BuiltinVehicle.__init__)
    t_s: float
    state: VehicleState
    status: Status
    target: Target
    plant: ClosedLoop
    params: ParamStore
    navigator: Navigator
    arm_driver: ArmDriver | None
    battery_consumed_mah: float
    battery_current_a: float
    links: list[MavlinkLink]
    # and statustext, snapshot, _broadcast of hil.vehicle.mavlink_io.MavlinkEndpoint

    # -- plant helpers -----------------------------------------------------------------------
    def _ground_state(self) -> None:
        """Hold the vehicle at rest on the ground where it is (plant not stepped)."""
        s = self.state
        pos = np.array(s.position_ned_m, dtype=float)
        pos[2] = GROUND_Z_M
        yaw = tm.quat_to_euler(s.quaternion_wxyz)[2]
        self.plant.reset(tuple(pos), yaw, float(self.status.arm_angle_setpoint_rad))
        st = self.plant.state
        self.state = VehicleState(self.t_s, st.position_ned_m, np.zeros(3), np.zeros(3),
                                  st.quaternion_wxyz, np.zeros(3), st.arm_angle_rad, 0.0,
                                  np.zeros(4))

    def _detect_landing(self) -> None:
        st = self.status
        z = float(self.state.position_ned_m[2])
        vz = float(self.state.velocity_ned_m_s[2])
        descending_to_ground = self.target.position_ned_m[2] >= GROUND_Z_M - 0.05
        if z >= GROUND_Z_M - 0.05 and (descending_to_ground or vz > 0.5) and st.landed_state != \
                ON_GROUND and not (st.landed_state == 3 and vz < 0):
            st.landed_state = ON_GROUND
            st.landed_since_s = self.t_s
            self._ground_state()
            self.statustext("Landing detected", M.MAV_SEVERITY_INFO)

    def position_yaw(self) -> tuple[np.ndarray, float]:
        return (np.array(self.state.position_ned_m, dtype=float),
                tm.quat_to_euler(self.state.quaternion_wxyz)[2])

    def _battery(self, dt: float) -> None:
        forces = np.asarray(self.state.rotor_forces_n)
        self.battery_current_a = 0.4 + 1.1 * float(forces.sum())  # ~20 A in hover
        self.battery_consumed_mah += self.battery_current_a * dt / 3.6

    def _battery_fraction(self) -> float:
        return max(0.0, 1.0 - self.battery_consumed_mah / BATTERY_CAPACITY_MAH)

    # -- commander hooks and failsafes -------------------------------------------------------
    def switch_mode(self, mode: FlightMode) -> None:
        st = self.status
        pos, yaw = self.position_yaw()
        st.mode = mode
        st.failsafe = ""
        if self.arm_driver is not None and mode == FlightMode.OFFBOARD and st.flying:
            self.arm_driver.start(self.t_s)
        self.navigator.enter(mode, st, pos, yaw)
        self._broadcast(tm.build(M.MAVLINK_MSG_ID_HEARTBEAT, self.links[0].mav, self.snapshot()),
                        M.MAVLINK_MSG_ID_HEARTBEAT)

    def disarm_now(self, reason: str) -> None:
        st = self.status
        st.armed = False
        if st.landed_state != ON_GROUND:
            self.statustext("Disarmed in air", M.MAV_SEVERITY_CRITICAL)
        st.landed_state = ON_GROUND
        self._ground_state()
        self.statustext(reason, M.MAV_SEVERITY_INFO)

    def offboard_stream_ok(self) -> bool:
        sp = self.navigator.offboard
        return sp is not None and self.t_s - sp.received_s <= float(
            self.params.get("COM_OF_LOSS_T"))

    def _failsafes(self) -> None:
        st = self.status
        if st.mode == FlightMode.OFFBOARD and not self.offboard_stream_ok():
            self.statustext("Failsafe activated: offboard signal lost, holding",
                            M.MAV_SEVERITY_CRITICAL)
            self.switch_mode(FlightMode.AUTO_LOITER)
            st.failsafe = "offboard_lost"
        if st.armed and st.landed_state == ON_GROUND:
            if st.landed_since_s > st.armed_since_s:
                if self.t_s - st.landed_since_s > float(self.params.get("COM_DISARM_LAND")):
                    self.disarm_now("Disarmed: landed")
            elif self.t_s - st.armed_since_s > 10.0 and st.mode not in (
                    FlightMode.AUTO_TAKEOFF, FlightMode.AUTO_MISSION, FlightMode.OFFBOARD):
                self.disarm_now("Disarmed: no takeoff (COM_DISARM_PRFLT)")
