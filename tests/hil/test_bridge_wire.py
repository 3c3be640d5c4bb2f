"""The bridge's fast MAVLink framing gives pymavlink's bytes and reads PX4's stream as pymavlink does."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from flatuav.hil.bridge.wire import ActuatorControls, Framer, StreamSplitter


def _messages(mav: M.MAVLink) -> list:
    return [
        mav.hil_sensor_encode(123456, 0.1, 0.2, -9.8, 0.01, 0.02, 0.03, 0.2, 0.01, 0.4, 1000.0,
                              0.0, 488.0, 15.0, 0x1FFF, 0),
        mav.hil_sensor_encode(8, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                              0, 0),  # all zeros: the payload truncates to one byte
        mav.hil_gps_encode(1, 3, 473977420, 85455940, 488000, 30, 40, 0, -12, 7, 0, 65535, 12, 0, 0),
        mav.hil_state_quaternion_encode(5, [1.0, 0.0, 0.0, 0.0], 0.1, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8,
                                        0, 0, -1000),
        mav.heartbeat_encode(1, 2, 3, 4, 5, 3),
        mav.statustext_encode(3, b"hello"),  # a char array
    ]


def test_frames_are_pymavlinks_bytes():
    mav = M.MAVLink(None, srcSystem=1, srcComponent=51)
    framer = Framer(1, 51)
    for _ in range(50):  # past a sequence wrap (256 frames)
        for msg in _messages(mav):
            expected = msg.pack(mav)
            mav.seq = (mav.seq + 1) % 256
            assert framer.frame(msg) == expected
    assert framer.seq == mav.seq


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
