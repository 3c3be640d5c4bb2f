"""The built-in vehicle's MAVLink protocols seen by a bare pymavlink client: heartbeat and
identification, parameters, commands and their ACKs, message intervals, missions/fences/rally
points, and the AUTO modes (takeoff, RTL, mission with speed/servo/gripper items)."""

from __future__ import annotations

import math
import struct
import time

import pytest
from pymavlink.dialects.v20 import common as M

from flatuav.hil.vehicle.px4_modes import FlightMode
from flatuav.hil.vehicle.testing import (
    RawClient,
    connected_vehicle,
    download_items,
    start_vehicle,
    upload_items,
    wait_simulated,
)

HOME = (47.397742, 8.545594, 488.0)


@pytest.fixture
def link():
    with connected_vehicle(speed=10.0) as (vehicle, client):
        yield vehicle, client
    assert vehicle.error is None and vehicle.handler_errors == []



def item_int(seq, command, lat=0.0, lon=0.0, alt=0.0, p=(0.0, 0.0, 0.0, math.nan),
             frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mission_type=0, current=0):
    return M.MAVLink_mission_item_int_message(
        1, 1, seq, frame, command, current, 1, *p, round(lat * 1e7), round(lon * 1e7), alt,
        mission_type)


def offset(north_m, east_m):
    lat = HOME[0] + north_m / 111_195.0
    lon = HOME[1] + east_m / (111_195.0 * math.cos(math.radians(HOME[0])))
    return lat, lon


def test_heartbeat_is_px4_quadrotor_sent_before_any_client_writes(link):
    vehicle, client = link
    hb = client.recv_match("HEARTBEAT", 3.0)  # the client has sent nothing yet
    assert hb is not None
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
    assert hb.autopilot == M.MAV_AUTOPILOT_PX4 and hb.type == M.MAV_TYPE_QUADROTOR
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == (4 << 16) | (3 << 24)  # AUTO.LOITER
    assert FlightMode.from_custom_mode(hb.custom_mode) == FlightMode.AUTO_LOITER


def test_request_message_autopilot_version_and_home(link):
    _, client = link
    ack = client.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    assert (ack.target_system, ack.target_component) == (255, 190)
    ver = client.recv_match("AUTOPILOT_VERSION", 2.0)
    assert ver is not None
    for bit in (M.MAV_PROTOCOL_CAPABILITY_MISSION_INT, M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT, M.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
                M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED):
        assert ver.capabilities & bit, bit
    client.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
    home = client.recv_match("HOME_POSITION", 2.0)
    assert (home.latitude, home.longitude, home.altitude) == (
        round(HOME[0] * 1e7), round(HOME[1] * 1e7), round(HOME[2] * 1000))
    ack = client.command(M.MAV_CMD_REQUEST_MESSAGE, 12345)
    assert ack.result == M.MAV_RESULT_UNSUPPORTED


def _param(client, name, timeout_s=1.0):
    client.send(client.mav.param_request_read_encode(1, 1, name.encode(), -1))
    return client.recv_match("PARAM_VALUE", timeout_s, lambda m: m.param_id == name)


def test_parameter_protocol_list_read_set(link):
    vehicle, client = link
    client.send(client.mav.param_request_list_encode(1, 1))
    values = {}
    deadline = time.monotonic() + 3.0
    count = None
    while time.monotonic() < deadline and (count is None or len(values) < count):
        msg = client.recv_match("PARAM_VALUE", 0.5)
        if msg is not None:
            values[msg.param_index] = msg
            count = msg.param_count
    assert count == len(vehicle.params.as_dict()) and sorted(values) == list(range(count))
    # REAL32 read and set
    assert _param(client, "MPC_XY_CRUISE").param_value == pytest.approx(5.0)
    client.send(client.mav.param_set_encode(1, 1, b"MPC_XY_CRUISE", 3.5, M.MAV_PARAM_TYPE_REAL32))
    echo = client.recv_match("PARAM_VALUE", 1.0, lambda m: m.param_id == "MPC_XY_CRUISE")
    assert echo.param_value == pytest.approx(3.5) and vehicle.params.get("MPC_XY_CRUISE") == 3.5
    # INT32 travels bytewise (PX4's encoding)
    raw = struct.unpack("<f", struct.pack("<i", 2))[0]
    client.send(client.mav.param_set_encode(1, 1, b"COM_OBL_RC_ACT", raw, M.MAV_PARAM_TYPE_INT32))
    echo = client.recv_match("PARAM_VALUE", 1.0, lambda m: m.param_id == "COM_OBL_RC_ACT")
    assert echo.param_type == M.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", echo.param_value))[0] == 2
    assert vehicle.params.get("COM_OBL_RC_ACT") == 2
    # NaN refused (old value echoed), unknown name unanswered
    client.send(client.mav.param_set_encode(1, 1, b"MPC_XY_CRUISE", math.nan,
                                            M.MAV_PARAM_TYPE_REAL32))
    echo = client.recv_match("PARAM_VALUE", 1.0, lambda m: m.param_id == "MPC_XY_CRUISE")
    assert echo.param_value == pytest.approx(3.5)
    assert _param(client, "NO_SUCH_PARAM", 0.5) is None


