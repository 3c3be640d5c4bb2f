"""Host side of the servo link: talks to the arm MCU over a serial port with pyserial.
Protocol: ``firmware_bridge/PROTOCOL.md``.
"""

from __future__ import annotations

import os
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import serial

from flatuav.errors import InputError, VehicleError

from .protocol import Frame, FrameReader, ProtocolError, encode_frame, error_name
from .protocol_defs import (
    FLAGS,
    PERIOD_US,
    PROTOCOL_VERSION,
    PULSE_MAX_US,
    PULSE_MIN_US,
    SCHED_CAPACITY,
    SCHED_CHUNK_MAX,
)

FRAME_S = PERIOD_US * 1e-6
#: The schedule playback fails when the MCU plays no frame for this many periods (1 s at 50 Hz).
STALL_FRAMES = 50


class LinkError(VehicleError):
    """The serial link to the arm MCU failed at run time (exit 3): port missing or unopenable, MCU
    silent, link dropped, or a request refused. Bad values are caught before, as ``InputError``."""


class NakError(LinkError):
    """The MCU refused a request (nothing changed on the MCU)."""

    def __init__(self, message: str, error: str, detail: int) -> None:
        super().__init__(message)
        self.error = error
        self.detail = detail


@dataclass(frozen=True)
class VersionInfo:
    """What the MCU reports in VERSION."""

    protocol: int
    firmware: tuple[int, int]
    n_channels: int
    sched_capacity: int
    chunk_max: int
    reset_flags: int

    @property
    def watchdog_reset(self) -> bool:
        """The MCU's last reset came from the AVR hardware watchdog (MCUSR.WDRF)."""
        return bool(self.reset_flags & 0x08)


@dataclass(frozen=True)
class McuStatus:
    """The MCU's STATUS: current pulses (µs), state flags and counters."""

    pulses_us: tuple[int, int, int]
    playing: bool
    safe_pose: bool
    schedule_done: bool
    link_armed: bool
    play_index: int
    n_frames: int
    buffered: int
    frames_ok: int
    frames_dropped: int
    seq_gaps: int
    underruns: int
    watchdog_trips: int
    uptime_ms: int

    @classmethod
    def from_frame(cls, f: Frame) -> McuStatus:
        flags = f["flags"]
        return cls(
            pulses_us=tuple(f["pulses_us"]),  # type: ignore[arg-type]
            playing=bool(flags & FLAGS["PLAYING"]), safe_pose=bool(flags & FLAGS["SAFE_POSE"]),
            schedule_done=bool(flags & FLAGS["SCHED_DONE"]),
            link_armed=bool(flags & FLAGS["LINK_ARMED"]),
            play_index=f["play_index"], n_frames=f["n_frames"], buffered=f["buffered"],
            frames_ok=f["frames_ok"], frames_dropped=f["frames_dropped"], seq_gaps=f["seq_gaps"],
            underruns=f["underruns"], watchdog_trips=f["watchdog_trips"], uptime_ms=f["uptime_ms"],
        )  # fmt: skip


@dataclass
class StreamReport:
    """What happened while streaming a schedule."""

    n_frames: int = 0
    frames_sent: int = 0
    chunks_sent: int = 0
    late_frames: int = 0  # skipped: their time had passed before they reached the MCU
    lost_requests: int = 0  # requests without a reply (each was retried)
    corrupted_requests: int = 0  # answered by a CRC/FRAMING NAK (retried)
    naks: Counter = field(default_factory=Counter)  # NAK error name -> count
    min_lead_ms: float = float("inf")  # smallest margin between a chunk's arrival and its play time
    duration_s: float = 0.0
    mcu: McuStatus | None = None

    @property
    def clean(self) -> bool:
        """Every frame reached the MCU in time and the MCU never had to hold."""
        under = self.mcu.underruns if self.mcu else 0
        return self.late_frames == 0 and under == 0 and not any(
            k not in ("FULL",) for k in self.naks
        )


def check_pulses(pulses_us: Sequence[float], what: str = "pulses") -> tuple[int, int, int]:
    """Three whole pulse widths in [500, 2500] µs, else :class:`InputError`."""
    if len(pulses_us) != 3:
        raise InputError(f"{what}: need 3 pulse widths (tilt, yaw, gripper), got {len(pulses_us)}")
    out = []
    for name, v in zip(("arm_tilt", "arm_yaw", "gripper"), pulses_us, strict=True):
        if not isinstance(v, int | float) or v != v or not PULSE_MIN_US <= v <= PULSE_MAX_US:
            raise InputError(f"{what}: {name} {v} us outside [{PULSE_MIN_US}, {PULSE_MAX_US}] us")
        out.append(int(round(v)))
    return tuple(out)  # type: ignore[return-value]


