"""The built-in vehicle's telemetry packer (hil/vehicle/fast_pack.py) gives pymavlink's bytes, message
for message, and pymavlink reads them back."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as M

from flatuav.hil.vehicle import BuiltinVehicle, VehicleConfig
from flatuav.hil.vehicle import telemetry as tm
from flatuav.hil.vehicle.fast_pack import Packer
from flatuav.hil.vehicle.px4_modes import FlightMode

STREAMED = sorted(set(tm.ONBOARD_RATES_HZ) | set(tm.NORMAL_RATES_HZ) | {M.MAVLINK_MSG_ID_AUTOPILOT_VERSION})


@pytest.fixture(scope="module")
def snapshots():
    """The vehicle on the ground, then climbing in a takeoff (every field moving)."""
    vehicle = BuiltinVehicle(VehicleConfig(api_local_port=0, api_remote=None, gcs_local_port=None,
                                           lockstep=True))
    try:
        ground = vehicle.snapshot()
        vehicle.commander.arm()
        vehicle.switch_mode(FlightMode.AUTO_TAKEOFF)
        for _ in range(60):
            vehicle.tick()
        yield [ground, vehicle.snapshot()]
    finally:
        vehicle.close()


@pytest.mark.parametrize("msg_id", STREAMED)
@pytest.mark.parametrize("seq", [0, 1, 200, 255])
def test_packed_bytes_are_pymavlinks_and_read_back(snapshots, msg_id: int, seq: int) -> None:
    for snap in snapshots:
        mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
        mav.seq = seq
        expected = tm.build(msg_id, mav, snap).pack(mav)
        assert tm.encode(msg_id, mav, snap) == expected
        reader = M.MAVLink(None)
        (msg,) = reader.parse_buffer(expected)
        assert msg.get_msgId() == msg_id and msg.get_seq() == seq


def test_an_all_zero_payload_keeps_one_byte_and_extension_fields_default() -> None:
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    packer = Packer(M.MAVLink_mission_current_message)
    assert packer.pack(mav, (0,)) == M.MAVLink_mission_current_message(0).pack(mav)  # extensions left out
    assert len(packer.pack(mav, (0, 0, 0, 0))) == 10 + 1 + 2  # header, one payload byte, CRC
