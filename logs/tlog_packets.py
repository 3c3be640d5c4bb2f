"""The records of a tlog (8-byte µs timestamp + a MAVLink 1 or 2 packet) framed here, decoded by
pymavlink's ``all`` dialect, with what was skipped counted exactly.
"""

from __future__ import annotations

import functools
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flatuav.errors import InputError

from .ulog_file import Problem

MAGIC_V1, MAGIC_V2 = 0xFE, 0xFD
#: Records whose timestamp is more than this from the previous good one are not records (the
#: same bound as pymavlink's ``mavlogfile.scan_timestamp``), s.
MAX_TIME_JUMP_S = 3 * 24 * 3600


@functools.cache
def _dialect():
    from pymavlink.dialects.v20 import all as dialect

    return dialect


@dataclass
class TlogPackets:
    """Every whole record of a tlog, in file order.

    Attributes
    ----------
    times_us:
        Record timestamps (µs since the Unix epoch, the recorder's clock).
    packets:
        The MAVLink packets, byte for byte.
    messages:
        pymavlink's decoded message per packet; None for an unknown message id or a failed CRC.
    skipped:
        (file offset, bytes) of each run of bytes that is not a whole record.
    crc_failed:
        Number of framed packets of a known message whose CRC did not check (kept raw only);
        ``first_crc_failed_at`` is the file offset of the first.
    unknown_ids:
        Message id -> packets of ids no pymavlink dialect defines (kept raw only).
    truncated:
        (file offset, bytes) of a last record cut short, or None.
    versions:
        Packets per MAVLink version (1, 2).
    """

    path: Path
    size: int
    times_us: np.ndarray
    packets: list[bytes]
    messages: list
    skipped: list[tuple[int, int]] = field(default_factory=list)
    crc_failed: int = 0
    first_crc_failed_at: int = -1
    unknown_ids: Counter = field(default_factory=Counter)
    truncated: tuple[int, int] | None = None
    versions: Counter = field(default_factory=Counter)


def _packet_length(data: bytes, start: int) -> int:
    """Bytes of the MAVLink packet starting at ``start`` (0: not a start byte)."""
    magic = data[start]
    if magic == MAGIC_V1:
        return 8 + data[start + 1]
    if magic == MAGIC_V2:
        return 12 + data[start + 1] + (13 if data[start + 2] & 0x01 else 0)
    return 0


def read_packets(path: Path) -> TlogPackets:
    """Frame and decode every record of a tlog.

    A tlog (QGroundControl, Mission Planner, MAVProxy) is a sequence of records: an 8-byte
    big-endian timestamp (µs since the Unix epoch, when the recorder received the packet) and one
    MAVLink packet as it came off the link, MAVLink 1 (start byte 0xFE) or 2 (0xFD, 13 more bytes
    when signed) mixed in any order. Each packet is decoded with pymavlink's MAVLink 2 parser of
    the ``all`` dialect (common, ArduPilot's ``ardupilotmega`` with AHRS2, development, ...), which
    reads MAVLink 1 frames too; a parser object of its own, so pymavlink's process-wide dialect
    (``mavutil.set_dialect``) is never changed. Framing here rather than by pymavlink's
    ``mavlogfile`` counts damage exactly: bytes between whole records (skipped to the next record
    whose packet checks), packets whose CRC fails, a last record cut short.

    Raises
    ------
    InputError
        Empty file, or no MAVLink record in it.
    """
    data = path.read_bytes()
    size = len(data)
    if size == 0:
        raise InputError(f"{path}: empty file, expected a MAVLink .tlog")
    dialect = _dialect()
    parser = dialect.MAVLink(None)
    out = TlogPackets(path, size, np.zeros(0, dtype=np.uint64), [], [])
    times: list[int] = []
    last_time: int | None = None
    pos = 0

    def decode(start: int, length: int):
        """(message or None, ok): ok False = a known message whose CRC fails."""
        try:
            message = parser.decode(bytearray(data[start:start + length]))
        except dialect.MAVError:
            return None, False
        if isinstance(message, dialect.MAVLink_unknown):
            return None, True
        return message, True

    def plausible(at: int) -> bool:
        """A whole record that decodes starts at ``at`` (used to resynchronise)."""
        if at + 16 > size:
            return False
        length = _packet_length(data, at + 8)
        if not length or at + 8 + length > size:
            return False
        stamp = int.from_bytes(data[at:at + 8], "big")
        if last_time is not None and abs(stamp - last_time) > MAX_TIME_JUMP_S * 1_000_000:
            return False
        message, ok = decode(at + 8, length)
        if message is not None:
            return True
        follow = at + 8 + length
        return ok and (follow == size or (follow + 9 <= size and data[follow + 8] in (MAGIC_V1,
                                                                                  MAGIC_V2)))

    array = np.frombuffer(data, dtype=np.uint8)
    while pos < size:
        if pos + 9 > size:
            out.truncated = (pos, size - pos)
            break
        length = _packet_length(data, pos + 8)
        stamp = int.from_bytes(data[pos:pos + 8], "big")
        jump = last_time is not None and abs(stamp - last_time) > MAX_TIME_JUMP_S * 1_000_000
        if length and not jump and pos + 8 + length > size:
            out.truncated = (pos, size - pos)
            break
        good = bool(length) and not jump and (last_time is not None or plausible(pos))
        if good:
            message, ok = decode(pos + 8, length)
            follow = pos + 8 + length
            framed = follow == size or (follow + 9 <= size and _packet_length(data, follow + 8))
            if message is None and not ok and not framed:
                good = False  # a corrupt header: the length is wrong, look for the next record
        if not good:
            starts = np.flatnonzero((array[pos + 9:] == MAGIC_V1) | (array[pos + 9:] == MAGIC_V2))
            resume = next((pos + 1 + int(s) for s in starts if plausible(pos + 1 + int(s))), size)
            out.skipped.append((pos, resume - pos))
            pos = resume
            continue
        packet = data[pos + 8:pos + 8 + length]
        if message is None and ok:
            msg_id = packet[5] if packet[0] == MAGIC_V1 else int.from_bytes(packet[7:10], "little")
            out.unknown_ids[msg_id] += 1
        elif message is None:
            out.crc_failed += 1
            if out.first_crc_failed_at < 0:
                out.first_crc_failed_at = pos
        out.versions[1 if packet[0] == MAGIC_V1 else 2] += 1
        times.append(stamp)
        out.packets.append(packet)
        out.messages.append(message)
        last_time = stamp
        pos += 8 + length
    if not out.packets:
        raise InputError(f"{path}: no MAVLink record found (not a .tlog? expected 8-byte "
                         "timestamps each followed by a MAVLink 1 or 2 packet)")
    out.times_us = np.array(times, dtype=np.uint64)
    return out


def damage(packets: TlogPackets) -> list[Problem]:
    """What reading skipped, for :attr:`FlightLog.problems` and the conversion report."""
    out = [Problem(offset, "bytes skipped: not a whole tlog record (timestamp + a MAVLink packet "
                   "that checks); reading resumed at the next one", f"{count} bytes", count=1)
           for offset, count in packets.skipped]
    if packets.crc_failed:
        out.append(Problem(packets.first_crc_failed_at, "MAVLink packets failed their CRC (corrupt, "
                           "or another dialect's definition of the message): kept raw on "
                           "/mavlink/raw, not decoded", count=packets.crc_failed))
    if packets.truncated is not None:
        offset, count = packets.truncated
        out.append(Problem(offset, f"truncated: the last {count} bytes are not a whole tlog record "
                           "(timestamp + MAVLink packet); skipped"))
    return out
