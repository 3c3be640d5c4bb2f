"""The built-in vehicle's MAVLink endpoint: its UDP links, routing of received messages, telemetry
streams and STATUSTEXT. Units and frames are MAVLink's (local NED, body FRD)."""

from __future__ import annotations

import collections
import math
import select
import time
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink2

from . import telemetry as tm
from .clock import LOCKSTEP_EPOCH_US, ClockGate
from .commander import ACCEPTED, DENIED, UNSUPPORTED, Commander, addressed_to_us, command_params
from .config import VehicleConfig
from .control import VehicleControl
from .link import MavlinkLink
from .mission_protocol import MissionServer
from .offboard import decode_global_int, decode_local_ned
from .params import ParamStore

M = mavlink2
#: Commands the endpoint answers itself (PX4: ``MavlinkReceiver``, not the commander).
STREAM_COMMANDS = (M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_CMD_REQUEST_MESSAGE,
                   M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES)


def open_links(cfg: VehicleConfig,
               on_traffic: Callable[[str, str, bytes], None] | None) -> list[MavlinkLink]:
    """The ``api`` link and, if configured, the ``gcs`` link; none left open if a port is taken.

    Raises
    ------
    OSError
        A local port cannot be bound.
    """
    links: list[MavlinkLink] = []
    try:
        links.append(MavlinkLink(
            "api", cfg.api_local_port, cfg.api_remote, bind_host=cfg.bind_host,
            loss_fraction=cfg.loss_fraction, loss_model=cfg.loss_model, seed=cfg.seed,
            on_traffic=on_traffic))
        if cfg.gcs_local_port is not None:
            links.append(MavlinkLink(
                "gcs", cfg.gcs_local_port, cfg.gcs_remote, bind_host=cfg.bind_host,
                loss_fraction=cfg.loss_fraction, loss_model=cfg.loss_model,
                seed=cfg.seed + 1, on_traffic=on_traffic))
    except OSError:
        for link in links:
            link.close()
        raise
    return links


