"""The bridge's fast MAVLink splitting reads PX4's stream as pymavlink does (packing: test_vehicle_fast_pack.py)."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from flatuav.hil.bridge.wire import ActuatorControls, StreamSplitter


def _px4_stream() -> tuple[bytes, list[tuple[str, int | None]]]:
    px4 = M.MAVLink(None, srcSystem=1, srcComponent=1)
    parts, expected = [], []
    for k in range(40):
        if k % 7 == 0:
            parts.append(px4.heartbeat_encode(2, 12, 0, 0, 3, 3).pack(px4))
            expected.append(("HEARTBEAT", None))
        if k % 11 == 3:
            parts.append(px4.command_long_encode(0, 0, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                 M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 5000,
                                                 0, 0, 0, 0, 0).pack(px4))
            expected.append(("COMMAND_LONG", None))
        controls = [0.0] * 16 if k % 5 == 0 else [0.1 * (k % 9)] * 4 + [0.0] * 12
        parts.append(px4.hil_actuator_controls_encode(4000 * k, controls, 129, 1).pack(px4))
        expected.append(("HIL_ACTUATOR_CONTROLS", 4000 * k))
    return b"".join(parts), expected


@pytest.mark.parametrize("chunk", [1, 7, 33, 4096])
def test_split_stream_matches_pymavlink_in_any_chunking(chunk):
    data, expected = _px4_stream()
    mav = M.MAVLink(None, srcSystem=1, srcComponent=51)
    mav.robust_parsing = True
    splitter = StreamSplitter(mav)
    got = []
    for start in range(0, len(data), chunk):
        got += list(splitter.feed(data[start:start + chunk]))
    assert [(m.get_type(), getattr(m, "time_usec", None)) for m in got] == expected
    reference = M.MAVLink(None, srcSystem=1, srcComponent=51)
    reference.robust_parsing = True
    ours = [m for m in got if isinstance(m, ActuatorControls)]
    theirs = [m for m in reference.parse_buffer(data) if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
    assert len(ours) == len(theirs) == 40
    for a, b in zip(ours, theirs, strict=True):
        assert (a.time_usec, a.mode, a.flags) == (b.time_usec, b.mode, b.flags)
        assert np.array_equal(a.controls, b.controls)


def test_damaged_frames_go_to_pymavlink_and_the_stream_recovers():
    data, expected = _px4_stream()
    damaged = bytearray(data)
    first = damaged.index(0xFD, 30)  # corrupt one byte inside an early frame's payload
    damaged[first + 12] ^= 0xFF
    mav = M.MAVLink(None, srcSystem=1, srcComponent=51)
    mav.robust_parsing = True
    got = list(StreamSplitter(mav).feed(bytes(damaged)))
    kinds = [m.get_type() for m in got]
    assert "BAD_DATA" in kinds  # what pymavlink says of it, as before
    good = [(m.get_type(), getattr(m, "time_usec", None)) for m in got if m.get_type() != "BAD_DATA"]
    assert len(good) == len(expected) - 1 and good[-5:] == expected[-5:]
