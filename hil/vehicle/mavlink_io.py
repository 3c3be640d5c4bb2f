"""The MAVLink side of the built-in vehicle: message dispatch, sending, telemetry streams.

A mixin of :class:`flatuav.hil.vehicle.core.BuiltinVehicle` (its methods share the vehicle's state, listed
below as annotations): routing each received message to the commander, parameter store, mission
server, offboard decoder, TIMESYNC and PING answers; sending to one link or all of them (nothing
once closed); the telemetry :class:`flatuav.hil.vehicle.telemetry.Snapshot` of the vehicle and the
streams due on each link (plus a heartbeat every wall-clock second, which MAVSDK needs); and
STATUSTEXT events. Frames: local NED, body FRD.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from . import telemetry as tm
from .flight_rules import BATTERY_CELLS
from .offboard import decode_global_int, decode_local_ned

if TYPE_CHECKING:
    from flatuav.geodesy import Home

    from ..closed_loop import ClosedLoop, VehicleState
    from .commander import Commander
    from .link import MavlinkLink
    from .mission_protocol import MissionServer
    from .navigator import Navigator
    from .params import ParamStore
    from .recorder import Recorder
    from .status import Status

M = mavlink2


class MavlinkEndpoint:
    """Dispatch of received MAVLink messages, sending, telemetry and STATUSTEXT (mixin)."""

    # state of the vehicle these methods read and write (set in BuiltinVehicle.__init__)
    t_s: float
    home: Home
    state: VehicleState
    status: Status
    plant: ClosedLoop
    params: ParamStore
    navigator: Navigator
    commander: Commander
    missions: MissionServer
    recorder: Recorder | None
    links: list[MavlinkLink]
    schedules: dict[str, tm.StreamSchedule]
    events: list[tuple[float, str]]
    battery_consumed_mah: float
    battery_current_a: float
    _current_link: MavlinkLink | None
    _closed: bool
    _last_wall_heartbeat: float
    # and position_yaw, _battery_fraction of hil.vehicle.flight_rules.FlightRules

    # -- MAVLink -----------------------------------------------------------------------------
    def _send(self, link: MavlinkLink, msg) -> None:
        if msg is not None and not self._closed:
            link.send(msg)

    def _broadcast(self, msg, msg_id: int) -> None:
        for link in self.links:
            self._send(link, msg)

    def _broadcast_each(self, make) -> None:
        for link in self.links:
            self._send(link, make(link))

    def _on_traffic(self, link: str, direction: str, data: bytes) -> None:
        if self.recorder is not None and not self.recorder.closed:
            self.recorder.add_raw(link, direction, data, self.t_s)

    def set_message_interval(self, msg_id: int, interval_us: float) -> bool:
        link = self._current_link or self.links[0]
        return self.schedules[link.name].set_interval(msg_id, interval_us)

    def send_requested(self, msg_id: int, param2: float) -> bool:
        link = self._current_link or self.links[0]
        if msg_id == M.MAVLINK_MSG_ID_MISSION_CURRENT:
            self.missions.send_current(link)
            return True
        msg = tm.build(msg_id, link.mav, self.snapshot())
        if msg is None:
            return False
        self._send(link, msg)
        return True

    def _dispatch(self, msg, link: MavlinkLink) -> None:
        self._current_link = link
        kind = msg.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            result = self.commander.handle(msg)
            if result is not None:
                self._send(link, link.mav.command_ack_encode(
                    msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))
        elif kind.startswith("PARAM_"):
            if getattr(msg, "target_system", 1) in (0, 1):
                for reply in self.params.handle(msg, link.mav):
                    self._send(link, reply)
        elif kind.startswith("MISSION_"):
            self.missions.handle(msg, link)
        elif kind in ("SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT"):
            self._offboard(msg)
        elif kind == "TIMESYNC":
            if msg.tc1 == 0:
                self._send(link, link.mav.timesync_encode(int(self.t_s * 1e9), msg.ts1))
        elif kind == "PING":
            if msg.target_system == 0:
                self._send(link, link.mav.ping_encode(msg.time_usec, msg.seq,
                                                      msg.get_srcSystem(),
                                                      msg.get_srcComponent()))
        self._current_link = None

    def _offboard(self, msg) -> None:
        if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
            here, yaw = self.position_yaw()
            sp = decode_local_ned(msg, self.t_s, here, yaw)
        else:
            sp = decode_global_int(msg, self.t_s, self.home)
        if sp is not None:
            self.navigator.offboard = sp

    # -- telemetry ---------------------------------------------------------------------------
    def snapshot(self) -> tm.Snapshot:
        s, st = self.state, self.status
        vp = self.plant.vehicle
        frac = self._battery_fraction()
        cell_v = 3.5 + 0.7 * frac
        thrust = float(np.sum(s.rotor_forces_n)) / (4.0 * vp.max_rotor_force_n)
        return tm.Snapshot(
            t_s=self.t_s, position_ned_m=s.position_ned_m, velocity_ned_m_s=s.velocity_ned_m_s,
            quaternion_wxyz=s.quaternion_wxyz,
            angular_velocity_frd_rad_s=s.angular_velocity_frd_rad_s, armed=st.armed,
            mode=st.mode, landed_state=st.landed_state, failsafe=bool(st.failsafe),
            battery_voltage_v=cell_v * BATTERY_CELLS, battery_current_a=self.battery_current_a,
            battery_consumed_mah=self.battery_consumed_mah,
            battery_remaining_pct=100.0 * frac, thrust_fraction=thrust,
            mission_seq=self.missions.current_seq,
            mission_total=len(self.missions.lists[0]), mission_finished=st.mission_finished,
            servo_pulse_us=tuple(st.servo_pulse_us), home=self.home,
        )

    def _send_telemetry(self) -> None:
        snap = None
        now = time.monotonic()
        wall_hb = now - self._last_wall_heartbeat > 1.0
        for link in self.links:
            due = self.schedules[link.name].due(self.t_s)
            if wall_hb and M.MAVLINK_MSG_ID_HEARTBEAT not in due:
                due.append(M.MAVLINK_MSG_ID_HEARTBEAT)  # MAVSDK drops a link after 3 s wall
            if not due:
                continue
            snap = snap or self.snapshot()
            for msg_id in due:
                if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
                    self._last_wall_heartbeat = now
                self._send(link, tm.build(msg_id, link.mav, snap))

    def statustext(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> None:
        self.events.append((self.t_s, text))
        if self.recorder is not None and not self.recorder.closed:
            self.recorder.add_text(self.t_s, severity, text)
        for link in self.links:
            self._send(link, link.mav.statustext_encode(severity, text.encode()[:50]))
