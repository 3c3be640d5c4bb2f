"""The built-in vehicle's lockstep clock, as a client drives it (hil/vehicle/clock.py): SYSTEM_TIME
grants, the answers, what is handled when, letting go, and what stays alive while the clock is held.
A raw pymavlink client on real UDP; the vehicle in its own thread."""

from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import common as M

from flatuav.hil.vehicle.clock import LOCKSTEP_EPOCH_US, RELEASE_MS
from flatuav.hil.vehicle.testing import connected_vehicle, wait_until

pytestmark = pytest.mark.realtime  # the raw client's reads time out on the wall clock


def _grant(client, time_boot_ms: int):
    """Grant the vehicle up to ``time_boot_ms`` and return its answer (SYSTEM_TIME, or None)."""
    client.send(client.mav.system_time_encode(0, time_boot_ms))
    return client.recv_match("SYSTEM_TIME", 3.0)


def test_a_held_clock_moves_only_on_grants_and_each_is_answered_with_the_time_reached() -> None:
    with connected_vehicle(lockstep=True, wait_for_client=True) as (vehicle, client):
        time.sleep(0.3)
        assert vehicle.t_s == 0.0  # waits for its client from t = 0
        answer = _grant(client, 1000)
        assert answer is not None and answer.time_boot_ms == 1000
        assert answer.time_unix_usec == LOCKSTEP_EPOCH_US + 1_000_000  # its simulated RTC
        time.sleep(0.2)
        assert vehicle.t_s == pytest.approx(1.0, abs=1e-12)  # and holds there
        assert _grant(client, 1010).time_boot_ms == 1020  # the first 20 ms step at or past it
        assert _grant(client, 500).time_boot_ms == 1020  # a time passed: answered at once, no step
        assert vehicle.t_s == pytest.approx(1.02, abs=1e-12)


def test_what_the_client_sends_after_a_grant_is_handled_once_the_vehicle_is_there() -> None:
    """Grant, command, grant, command, sent back to back: each command is handled at the time of
    the grant before it, however far behind the vehicle is when they arrive."""
    with connected_vehicle(lockstep=True, wait_for_client=True) as (vehicle, client):
        assert _grant(client, 0).time_boot_ms == 0
        client.drain()
        for ms, arm in ((500, 1), (1000, 0), (1500, 1)):
            client.send(client.mav.system_time_encode(0, ms))
            client.send(client.mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                       arm, 0, 0, 0, 0, 0, 0))
        acks = [client.recv_match("COMMAND_ACK", 3.0) for _ in range(3)]  # the last one comes after
        assert all(a is not None and a.result == M.MAV_RESULT_ACCEPTED for a in acks)  # the 1.5 s answer
        events = [(round(t, 6), text) for t, text in vehicle.events if "external command" in text]
        assert events == [(0.5, "Armed by external command"), (1.0, "Disarmed by external command"),
                          (1.5, "Armed by external command")]


def test_while_held_it_answers_at_once_and_keeps_the_link_alive() -> None:
    with connected_vehicle(lockstep=True, wait_for_client=True) as (vehicle, client):
        _grant(client, 200)
        client.send(client.mav.param_request_read_encode(1, 1, b"FLAT_LOCKSTEP", -1))
        value = client.recv_match("PARAM_VALUE", 2.0, lambda m: m.param_id == "FLAT_LOCKSTEP")
        assert value is not None  # parameters (and commands, missions) need no simulated time
        beats = [m for m in client.collect(2.5) if m.get_type() == "HEARTBEAT"]
        assert len(beats) >= 2  # one each wall-clock second: MAVSDK drops a link after 3 s
        assert vehicle.t_s == pytest.approx(0.2, abs=1e-12)


def test_a_ground_stations_system_time_is_not_a_grant() -> None:
    with connected_vehicle(lockstep=True) as (vehicle, client):  # runs free: nobody drives it
        client.send(client.mav.system_time_encode(1_700_000_000_000_000, 1000))  # QGC's wall time
        t0 = vehicle.t_s
        assert wait_until(lambda: vehicle.t_s > t0 + 1.0, 10.0)
        assert vehicle.clock.driver is None


@pytest.mark.parametrize("wait_for_client", [False, True])
def test_letting_go_runs_free_or_holds_as_the_vehicle_was_started(wait_for_client: bool) -> None:
    with connected_vehicle(lockstep=True, wait_for_client=wait_for_client) as (vehicle, client):
        held = _grant(client, 0).time_boot_ms  # takes the clock where it is
        time.sleep(0.2)
        assert round(vehicle.t_s * 1000) == held
        client.send(client.mav.system_time_encode(0, RELEASE_MS))
        if wait_for_client:
            time.sleep(0.3)
            assert round(vehicle.t_s * 1000) == held
        else:
            assert wait_until(lambda: vehicle.t_s > held / 1000 + 1.0, 10.0)


@pytest.mark.parametrize(("lockstep", "value"), [(False, 0), (True, 1)])
def test_flat_lockstep_says_which_clock_and_cannot_be_set(lockstep: bool, value: int) -> None:
    import struct

    def as_int(raw: float) -> int:
        return struct.unpack("<i", struct.pack("<f", raw))[0]

    with connected_vehicle(lockstep=lockstep, speed=5.0) as (_vehicle, client):
        client.send(client.mav.param_request_read_encode(1, 1, b"FLAT_LOCKSTEP", -1))
        got = client.recv_match("PARAM_VALUE", 2.0, lambda m: m.param_id == "FLAT_LOCKSTEP")
        assert got is not None and as_int(got.param_value) == value
        other = struct.unpack("<f", struct.pack("<i", 1 - value))[0]
        client.send(client.mav.param_set_encode(1, 1, b"FLAT_LOCKSTEP", other, M.MAV_PARAM_TYPE_INT32))
        echo = client.recv_match("PARAM_VALUE", 2.0, lambda m: m.param_id == "FLAT_LOCKSTEP")
        assert echo is not None and as_int(echo.param_value) == value  # refused: the value in force
