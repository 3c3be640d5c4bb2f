"""Faults and bad input on the built-in vehicle's links: malformed, truncated and unknown frames,
NaN command parameters, out-of-range mission items, a client that stops mid-upload, offboard
setpoints that stop, and 20 % packet loss under a real MAVSDK mission upload."""

from __future__ import annotations

import math
import struct
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import pytest
from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.mission_raw.mission_raw import MissionItem as RawItem
from mavsdk.plugins.mission_raw.mission_raw import MissionRaw, MissionRawError
from pymavlink.dialects.v20 import common as M

from flatuav.hil.vehicle.px4_modes import FlightMode
from flatuav.hil.vehicle.testing import (
    RawClient,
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


# What a MAVSDK mission upload survives at 20 % loss each way. The drops are drawn per message type
# from seeded streams (hil/vehicle/link.py), so a seed fixes which of each message type's datagrams
# are lost. The vehicle asks for each item and asks again every 250 ms until it comes (PX4 v1.14,
# mavlink_mission.cpp: MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT), and MAVSDK 4.1 answers each request
# (mavlink_mission_transfer_client.cpp, UploadWorkItem: at most 5 sends of one item), so lost
# requests and items cost only time. The final MISSION_ACK is another matter: once MAVSDK has sent
# the last item it only waits for that ACK (process_timeout in Step::SendItems counts 5 timeouts of
# 0.5 s and re-sends nothing), and PX4 sends it once, again only when the last item comes again
# (handle_mission_item_both, IDLE state: "the GCS did not receive the last ack"), which QGC sends
# and MAVSDK does not (MAVSDK's own lossy-transfer test, src/system_tests/mission_transfer_lossy.cpp,
# never drops MISSION_ACK). So when that ACK is the datagram lost, MAVSDK reports TIMEOUT although
# the vehicle holds the whole mission: with PX4 as with this vehicle. Measured on seeds 0-49: the
# vehicle held the complete mission after all 50 uploads, MAVSDK said SUCCESS for the 40 whose ACK
# got through and TIMEOUT for exactly the 10 whose ACK was lost; real PX4 v1.14.3 through a relay
# as lossy (px4_mission_loss.py): 50 of 50 held, TIMEOUT for exactly the 11 whose ACK was lost,
# and the repeated last item ACCEPTED 11 of 11. Seed 3 loses requests and items
# but not the ACK, seed 24 loses requests, items and the ACK. ``FLATUAV_LOSS_SEEDS=0-49`` (or
# ``3,24,1``) runs others.
def _seeds(text: str) -> list[int]:
    seeds: list[int] = []
    for part in text.split(","):
        first, _, last = part.strip().partition("-")
        seeds += range(int(first), int(last or first) + 1)
    return seeds


LOSS_SEEDS = _seeds(__import__("os").environ.get("FLATUAV_LOSS_SEEDS", "3,24"))
MAVSDK_GCS_ID = (245, 190)  # Mavsdk::DEFAULT_SYSTEM_ID_GCS, MAV_COMP_ID_MISSIONPLANNER
LOSSY_ITEMS = [RawItem(i, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT, int(i == 0), 1, 0.0, 1.0,
                       0.0, math.nan, round((HOME[0] + 1e-4 * i) * 1e7), round(HOME[1] * 1e7), 5.0 + i, 0)
               for i in range(6)]  # fmt: skip


def _item_tuple(item) -> tuple:
    """What an item says (the vehicle stores which one is current apart, as ``current_seq``)."""
    return (item.seq, item.frame, item.command, item.param1, item.param2, item.x, item.y, item.z)


@dataclass
class LossyUpload:
    """One seed's upload and download under 20 % loss, and what the vehicle's link dropped."""

    seed: int
    upload_error: str | None = None
    stored: list = field(default_factory=list)  # the vehicle's mission after the upload
    current_seq: int = -1
    dropped: dict = field(default_factory=dict)  # (direction, msg id) -> datagrams, during the upload
    request_retries: int = 0
    uploads_completed: int = 0
    download_errors: list = field(default_factory=list)
    downloaded: list | None = None
    downloaded_current: list | None = None
    reack: object = None  # the MISSION_ACK a repeated last item got (when the first was lost)
    tx_fraction: float = 0.0
    rx_dropped: int = 0
    rx_datagrams: int = 0
    vehicle_error: object = None


def _lossy_upload(seed: int) -> LossyUpload:
    result = LossyUpload(seed)
    client_port = free_udp_port()
    vehicle = start_vehicle(client_port, speed=2.0, loss_fraction=0.2, seed=seed)
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        mavsdk.add_any_connection(f"udpin://127.0.0.1:{client_port}")
        system = mavsdk.first_autopilot(8.0)
        assert system is not None, f"seed {seed}: MAVSDK found no autopilot in 8 s"
        raw = MissionRaw(system)
        try:
            raw.upload_mission(LOSSY_ITEMS)
        except MissionRawError as exc:
            result.upload_error = str(exc).split(";")[0]
        link = vehicle.links[0]
        result.stored = [_item_tuple(i) for i in vehicle.missions.lists[M.MAV_MISSION_TYPE_MISSION]]
        result.current_seq = vehicle.missions.current_seq
        result.dropped = dict(link.stats.dropped_by_message)
        result.request_retries = vehicle.missions.stats.request_retries
        result.uploads_completed = vehicle.missions.stats.uploads_completed
        if result.upload_error is not None:  # what QGC does on its ACK timeout: the last item again
            gcs = RawClient(vehicle.ports["api"], *MAVSDK_GCS_ID)
            try:
                last = LOSSY_ITEMS[-1]
                again = M.MAVLink_mission_item_int_message(
                    1, 1, last.seq, last.frame, last.command, last.current, last.autocontinue, last.param1,
                    last.param2, last.param3, last.param4, last.x, last.y, last.z, 0)  # fmt: skip
                for _ in range(10):  # 20 % loss each way still: until one round trip gets through
                    gcs.send(again)
                    result.reack = gcs.recv_match("MISSION_ACK", 0.3)
                    if result.reack is not None:
                        break
            finally:
                gcs.close()
        for _attempt in range(3):  # a download meets its own drops: a user tries again
            try:
                down = raw.download_mission()
                result.downloaded = [_item_tuple(d) for d in down]
                result.downloaded_current = [d.current for d in down]
                break
            except MissionRawError as exc:
                result.download_errors.append(str(exc).split(";")[0])
        stats = link.stats
        result.tx_fraction = stats.tx_dropped / stats.tx_messages
        result.rx_dropped, result.rx_datagrams = stats.rx_dropped, stats.rx_datagrams
    finally:
        mavsdk.destroy()
        vehicle.stop()
    result.vehicle_error = vehicle.error
    return result


@pytest.fixture(scope="module")
def lossy_uploads() -> dict[int, LossyUpload]:
    """Every seed of :data:`LOSS_SEEDS`, two at a time (each mostly waits on the protocol's timers)."""
    with ThreadPoolExecutor(max_workers=2) as pool:
        return dict(zip(LOSS_SEEDS, pool.map(_lossy_upload, LOSS_SEEDS), strict=True))


@pytest.mark.parametrize("seed", LOSS_SEEDS, ids=[f"seed{s}" for s in LOSS_SEEDS])
def test_mission_upload_survives_20_percent_packet_loss(seed, lossy_uploads) -> None:
    """Whatever the drops, the vehicle ends with exactly the uploaded mission; MAVSDK says SUCCESS
    exactly when the vehicle's final MISSION_ACK got through and TIMEOUT when it was lost, and then
    the last item sent again (as QGC does) gets MAV_MISSION_ACCEPTED; each lost item was asked for
    again; the mission downloads back under the same loss."""
    r = lossy_uploads[seed]
    lost = {name: r.dropped.get(key, 0) for name, key in (
        ("requests", ("tx", M.MAVLINK_MSG_ID_MISSION_REQUEST_INT)), ("items", ("rx", M.MAVLINK_MSG_ID_MISSION_ITEM_INT)),
        ("counts", ("rx", M.MAVLINK_MSG_ID_MISSION_COUNT)), ("final ACKs", ("tx", M.MAVLINK_MSG_ID_MISSION_ACK)))}  # fmt: skip
    seen = f"seed {seed}: lost {lost}, MAVSDK upload {r.upload_error or 'SUCCESS'}"
    assert r.stored == [_item_tuple(i) for i in LOSSY_ITEMS] and r.current_seq == 0, seen
    assert r.uploads_completed == 1, seen
    assert r.upload_error == ("TIMEOUT" if lost["final ACKs"] else None), seen
    if lost["final ACKs"]:
        assert r.reack is not None and r.reack.type == M.MAV_MISSION_ACCEPTED, seen + ": the repeated last item"
    assert r.request_retries >= lost["items"], seen  # MAVSDK sends an item only when asked for it
    assert r.downloaded == r.stored, f"{seen}; download: {r.download_errors}"
    assert r.downloaded_current == [i.current for i in LOSSY_ITEMS], seen
    assert 0.15 < r.tx_fraction < 0.25, seen  # hundreds of telemetry messages: 20 % of them lost
    assert r.vehicle_error is None


def test_the_loss_was_20_percent_each_way(lossy_uploads) -> None:
    """Over the seeds' runs together, 20 % of the datagrams the vehicle received were dropped too
    (one run receives only some 50: a seed may lose none of them, or a third)."""
    rx = sum(r.rx_datagrams for r in lossy_uploads.values())
    dropped = sum(r.rx_dropped for r in lossy_uploads.values())
    assert 0.1 < dropped / rx < 0.3, f"{dropped} of {rx} received datagrams dropped"
