"""Protocol codec: CRC-16/CCITT-FALSE check value, COBS round trips, frame decoding errors, and the
committed C header being the one generated from the Python definition."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flatuav.firmware_bridge import protocol_gen
from flatuav.firmware_bridge.protocol import (
    FrameReader,
    ProtocolError,
    cobs_decode,
    cobs_encode,
    crc16_ccitt_false,
    decode_frame,
    encode_frame,
)
from flatuav.firmware_bridge.protocol_defs import MAX_ENCODED, MAX_FRAME, MESSAGES, MSG_BY_NAME


def test_crc_is_ccitt_false() -> None:
    # the catalogue check value of CRC-16/CCITT-FALSE (a.k.a. CRC-16/IBM-3740)
    assert crc16_ccitt_false(b"123456789") == 0x29B1
    assert crc16_ccitt_false(b"") == 0xFFFF


@given(st.binary(max_size=600))
def test_cobs_round_trip_has_no_zero(data: bytes) -> None:
    enc = cobs_encode(data)
    assert 0 not in enc
    assert cobs_decode(enc) == data
    assert len(enc) <= len(data) + len(data) // 254 + 1


def test_cobs_known_vectors() -> None:
    # vectors from the COBS paper / Wikipedia
    assert cobs_encode(b"\x00") == b"\x01\x01"
    assert cobs_encode(b"\x00\x00") == b"\x01\x01\x01"
    assert cobs_encode(b"\x11\x22\x00\x33") == b"\x03\x11\x22\x02\x33"
    assert cobs_encode(b"\x11\x00\x00\x00") == b"\x02\x11\x01\x01\x01"


def test_every_message_round_trips_and_fits() -> None:
    for msg in MESSAGES:
        values = {f.name: (tuple(range(1, f.count + 1)) if f.count > 1 else 7) for f in msg.fields}
        if msg.repeat is not None:
            values["entries"] = [(1500, 1600, 1700)] * msg.repeat_max
            values["count"] = msg.repeat_max
        wire = encode_frame(msg.name, 200, **values)
        assert wire.endswith(b"\x00") and 0 not in wire[:-1]
        assert len(wire) <= MAX_ENCODED
        frame = decode_frame(wire[:-1])
        assert frame.type == msg.name and frame.seq == 200
        for k, v in values.items():
            assert frame[k] == (list(v) if k == "entries" else v)


def test_decode_errors_are_classified() -> None:
    wire = encode_frame("SET_PULSES", 3, pulses_us=(1500, 1500, 1000))[:-1]
    body = bytearray(cobs_decode(wire))
    body[4] ^= 0x40
    with pytest.raises(ProtocolError) as err:
        decode_frame(cobs_encode(bytes(body)))
    assert err.value.kind == "CRC"
    with pytest.raises(ProtocolError) as err:
        decode_frame(encode_frame("HELLO", 1, version=2)[:-1])
    assert err.value.kind == "VERSION"
    with pytest.raises(ProtocolError) as err:
        decode_frame(b"\x05\x01\x02")  # block runs past the end
    assert err.value.kind == "FRAMING"
    with pytest.raises(ProtocolError) as err:
        decode_frame(cobs_encode(b"\x01\x02"))  # too short for header + CRC
    assert err.value.kind == "FRAMING"


def test_frame_reader_splits_and_survives_garbage() -> None:
    good = encode_frame("HEARTBEAT", 9)
    stream = b"\x13\x37garbage\x00" + good[:4] + good[4:] + b"\xff" * (MAX_FRAME + 10) + b"\x00" + good
    reader = FrameReader()
    items = reader.feed(stream[:7]) + reader.feed(stream[7:])
    kinds = [i.type if not isinstance(i, ProtocolError) else i.kind for i in items]
    assert kinds == ["FRAMING", "HEARTBEAT", "FRAMING", "HEARTBEAT"]


@settings(max_examples=300)
@given(st.binary(max_size=200))
def test_decoder_never_raises_anything_but_protocol_error(data: bytes) -> None:
    for item in FrameReader().feed(data + b"\x00"):
        assert not isinstance(item, Exception) or isinstance(item, ProtocolError)


def test_committed_header_is_generated() -> None:
    committed = protocol_gen.HEADER_PATH.read_text()
    assert committed == protocol_gen.generate_header(), (
        "firmware_bridge/firmware/protocol_gen.h is stale: run python -m flatuav.firmware_bridge.protocol_gen"
    )
    doc = protocol_gen.DOC_PATH.read_text()
    assert doc == protocol_gen.render_doc(doc), "PROTOCOL.md's tables are stale: run protocol_gen"
    assert protocol_gen.main(["--check"]) == 0


def test_header_states_every_type_and_offset() -> None:
    text = protocol_gen.generate_header()
    for msg in MESSAGES:
        assert f"#define FUAV_MSG_{msg.name} 0x{msg.code:02X}" in text
    assert "#define FUAV_OFF_STATUS_WATCHDOG_TRIPS 24" in text
    assert MSG_BY_NAME["STATUS"].offset("watchdog_trips") == 24