def test_command_acks(link):
    vehicle, client = link
    nan = math.nan
    assert client.command(M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1).result == \
        M.MAV_RESULT_UNSUPPORTED
    assert client.command(31999).result == M.MAV_RESULT_UNSUPPORTED
    assert client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, nan).result == M.MAV_RESULT_DENIED
    assert client.command(M.MAV_CMD_DO_SET_MODE, 1, 42).result == M.MAV_RESULT_DENIED
    assert client.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0).result == \
        M.MAV_RESULT_TEMPORARILY_REJECTED  # OFFBOARD without a setpoint stream
    assert client.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 4).result == \
        M.MAV_RESULT_TEMPORARILY_REJECTED  # MISSION without a mission
    # a command for another component (a camera, 100) is not ours to answer
    client.send(client.mav.command_long_encode(1, 100, M.MAV_CMD_REQUEST_MESSAGE, 0, 259,
                                               0, 0, 0, 0, 0, 0))
    assert client.recv_match("COMMAND_ACK", 0.5) is None
    # arm / disarm, visible in the heartbeat; POSCTL via DO_SET_MODE
    assert client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    hb = client.recv_match("HEARTBEAT", 2.0, lambda m: m.base_mode & 128)
    assert hb is not None and vehicle.status.armed
    assert client.command(M.MAV_CMD_DO_SET_MODE, 1 | 128, 3, nan).result == \
        M.MAV_RESULT_ACCEPTED
    assert client.recv_match("HEARTBEAT", 2.0, lambda m: m.custom_mode == 3 << 16) is not None
    assert client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == M.MAV_RESULT_ACCEPTED
    assert not vehicle.status.armed
    # COMMAND_INT is handled like COMMAND_LONG
    client.send(client.mav.command_int_encode(1, 1, 0, M.MAV_CMD_REQUEST_MESSAGE, 0, 0,
                                              M.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0))
    ack = client.recv_match("COMMAND_ACK", 1.0)
    assert ack.command == M.MAV_CMD_REQUEST_MESSAGE and ack.result == M.MAV_RESULT_ACCEPTED
    assert client.recv_match("HOME_POSITION", 1.0).latitude == round(HOME[0] * 1e7)


def test_set_message_interval_disables_and_restores(link):
    _, client = link
    att = M.MAVLINK_MSG_ID_ATTITUDE
    assert client.recv_match("ATTITUDE", 1.0) is not None
    assert client.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, att, -1).result == \
        M.MAV_RESULT_ACCEPTED
    client.collect(0.1)
    assert not [m for m in client.collect(0.5) if m.get_type() == "ATTITUDE"]
    assert client.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, att, 0).result == \
        M.MAV_RESULT_ACCEPTED
    assert client.recv_match("ATTITUDE", 1.0) is not None
    assert client.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 4242, 1e5).result == \
        M.MAV_RESULT_UNSUPPORTED


