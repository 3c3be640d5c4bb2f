"""The vehicle's clock as an upload's waits read it (:func:`flight_clock`): every wait of a flight is
in the vehicle's seconds (s since its boot), never in this computer's."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable

from flatuav.errors import UploadFailed

POLL_S = 0.05  # longest wall-clock slice of a wait (a signal is handled within it)
STALLED_S = 30.0  # wall s without the vehicle's clock moving, its link alive: the vehicle is stuck
BUILTIN_UID = 0x464C4154  # "FLAT": AUTOPILOT_VERSION.uid of flatuav's built-in vehicle
RELEASE_MS = 0xFFFFFFFF  # SYSTEM_TIME.time_boot_ms that lets go of a lockstep clock
#: A lockstep built-in vehicle's simulated real-time clock at its boot (2020-01-01 00:00:00 UTC, µs):
#: its answers' SYSTEM_TIME.time_unix_usec is this + its time since boot.
LOCKSTEP_EPOCH_US = 1_577_836_800_000_000
ANSWER_POLL_S = 0.0001  # how often a wait on a lockstep vehicle reads MAVSDK's SYSTEM_TIME (wall s)
IDENTIFY_S = 1.0  # wall s to wait for AUTOPILOT_VERSION (MAVSDK asks for it on connecting)

__all__ = ["FlightClock", "LockstepClock", "ObservedClock", "flight_clock"]


class FlightClock:
    """The vehicle's time (s since its boot) and waits on it.

    Attributes
    ----------
    kind:
        ``"lockstep"``, ``"vehicle"`` or ``"wall"`` (module docstring).
    poll_s:
        How often a wait reads the vehicle's telemetry, s of its clock.
    """

    kind = "wall"
    poll_s = 0.05

    def __init__(self, link_lost: Callable[[], bool] | None = None, time_scale: float = 1.0) -> None:
        self._link_lost = link_lost or (lambda: False)
        self.time_scale = time_scale
        self._wall0 = time.monotonic()

    def now_s(self) -> float:
        """The vehicle's time now, s."""
        return (time.monotonic() - self._wall0) * self.time_scale

    def sleep_until(self, t_s: float) -> float:
        """Return once the vehicle's time has reached ``t_s`` (s); its time then.

        Raises
        ------
        flatuav.errors.UploadFailed
            The link was lost, or the vehicle's clock stood still for :data:`STALLED_S` wall
            seconds with its link alive.
        """
        now = self.now_s()
        moved_s, moved_at = now, time.monotonic()
        while now < t_s:
            time.sleep(min(POLL_S, max((t_s - now) / self.time_scale, 0.0005)))
            now = self.now_s()
            if now > moved_s:
                moved_s, moved_at = now, time.monotonic()
            elif time.monotonic() - moved_at > POLL_S:
                self._check_alive(moved_at, now)
        return now

    def sleep(self, dt_s: float) -> float:
        """Wait ``dt_s`` seconds of the vehicle's time; its time then."""
        return self.sleep_until(self.now_s() + dt_s)

    def close(self) -> None:
        """Stop using the clock (a lockstep vehicle is let go)."""

    def _check_alive(self, moved_at: float, now_s: float) -> None:
        if self._link_lost():
            raise UploadFailed(f"link to the vehicle lost (its clock stopped at t = {now_s:.2f} s)")
        if time.monotonic() - moved_at > STALLED_S:
            raise UploadFailed(f"the vehicle's clock stood still at t = {now_s:.2f} s for "
                               f"{STALLED_S:.0f} s although its link is alive")


class ObservedClock(FlightClock):
    """A vehicle's clock read from its attitude timestamps (``read_s``: the newest, s).

    Between two messages the clock runs on at ``time_scale`` × the wall clock for at most
    ``max_extrapolation_s``, so it stops with a vehicle that stops, and never runs backwards (the
    same rule as :class:`flatuav.firmware_bridge.offboard.VehicleClock`, which it uses).
    """

    kind = "vehicle"

    def __init__(self, read_s: Callable[[], float], link_lost: Callable[[], bool] | None = None,
                 time_scale: float = 1.0, max_extrapolation_s: float = 0.1) -> None:
        from .offboard import VehicleClock

        super().__init__(link_lost, time_scale)
        self._clock = VehicleClock(read_s, time_scale, max_extrapolation_s)

    def now_s(self) -> float:
        return self._clock()

    def advances(self, wait_s: float) -> bool:
        """True if the vehicle's timestamps advance within ``wait_s`` wall seconds."""
        return self._clock.advances(wait_s)


