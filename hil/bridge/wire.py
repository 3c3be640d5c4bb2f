"""MAVLink 2 framing for the HIL bridge's hot path: pack pymavlink messages and split PX4's stream
without pymavlink's per-message Python work (bytes as pymavlink's; wire format in :class:`Framer`).
"""

from __future__ import annotations

import struct
from collections.abc import Iterator

from fastcrc import crc16
from pymavlink.dialects.v20 import common as mavlink2

STX_V2 = 0xFD
STX_V1 = 0xFE
HEADER_V2 = struct.Struct("<BBBBBBBHB")  # stx len incompat compat seq sys comp msgid(lo16, hi8)
SIGNED = 0x01
_mcrf4xx = crc16.mcrf4xx

HIL_ACTUATOR_CONTROLS_ID = mavlink2.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
_ACTUATOR = mavlink2.MAVLink_hil_actuator_controls_message
_ACTUATOR_SIZE = _ACTUATOR.unpacker.size


def _value_order(cls) -> list[tuple[str, int]]:
    """(attribute, array length to expand or 0) in the order of ``cls.unpacker``'s format: a
    char array is one ``s`` value, its raw bytes (pymavlink keeps them as ``_<name>_raw``)."""
    order = []
    for name, length, kind in zip(cls.ordered_fieldnames, cls.array_lengths,
                                  cls.native_format.decode()[1:], strict=True):
        order.append((f"_{name}_raw", 0) if kind == "c" else (name, length))
    return order


class Framer:
    """Packs pymavlink message objects as MAVLink 2 frames with its own sequence number.

    Parameters
    ----------
    system_id, component_id:
        Source of every frame (the bridge: 1, 51, as ``pymavlink.MAVLink(srcSystem, srcComponent)``).

    Notes
    -----
    The bytes are those of pymavlink's ``msg.pack(mav)`` with ``mav.seq`` advanced by one per
    frame (unsigned, MAVLink 2); ``tests/hil/test_bridge_wire.py`` checks them against it.

    pymavlink's own ``pack`` and ``parse_buffer`` cost about 100 µs per 4 ms lockstep step in Python
    (header objects, a byte-by-byte state machine); at 10x real time a whole step has 400 µs for PX4 and
    the bridge together. This module frames the same bytes directly with :mod:`struct` and
    ``fastcrc`` (pymavlink's own CRC dependency), and decodes HIL_ACTUATOR_CONTROLS (the one message
    of every step) without building a pymavlink object; every other message still goes through
    pymavlink's parser, so what the bridge understands is unchanged.

    Wire format (MAVLink 2, ``mavlink/pymavlink`` ``generator/mavgen_python.py``; PX4 uses the C
    library's ``mavlink_helpers.h``): ``0xFD len incompat compat seq sysid compid msgid[3] payload crc[2]
    [signature 13]``; the CRC is CRC-16/MCRF4XX over ``len..payload`` then the message's CRC_EXTRA byte;
    trailing zero bytes of the payload are not sent (the receiver pads them back).
    """

    def __init__(self, system_id: int, component_id: int) -> None:
        self.system_id = system_id
        self.component_id = component_id
        self.seq = 0
        self._orders: dict[type, list[tuple[str, int]]] = {}

    def payload(self, msg) -> bytes:
        """The message's packed payload (all fields, wire order, before truncation)."""
        cls = type(msg)
        order = self._orders.get(cls)
        if order is None:
            order = self._orders[cls] = _value_order(cls)
        values = []
        for name, length in order:
            if length:
                values.extend(getattr(msg, name))
            else:
                values.append(getattr(msg, name))
        return cls.unpacker.pack(*values)

    def frame(self, msg) -> bytes:
        """One MAVLink 2 frame of ``msg``; advances the sequence number."""
        payload = self.payload(msg)
        end = len(payload)
        while end > 1 and payload[end - 1] == 0:
            end -= 1
        cls = type(msg)
        msg_id = cls.id  # the class's (a message instance's own ``id`` attribute is 0)
        header = HEADER_V2.pack(STX_V2, end, 0, 0, self.seq, self.system_id, self.component_id,
                                msg_id & 0xFFFF, msg_id >> 16)
        self.seq = (self.seq + 1) & 0xFF
        body = header[1:] + payload[:end]
        crc = _mcrf4xx(body + bytes((cls.crc_extra,)), 0xFFFF)
        return header[:1] + body + crc.to_bytes(2, "little")