def test_mission_fence_rally_upload_download_clear_set_current(link):
    vehicle, client = link
    wps = [item_int(i, M.MAV_CMD_NAV_WAYPOINT, *offset(10.0 * i, 0.0), 5.0 + i,
                    current=int(i == 0)) for i in range(3)]
    assert upload_items(client, wps) == M.MAV_MISSION_ACCEPTED
    down = download_items(client)
    assert [(d.x, d.y, d.z, d.command) for d in down] == [(w.x, w.y, w.z, w.command) for w in wps]
    assert [d.current for d in down] == [1, 0, 0]
    floats = download_items(client, use_int=False)  # old MISSION_REQUEST gets MISSION_ITEM
    assert floats[1].x == pytest.approx(wps[1].x * 1e-7, abs=1e-6)

    fence = [item_int(i, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, *offset(*c), 0.0,
                      p=(4.0, 0.0, 0.0, 0.0), frame=M.MAV_FRAME_GLOBAL_INT, mission_type=1)
             for i, c in enumerate([(50, 50), (50, -50), (-50, -50), (-50, 50)])]
    assert upload_items(client, fence, 1) == M.MAV_MISSION_ACCEPTED
    rally = [item_int(0, M.MAV_CMD_NAV_RALLY_POINT, *offset(20, 20), 10.0, mission_type=2)]
    assert upload_items(client, rally, 2) == M.MAV_MISSION_ACCEPTED
    assert len(download_items(client, 1)) == 4 and len(download_items(client, 2)) == 1
    assert len(download_items(client, 0)) == 3  # the mission is untouched

    client.send(client.mav.mission_set_current_encode(1, 1, 2))
    cur = client.recv_match("MISSION_CURRENT", 1.0, lambda m: m.seq == 2)
    assert cur is not None and cur.total == 3
    assert client.command(M.MAV_CMD_DO_SET_MISSION_CURRENT, 7).result == M.MAV_RESULT_DENIED

    client.send(client.mav.mission_clear_all_encode(1, 1, 1))
    ack = client.recv_match("MISSION_ACK", 1.0)
    assert ack.type == M.MAV_MISSION_ACCEPTED and ack.mission_type == 1
    assert download_items(client, 1) == [] and len(download_items(client, 0)) == 3
    assert upload_items(client, []) == M.MAV_MISSION_ACCEPTED  # count 0 clears
    assert vehicle.missions.lists[0] == []


def test_takeoff_then_rtl_lands_at_home_and_disarms(link):
    vehicle, client = link
    nan = math.nan
    client.send(client.mav.param_set_encode(1, 1, b"RTL_RETURN_ALT", 4.0,
                                            M.MAV_PARAM_TYPE_REAL32))
    assert client.recv_match("PARAM_VALUE", 1.0, lambda m: m.param_id == "RTL_RETURN_ALT")
    assert client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    assert client.command(M.MAV_CMD_NAV_TAKEOFF, *[nan] * 7).result == M.MAV_RESULT_ACCEPTED
    assert wait_simulated(vehicle, lambda: vehicle.status.mode == FlightMode.AUTO_LOITER
                          and vehicle.state.position_ned_m[2] < -2.0, 50.0)
    ext = client.recv_match("EXTENDED_SYS_STATE", 1.0, lambda m: m.landed_state ==
                            M.MAV_LANDED_STATE_IN_AIR)
    assert ext is not None
    # move away with DO_REPOSITION, then RTL
    lat, lon = offset(8.0, -6.0)
    assert client.command(M.MAV_CMD_DO_REPOSITION, -1, 0, 0, nan, lat, lon,
                          HOME[2] + 3.0).result == M.MAV_RESULT_ACCEPTED
    assert wait_simulated(vehicle, lambda: math.dist(vehicle.state.position_ned_m,
                                                     (8.0, -6.0, -3.0)) < 0.5, 60.0)
    assert client.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == M.MAV_RESULT_ACCEPTED
    assert wait_simulated(vehicle, lambda: vehicle.status.mode == FlightMode.AUTO_RTL, 10.0)
    assert wait_simulated(vehicle, lambda: not vehicle.status.armed, 100.0)
    assert math.hypot(*vehicle.state.position_ned_m[:2]) < 1.0
    assert vehicle.state.position_ned_m[2] == 0.0


