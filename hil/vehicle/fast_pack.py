"""MAVLink 2 packets of pymavlink's message classes packed without building message objects: the
built-in vehicle's telemetry, several messages every control step (byte-identical to pymavlink's)."""

from __future__ import annotations

import inspect
import operator
import struct
from functools import cache

from pymavlink.dialects.v20 import common as mavlink2

_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
STX_V2 = 253
_mcrf4xx = mavlink2.mcrf4xx  # pymavlink's C CRC (fastcrc), None without it


class Packer:
    """Packs one message type as :meth:`pymavlink.dialects.v20.common.MAVLink_message.pack` does
    (MAVLink 2, unsigned): the payload in wire order (``ordered_fieldnames``, arrays flattened),
    its trailing zero bytes dropped (at least one kept), the header, CRC-16/MCRF4XX over header and
    payload plus the message's CRC_EXTRA (pymavlink's own ``x25crc``).

    Parameters
    ----------
    cls:
        The pymavlink message class (e.g. ``MAVLink_attitude_quaternion_message``).
    """

    def __init__(self, cls: type) -> None:
        self.msg_id = int(cls.id)
        self.crc_extra = bytes([cls.crc_extra])
        self.payload = cls.unpacker
        declared = list(cls.fieldnames)
        self.wire = [(declared.index(name), length)
                     for name, length in zip(cls.ordered_fieldnames, cls.array_lengths, strict=True)]
        params = list(inspect.signature(cls.__init__).parameters.values())[1:]
        self.defaults = tuple(p.default for p in params)  # the extension fields' (others: empty)
        self.scalar = not any(length for _, length in self.wire)
        self.in_order = operator.itemgetter(*(index for index, _ in self.wire))
        self.id_low, self.id_high = self.msg_id & 0xFFFF, self.msg_id >> 16

    def pack(self, mav: mavlink2.MAVLink, values: tuple) -> bytes:
        """The packet of a message with ``values`` in declaration order (the class's constructor
        arguments), with ``mav``'s sequence number and system/component ids (``mav.seq`` is left
        to the caller, as pymavlink leaves it)."""
        if len(values) < len(self.defaults):  # extension fields left out: pymavlink's defaults
            values = (*values, *self.defaults[len(values):])
        if self.scalar:
            wire = self.in_order(values)
            payload = self.payload.pack(*wire) if len(self.wire) > 1 else self.payload.pack(wire)
        else:
            flat: list = []
            for index, length in self.wire:
                if length:
                    flat.extend(values[index])
                else:
                    flat.append(values[index])
            payload = self.payload.pack(*flat)
        payload = payload.rstrip(b"\0") or b"\0"
        header = _HEADER.pack(STX_V2, len(payload), 0, 0, mav.seq, mav.srcSystem, mav.srcComponent,
                              self.id_low, self.id_high)
        body = header[1:] + payload + self.crc_extra
        crc = _mcrf4xx(body, 0xFFFF) if _mcrf4xx is not None else mavlink2.x25crc(body).crc
        return header + payload + _CRC.pack(crc)


@cache
def packer(msg_id: int) -> Packer:
    """The :class:`Packer` of message ``msg_id`` (common dialect)."""
    return Packer(mavlink2.mavlink_map[msg_id])
