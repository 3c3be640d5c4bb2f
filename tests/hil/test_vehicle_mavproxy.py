"""Waypoint files reach the built-in vehicle through MAVProxy (``wp load`` on its GCS link,
UDP like PX4's 14550) and through pymavlink's MAVWPLoader (QGC WPL 110, float MISSION_ITEMs)."""

from __future__ import annotations

import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pymavlink import mavutil, mavwp
from pymavlink.dialects.v20 import common as M

from flatuav.hil.vehicle import BuiltinVehicle, VehicleConfig
from flatuav.hil.vehicle.testing import RawClient, download_items, free_udp_port

pytestmark = pytest.mark.realtime  # on the wall clock: see tests/conftest.py

WAYPOINTS = Path(__file__).parent / "data" / "vehicle_grasp.waypoints"
MAVPROXY = Path(sys.executable).parent / "mavproxy.py"


def f32(value: float) -> float:
    return struct.unpack("<f", struct.pack("<f", value))[0]


def expected_items() -> list:
    loader = mavwp.MAVWPLoader()
    loader.load(str(WAYPOINTS))
    return [loader.wp(i) for i in range(loader.count())]


def assert_matches_file(vehicle: BuiltinVehicle, api_port: int) -> None:
    client = RawClient(api_port)
    try:
        down = download_items(client)
    finally:
        client.close()
    want = expected_items()
    assert len(down) == len(want)
    for got, exp in zip(down, want, strict=True):
        assert (got.command, got.frame) == (exp.command, exp.frame)
        assert (got.param1, got.param2) == (exp.param1, exp.param2)
        if exp.frame in (0, 3):  # exact with MISSION_ITEM_INT, float32 degrees with MISSION_ITEM
            for got_e7, deg in ((got.x, exp.x), (got.y, exp.y)):
                assert min(abs(got_e7 - round(deg * 1e7)), abs(got_e7 - round(f32(deg) * 1e7))) <= 1
        assert got.z == pytest.approx(exp.z, abs=1e-4)


@pytest.mark.skipif(not MAVPROXY.exists(), reason="MAVProxy not installed (pip install .[test])")
def test_mavproxy_wp_load_uploads_waypoint_file():
    gcs_client_port = free_udp_port()
    vehicle = BuiltinVehicle(VehicleConfig(
        api_local_port=0, api_remote=("127.0.0.1", free_udp_port()), gcs_local_port=0,
        gcs_remote=("127.0.0.1", gcs_client_port), speed=2.0)).start()
    proc = subprocess.Popen(
        [sys.executable, str(MAVPROXY), f"--master=udp:127.0.0.1:{gcs_client_port}",
         "--no-state"], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True,
        env={"PATH": "/usr/bin:/bin", "HOME": str(Path.home()), "MAVLINK20": "1"})
    lines: list[str] = []
    detected = threading.Event()

    def reader() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)
            if "Detected vehicle 1:1" in line:
                detected.set()

    threading.Thread(target=reader, daemon=True).start()
    try:
        assert detected.wait(20.0), "MAVProxy saw no heartbeat:\n" + "".join(lines)
        assert proc.stdin is not None
        proc.stdin.write(f"wp load {WAYPOINTS}\n")
        proc.stdin.flush()
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and not vehicle.missions.stats.uploads_completed:
            time.sleep(0.05)
        assert vehicle.missions.stats.uploads_completed == 1, "".join(lines)
        assert_matches_file(vehicle, vehicle.ports["api"])
        time.sleep(0.3)
        assert any("ACCEPTED" in line for line in lines), "".join(lines)
    finally:
        proc.terminate()
        try:
            proc.wait(5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        vehicle.stop()
    assert vehicle.error is None and vehicle.handler_errors == []


def test_pymavlink_wploader_uploads_float_mission_items():
    client_port = free_udp_port()
    vehicle = BuiltinVehicle(VehicleConfig(api_local_port=0, gcs_local_port=None,
                                           api_remote=("127.0.0.1", client_port),
                                           speed=2.0)).start()
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{vehicle.ports['api']}",
                                      source_system=255, source_component=190, dialect="common")
    try:
        items = expected_items()
        conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        assert conn.wait_heartbeat(timeout=5) is not None
        conn.mav.mission_count_send(1, 1, len(items), 0)
        deadline = time.monotonic() + 10.0
        ack = None
        while time.monotonic() < deadline:
            msg = conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"],
                                  blocking=True, timeout=0.5)
            if msg is None:
                continue
            if msg.get_type() == "MISSION_ACK":
                ack = msg
                break
            item = items[msg.seq]
            item.target_system, item.target_component = 1, 1
            conn.mav.send(item)  # float MISSION_ITEM, degrees
        assert ack is not None and ack.type == M.MAV_MISSION_ACCEPTED
        assert_matches_file(vehicle, vehicle.ports["api"])
    finally:
        conn.close()
        vehicle.stop()
    assert vehicle.error is None and vehicle.handler_errors == []