def frames(datagram: bytes) -> Iterator[tuple[int, bytes]]:
    """(msgid, payload) of each whole MAVLink 2 frame in ``datagram``, unchecked (a UDP datagram of
    MAVLink holds whole frames; MAVLink 1 frames and stray bytes are skipped)."""
    pos, size = 0, len(datagram)
    while pos + 12 <= size:
        if datagram[pos] != STX_V2:
            nxt = datagram.find(b"\xfd", pos + 1)
            if nxt < 0:
                return
            pos = nxt
            continue
        length = datagram[pos + 1]
        end = pos + 12 + length + (13 if datagram[pos + 2] & 1 else 0)
        if end > size:
            return
        msg_id = datagram[pos + 7] | (datagram[pos + 8] << 8) | (datagram[pos + 9] << 16)
        yield msg_id, datagram[pos + 10:pos + 10 + length]
        pos = end


class ActuatorControls:
    """HIL_ACTUATOR_CONTROLS as the bridge reads it: time (µs), controls (16), mode, flags."""

    __slots__ = ("time_usec", "controls", "mode", "flags")

    def __init__(self, time_usec: int, controls: tuple[float, ...], mode: int, flags: int) -> None:
        self.time_usec, self.controls, self.mode, self.flags = time_usec, controls, mode, flags

    def get_type(self) -> str:
        return "HIL_ACTUATOR_CONTROLS"


class StreamSplitter:
    """Splits a TCP byte stream from PX4 into messages, in order.

    HIL_ACTUATOR_CONTROLS frames (MAVLink 2, CRC checked) come out as :class:`ActuatorControls`;
    every other frame, a MAVLink 1 frame or bytes that do not frame (damage, a resync) are handed
    to pymavlink's parser (``mav.parse_buffer``) in stream order, so its robust parsing still
    decides what they are.
    """

    def __init__(self, mav: mavlink2.MAVLink) -> None:
        self.mav = mav
        self._buf = b""

    def feed(self, data: bytes) -> Iterator:
        """Messages completed by ``data`` (pymavlink objects or :class:`ActuatorControls`)."""
        buf = self._buf + data if self._buf else data
        pos, size = 0, len(buf)
        other_from = -1  # start of bytes not framed here (handed to pymavlink)
        while pos < size:
            if buf[pos] != STX_V2:
                if other_from < 0:
                    other_from = pos
                nxt = buf.find(b"\xfd", pos + 1)
                pos = size if nxt < 0 else nxt
                continue
            if size - pos < 10:
                break
            length = buf[pos + 1]
            end = pos + 12 + length + (13 if buf[pos + 2] & SIGNED else 0)
            if end > size:
                break
            msg_id = buf[pos + 7] | (buf[pos + 8] << 8) | (buf[pos + 9] << 16)
            if msg_id == HIL_ACTUATOR_CONTROLS_ID and length <= _ACTUATOR_SIZE:
                crc = _mcrf4xx(buf[pos + 1:pos + 10 + length] + bytes((_ACTUATOR.crc_extra,)), 0xFFFF)
                if crc == int.from_bytes(buf[pos + 10 + length:pos + 12 + length], "little"):
                    if other_from >= 0:
                        yield from self._other(buf[other_from:pos])
                        other_from = -1
                    payload = buf[pos + 10:pos + 10 + length].ljust(_ACTUATOR_SIZE, b"\0")
                    values = _ACTUATOR.unpacker.unpack(payload)
                    yield ActuatorControls(values[0], values[2:18], values[18], values[1])
                    pos = end
                    continue
            if other_from < 0:
                other_from = pos
            pos = end
        if other_from >= 0:
            self._buf = buf[pos:]
            yield from self._other(buf[other_from:pos])
        else:
            self._buf = buf[pos:]

    def _other(self, chunk: bytes) -> list:
        return (self.mav.parse_buffer(chunk) or []) if chunk else []
