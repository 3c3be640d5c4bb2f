"""Servo link codec: COBS framing, CRC-16/CCITT-FALSE and message packing (host side).
Wire format and message tables: ``firmware_bridge/PROTOCOL.md``.
"""

from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass
from typing import Any

from .protocol_defs import (
    CRC_INIT,
    CRC_SIZE,
    ERROR_NAMES,
    HEADER_SIZE,
    MAX_FRAME,
    MSG_BY_CODE,
    MSG_BY_NAME,
    PROTOCOL_VERSION,
    Field,
    Message,
)

_STRUCT = {"u8": "B", "u16": "H", "u32": "I"}


class ProtocolError(ValueError):
    """A frame that cannot be decoded (framing, CRC, version, type or length)."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind  # "FRAMING", "CRC", "VERSION", "UNKNOWN_TYPE", "LENGTH"


def crc16_ccitt_false(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (poly 0x1021, init 0xFFFF)."""
    return binascii.crc_hqx(data, CRC_INIT)


def cobs_encode(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing (no delimiter appended)."""
    out = bytearray()
    block = bytearray()
    for byte in data:
        if byte == 0:
            out.append(len(block) + 1)
            out += block
            block.clear()
        else:
            block.append(byte)
            if len(block) == 254:
                out.append(255)
                out += block
                block.clear()
    out.append(len(block) + 1)
    out += block
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Inverse of :func:`cobs_encode`; raises :class:`ProtocolError` on bad stuffing."""
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        if code == 0:
            raise ProtocolError("FRAMING", "zero byte inside a COBS frame")
        end = i + code
        if end > n:
            raise ProtocolError("FRAMING", "COBS block runs past the end of the frame")
        block = data[i + 1 : end]
        if 0 in block:
            raise ProtocolError("FRAMING", "zero byte inside a COBS frame")
        out += block
        i = end
        if code < 255 and i < n:
            out.append(0)
    return bytes(out)


def _field_fmt(f: Field) -> str:
    return _STRUCT[f.type] * f.count


@dataclass(frozen=True)
class Frame:
    """A decoded message: type name, sequence number and its fields (arrays as tuples)."""

    type: str
    seq: int
    fields: dict[str, Any]
    version: int = PROTOCOL_VERSION

    def __getitem__(self, key: str) -> Any:
        return self.fields[key]


def pack_payload(msg: Message, values: dict[str, Any]) -> bytes:
    """Pack a payload: fixed fields by name, the repeated tail from ``values['entries']``."""
    out = bytearray()
    for f in msg.fields:
        v = values[f.name]
        out += struct.pack("<" + _field_fmt(f), *(v if f.count > 1 else (v,)))
    if msg.repeat is not None:
        for entry in values.get("entries", ()):
            out += struct.pack("<" + _field_fmt(msg.repeat), *entry)
    return bytes(out)


def unpack_payload(msg: Message, payload: bytes) -> dict[str, Any]:
    """Parse a payload of ``msg``; raises :class:`ProtocolError` ('LENGTH') on a bad length."""
    n_fixed = msg.fixed_size
    tail = len(payload) - n_fixed
    rep = msg.repeat.size if msg.repeat else 0
    if tail < 0 or (rep == 0 and tail != 0) or (rep and (tail % rep or tail // rep > msg.repeat_max)):
        raise ProtocolError("LENGTH", f"{msg.name} payload of {len(payload)} bytes is malformed")
    values: dict[str, Any] = {}
    off = 0
    for f in msg.fields:
        got = struct.unpack_from("<" + _field_fmt(f), payload, off)
        values[f.name] = got if f.count > 1 else got[0]
        off += f.size
    if msg.repeat is not None:
        fmt = "<" + _field_fmt(msg.repeat)
        values["entries"] = [struct.unpack_from(fmt, payload, off + k * rep) for k in range(tail // rep)]
    return values


def encode_frame(type_name: str, seq: int, version: int = PROTOCOL_VERSION, **values: Any) -> bytes:
    """One wire frame (COBS + trailing 0x00) for message ``type_name`` with sequence ``seq``.

    Notes
    -----
    Wire format of one frame (see ``firmware_bridge/PROTOCOL.md``)::

        COBS( version:u8 | type:u8 | seq:u8 | payload | crc16:u16 big-endian ) 0x00

    The CRC is CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final XOR; check value
    0x29B1 for ``b"123456789"``) over version..payload. Payload fields are little-endian, laid out by
    :mod:`flatuav.firmware_bridge.protocol_defs`.
    """
    msg = MSG_BY_NAME[type_name]
    body = bytes((version & 0xFF, msg.code, seq & 0xFF)) + pack_payload(msg, values)
    body += crc16_ccitt_false(body).to_bytes(2, "big")
    return cobs_encode(body) + b"\x00"


def decode_frame(encoded: bytes) -> Frame:
    """Decode one frame (COBS bytes without the 0x00 delimiter).

    Raises
    ------
    ProtocolError
        ``kind`` FRAMING, CRC, VERSION, UNKNOWN_TYPE or LENGTH.
    """
    body = cobs_decode(encoded)
    if len(body) < HEADER_SIZE + CRC_SIZE or len(body) > MAX_FRAME:
        raise ProtocolError("FRAMING", f"frame of {len(body)} bytes (want 5..{MAX_FRAME})")
    if crc16_ccitt_false(body[:-2]) != int.from_bytes(body[-2:], "big"):
        raise ProtocolError("CRC", "CRC mismatch")
    version, code, seq = body[0], body[1], body[2]
    if version != PROTOCOL_VERSION:
        raise ProtocolError("VERSION", f"protocol version {version}, expected {PROTOCOL_VERSION}")
    msg = MSG_BY_CODE.get(code)
    if msg is None:
        raise ProtocolError("UNKNOWN_TYPE", f"unknown message type 0x{code:02x}")
    return Frame(msg.name, seq, unpack_payload(msg, body[HEADER_SIZE:-2]), version)


def error_name(code: int) -> str:
    """Name of a NAK error code (``'E<code>'`` for unknown codes)."""
    return ERROR_NAMES.get(code, f"E{code}")


class FrameReader:
    """Splits a byte stream at 0x00 delimiters into decoded frames (or decode errors).

    :meth:`feed` returns a list whose items are :class:`Frame` or :class:`ProtocolError`; bytes
    after the last delimiter wait for the next call. Runs longer than any valid frame are dropped
    and reported once as FRAMING.
    """

    def __init__(self, max_encoded: int = MAX_FRAME + 2) -> None:
        self._buf = bytearray()
        self._overflow = False
        self._max = max_encoded

    def feed(self, data: bytes) -> list[Frame | ProtocolError]:
        out: list[Frame | ProtocolError] = []
        for byte in data:
            if byte == 0:
                if self._overflow:
                    out.append(ProtocolError("FRAMING", "frame too long"))
                elif self._buf:
                    try:
                        out.append(decode_frame(bytes(self._buf)))
                    except ProtocolError as exc:
                        out.append(exc)
                self._buf.clear()
                self._overflow = False
            elif not self._overflow:
                self._buf.append(byte)
                if len(self._buf) > self._max:
                    self._overflow = True
                    self._buf.clear()
        return out
