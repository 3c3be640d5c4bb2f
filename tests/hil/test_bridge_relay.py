"""The bridge's relay between MAVSDK and PX4's API link: forwards both ways, follows each setpoint
and request with a PING and counts it read only once PX4's answer came (a stand-in PX4 socket
answering PINGs as PX4's mavlink_receiver does)."""

from __future__ import annotations

import socket
import time

from pymavlink.dialects.v20 import common as M

from flatuav.hil.bridge.relay import RELAY_COMPONENT_ID, RELAY_SYSTEM_ID, OffboardRelay


def _relay_and_px4() -> tuple[OffboardRelay, socket.socket]:
    """The relay and a stand-in PX4 on ephemeral ports of their own (a port map, as campaign runs
    use): PX4's fixed 14540 + N could be in use by a real PX4 another test left streaming there,
    whose HIGHRES_IMU then reached this test's client (fresh-clone CI)."""
    from flatuav.hil.bridge.px4_process import free_udp_ports

    for _attempt in range(5):
        px4_port, partner_port = free_udp_ports(2)
        px4 = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            px4.bind(("127.0.0.1", px4_port))
            return OffboardRelay(12, mavlink_ports={"udp_offboard_port_local": px4_port,
                                                    "udp_offboard_port_remote": partner_port}), px4
        except OSError:  # taken between the choice and the bind: choose again
            px4.close()
    raise AssertionError("no free pair of UDP ports in 5 tries")


def _pump_until(relay: OffboardRelay, done, seconds: float = 2.0) -> None:
    deadline = time.monotonic() + seconds
    while not done() and time.monotonic() < deadline:
        relay.pump()
        time.sleep(0.001)


def test_setpoint_counts_as_read_only_after_px4_answers_the_ping():
    relay, px4 = _relay_and_px4()
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    px4.settimeout(2.0)
    try:
        host, port = relay.client_url.removeprefix("udpout://").split(":")
        gcs = M.MAVLink(None, srcSystem=245, srcComponent=190)
        setpoint = gcs.set_position_target_local_ned_encode(
            1, 1, 1, M.MAV_FRAME_LOCAL_NED, 0, 1.25, -2.5, -10.0, 0, 0, 0, 0, 0, 0, 0, 0)
        client.sendto(setpoint.pack(gcs), (host, int(port)))
        relay.now_s = 3.2
        _pump_until(relay, lambda: relay.stats.to_px4 > 0)
        # PX4 gets the client's datagram as it was, then the relay's PING (target 0/0)
        parser = M.MAVLink(None)
        first = parser.parse_buffer(px4.recvfrom(4096)[0])
        assert [m.get_type() for m in first] == ["SET_POSITION_TARGET_LOCAL_NED"]
        ping_bytes, relay_address = px4.recvfrom(4096)
        (ping,) = parser.parse_buffer(ping_bytes)
        assert ping.get_type() == "PING" and (ping.target_system, ping.target_component) == (0, 0)
        # the relay's own frame, byte for byte pymavlink's (source 1/52, its first sequence number)
        mine = M.MAVLink(None, srcSystem=RELAY_SYSTEM_ID, srcComponent=RELAY_COMPONENT_ID)
        assert ping_bytes == mine.ping_encode(3_200_000, 1, 0, 0).pack(mine)
        assert relay.waiting_for_px4 and not relay.acknowledged((1.25, -2.5, -10.0))
        # PX4 answers (mavlink_receiver.cpp handle_message_ping), and says something for the client
        px4_mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
        answer = px4_mav.ping_encode(ping.time_usec, ping.seq, RELAY_SYSTEM_ID, RELAY_COMPONENT_ID)
        px4.sendto(answer.pack(px4_mav), relay_address)
        px4.sendto(px4_mav.heartbeat_encode(2, 12, 0, 0, 3, 3).pack(px4_mav), relay_address)
        client.settimeout(2.0)
        relay.now_s = 3.2
        _pump_until(relay, lambda: relay.stats.to_client > 0)
        assert relay.acknowledged((1.25, -2.5, -10.0)) and not relay.waiting_for_px4
        assert relay.stats.setpoints_read[-1][3:] == (3.2, 3.2)
        # the client sees PX4's heartbeat but not the relay's PING answer
        got = M.MAVLink(None).parse_buffer(client.recvfrom(4096)[0])
        assert [m.get_type() for m in got] == ["HEARTBEAT"]
        # a command counts as a request read once its PING is answered
        client.sendto(gcs.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0,
                                              0, 0, 0, 0).pack(gcs), (host, int(port)))
        _pump_until(relay, lambda: relay.stats.to_px4 > 1)
        px4.recvfrom(4096)
        (ping2,) = parser.parse_buffer(px4.recvfrom(4096)[0])
        assert relay.stats.requests_read == 0
        px4.sendto(px4_mav.ping_encode(0, ping2.seq, RELAY_SYSTEM_ID, RELAY_COMPONENT_ID)
                   .pack(px4_mav), relay_address)
        _pump_until(relay, lambda: relay.stats.requests_read > 0)
        assert relay.stats.requests_read == 1
    finally:
        client.close()
        px4.close()
        relay.close()