def test_mission_items_speed_servo_gripper_takeoff_land(link):
    vehicle, client = link
    M_ = M
    grip_pwm = 1800.0  # flatuav arm mapping: (1800 - 1500) / 500 * 90 deg = 54 deg
    items = [
        item_int(0, M_.MAV_CMD_NAV_TAKEOFF, 0, 0, 3.0, current=1),
        item_int(1, M_.MAV_CMD_DO_CHANGE_SPEED, p=(1.0, 2.0, -1.0, 0.0),
                 frame=M_.MAV_FRAME_MISSION),
        item_int(2, M_.MAV_CMD_NAV_WAYPOINT, *offset(10.0, 0.0), 3.0, p=(0.5, 0.5, 0.0, math.nan)),
        item_int(3, M_.MAV_CMD_DO_SET_SERVO, p=(1.0, grip_pwm, 0.0, 0.0),
                 frame=M_.MAV_FRAME_MISSION),
        item_int(4, M_.MAV_CMD_DO_GRIPPER, p=(1.0, M_.GRIPPER_ACTION_GRAB, 0.0, 0.0),
                 frame=M_.MAV_FRAME_MISSION),
        item_int(5, M_.MAV_CMD_NAV_WAYPOINT, *offset(10.0, 0.0), 3.0, p=(1.5, 0.5, 0.0, math.nan)),
        item_int(6, M_.MAV_CMD_NAV_LAND, *offset(10.0, 4.0), 0.0),
    ]
    assert upload_items(client, items) == M.MAV_MISSION_ACCEPTED
    assert client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    assert client.command(M.MAV_CMD_MISSION_START, 0, 0).result == M.MAV_RESULT_ACCEPTED
    reached, speeds, ref_speeds, grip = set(), [], [], []
    deadline = time.monotonic() + 12.0
    while time.monotonic() < deadline and vehicle.status.armed:
        for msg in client.collect(0.05):
            if msg.get_type() == "MISSION_ITEM_REACHED":
                reached.add(msg.seq)
        s = vehicle.state
        speeds.append(math.hypot(*s.velocity_ned_m_s[:2]))
        ref_speeds.append(math.hypot(*vehicle.target.velocity_ned_m_s[:2]))
        if vehicle.status.gripper > 0:
            grip.append((s.position_ned_m.copy(), s.arm_angle_rad))
    assert not vehicle.status.armed, "mission did not end with a landing"
    assert {0, 2, 5, 6} <= reached
    # DO_CHANGE_SPEED to 2 m/s (MPC_XY_CRUISE is 5): the commanded speed obeys it, the flown
    # speed follows it (the SM-PID overshoots a little when the deployed arm swings)
    assert 1.9 < max(ref_speeds) <= 2.0 + 1e-9
    assert 1.5 < max(speeds) < 3.5
    assert vehicle.status.servo_pulse_us[0] == grip_pwm
    first_grip_pos = grip[0][0]
    assert math.hypot(first_grip_pos[0] - 10.0, first_grip_pos[1]) < 0.6  # at the grip point
    settled = sorted(a for _, a in grip[len(grip) // 2:])  # after the swing's transient
    assert settled[len(settled) // 2] == pytest.approx(math.radians(54.0), abs=0.05)
    final = vehicle.state.position_ned_m
    assert math.hypot(final[0] - 10.0, final[1] - 4.0) < 0.6 and final[2] == 0.0


def test_answers_whoever_writes_to_its_port():
    from flatuav.hil.vehicle import VehicleConfig
    from flatuav.hil.vehicle.testing import free_udp_port

    defaults = VehicleConfig()  # PX4 SITL's ports (px4-rc.mavlink)
    assert (defaults.api_local_port, defaults.api_remote[1]) == (14580, 14540)
    assert (defaults.gcs_local_port, defaults.gcs_remote[1]) == (18570, 14550)
    vehicle = start_vehicle(free_udp_port(), speed=10.0)  # configured remote: nobody listens
    client = RawClient(vehicle.ports["api"])  # writes from another port
    try:
        assert client.recv_match("HEARTBEAT", 0.5) is None  # not ours until we write
        client.send(client.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))
        assert client.recv_match("HEARTBEAT", 3.0) is not None
        assert vehicle.links[0].remote == ("127.0.0.1", client.port)
        ack = client.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    finally:
        vehicle.stop()
        client.close()
