"""Faults and bad input on the built-in vehicle's links: malformed, truncated and unknown frames,
NaN command parameters, out-of-range mission items, a client that stops mid-upload, offboard
setpoints that stop, and 20 % packet loss under a real MAVSDK mission upload."""

from __future__ import annotations

import math
import struct
import time

import pytest
from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.mission_raw.mission_raw import MissionItem as RawItem
from mavsdk.plugins.mission_raw.mission_raw import MissionRaw
from pymavlink.dialects.v20 import common as M

from flatuav.hil.vehicle.px4_modes import FlightMode
from flatuav.hil.vehicle.testing import (
    connected_vehicle,
    download_items,
    free_udp_port,
    start_vehicle,
    upload_items,
    wait_until,
)

pytestmark = pytest.mark.realtime  # on the wall clock: see tests/conftest.py

HOME = (47.397742, 8.545594, 488.0)



@pytest.fixture
def link():
    with connected_vehicle(speed=10.0) as (vehicle, client):
        yield vehicle, client
    assert vehicle.error is None and vehicle.handler_errors == []


def wp(seq, lat=HOME[0], lon=HOME[1], alt=5.0, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
       command=M.MAV_CMD_NAV_WAYPOINT, params=(0.0, 1.0, 0.0, math.nan), lat_e7=None):
    x = round(lat * 1e7) if lat_e7 is None else lat_e7
    return M.MAVLink_mission_item_int_message(1, 1, seq, frame, command, 0, 1, *params, x,
                                              round(lon * 1e7), alt, 0)


def test_malformed_truncated_and_unknown_frames_are_skipped(link):
    vehicle, client = link
    good = client.mav.command_long_encode(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                          M.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0)
    frame = bytes(good.pack(client.mav))
    client.send_raw(b"\x00\x01garbage, not MAVLink at all\xff" * 3)
    client.send_raw(frame[:-7])  # truncated
    bad_crc = bytearray(frame)
    bad_crc[-1] ^= 0xFF
    client.send_raw(bytes(bad_crc))
    flipped_len = bytearray(frame)
    flipped_len[1] = 200  # length says more than there is
    client.send_raw(bytes(flipped_len))
    # a well-formed MAVLink 2 frame with an id the common dialect does not have
    payload = b"\x01\x02\x03\x04"
    unknown = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, 0, 255, 190, 0xEA60, 0x00)
    client.send_raw(unknown + payload + b"\x00\x00")
    # ... and valid frames glued to garbage in one datagram still get through
    client.send_raw(b"\x13\x37" + frame)
    ack = client.recv_match("COMMAND_ACK", 2.0)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    stats = vehicle.links[0].stats
    assert stats.rx_bad_frames >= 4
    assert stats.unknown_messages == {60000: 1}
    assert client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED


def test_nan_command_parameters(link):
    vehicle, client = link
    nan = math.nan
    for cmd, params in [
        (M.MAV_CMD_COMPONENT_ARM_DISARM, (nan,)),
        (M.MAV_CMD_DO_SET_MODE, (nan, 4, 3)),
        (M.MAV_CMD_DO_SET_MODE, (1, nan, 0)),
        (M.MAV_CMD_SET_MESSAGE_INTERVAL, (M.MAVLINK_MSG_ID_ATTITUDE, nan)),
        (M.MAV_CMD_REQUEST_MESSAGE, (nan,)),
        (M.MAV_CMD_DO_CHANGE_SPEED, (1, nan, -1)),
        (M.MAV_CMD_DO_SET_SERVO, (1, nan)),
        (M.MAV_CMD_DO_SET_MISSION_CURRENT, (nan,)),
    ]:
        ack = client.command(cmd, *params)
        assert ack is not None and ack.result == M.MAV_RESULT_DENIED, (cmd, params)
    assert not vehicle.status.armed and vehicle.status.mode == FlightMode.AUTO_LOITER
    # PX4 style: takeoff and land with every parameter NaN mean "use the defaults"
    assert client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    assert client.command(M.MAV_CMD_NAV_TAKEOFF, *[nan] * 7).result == M.MAV_RESULT_ACCEPTED
    takeoff_alt = vehicle.params.get("MIS_TAKEOFF_ALT")
    assert wait_until(lambda: vehicle.status.mode == FlightMode.AUTO_LOITER, 5.0)
    assert vehicle.state.position_ned_m[2] == pytest.approx(-takeoff_alt, abs=0.8)
    assert client.command(M.MAV_CMD_NAV_LAND, *[nan] * 7).result == M.MAV_RESULT_ACCEPTED
    assert wait_until(lambda: not vehicle.status.armed, 8.0)