def test_the_relay_takes_px4s_api_link_where_px4_sends_it():
    """PX4's px4-rc.mavlink: the API link listens on 14580 + N and sends to 14540 + N (14549 above
    instance 9); a run with its own port map (instances from 10 up) has ports of its own, and the
    relay binds the one PX4 sends to and forwards to the one it listens on."""
    from flatuav.hil.bridge.px4_process import api_link_ports, free_udp_ports

    assert api_link_ports(3) == (14583, 14543)
    assert api_link_ports(12) == (14592, 14549)
    px4_port, partner_port = free_udp_ports(2)
    ports = {"udp_offboard_port_local": px4_port, "udp_offboard_port_remote": partner_port}
    assert api_link_ports(12, ports) == (px4_port, partner_port)
    px4 = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    px4.bind(("127.0.0.1", px4_port))
    px4.settimeout(2.0)
    relay = OffboardRelay(12, mavlink_ports=ports)
    try:
        assert relay.px4_side.getsockname()[1] == partner_port
        host, port = relay.client_url.removeprefix("udpout://").split(":")
        gcs = M.MAVLink(None, srcSystem=245, srcComponent=190)
        client.sendto(gcs.heartbeat_encode(6, 8, 0, 0, 4, 3).pack(gcs), (host, int(port)))
        _pump_until(relay, lambda: relay.stats.to_px4 > 0)
        data, relay_address = px4.recvfrom(4096)
        (got,) = M.MAVLink(None).parse_buffer(data)
        assert got.get_type() == "HEARTBEAT" and got.get_srcSystem() == 245
        assert relay_address[1] == partner_port  # PX4 hears its partner where it sends
        mav = M.MAVLink(None, srcSystem=2, srcComponent=1)
        px4.sendto(mav.heartbeat_encode(2, 12, 0, 0, 3, 3).pack(mav), ("127.0.0.1", partner_port))
        _pump_until(relay, lambda: relay.stats.to_client > 0)  # PX4's heartbeat reached the client
        client.settimeout(2.0)
        (heard,) = M.MAVLink(None).parse_buffer(client.recvfrom(4096)[0])
        assert heard.get_srcSystem() == 2
    finally:
        for sock in (px4, client):
            sock.close()
        relay.close()


def test_a_lost_ping_is_sent_again_while_the_clock_is_held():
    """A PING (or PX4's answer) lost on loopback left the setpoint unanswered for good and the
    held clock stuck until the bridge gave up after 30 s; the relay pings again when an answer is
    late, and PX4's answer to the new PING stands for the setpoint before it."""
    relay, px4 = _relay_and_px4()
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    px4.settimeout(2.0)
    try:
        host, port = relay.client_url.removeprefix("udpout://").split(":")
        gcs = M.MAVLink(None, srcSystem=245, srcComponent=190)
        setpoint = gcs.set_position_target_local_ned_encode(
            1, 1, 1, M.MAV_FRAME_LOCAL_NED, 0, 0.5, 0.25, -3.0, 0, 0, 0, 0, 0, 0, 0, 0)
        client.sendto(setpoint.pack(gcs), (host, int(port)))
        _pump_until(relay, lambda: relay.stats.to_px4 > 0)
        parser = M.MAVLink(None)
        px4.recvfrom(4096)  # the setpoint
        (lost,) = parser.parse_buffer(px4.recvfrom(4096)[0])  # its PING: PX4 never answers this one
        assert lost.get_type() == "PING"
        assert not relay.ping_again(after_s=0.5)  # not late yet
        time.sleep(0.6)
        assert relay.ping_again(after_s=0.5) and relay.stats.pings_again == 1
        ping_bytes, relay_address = px4.recvfrom(4096)
        (again,) = parser.parse_buffer(ping_bytes)
        assert again.get_type() == "PING" and again.seq == lost.seq + 1
        assert not relay.acknowledged((0.5, 0.25, -3.0))
        px4_mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
        px4.sendto(px4_mav.ping_encode(again.time_usec, again.seq, RELAY_SYSTEM_ID, RELAY_COMPONENT_ID)
                   .pack(px4_mav), relay_address)
        _pump_until(relay, lambda: relay.acknowledged((0.5, 0.25, -3.0)))
        assert relay.acknowledged((0.5, 0.25, -3.0)) and not relay.waiting_for_px4
        assert not relay.ping_again(after_s=0.0)  # nothing is waiting: no PING
    finally:
        client.close()
        px4.close()
        relay.close()


