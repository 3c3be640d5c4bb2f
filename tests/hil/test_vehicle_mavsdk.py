"""MAVSDK-Python 4.x (the real C++ library) flies the built-in vehicle as it would fly PX4 SITL:
connect, health, parameters, mission upload, arm, takeoff, mission to the end, download and
compare, offboard tracking, landing. The vehicle runs 4x faster than real time."""

from __future__ import annotations

import math
import time

import pytest
from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.action.action import Action
from mavsdk.plugins.mission.mission import Mission, MissionItem, MissionPlan
from mavsdk.plugins.offboard.offboard import Offboard, PositionNedYaw, VelocityNedYaw
from mavsdk.plugins.param.param import Param
from mavsdk.plugins.telemetry.telemetry import FlightMode, Telemetry

from flatuav.hil.vehicle.testing import free_udp_port, start_vehicle, wait_until

pytestmark = pytest.mark.realtime  # on the wall clock: see tests/conftest.py

SPEED = 4.0



@pytest.fixture
def connected(tmp_path):
    client_port = free_udp_port()
    vehicle = start_vehicle(client_port, speed=SPEED, record=tmp_path / "run.mcap")
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        assert int(mavsdk.add_any_connection(f"udpin://127.0.0.1:{client_port}")) == 0
        system = mavsdk.first_autopilot(5.0)
        assert system is not None, "MAVSDK found no autopilot"
        yield vehicle, system
    finally:
        mavsdk.destroy()
        vehicle.stop()
        assert vehicle.error is None


def _item(lat, lon, alt, speed, radius):
    nan = float("nan")
    return MissionItem(lat, lon, alt, speed, True, nan, nan, None, nan, nan, radius, nan, nan,
                       None)


def test_mavsdk_mission_offboard_and_landing(connected):
    vehicle, system = connected
    tel, action, mission, offboard = (Telemetry(system), Action(system), Mission(system),
                                      Offboard(system))
    assert wait_until(tel.health_all_ok, 5.0), f"health never all ok: {tel.health()}"
    assert tel.flight_mode() == FlightMode.HOLD

    # parameter protocol through Action: MIS_TAKEOFF_ALT
    action.set_takeoff_altitude(4.0)
    assert action.get_takeoff_altitude() == pytest.approx(4.0)
    assert vehicle.params.get("MIS_TAKEOFF_ALT") == pytest.approx(4.0)
    param = Param(system)  # INT32 parameters travel bytewise, as with PX4
    assert param.get_param_int("COM_OBL_RC_ACT") == 5
    param.set_param_int("COM_OBL_RC_ACT", 3)
    assert vehicle.params.get("COM_OBL_RC_ACT") == 3
    every = param.get_all_params()
    assert len(every.int_params) + len(every.float_params) == len(vehicle.params)

    home = tel.home()
    lat0, lon0 = home.latitude_deg, home.longitude_deg
    deg_per_m_lat = 1.0 / 111_195.0
    deg_per_m_lon = deg_per_m_lat / math.cos(math.radians(lat0))
    plan = [  # an L: 12 m north, then 8 m east, climbing to 6 m
        _item(lat0 + 12 * deg_per_m_lat, lon0, 5.0, 4.0, 1.0),
        _item(lat0 + 12 * deg_per_m_lat, lon0 + 8 * deg_per_m_lon, 6.0, 3.0, 1.0),
    ]
    mission.upload_mission(MissionPlan(plan))

    action.arm()
    assert wait_until(tel.armed, 2.0)
    action.takeoff()
    assert wait_until(lambda: tel.position().relative_altitude_m > 3.5, 6.0)
    assert tel.in_air()

    mission.start_mission()
    assert wait_until(lambda: tel.flight_mode() == FlightMode.MISSION, 2.0)
    assert wait_until(mission.is_mission_finished, 15.0), str(mission.mission_progress())
    progress = mission.mission_progress()
    assert progress.current == progress.total == 2
    pos = tel.position()
    north = (pos.latitude_deg - lat0) / deg_per_m_lat
    east = (pos.longitude_deg - lon0) / deg_per_m_lon
    assert math.hypot(north - 12.0, east - 8.0) < 1.5, (north, east)
    assert pos.relative_altitude_m == pytest.approx(6.0, abs=0.9)

    downloaded = mission.download_mission().mission_items
    assert len(downloaded) == len(plan)
    for up, down in zip(plan, downloaded, strict=True):
        assert down.latitude_deg == pytest.approx(up.latitude_deg, abs=2e-7)
        assert down.longitude_deg == pytest.approx(up.longitude_deg, abs=2e-7)
        assert down.relative_altitude_m == pytest.approx(up.relative_altitude_m, abs=1e-3)
        assert down.speed_m_s == pytest.approx(up.speed_m_s, abs=1e-3)
        assert down.acceptance_radius_m == pytest.approx(up.acceptance_radius_m, abs=1e-3)

    # offboard: stream first (PX4 refuses OFFBOARD otherwise), then track a moving setpoint
    here = tel.position_velocity_ned().position
    target = (here.north_m - 4.0, here.east_m + 3.0, -5.0)
    offboard.set_position_ned(PositionNedYaw(*target, 90.0))
    offboard.start()
    assert wait_until(lambda: tel.flight_mode() == FlightMode.OFFBOARD, 2.0)

    def near(goal, tol=0.3):
        p = tel.position_velocity_ned().position
        return math.dist((p.north_m, p.east_m, p.down_m), goal) < tol

    assert wait_until(lambda: near(target), 8.0), tel.position_velocity_ned()
    assert tel.attitude_euler().yaw_deg == pytest.approx(90.0, abs=5.0)
    target2 = (target[0] + 2.0, target[1], -4.0)
    offboard.set_position_ned(PositionNedYaw(*target2, 90.0))
    assert wait_until(lambda: near(target2), 8.0), tel.position_velocity_ned()
    # velocity setpoints (type_mask ignores position): fly north at 2 m/s
    offboard.set_velocity_ned(VelocityNedYaw(2.0, 0.0, 0.0, 90.0))
    assert wait_until(lambda: abs(tel.velocity_ned().north_m_s - 2.0) < 0.2, 4.0)
    start_north = tel.position_velocity_ned().position.north_m
    time.sleep(0.5)  # 2 s simulated
    assert tel.position_velocity_ned().position.north_m - start_north > 3.0
    offboard.stop()
    assert wait_until(lambda: tel.flight_mode() == FlightMode.HOLD, 2.0)

    action.land()
    assert wait_until(lambda: not tel.in_air(), 12.0)
    assert wait_until(lambda: not tel.armed(), 3.0)  # auto-disarm after COM_DISARM_LAND
    assert tel.position().relative_altitude_m == pytest.approx(0.0, abs=0.05)