@pytest.mark.parametrize(
    ("item", "error"),
    [
        (wp(1, lat_e7=910_000_000), M.MAV_MISSION_INVALID_PARAM5_X),
        (wp(1, lon=181.0), M.MAV_MISSION_INVALID_PARAM6_Y),
        (wp(1, alt=math.nan), M.MAV_MISSION_INVALID_PARAM7),
        (wp(1, frame=M.MAV_FRAME_BODY_FRD), M.MAV_MISSION_UNSUPPORTED_FRAME),
        (wp(1, command=M.MAV_CMD_DO_SET_CAM_TRIGG_DIST), M.MAV_MISSION_UNSUPPORTED),
        (wp(1, params=(0.0, -2.0, 0.0, 0.0)), M.MAV_MISSION_INVALID_PARAM2),
        (wp(1, params=(-1.0, 1.0, 0.0, 0.0)), M.MAV_MISSION_INVALID_PARAM1),
        (wp(1, command=M.MAV_CMD_DO_SET_SERVO, frame=M.MAV_FRAME_MISSION,
            params=(1.0, 9999.0, 0.0, 0.0)), M.MAV_MISSION_INVALID_PARAM2),
        (wp(1, command=M.MAV_CMD_DO_GRIPPER, frame=M.MAV_FRAME_MISSION,
            params=(1.0, 7.0, 0.0, 0.0)), M.MAV_MISSION_INVALID_PARAM2),
        (wp(5), M.MAV_MISSION_INVALID_SEQUENCE),
    ],
    ids=["lat", "lon", "alt-nan", "frame", "command", "radius", "hold", "servo-pwm", "gripper",
         "seq"],
)
def test_out_of_range_mission_item_gets_its_mission_ack_error(link, item, error):
    vehicle, client = link
    old = [wp(0, alt=3.0), wp(1, alt=4.0)]
    assert upload_items(client, old) == M.MAV_MISSION_ACCEPTED
    client.send(client.mav.mission_count_encode(1, 1, 3, 0))
    assert client.recv_match("MISSION_REQUEST_INT", 1.0, lambda m: m.seq == 0) is not None
    client.send(wp(0, alt=6.0))
    assert client.recv_match("MISSION_REQUEST_INT", 1.0, lambda m: m.seq == 1) is not None
    client.send(item)
    ack = client.recv_match("MISSION_ACK", 1.0)
    assert ack is not None and ack.type == error
    assert [i.z for i in download_items(client)] == [3.0, 4.0]  # old mission kept


def test_too_many_items_no_space(link):
    _, client = link
    client.send(client.mav.mission_count_encode(1, 1, 60000, 0))
    assert client.recv_match("MISSION_ACK", 1.0).type == M.MAV_MISSION_NO_SPACE


def test_client_stopping_mid_upload_retries_then_times_out():
    with connected_vehicle(speed=10.0, mission_retry_timeout_s=0.2,
                           mission_protocol_timeout_s=1.2) as (vehicle, client):
        assert upload_items(client, [wp(0, alt=3.0)]) == M.MAV_MISSION_ACCEPTED
        client.send(client.mav.mission_count_encode(1, 1, 3, 0))
        assert client.recv_match("MISSION_REQUEST_INT", 1.0, lambda m: m.seq == 0)
        client.send(wp(0, alt=8.0))
        # the client goes silent: the vehicle re-requests seq 1, then gives up
        msgs = client.collect(1.8)
        requests = [m for m in msgs if m.get_type() == "MISSION_REQUEST_INT"]
        assert {m.seq for m in requests} == {1}
        assert 3 <= len(requests) <= 8  # every 0.2 s until the 1.2 s timeout
        assert any(m.get_type() == "STATUSTEXT" and "timeout" in m.text for m in msgs)
        assert vehicle.missions.transfer is None
        assert vehicle.missions.stats.uploads_timed_out == 1
        assert [i.z for i in download_items(client)] == [3.0]  # old mission intact
        assert upload_items(client, [wp(0, alt=7.0), wp(1, alt=9.0)]) == M.MAV_MISSION_ACCEPTED
        assert [i.z for i in download_items(client)] == [7.0, 9.0]


