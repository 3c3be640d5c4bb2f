"""A UDP relay between a MAVLink client (MAVSDK) and PX4's API link that sees PX4 read each
setpoint and command, so the HIL bridge can hold PX4's lockstep clock until it has.
"""

from __future__ import annotations

import select
import socket
import struct
import time
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink2

from ..vehicle.fast_pack import STX_V2, packer
from .px4_process import api_link_ports
from .wire import SIGNED, frames

SET_POSITION_TARGET_LOCAL_NED_ID = mavlink2.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED
#: Requests whose reading time changes the flight: commands (arm, mode, land) and parameters.
REQUEST_IDS = frozenset({mavlink2.MAVLINK_MSG_ID_COMMAND_LONG, mavlink2.MAVLINK_MSG_ID_COMMAND_INT,
                         mavlink2.MAVLINK_MSG_ID_PARAM_SET, mavlink2.MAVLINK_MSG_ID_PARAM_REQUEST_READ})
PING_ID = mavlink2.MAVLINK_MSG_ID_PING
_XYZ = struct.Struct("<3f")  # x, y, z follow time_boot_ms in SET_POSITION_TARGET_LOCAL_NED
_PING = mavlink2.MAVLink_ping_message.unpacker
_PING_PACKER = packer(PING_ID)
RELAY_SYSTEM_ID, RELAY_COMPONENT_ID = 1, 52  # the bridge's system, a component of its own
#: PX4's API-link streams (onboard mode: src/modules/mavlink/mavlink_main.cpp,
#: ``configure_streams_to_default``, MAVLINK_MODE_ONBOARD, rates on PX4's clock) whose data the
#: flight's pilot (:mod:`flatuav.campaign.px4_flight`) never reads: it reads the armed state and
#: flight mode (HEARTBEAT), health (SYS_STATUS, HOME_POSITION), PX4's local position
#: (LOCAL_POSITION_NED), the EKF origin (GPS_GLOBAL_ORIGIN), warnings (STATUSTEXT) and the answers
#: to its commands and parameters, all still passed on (with TIMESYNC, GPS_RAW_INT and the rest).
#: These are about 340 of the ~410 datagrams PX4 sends on its API link per simulated second.
PILOT_UNREAD_STREAMS = frozenset({
    mavlink2.MAVLINK_MSG_ID_ATTITUDE,  # 100 Hz
    mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,  # 50 Hz
    mavlink2.MAVLINK_MSG_ID_HIGHRES_IMU,  # 50 Hz
    mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,  # 50 Hz
    mavlink2.MAVLINK_MSG_ID_ODOMETRY,  # 30 Hz
    mavlink2.MAVLINK_MSG_ID_ALTITUDE,  # 10 Hz
    mavlink2.MAVLINK_MSG_ID_ATTITUDE_TARGET,  # 10 Hz
    mavlink2.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,  # 10 Hz
    mavlink2.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,  # 10 Hz
    mavlink2.MAVLINK_MSG_ID_VFR_HUD,  # 10 Hz
    290, 291,  # ESC_INFO, ESC_STATUS, 10 Hz each (common.xml; not in pymavlink's common dialect)
})


@dataclass
class RelayStats:
    """What went through: datagrams each way, setpoints forwarded and acknowledged by PX4."""

    to_px4: int = 0
    to_client: int = 0
    setpoints: int = 0
    acknowledged: int = 0
    #: commands and parameter sets PX4 has read (their PING came back)
    requests_read: int = 0
    #: PINGs sent again while the clock was held because an answer was late (lost datagrams)
    pings_again: int = 0
    #: datagrams of PX4's not passed on to the client (:attr:`OffboardRelay.not_for_client`)
    kept_from_client: int = 0
    #: (x, y, z as float32 NED m, PX4's clock when forwarded, PX4's clock when PX4 had read it, s)
    #: of every setpoint, in order (MAVSDK's own wall-clock repeats of the last one included)
    setpoints_read: list[tuple[float, float, float, float, float]] = field(default_factory=list)