class LockstepClock(FlightClock):
    """Drives the lockstep clock of flatuav's built-in vehicle through MAVSDK.

    Grants go out as SYSTEM_TIME through MAVSDK's ``MavlinkDirect`` on the same connection as
    every other message of the flight (MAVSDK packs and sends them in order, from the calling
    thread onto its one I/O thread), so a setpoint sent before a grant reaches the vehicle before
    it. The vehicle answers each grant with SYSTEM_TIME whose ``time_unix_usec`` is its simulated
    real-time clock (:data:`LOCKSTEP_EPOCH_US` + its time since boot), after every other message
    of that step; MAVSDK's telemetry keeps it (``Telemetry.unix_epoch_time``), and as MAVSDK handles
    received messages in order, once it shows a time every telemetry value is as of that time.

    Parameters
    ----------
    system:
        The MAVSDK ``System`` of the vehicle.
    telemetry:
        Its MAVSDK ``Telemetry`` plugin.
    link_lost:
        True once the link is gone (ends a wait with :class:`~flatuav.errors.UploadFailed`).
    """

    kind = "lockstep"
    #: each read costs a round trip to a vehicle that holds its clock meanwhile: 5 per simulated s
    poll_s = float(os.environ.get("FLATUAV_LOCKSTEP_POLL_S", "0.1"))

    def __init__(self, system, telemetry, link_lost: Callable[[], bool] | None = None) -> None:
        from mavsdk.plugins.mavlink_direct.mavlink_direct import MavlinkDirect, MavlinkMessage

        super().__init__(link_lost)
        self._direct = MavlinkDirect(system)
        self._message = MavlinkMessage
        self._telemetry = telemetry
        self._granted_ms = -1
        self._closed = False
        self._wall_per_sim = 0.0  # wall s the vehicle needs per simulated s (measured by wait)
        self._grant(0)  # takes the clock: the vehicle stops where it is and says so
        self.wait(0.0)

    def _grant(self, time_boot_ms: int) -> None:
        body = f'{{"time_unix_usec":0,"time_boot_ms":{time_boot_ms}}}'
        self._direct.send_message(self._message("SYSTEM_TIME", 0, 0, 1, 1, body))

    def _answered_ms(self) -> int:
        """The vehicle's time as of its last answer, ms (-1: no answer yet)."""
        rtc_us = self._telemetry.unix_epoch_time()
        return (rtc_us - LOCKSTEP_EPOCH_US + 500) // 1000 if rtc_us >= LOCKSTEP_EPOCH_US else -1

    def now_s(self) -> float:
        return max(self._answered_ms(), 0) * 1e-3

    def grant(self, t_s: float) -> None:
        """Let the vehicle step until its clock reaches ``t_s`` (s), without waiting: what this
        client sends next is handled by the vehicle once it is there."""
        target_ms = max(int(math.ceil(t_s * 1000.0 - 1e-6)), 0)
        if target_ms > self._granted_ms:
            self._granted_ms = target_ms
            self._grant(target_ms)

    def wait(self, t_s: float) -> float:
        """Until the vehicle says its clock has reached ``t_s`` (granted before); its time then.

        The vehicle runs in this process's Python too (``fly_builtin``): a waiting thread that
        wakes while it steps takes the interpreter's lock from it. So the wait first sleeps most
        of the time the vehicle is expected to need (its measured wall time per simulated second),
        then reads MAVSDK's copy of the answer every :data:`ANSWER_POLL_S`.
        """
        target_ms = max(int(math.ceil(t_s * 1000.0 - 1e-6)), 0)
        answered = self._answered_ms()
        if answered >= target_ms:
            return answered * 1e-3
        started, from_ms = time.monotonic(), max(answered, 0)
        expected_s = (target_ms - from_ms) * 1e-3 * self._wall_per_sim
        if expected_s > 2 * ANSWER_POLL_S:
            time.sleep(0.8 * min(expected_s, POLL_S))
        answered = self._answered_ms()
        moved_at, last = time.monotonic(), answered
        while answered < target_ms:
            time.sleep(ANSWER_POLL_S)
            answered = self._answered_ms()
            if answered != last:
                moved_at, last = time.monotonic(), answered
            elif time.monotonic() - moved_at > POLL_S:
                self._check_alive(moved_at, max(answered, 0) * 1e-3)
        if answered > from_ms:  # how fast the vehicle runs now (wall s per simulated s)
            rate = (time.monotonic() - started) / ((answered - from_ms) * 1e-3)
            self._wall_per_sim += 0.3 * (rate - self._wall_per_sim)
        return answered * 1e-3

    def sleep_until(self, t_s: float) -> float:
        self.grant(t_s)
        return self.wait(t_s)

    def close(self) -> None:
        """Let go of the vehicle's clock (it holds it, or runs free, as it was started)."""
        if not self._closed:
            self._closed = True
            self._grant(RELEASE_MS)