def test_a_read_setpoint_stays_read_while_mavsdks_repeats_of_it_are_unanswered():
    """MAVSDK resends the last setpoint at 20 Hz (wall clock); on a loaded machine PX4's answers
    to the relay's PINGs took longer than that, so one was always outstanding and the old rule
    (nothing unanswered) never said "read": the held clock stalled for 30 s. A repeat of the same
    position does not undo the read; a new position does."""
    relay, px4 = _relay_and_px4()
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    px4.settimeout(2.0)
    try:
        host, port = relay.client_url.removeprefix("udpout://").split(":")
        gcs = M.MAVLink(None, srcSystem=245, srcComponent=190)
        px4_mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
        parser = M.MAVLink(None)

        def setpoint(north: float) -> tuple[int, tuple]:
            msg = gcs.set_position_target_local_ned_encode(
                1, 1, 1, M.MAV_FRAME_LOCAL_NED, 0, north, 0.25, -3.0, 0, 0, 0, 0, 0, 0, 0, 0)
            sent = relay.stats.to_px4
            client.sendto(msg.pack(gcs), (host, int(port)))
            _pump_until(relay, lambda: relay.stats.to_px4 > sent)
            px4.recvfrom(4096)  # the setpoint
            ping_bytes, address = px4.recvfrom(4096)
            (ping,) = parser.parse_buffer(ping_bytes)
            return ping.seq, address

        def answer(seq: int, address: tuple) -> None:
            read = relay.stats.acknowledged
            px4.sendto(px4_mav.ping_encode(0, seq, RELAY_SYSTEM_ID, RELAY_COMPONENT_ID).pack(px4_mav), address)
            _pump_until(relay, lambda: relay.stats.acknowledged > read)

        seq, address = setpoint(0.5)
        answer(seq, address)
        assert relay.acknowledged((0.5, 0.25, -3.0))
        setpoint(0.5)  # MAVSDK's repeat, its PING not answered yet
        assert relay.waiting_for_px4 and relay.acknowledged((0.5, 0.25, -3.0))
        setpoint(0.75)  # a new position, not read yet: neither is "the newest read"
        assert not relay.acknowledged((0.5, 0.25, -3.0)) and not relay.acknowledged((0.75, 0.25, -3.0))
    finally:
        client.close()
        px4.close()
        relay.close()


def test_streams_the_pilot_never_reads_stay_with_the_relay_and_the_rest_reaches_the_client():
    """With ``not_for_client`` (the flight's pilot: PILOT_UNREAD_STREAMS) PX4's ATTITUDE and
    HIGHRES_IMU are not passed on, its LOCAL_POSITION_NED, HEARTBEAT and STATUSTEXT are, byte for
    byte and in order; PX4's answer to the relay's PING still counts the setpoint read; a datagram
    of two frames (one of them a kept stream) goes on whole."""
    from flatuav.hil.bridge.relay import PILOT_UNREAD_STREAMS

    relay, px4 = _relay_and_px4()
    relay.not_for_client = PILOT_UNREAD_STREAMS
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    px4.settimeout(2.0)
    client.settimeout(2.0)
    try:
        host, port = relay.client_url.removeprefix("udpout://").split(":")
        gcs = M.MAVLink(None, srcSystem=245, srcComponent=190)
        client.sendto(gcs.set_position_target_local_ned_encode(
            1, 1, 1, M.MAV_FRAME_LOCAL_NED, 0, 2.0, 1.0, -4.0, 0, 0, 0, 0, 0, 0, 0, 0).pack(gcs),
            (host, int(port)))
        _pump_until(relay, lambda: relay.stats.to_px4 > 0)
        px4.recvfrom(4096)  # the setpoint, then the relay's PING
        ping_bytes, relay_address = px4.recvfrom(4096)
        (ping,) = M.MAVLink(None).parse_buffer(ping_bytes)
        mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
        sent = [mav.attitude_encode(1, 0.1, 0.2, 0.3, 0, 0, 0).pack(mav),
                mav.local_position_ned_encode(1, 2.0, 1.0, -4.0, 0, 0, 0).pack(mav),
                mav.highres_imu_encode(1, *[0.0] * 13, 0).pack(mav),
                mav.ping_encode(ping.time_usec, ping.seq, RELAY_SYSTEM_ID, RELAY_COMPONENT_ID).pack(mav),
                mav.heartbeat_encode(2, 12, 0, 0, 3, 3).pack(mav),
                mav.statustext_encode(4, b"Failsafe activated").pack(mav)]
        both = mav.attitude_encode(2, 0, 0, 0, 0, 0, 0).pack(mav) + mav.heartbeat_encode(2, 12, 0, 0, 3, 3).pack(mav)
        for data in [*sent, both]:
            px4.sendto(data, relay_address)
        _pump_until(relay, lambda: relay.stats.to_client >= 4)
        heard = [client.recvfrom(4096)[0] for _ in range(4)]
        assert heard == [sent[1], sent[4], sent[5], both]
        assert relay.stats.kept_from_client == 2  # ATTITUDE, HIGHRES_IMU
        assert relay.acknowledged((2.0, 1.0, -4.0))
    finally:
        client.close()
        px4.close()
        relay.close()
