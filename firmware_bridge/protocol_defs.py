"""The servo link protocol's definition: the one source of truth for host and firmware.
Everything numeric lives here: version, message types, error codes, payload layouts (little-endian
fields), sizes and timing constants; ``firmware_bridge/PROTOCOL.md`` explains them.
"""

from __future__ import annotations

from dataclasses import dataclass

#: Protocol version carried in every frame; a frame of another version is NAKed with VERSION.
PROTOCOL_VERSION = 1
#: Firmware version the host expects at least (major, minor), reported by VERSION.
FIRMWARE_VERSION = (1, 0)

#: Number of servo channels: 0 arm tilt (OC1A/PB1), 1 arm yaw (OC1B/PB2), 2 gripper (PB0).
N_CHANNELS = 3
PULSE_MIN_US = 500
PULSE_MAX_US = 2500
#: PWM frame period (Timer1 TOP = 39999 at prescaler 8: 0.5 us ticks).
PERIOD_US = 20000
#: Link watchdog: servos go to the safe pose when no valid frame arrived for this long.
LINK_TIMEOUT_MS = 250
#: Schedule ring buffer on the MCU (frames of 20 ms; a power of two) and entries per chunk.
SCHED_CAPACITY = 32
SCHED_CHUNK_MAX = 8

#: Frame header (version, type, seq) and CRC sizes; the decoded frame is header + payload + CRC.
HEADER_SIZE = 3
CRC_SIZE = 2
#: CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, not reflected, no final XOR; sent high byte first.
CRC_POLY = 0x1021
CRC_INIT = 0xFFFF

_TYPE_SIZES = {"u8": 1, "u16": 2, "u32": 4}


@dataclass(frozen=True)
class Field:
    """One little-endian payload field; ``count`` > 1 makes it an array."""

    name: str
    type: str  # "u8", "u16" or "u32"
    count: int = 1
    doc: str = ""

    @property
    def size(self) -> int:
        """Bytes the field takes."""
        return _TYPE_SIZES[self.type] * self.count


@dataclass(frozen=True)
class Message:
    """A message type: code, direction, fixed fields and an optional repeated tail."""

    name: str
    code: int
    direction: str  # "host" (host -> MCU) or "mcu" (MCU -> host)
    fields: tuple[Field, ...] = ()
    repeat: Field | None = None  # repeated 0..repeat_max times after the fixed fields
    repeat_max: int = 0
    doc: str = ""

    @property
    def fixed_size(self) -> int:
        """Bytes of the fixed fields."""
        return sum(f.size for f in self.fields)

    @property
    def max_size(self) -> int:
        """Largest payload of this message, bytes."""
        return self.fixed_size + (self.repeat.size * self.repeat_max if self.repeat else 0)

    def offset(self, name: str) -> int:
        """Byte offset of a fixed field in the payload."""
        off = 0
        for f in self.fields:
            if f.name == name:
                return off
            off += f.size
        raise KeyError(name)


PULSES = Field("pulses_us", "u16", N_CHANNELS, "pulse widths, us, channels 0..2")