class MavlinkEndpoint:
    """Receives on the vehicle's links, answers or routes each message, sends its telemetry.

    Routing: commands to the :class:`~flatuav.hil.vehicle.commander.Commander` (stream commands
    answered here), PARAM_* to the parameter store, MISSION_* to the mission server, offboard
    setpoints (SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT) to the vehicle, SYSTEM_TIME clock
    grants to the lockstep ``clock`` (:mod:`flatuav.hil.vehicle.clock`; None: not in lockstep,
    SYSTEM_TIME is ignored); TIMESYNC and PING are answered here. Telemetry: the streams due on
    each link's schedule (simulated clock) plus a heartbeat every wall-clock second, which MAVSDK
    needs (also while a lockstep clock is held), and one at once to a client heard for the first
    time. Nothing is sent once closed.
    """

    def __init__(self, links: list[MavlinkLink], vehicle: VehicleControl, commander: Commander,
                 params: ParamStore, missions: MissionServer, clock: ClockGate | None = None) -> None:
        self.links = links
        self.vehicle = vehicle
        self.commander = commander
        self.params = params
        self.missions = missions
        self.clock = clock
        self.heard_wall_s = {link.name: time.monotonic() for link in links}  # last datagram from a client
        self.pending: collections.deque = collections.deque()  # (link, message) received, not handled yet
        self.schedules = {
            link.name: tm.StreamSchedule(tm.ONBOARD_RATES_HZ if link.name == "api"
                                         else tm.NORMAL_RATES_HZ)
            for link in links
        }
        self.handler_errors: list[str] = []  # exceptions raised while handling a message
        self.closed = False
        self._socks = [link.sock for link in links]
        self._by_fd = {link.sock.fileno(): link for link in links}
        self._last_wall_heartbeat = 0.0

    # -- sending -----------------------------------------------------------------------------
    def send(self, link: MavlinkLink, msg) -> None:
        """Send ``msg`` (None: nothing) on ``link`` unless closed."""
        if msg is not None and not self.closed:
            link.send(msg)

    def broadcast(self, msg) -> None:
        """Send the same message on every link."""
        for link in self.links:
            self.send(link, msg)

    def broadcast_each(self, make: Callable[[MavlinkLink], object]) -> None:
        """Send ``make(link)`` (encoded with that link's sequence numbers) on every link."""
        for link in self.links:
            self.send(link, make(link))

    def send_statustext(self, text: str, severity: int) -> None:
        """A STATUSTEXT (text cut to 50 bytes) on every link."""
        for link in self.links:
            self.send(link, link.mav.statustext_encode(severity, text.encode()[:50]))

    def begin_batch(self) -> None:
        """Collect what goes out on each link into as few datagrams as fit, until :meth:`flush`."""
        for link in self.links:
            link.begin_batch()

    def batched(self) -> int:
        """Messages collected on all links since :meth:`begin_batch`."""
        return sum(link.batched for link in self.links)

    def flush(self) -> None:
        """Send what each link collected since :meth:`begin_batch`."""
        for link in self.links:
            link.flush()

    def close(self) -> None:
        """Stop sending and close the sockets."""
        self.closed = True
        for link in self.links:
            link.close()

    # -- receiving ---------------------------------------------------------------------------
    def poll(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for datagrams and handle them; False if the sockets failed.

        A message whose handling raises is recorded in :attr:`handler_errors` (a command is then
        answered MAV_RESULT_FAILED); one bad message does not stop the vehicle. With a lockstep
        clock that a client drives, what that client sent after a grant is handled once the vehicle
        has stepped to it: the messages wait in :attr:`pending` (a client may send several steps
        ahead: the setpoint for the next step, its grant, ...), so each step gets the messages its
        client sent for it, in order.
        """
        pending = self.pending
        try:
            ready, _, _ = select.select(self._socks, [], [], 0.0 if pending else max(0.0, timeout_s))
        except (OSError, ValueError):
            return False
        for sock in ready:
            link = self._by_fd[sock.fileno()]
            msgs = link.receive()
            if msgs:
                self.heard_wall_s[link.name] = time.monotonic()
            if link.new_partner:  # tell a new client at once who we are (MAVSDK waits for it)
                link.new_partner = False
                self.send(link, tm.build(M.MAVLINK_MSG_ID_HEARTBEAT, link.mav, self.vehicle.snapshot()))
            pending.extend((link, msg) for msg in msgs)
        clock = self.clock
        self.begin_batch()
        try:
            self._handle_pending(pending, clock)
        finally:
            self.flush()
        return True

    def _handle_pending(self, pending, clock: ClockGate | None) -> None:
        while pending:
            if clock is not None and clock.driver is not None and clock.may_step(self.vehicle.t_s):
                break  # what came after a grant is handled once the vehicle is there
            link, msg = pending.popleft()
            try:
                self.dispatch(msg, link)
            except Exception as exc:  # one bad message must not stop the vehicle
                self.handler_errors.append(f"{msg.get_type()}: {exc!r}")
                if msg.get_type() in ("COMMAND_LONG", "COMMAND_INT"):
                    self.send(link, link.mav.command_ack_encode(
                        msg.command, M.MAV_RESULT_FAILED, 0, 0, msg.get_srcSystem(),
                        msg.get_srcComponent()))

    def dispatch(self, msg, link: MavlinkLink) -> None:
        """Answer or route one received message (see the class docstring)."""
        kind = msg.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            result = self._command(msg, link)
            if result is not None:
                self.send(link, link.mav.command_ack_encode(
                    msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))
        elif kind.startswith("PARAM_"):
            if getattr(msg, "target_system", 1) in (0, 1):
                for reply in self.params.handle(msg, link.mav):
                    self.send(link, reply)
        elif kind.startswith("MISSION_"):
            self.missions.handle(msg, link)
        elif kind in ("SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT"):
            self._offboard(msg)
        elif kind == "SYSTEM_TIME":
            if self.clock is not None:
                self.clock.grant(link.name, int(msg.time_unix_usec), int(msg.time_boot_ms))
        elif kind == "TIMESYNC":
            if msg.tc1 == 0:
                self.send(link, link.mav.timesync_encode(int(self.vehicle.t_s * 1e9), msg.ts1))
        elif kind == "PING":
            if msg.target_system == 0:
                self.send(link, link.mav.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(),
                                                     msg.get_srcComponent()))

    def _command(self, msg, link: MavlinkLink) -> int | None:
        if not addressed_to_us(msg):
            return None
        cmd = int(msg.command)
        if cmd not in STREAM_COMMANDS:
            return self.commander.handle(msg)
        p = command_params(msg)
        if cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:  # p1 id, p2 us; -1 off, 0 default
            if not (math.isfinite(p[0]) and math.isfinite(p[1])):
                return DENIED
            ok = self.schedules[link.name].set_interval(int(p[0]), p[1], self.vehicle.t_s)
            return ACCEPTED if ok else UNSUPPORTED
        if cmd == M.MAV_CMD_REQUEST_MESSAGE:  # p1 id
            if not math.isfinite(p[0]):
                return DENIED
            return ACCEPTED if self._send_requested(link, int(p[0])) else UNSUPPORTED
        self._send_requested(link, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        return ACCEPTED

    def _send_requested(self, link: MavlinkLink, msg_id: int) -> bool:
        if msg_id == M.MAVLINK_MSG_ID_MISSION_CURRENT:
            self.missions.send_current(link)
            return True
        msg = tm.build(msg_id, link.mav, self.vehicle.snapshot())
        if msg is None:
            return False
        self.send(link, msg)
        return True

    def _offboard(self, msg) -> None:
        v = self.vehicle
        if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
            here, yaw = v.position_yaw()
            sp = decode_local_ned(msg, v.t_s, here, yaw)
        else:
            sp = decode_global_int(msg, v.t_s, v.home)
        if sp is not None:
            v.set_offboard_setpoint(sp)

    # -- telemetry ---------------------------------------------------------------------------
    def answer_clock(self) -> None:
        """SYSTEM_TIME (``time_boot_ms`` = now, ``time_unix_usec`` = the simulated real-time clock)
        to the client that drives the lockstep clock: the answer to its grant, after everything the
        vehicle sent before."""
        clock = self.clock
        if clock is None or clock.driver is None:
            return
        t_s = self.vehicle.t_s
        for link in self.links:
            if link.name == clock.driver:
                self.send(link, link.mav.system_time_encode(LOCKSTEP_EPOCH_US + int(round(t_s * 1e6)),
                                                            int(round(t_s * 1000)) & 0xFFFFFFFF))
        clock.answer_due = False

    def send_wall_heartbeat(self) -> None:
        """A HEARTBEAT on every link if none went out for a wall-clock second (while the clock is held)."""
        now = time.monotonic()
        if now - self._last_wall_heartbeat > 1.0:
            self._last_wall_heartbeat = now
            snap = self.vehicle.snapshot()
            for link in self.links:
                self.send(link, tm.build(M.MAVLINK_MSG_ID_HEARTBEAT, link.mav, snap))

    def send_telemetry(self) -> None:
        """The streams due now on each link (one snapshot shared by all of them)."""
        snap = None
        now = time.monotonic()
        wall_hb = now - self._last_wall_heartbeat > 1.0
        t_s = self.vehicle.t_s
        for link in self.links:
            due = self.schedules[link.name].due(t_s)
            if wall_hb and M.MAVLINK_MSG_ID_HEARTBEAT not in due:
                due.append(M.MAVLINK_MSG_ID_HEARTBEAT)  # MAVSDK drops a link after 3 s wall
            if not due:
                continue
            snap = snap or self.vehicle.snapshot()
            for msg_id in due:
                if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
                    self._last_wall_heartbeat = now
                buf = tm.encode(msg_id, link.mav, snap)
                if buf is not None and not self.closed:
                    link.send_packed(msg_id, buf)