def is_lockstep_builtin(system) -> bool:
    """Whether the vehicle is flatuav's built-in vehicle in lockstep: it says so in AUTOPILOT_VERSION
    (``uid`` "FLAT", :data:`BUILTIN_UID`) and in its read-only parameter ``FLAT_LOCKSTEP`` = 1."""
    from mavsdk.plugins.info.info import Info, InfoError
    from mavsdk.plugins.param.param import Param, ParamError

    info = Info(system)
    deadline = time.monotonic() + IDENTIFY_S
    while True:
        try:
            uid = info.get_identification().legacy_uid
            break
        except InfoError:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.01)
    if uid != BUILTIN_UID:
        return False
    try:
        return Param(system).get_param_int("FLAT_LOCKSTEP") == 1
    except ParamError:
        return False


def flight_clock(system, telemetry, read_s: Callable[[], float], link_lost: Callable[[], bool],
                 time_scale: float = 1.0) -> FlightClock:
    """The clock a flight's waits use on this vehicle: :class:`LockstepClock` for the built-in
    vehicle in lockstep, else :class:`ObservedClock` on its attitude stamps (``read_s``), else
    the wall clock × ``time_scale`` when those do not advance within 3 s (wall) of the vehicle's
    time scaled.

    Notes
    -----
    Three kinds (:func:`flight_clock` picks one once connected):

    - ``lockstep``: the built-in vehicle in lockstep (``flatuav sim --lockstep``, ``flatuav demo``):
      this client *drives* its clock. Each wait grants the vehicle the time it waits for
      (SYSTEM_TIME with ``time_unix_usec = 0``, ``time_boot_ms`` = the time) and returns when the
      vehicle says it got there (its SYSTEM_TIME back); the vehicle holds its clock in between, so
      nothing the client does (or how busy the machine is) changes what the vehicle flies
      (:mod:`flatuav.hil.vehicle.clock` is the vehicle's side).
    - ``vehicle``: any vehicle that stamps its attitude (PX4 SITL and SIH, a real PX4, ``flatuav sim
      --speed N``): waits follow its ATTITUDE_QUATERNION ``time_boot_ms``, which PX4 takes from its
      lockstep clock in SITL, so a simulator slower than real time gets every wait on its own time.
    - ``wall``: a vehicle whose attitude stamps do not advance: this computer's clock × ``time_scale``.

    Link protocols (the connection, parameter and mission transfers, command acknowledgements) are
    not waits of the flight: they run on MAVSDK's own wall-clock timers, and a lockstep vehicle answers
    them while its clock is held, so they take no simulated time.
    """
    if is_lockstep_builtin(system):
        return LockstepClock(system, telemetry, link_lost)
    observed = ObservedClock(read_s, link_lost, time_scale)
    # 3 s (wall, scaled): MAVSDK subscribes to ATTITUDE_QUATERNION on the first read, and PX4 SIH
    # on a loaded machine took more than 0.5 s to start the stream (the docs' SIH tutorial then
    # fell back to the wall clock); a vehicle that never stamps costs these seconds once
    if observed.advances(max(3.0 / time_scale, 1.0)):
        return observed
    return FlightClock(link_lost, time_scale)
