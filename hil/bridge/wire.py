"""MAVLink 2 frames split for the HIL bridge's hot path (PX4's TCP stream, the relay's datagrams)
without pymavlink's per-message Python work; packing is :mod:`flatuav.hil.vehicle.fast_pack`'s.
"""

from __future__ import annotations

from collections.abc import Iterator

from fastcrc import crc16
from pymavlink.dialects.v20 import common as mavlink2

from ..vehicle.fast_pack import STX_V2

SIGNED = 0x01  # incompat flag: a 13-byte signature follows the CRC
_mcrf4xx = crc16.mcrf4xx

HIL_ACTUATOR_CONTROLS_ID = mavlink2.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
_ACTUATOR = mavlink2.MAVLink_hil_actuator_controls_message
_ACTUATOR_SIZE = _ACTUATOR.unpacker.size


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

    Wire format (MAVLink 2, ``mavlink/pymavlink`` ``generator/mavgen_python.py``; PX4 uses the C
    library's ``mavlink_helpers.h``): ``0xFD len incompat compat seq sysid compid msgid[3] payload
    crc[2] [signature 13]``; the CRC is CRC-16/MCRF4XX over ``len..payload`` then the message's
    CRC_EXTRA byte; trailing zero bytes of the payload are not sent (the receiver pads them back).
    pymavlink's ``parse_buffer`` is a byte-by-byte state machine in Python (about 100 µs per 4 ms
    lockstep step); the one message of every step is decoded here with :mod:`struct` and
    ``fastcrc`` (pymavlink's own CRC dependency).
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