MESSAGES: tuple[Message, ...] = (
    Message("HELLO", 0x01, "host", doc="ask for VERSION; also feeds the link watchdog"),
    Message("SET_PULSES", 0x02, "host", (PULSES,),
            doc="set the three pulses now (stops a running schedule); NAK RANGE if any is "
                "outside [500, 2500] us"),
    Message("SCHED_CHUNK", 0x03, "host",
            (Field("first_frame", "u32", doc="schedule frame index of the first entry"),
             Field("count", "u8", doc="entries that follow, 1..SCHED_CHUNK_MAX")),
            repeat=Field("entry_us", "u16", N_CHANNELS, "pulses of one 20 ms frame, us"),
            repeat_max=SCHED_CHUNK_MAX,
            doc="buffer schedule frames; frame k plays in the k-th PWM period after SCHED_START"),
    Message("SCHED_START", 0x04, "host",
            (Field("n_frames", "u32", doc="length of the schedule, frames"),),
            doc="start playing: frame 0 in the next PWM period"),
    Message("SCHED_STOP", 0x05, "host", doc="stop the schedule and hold the current pulses"),
    Message("HEARTBEAT", 0x06, "host", doc="feed the link watchdog"),
    Message("GET_STATUS", 0x07, "host", doc="ask for STATUS"),
    Message("SET_SAFE_POSE", 0x08, "host", (PULSES,),
            doc="pose the link watchdog moves to; NAK RANGE if outside [500, 2500] us"),
    Message("ACK", 0x80, "mcu",
            (Field("acked_type", "u8", doc="type of the request"),
             Field("free_slots", "u8", doc="free schedule slots after the request")),
            doc="request done; header seq = the request's seq"),
    Message("VERSION", 0x81, "mcu",
            (Field("protocol", "u8"), Field("fw_major", "u8"), Field("fw_minor", "u8"),
             Field("n_channels", "u8"), Field("sched_capacity", "u8"),
             Field("chunk_max", "u8"), Field("reset_flags", "u8", doc="MCUSR at boot (bit 3: WDT)")),
            doc="answer to HELLO"),
    Message("STATUS", 0x82, "mcu",
            (PULSES,
             Field("flags", "u8", doc="bit0 playing, bit1 safe pose (watchdog), bit2 schedule done, "
                                      "bit3 link armed"),
             Field("play_index", "u32", doc="next schedule frame to play"),
             Field("n_frames", "u32", doc="schedule length"),
             Field("buffered", "u8", doc="schedule frames waiting in the ring"),
             Field("frames_ok", "u16", doc="valid frames received (wraps)"),
             Field("frames_dropped", "u16", doc="frames with bad COBS/CRC/length/version"),
             Field("seq_gaps", "u16", doc="host frames missing by sequence number"),
             Field("underruns", "u16", doc="schedule periods played without data (held)"),
             Field("watchdog_trips", "u16", doc="link watchdog trips since boot"),
             Field("uptime_ms", "u32", doc="ms since boot (PWM periods x 20)")),
            doc="answer to GET_STATUS"),
    Message("NAK", 0x83, "mcu",
            (Field("nak_type", "u8", doc="type of the refused request (0 if unreadable)"),
             Field("error", "u8", doc="error code"),
             Field("detail", "u32", doc="for LATE/FULL: play_index; else 0")),
            doc="request refused, nothing changed; header seq = the request's seq"),
)  # fmt: skip

#: NAK error codes.
ERRORS: dict[str, tuple[int, str]] = {
    "CRC": (1, "CRC mismatch"),
    "FRAMING": (2, "bad COBS framing or frame too long"),
    "LENGTH": (3, "payload length wrong for the message type"),
    "VERSION": (4, "unsupported protocol version"),
    "UNKNOWN_TYPE": (5, "unknown message type"),
    "RANGE": (6, "pulse outside [500, 2500] us"),
    "LATE": (7, "schedule frame already played"),
    "FULL": (8, "schedule frame beyond the ring buffer"),
    "STATE": (9, "not allowed in the current state"),
}

#: STATUS flag bits.
FLAGS: dict[str, int] = {"PLAYING": 0x01, "SAFE_POSE": 0x02, "SCHED_DONE": 0x04, "LINK_ARMED": 0x08}

MSG_BY_NAME: dict[str, Message] = {m.name: m for m in MESSAGES}
MSG_BY_CODE: dict[int, Message] = {m.code: m for m in MESSAGES}
ERROR_NAMES: dict[int, str] = {code: name for name, (code, _) in ERRORS.items()}

#: Largest payload of any message, largest decoded frame, largest COBS-encoded frame (+ delimiter).
MAX_PAYLOAD = max(m.max_size for m in MESSAGES)
MAX_FRAME = HEADER_SIZE + MAX_PAYLOAD + CRC_SIZE
MAX_ENCODED = MAX_FRAME + (MAX_FRAME // 254) + 1 + 1