class ServoLink:
    """A serial connection to the arm MCU.

    Parameters
    ----------
    port:
        Serial device (``/dev/ttyUSB0``, or the pseudo-terminal printed by the simavr harness).
    baud:
        Baud rate (the firmware is built for 115200).
    reply_timeout_s:
        How long to wait for each reply before sending the request again.
    retries:
        Extra attempts per request.

    Notes
    -----
    :class:`ServoLink` sends one request at a time and waits for the reply carrying the same sequence
    number (ACK, VERSION, STATUS or NAK); a request without a reply in ``reply_timeout_s``, or answered
    while CRC/FRAMING NAKs arrived (so it was probably corrupted on the way), is sent again with a new sequence number up to
    ``retries`` times. :meth:`ServoLink.stream_schedule` plays a :class:`~flatuav.firmware_bridge.servo.ServoSchedule`
    on the MCU's 20 ms PWM clock: it pre-fills the MCU's ring buffer, starts the schedule and refills
    the ring as the ACKs report free slots (the MCU's clock sets the pace), reporting late, lost and
    NAKed frames. Should the link drop, the MCU's link watchdog moves the servos to the safe pose 250 ms
    after the last valid frame (see ``firmware_bridge/PROTOCOL.md``).
    """

    def __init__(self, port: str, baud: int = 115200, reply_timeout_s: float = 0.1, retries: int = 3) -> None:
        self.port = port
        self.reply_timeout_s = reply_timeout_s
        self.retries = retries
        self._seq = 0
        self._reader = FrameReader()
        self.bad_replies = 0  # MCU->host frames that failed to decode
        self.lost = 0
        self.corrupted = 0
        try:
            self._ser = serial.Serial(port, baudrate=baud, timeout=0.005, write_timeout=1.0)
        except (serial.SerialException, OSError, ValueError) as exc:
            errno = getattr(exc, "errno", None)
            reason = os.strerror(errno) if isinstance(errno, int) else str(exc)
            raise LinkError(f"serial port {port}: cannot open ({reason}); is the MCU plugged in?") from None
        self._ser.reset_input_buffer()

    # -- plumbing -------------------------------------------------------------------------
    def close(self) -> None:
        """Close the port (the MCU's link watchdog then moves to the safe pose after 250 ms)."""
        try:
            self._ser.close()
        except (serial.SerialException, OSError):
            pass

    def __enter__(self) -> ServoLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def send_raw(self, data: bytes) -> None:
        """Write bytes as they are (tests use it to inject corrupt frames)."""
        try:
            self._ser.write(data)
            self._ser.flush()
        except (serial.SerialException, OSError) as exc:
            raise LinkError(f"serial port {self.port}: link lost while writing ({exc})") from None

    def read_frames(self, timeout_s: float) -> list[Frame]:
        """Every frame the MCU sends within ``timeout_s`` (decode failures are counted, not raised)."""
        end = time.monotonic() + timeout_s
        frames: list[Frame] = []
        while time.monotonic() < end:
            frames += self._read_frames()
        return frames

    def _read_frames(self) -> list[Frame]:
        try:
            data = self._ser.read(max(1, self._ser.in_waiting))
        except (serial.SerialException, OSError, TypeError) as exc:
            raise LinkError(f"serial port {self.port}: link lost while reading ({exc})") from None
        frames = []
        for item in self._reader.feed(data):
            if isinstance(item, ProtocolError):
                self.bad_replies += 1
            else:
                frames.append(item)
        return frames

    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) & 0xFF
        return self._seq

    def request(self, type_name: str, **values: object) -> Frame:
        """Send a request and return its reply (ACK, VERSION or STATUS).

        Raises
        ------
        NakError
            The MCU refused it (other than for corruption on the way, which is retried).
        LinkError
            No valid reply after all retries, or the port failed.
        """
        for _attempt in range(self.retries + 1):
            seq = self._next_seq()
            self.send_raw(encode_frame(type_name, seq, **values))
            deadline = time.monotonic() + self.reply_timeout_s
            corrupted = False
            while time.monotonic() < deadline:
                for f in self._read_frames():
                    if f.type == "NAK" and error_name(f["error"]) in ("CRC", "FRAMING"):
                        corrupted = True  # some frame (maybe ours) was damaged on the way
                        continue
                    if f.seq != seq:
                        continue  # a late reply to an earlier attempt
                    if f.type == "NAK":
                        err = error_name(f["error"])
                        raise NakError(
                            f"MCU on {self.port} refused {type_name}: {err} (detail {f['detail']})",
                            err, int(f["detail"]),
                        )  # fmt: skip
                    return f
            if corrupted:
                self.corrupted += 1
            else:
                self.lost += 1
        raise LinkError(
            f"serial port {self.port}: no reply from the MCU to {type_name} after "
            f"{self.retries + 1} attempts (link down? wrong baud rate?)"
        )

    # -- requests ---------------------------------------------------------------------------
    def hello(self, boot_wait_s: float = 0.0) -> VersionInfo:
        """HELLO -> VERSION; checks the MCU speaks this protocol version.

        ``boot_wait_s``: keep asking this long (an Arduino resets when its port is opened and its
        bootloader listens for ~1-2 s before the firmware starts).
        """
        deadline = time.monotonic() + boot_wait_s
        while True:
            try:
                f = self.request("HELLO")
                break
            except NakError:
                raise
            except LinkError:
                if time.monotonic() >= deadline:
                    raise
        if f.type != "VERSION":
            raise LinkError(f"serial port {self.port}: expected VERSION, got {f.type}")
        info = VersionInfo(f["protocol"], (f["fw_major"], f["fw_minor"]), f["n_channels"],
                           f["sched_capacity"], f["chunk_max"], f["reset_flags"])  # fmt: skip
        if info.protocol != PROTOCOL_VERSION:
            raise LinkError(f"MCU on {self.port} speaks protocol v{info.protocol}, host v{PROTOCOL_VERSION}")
        return info

    def set_pulses(self, pulses_us: Sequence[float]) -> None:
        """Hold these pulses (µs) now; out-of-range values raise before anything is sent."""
        self.request("SET_PULSES", pulses_us=check_pulses(pulses_us, "--set"))

    def set_safe_pose(self, pulses_us: Sequence[float]) -> None:
        """Configure the pose the MCU's link watchdog moves to."""
        self.request("SET_SAFE_POSE", pulses_us=check_pulses(pulses_us, "safe pose"))

    def wait_pwm_periods(self, n_periods: int, timeout_s: float = 5.0) -> McuStatus:
        """Wait until ``n_periods`` PWM periods (20 ms each) have passed on the MCU's own clock.

        A pulse set now is output from the next period on, so two periods make sure the pins show
        it. The wait is on the MCU's ``uptime_ms``, not this computer's clock: a simulated MCU on a
        loaded host runs slower than the wall. The status polls feed the link watchdog.

        Returns
        -------
        McuStatus
            The first status read after the periods passed.

        Raises
        ------
        LinkError
            The MCU's clock did not advance that far within ``timeout_s`` wall seconds.
        """
        start = self.status()
        deadline = time.monotonic() + timeout_s
        st = start
        while st.uptime_ms - start.uptime_ms < n_periods * FRAME_S * 1000:
            if time.monotonic() > deadline:
                raise LinkError(f"MCU on {self.port} stopped its clock: {st.uptime_ms - start.uptime_ms} ms "
                                f"passed in {timeout_s:g} s, {n_periods} PWM periods wanted")
            time.sleep(FRAME_S / 4)
            st = self.status()
        return st

    def heartbeat(self) -> None:
        """Feed the MCU's link watchdog."""
        self.request("HEARTBEAT")

    def status(self) -> McuStatus:
        """The MCU's current pulses, state and counters."""
        f = self.request("GET_STATUS")
        if f.type != "STATUS":
            raise LinkError(f"serial port {self.port}: expected STATUS, got {f.type}")
        return McuStatus.from_frame(f)

    def hold(self, seconds: float, period_s: float = 0.1) -> None:
        """Keep the link alive (heartbeats) for ``seconds``: the MCU holds its pose meanwhile."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.heartbeat()
            time.sleep(max(0.0, min(period_s, end - time.monotonic())))

    # -- streaming --------------------------------------------------------------------------
    def stream_schedule(
        self,
        pulses_us: Sequence[Sequence[int]],
        on_progress: Callable[[int, int], None] | None = None,
        lookahead_frames: int = SCHED_CAPACITY,
    ) -> StreamReport:
        """Play a (N, 3) pulse schedule (µs, one row per 20 ms frame) on the MCU.

        The stream is paced by the MCU's own PWM clock: every ACK reports the free slots of its
        ring, and a chunk goes out as soon as it fits (at most ``lookahead_frames`` buffered). When
        the ring is full the host waits a frame and polls with a HEARTBEAT (which also feeds the
        link watchdog). Frames the MCU reports LATE are skipped (``late_frames``; it holds the
        previous pulses) and the stream goes on; at the end it waits for the MCU to finish.

        Raises
        ------
        LinkError
            The link failed, or the MCU stopped the schedule (link watchdog tripped).
        """
        rows = [check_pulses(list(map(int, r)), f"schedule row {i}") for i, r in enumerate(pulses_us)]
        n = len(rows)
        report = StreamReport(n_frames=n)
        capacity = max(SCHED_CHUNK_MAX, min(int(lookahead_frames), SCHED_CAPACITY))
        lost0, corrupt0 = self.lost, self.corrupted
        t0 = time.monotonic()
        free = int(self.request("SCHED_STOP")["free_slots"])
        started = False
        sent = 0

        def buffered() -> int:
            return SCHED_CAPACITY - free

        def progress() -> None:
            if on_progress:
                on_progress(max(0, min(n, sent - buffered())) if started else 0, n)

        def check_running() -> None:
            st = self.status()
            if started and not st.playing and not st.schedule_done:
                raise LinkError(
                    f"MCU on {self.port} stopped the schedule at frame {st.play_index} of {n}"
                    + (" (link watchdog tripped: servos in the safe pose)" if st.safe_pose else "")
                )

        while sent < n:
            k = min(SCHED_CHUNK_MAX, n - sent)
            if not started and (free < k or sent >= capacity):
                self.request("SCHED_START", n_frames=n)
                started = True
                continue
            if free >= k and buffered() + k <= capacity:
                try:
                    ack = self.request("SCHED_CHUNK", first_frame=sent, count=k, entries=rows[sent : sent + k])
                except NakError as exc:
                    report.naks[exc.error] += 1
                    if exc.error == "LATE":
                        skip_to = min(max(exc.detail, sent + 1), n)
                        report.late_frames += skip_to - sent
                        sent = skip_to
                        continue
                    if exc.error == "FULL":
                        free = 0
                        check_running()
                        continue
                    raise
                free = int(ack["free_slots"])
                report.chunks_sent += 1
                report.frames_sent += k
                sent += k
                if started:
                    report.min_lead_ms = min(report.min_lead_ms, (buffered() - k) * FRAME_S * 1e3)
                progress()
                continue
            # the ring is full: let the MCU play a frame or more, then ask how much room there is
            need = k - free if free < k else buffered() + k - capacity
            time.sleep(max(1, need) * FRAME_S)
            before = free
            free = int(self.request("HEARTBEAT")["free_slots"])
            if free <= before and started:
                check_running()
            progress()
        if not started:
            self.request("SCHED_START", n_frames=n)
            started = True
        # wait for the MCU to play what it has buffered (heartbeats keep the link alive); a stall is
        # the failure, not a slow MCU: the deadline moves on each time the MCU plays a frame (a
        # simulated MCU under CPU load plays slower than real time, a real one at 50 Hz)
        stall_s = STALL_FRAMES * FRAME_S
        deadline = time.monotonic() + stall_s
        last_index = -1
        while True:
            st = self.status()
            if st.play_index != last_index:
                last_index = st.play_index
                deadline = time.monotonic() + stall_s
            free = SCHED_CAPACITY - st.buffered
            if on_progress:
                on_progress(min(st.play_index, n), n)
            if st.schedule_done or not st.playing:
                if st.schedule_done:
                    # the last frame is output in the period after it was taken: let it play, on
                    # the MCU's own clock (a simulated MCU under load runs slower than the wall)
                    st = self.wait_pwm_periods(2, timeout_s=max(0.0, deadline - time.monotonic()))
                break
            if time.monotonic() > deadline:
                raise LinkError(
                    f"MCU on {self.port} stalled at frame {st.play_index} of {n}: no frame played for "
                    f"{stall_s:.1f} s"
                )
            time.sleep(max(FRAME_S, min(0.1, (n - st.play_index) * FRAME_S)))
        report.mcu = st
        if not st.schedule_done:
            check_running()
        report.lost_requests = self.lost - lost0
        report.corrupted_requests = self.corrupted - corrupt0
        report.duration_s = time.monotonic() - t0
        return report