class OffboardRelay:
    """Relay of one PX4 instance's API link; driven by the bridge's loop (:meth:`pump`).

    Parameters
    ----------
    instance:
        PX4 instance (ports 14540/14580 + instance).
    host:
        Loopback address of PX4 and the client.
    mavlink_ports:
        The run's own UDP port map when PX4 has one (:func:`flatuav.hil.bridge.px4_process.mavlink_port_map`):
        the relay then takes PX4's API link on its ``udp_offboard_port_local`` / ``_remote``.

    Notes
    -----
    Why: PX4 SITL in lockstep runs as fast as the bridge steps it, while the client's setpoints travel
    on the wall clock (a Python thread, MAVSDK, UDP, PX4's MAVLink receiver thread). At 10x real time a
    4 ms step lasts 0.4 ms of wall time, so a setpoint the pilot sends "at t" reaches PX4's estimator
    and controllers one or more steps later, by an amount that depends on how busy the machine is:
    a different flight. With the relay in the path the bridge forwards each SET_POSITION_TARGET_LOCAL_NED
    itself, follows it with a PING request on the same link and does not send the next HIL_SENSOR until
    PX4 has answered that PING. PX4's receiver thread handles the messages of its UDP socket in order
    (``src/modules/mavlink/mavlink_receiver.cpp``: ``handle_message_set_position_target_local_ned``
    publishes ``trajectory_setpoint`` / ``offboard_control_mode`` at once, ``handle_message_ping``
    returns a PING whose target is 0/0 to its sender), so the answer proves the setpoint is published
    before PX4's clock moves on.

    Addresses (PX4 v1.14 ``ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink``): PX4's API link listens on
    ``udp_offboard_port_local`` (14580 + instance) and sends to ``udp_offboard_port_remote``
    (14540 + instance, 14549 above instance 9, or the ports of the run's own map,
    :func:`~flatuav.hil.bridge.px4_process.api_link_ports`) until it hears a partner; the relay
    binds the port PX4 sends to, so it is that partner, and serves the client on a port of its own
    (:attr:`OffboardRelay.client_url`, for MAVSDK ``udpout://``). All on 127.0.0.1.
    """

    def __init__(self, instance: int, host: str = "127.0.0.1",
                 mavlink_ports: dict[str, int] | None = None) -> None:
        px4_port, partner_port = api_link_ports(instance, mavlink_ports)
        self.px4_address = (host, px4_port)
        self.px4_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.client_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.px4_side.bind((host, partner_port))
            self.client_side.bind((host, 0))
        except OSError:
            self.close()
            raise
        for sock in (self.px4_side, self.client_side):
            sock.setblocking(False)
        # which side has datagrams, in one poll(2) with no exception: pump runs on every wake of
        # the bridge's loop (each 4 ms step at least), mostly with nothing to read on one side
        self._poller = select.poll()
        self._client_fd, self._px4_fd = self.client_side.fileno(), self.px4_side.fileno()
        for fd in (self._client_fd, self._px4_fd):
            self._poller.register(fd, select.POLLIN)
        self.client_url = f"udpout://{host}:{self.client_side.getsockname()[1]}"
        self.client_address: tuple[str, int] | None = None  # learnt from the client's first datagram
        #: source of the relay's own PINGs (its sequence number advanced per frame)
        self.mav = mavlink2.MAVLink(None, srcSystem=RELAY_SYSTEM_ID, srcComponent=RELAY_COMPONENT_ID)
        #: MAVLink message ids of PX4's streams not passed on to the client (empty: everything is):
        #: a client that reads none of them (:data:`PILOT_UNREAD_STREAMS`) saves this relay a
        #: ``sendto`` and MAVSDK a parse for each; PX4's streams themselves stay as they are.
        self.not_for_client: frozenset[int] = frozenset()
        self.stats = RelayStats()
        self._ping_seq = 0
        self._ping_sent_wall = 0.0  # time.monotonic() of the last PING sent
        self._pings_out: dict[int, tuple[list, int]] = {}  # seq -> (setpoints, requests)
        self._acked: list[tuple[float, float, float]] = []  # xyz (float32) PX4 has read, newest last
        self.now_s = 0.0  # the bridge's time, for the statistics
        self.last_from_client_wall: float | None = None  # time.monotonic() of each side's newest
        self.last_from_px4_wall: float | None = None  # datagram (for errors about a held clock)

    @property
    def sockets(self) -> list[socket.socket]:
        return [self.px4_side, self.client_side]

    @property
    def waiting_for_px4(self) -> bool:
        """True while a forwarded setpoint's PING has not come back."""
        return bool(self._pings_out)

    def acknowledged(self, xyz: tuple[float, float, float]) -> bool:
        """True once a setpoint with this position (as float32, as it went on the wire) was read
        by PX4 (its PING came back) as the newest, and no other position forwarded after it is
        still unanswered.

        Repeats of the same position may still be unanswered: MAVSDK resends the last setpoint on
        its own wall-clock timer (20 Hz), each with a PING of ours, and when PX4's answers took
        longer than that on a loaded machine there was always one outstanding: the old rule
        (nothing unanswered at all) then never held, and a client holding PX4's clock for the
        setpoint waited until the bridge gave up after 30 s (8 of 29 px4 campaign attempts at
        load 6-20). PX4 has read the position already; its repeats change nothing."""
        want = _XYZ.unpack(_XYZ.pack(*xyz))
        if not self._acked or self._acked[-1] != want:
            return False
        return all(tuple(sp[:3]) == want for setpoints, _requests in self._pings_out.values()
                   for sp in setpoints)

    def pump(self) -> int:
        """Forward every datagram waiting on either side (client's first); returns how many.

        One ``poll(2)`` says which side has a datagram, one ``recv`` takes it, and ``poll`` again
        until neither has: a ``poll`` costs a fifth of the ``recv`` that fails with EAGAIN (and its
        Python exception) that ended each side's reading before (1.1 against 5.4 µs here)."""
        moved = 0
        poll = self._poller.poll
        client_fd = self._client_fd
        ready = poll(0)
        if not ready:
            return 0
        while ready:
            for fd, _event in ready:
                if fd == client_fd:
                    try:
                        data, source = self.client_side.recvfrom(65536)
                    except (BlockingIOError, InterruptedError):
                        continue
                    self.client_address = source
                    self.last_from_client_wall = time.monotonic()
                    moved += 1
                    self._from_client(data)
                else:
                    try:
                        data = self.px4_side.recv(65536)
                    except (BlockingIOError, InterruptedError):
                        continue
                    except ConnectionRefusedError:  # PX4 not listening yet (ICMP of an earlier send)
                        continue
                    self.last_from_px4_wall = time.monotonic()
                    moved += 1
                    self._from_px4(data)
            ready = poll(0)
        return moved

    def _from_client(self, data: bytes) -> None:
        setpoints, requests = [], 0
        for msg_id, payload in frames(data):
            if msg_id == SET_POSITION_TARGET_LOCAL_NED_ID:
                setpoints.append(_XYZ.unpack(payload[4:16].ljust(12, b"\0")))
            elif msg_id in REQUEST_IDS:
                requests += 1
        self._send_px4(data)
        self.stats.to_px4 += 1
        if setpoints or requests:
            self.stats.setpoints += len(setpoints)
            self._send_ping(([(*xyz, self.now_s) for xyz in setpoints], requests))

    def _send_ping(self, waiting: tuple[list, int]) -> None:
        self._ping_seq = (self._ping_seq + 1) & 0xFFFFFFFF
        mav = self.mav
        frame = _PING_PACKER.pack(mav, (int(self.now_s * 1e6), self._ping_seq, 0, 0))
        mav.seq = (mav.seq + 1) & 0xFF
        self._pings_out[self._ping_seq] = waiting
        self._ping_sent_wall = time.monotonic()
        self._send_px4(frame)

    def px4_silent_s(self) -> float:
        """Wall seconds since PX4 last sent anything on its API link (inf if it never has)."""
        if self.last_from_px4_wall is None:
            return float("inf")
        return time.monotonic() - self.last_from_px4_wall

    def describe(self) -> str:
        """What the relay has seen, for an error about a held clock: the newest setpoint PX4 has
        read, PINGs unanswered and what they wait for, and how long ago each side last spoke."""
        now = time.monotonic()
        last = self._acked[-1] if self._acked else None
        waiting = sorted({tuple(round(c, 3) for c in sp[:3]) for setpoints, _ in self._pings_out.values()
                          for sp in setpoints})
        def ago(t: float | None) -> str:
            return "never" if t is None else f"{now - t:.1f} s ago"
        return (f"PX4 last read N/E/D {'none' if last is None else tuple(round(c, 3) for c in last)}; "
                f"{len(self._pings_out)} PING(s) unanswered (for {waiting or 'commands only' if self._pings_out else 'nothing'}), "
                f"{self.stats.pings_again} sent again; the client last sent {ago(self.last_from_client_wall)}, "
                f"PX4 last sent {ago(self.last_from_px4_wall)}")

    def ping_again(self, after_s: float = 1.0) -> bool:
        """PING PX4 once more when an answer is ``after_s`` wall seconds late (True if sent).

        A PING or its answer lost on loopback (a full UDP receive buffer on a loaded machine) left
        a setpoint unanswered for good, and a client holding PX4's clock for it waited until the
        bridge gave up (30 s). PX4 answers PINGs in order (mavlink_receiver.cpp
        handle_message_ping), so an answer to this one also stands for everything sent before it.
        """
        if not self._pings_out or time.monotonic() - self._ping_sent_wall < after_s:
            return False
        self.stats.pings_again += 1
        self._send_ping(([], 0))
        return True

    def _from_px4(self, data: bytes) -> None:
        # PX4 sends each message in a datagram of its own (mavlink_main.cpp: send_start/
        # send_finish around every message, one sendto each): one MAVLink 2 frame that is not a
        # PING goes on to the client from its header alone, the other ~400 datagrams of every
        # simulated second parsed by nobody here
        if len(data) >= 12 and data[0] == STX_V2 and \
                len(data) == 12 + data[1] + (13 if data[2] & SIGNED else 0):
            msg_id = data[7] | (data[8] << 8) | (data[9] << 16)
            if msg_id in self.not_for_client:
                self.stats.kept_from_client += 1
                return
            if msg_id != PING_ID:
                self._to_client(data)
                return
        mine = False
        for msg_id, payload in frames(data):
            if msg_id != PING_ID:
                continue
            _time, seq, target_system, target_component = _PING.unpack(payload.ljust(_PING.size, b"\0"))
            if (target_system, target_component) == (RELAY_SYSTEM_ID, RELAY_COMPONENT_ID):
                mine = True
                for done in sorted(s for s in self._pings_out if s <= seq):
                    setpoints, requests = self._pings_out.pop(done)
                    self.stats.requests_read += requests
                    for x, y, z, sent_s in setpoints:
                        self._acked.append((x, y, z))
                        self.stats.acknowledged += 1
                        self.stats.setpoints_read.append((x, y, z, sent_s, self.now_s))
                del self._acked[:-1]
        if mine and len(list(frames(data))) == 1:
            return  # PX4's answer to our PING: not the client's business
        self._to_client(data)

    def _to_client(self, data: bytes) -> None:
        if self.client_address is not None:
            try:
                self.client_side.sendto(data, self.client_address)
                self.stats.to_client += 1
            except (BlockingIOError, ConnectionRefusedError):
                pass  # the client is gone or slow: MAVLink over UDP loses datagrams anyway

    def _send_px4(self, data: bytes) -> None:
        try:
            self.px4_side.sendto(data, self.px4_address)
        except (BlockingIOError, ConnectionRefusedError):
            pass

    def close(self) -> None:
        for sock in (self.px4_side, self.client_side):
            try:
                sock.close()
            except OSError:
                pass
