"""The built-in vehicle's flight rules as plain functions: failsafes, landing detection, battery."""

from __future__ import annotations

import numpy as np
import pytest

from flatuav.hil.closed_loop import VehicleState
from flatuav.hil.vehicle.flight_rules import (
    BATTERY_CAPACITY_MAH,
    Battery,
    Disarm,
    Failsafe,
    Landed,
    drain,
    failsafe_events,
    landing_events,
)
from flatuav.hil.vehicle.px4_modes import FlightMode
from flatuav.hil.vehicle.status import IN_AIR, ON_GROUND, TAKEOFF, Status


def _state(z_m: float, vz_m_s: float) -> VehicleState:
    return VehicleState(0.0, np.array([1.0, 2.0, z_m]), np.array([0.0, 0.0, vz_m_s]), np.zeros(3),
                        np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3), 0.0, 0.0, np.zeros(4))


def test_offboard_loss_holds_and_a_healthy_stream_does_nothing() -> None:
    st = Status(armed=True, mode=FlightMode.OFFBOARD, landed_state=IN_AIR)
    assert failsafe_events(st, 5.0, offboard_ok=True, disarm_land_s=2.0) == []
    (event,) = failsafe_events(st, 5.0, offboard_ok=False, disarm_land_s=2.0)
    assert event == Failsafe(FlightMode.AUTO_LOITER, "offboard_lost",
                             "Failsafe activated: offboard signal lost, holding")
    # outside OFFBOARD the stream does not matter
    st.mode = FlightMode.AUTO_LOITER
    assert failsafe_events(st, 5.0, offboard_ok=False, disarm_land_s=2.0) == []


@pytest.mark.parametrize("t_s, expected", [(12.9, []), (13.1, [Disarm("Disarmed: landed")])])
def test_auto_disarm_after_com_disarm_land(t_s: float, expected) -> None:
    st = Status(armed=True, mode=FlightMode.AUTO_LAND, landed_state=ON_GROUND, armed_since_s=1.0,
                landed_since_s=11.0)
    assert failsafe_events(st, t_s, offboard_ok=False, disarm_land_s=2.0) == expected


@pytest.mark.parametrize("mode, disarms", [
    (FlightMode.AUTO_LOITER, True), (FlightMode.AUTO_TAKEOFF, False),
    (FlightMode.AUTO_MISSION, False), (FlightMode.OFFBOARD, True),  # OFFBOARD lost: now LOITER
])  # fmt: skip
def test_preflight_disarm_unless_a_mode_that_takes_off(mode: FlightMode, disarms: bool) -> None:
    st = Status(armed=True, mode=mode, landed_state=ON_GROUND, armed_since_s=0.0, landed_since_s=0.0)
    events = failsafe_events(st, 10.5, offboard_ok=False, disarm_land_s=2.0)
    assert (Disarm("Disarmed: no takeoff (COM_DISARM_PRFLT)") in events) is disarms
    assert failsafe_events(st, 9.5, offboard_ok=True, disarm_land_s=2.0) == []


def test_landing_detected_at_ground_height_when_asked_down_or_sinking() -> None:
    flying = Status(armed=True, landed_state=IN_AIR)
    assert landing_events(flying, _state(0.0, 0.1), target_down_m=0.0, t_s=7.0) == [Landed(7.0)]
    assert landing_events(flying, _state(0.0, 0.6), target_down_m=-3.0, t_s=7.0) == [Landed(7.0)]
    assert landing_events(flying, _state(0.0, 0.1), target_down_m=-3.0, t_s=7.0) == []
    assert landing_events(flying, _state(-0.5, 0.6), target_down_m=0.0, t_s=7.0) == []
    # a takeoff climbing off the ground is not a landing; nor is touching down twice
    assert landing_events(Status(armed=True, landed_state=TAKEOFF), _state(0.0, -0.2), 0.0, 7.0) == []
    assert landing_events(Status(armed=True, landed_state=ON_GROUND), _state(0.0, 0.1), 0.0, 7.0) == []


def test_battery_drains_with_rotor_force() -> None:
    full = Battery()
    assert full.fraction == 1.0 and full.voltage_v == pytest.approx(16.8)  # 4 S at 4.2 V
    hover = np.full(4, 4.5)  # N per rotor
    after = drain(full, hover, 3600.0)  # an hour at ~20 A
    assert after.current_a == pytest.approx(0.4 + 1.1 * 18.0)
    assert after.consumed_mah == pytest.approx(after.current_a * 1000.0)
    assert after.fraction == 0.0 and after.voltage_v == pytest.approx(14.0)  # empty: 3.5 V a cell
    half = Battery(10.0, BATTERY_CAPACITY_MAH / 2)
    assert half.fraction == pytest.approx(0.5)