@pytest.fixture
def slow_link():
    """4x real time: a 1 s (simulated) setpoint gap is 0.25 s of wall time, safe under load."""
    with connected_vehicle(speed=4.0) as (vehicle, client):
        yield vehicle, client
    assert vehicle.error is None and vehicle.handler_errors == []


def test_offboard_setpoints_stopping_trigger_failsafe_within_1s(slow_link):
    vehicle, client = slow_link
    nan = math.nan
    assert client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    assert client.command(M.MAV_CMD_NAV_TAKEOFF, *[nan] * 7).result == M.MAV_RESULT_ACCEPTED
    assert wait_until(lambda: vehicle.status.mode == FlightMode.AUTO_LOITER, 5.0)

    def setpoint():  # position + yaw, PX4/MAVSDK type_mask 0x09F8
        client.send(client.mav.set_position_target_local_ned_encode(
            0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0x09F8, 2.0, 1.0, -3.0, 0, 0, 0, 0, 0, 0, 0.0, 0))

    for _ in range(5):
        setpoint()
        time.sleep(0.02)
    assert client.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0).result == M.MAV_RESULT_ACCEPTED
    for _ in range(60):  # 1.2 s wall = 4.8 s simulated, a setpoint every 0.08 s simulated
        setpoint()
        time.sleep(0.02)
    assert vehicle.status.mode == FlightMode.OFFBOARD
    assert math.dist(vehicle.state.position_ned_m, (2.0, 1.0, -3.0)) < 0.3
    last_setpoint_t = vehicle.navigator.offboard.received_s
    assert wait_until(lambda: vehicle.status.mode != FlightMode.OFFBOARD, 2.0)
    assert vehicle.status.mode == FlightMode.AUTO_LOITER and vehicle.status.armed
    t_failsafe = next(t for t, text in vehicle.events if "offboard signal lost" in text)
    assert 0.9 <= t_failsafe - last_setpoint_t <= 1.0 + vehicle.dt_s + 1e-9  # COM_OF_LOSS_T
    hb = client.recv_match("HEARTBEAT", 1.0, lambda m: m.custom_mode == (4 << 16) | (3 << 24))
    assert hb is not None


# The drop pattern is fixed by the seed. MAVSDK 4.1 gives an item up after 4 resends
# (mavlink_mission_transfer_client.cpp, ``retries``), so some 20 % patterns defeat it whatever the
# vehicle does: of seeds 1..6, 1 and 4 end in MAVSDK TIMEOUT, the others complete.
SEED = int(__import__("os").environ.get("FLATUAV_LOSS_SEED", "3"))


def test_mission_upload_survives_20_percent_packet_loss():
    client_port = free_udp_port()
    # each datagram dropped with probability 0.2 each way, drawn per message type from seeded
    # streams: the drops the mission exchange meets do not depend on thread timing
    vehicle = start_vehicle(client_port, speed=2.0, loss_fraction=0.2, seed=SEED)
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        mavsdk.add_any_connection(f"udpin://127.0.0.1:{client_port}")
        system = mavsdk.first_autopilot(8.0)
        assert system is not None
        raw = MissionRaw(system)
        items = [RawItem(i, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT,
                         int(i == 0), 1, 0.0, 1.0, 0.0, math.nan,
                         round((HOME[0] + 1e-4 * i) * 1e7), round(HOME[1] * 1e7), 5.0 + i, 0)
                 for i in range(6)]
        raw.upload_mission(items)
        down = raw.download_mission()
        assert [(d.x, d.y, d.z, d.command, d.frame) for d in down] == \
            [(i.x, i.y, i.z, i.command, i.frame) for i in items]
        stats = vehicle.links[0].stats
        assert stats.rx_dropped >= 2  # requests/items really were lost on the way in ...
        assert 0.15 < stats.tx_dropped / stats.tx_messages < 0.25  # ... and 20 % on the way out
        assert vehicle.missions.stats.request_retries >= 2
        assert vehicle.missions.stats.uploads_completed == 1
    finally:
        mavsdk.destroy()
        vehicle.stop()
    assert vehicle.error is None
