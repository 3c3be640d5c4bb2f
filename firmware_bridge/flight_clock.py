"""The vehicle's clock as an upload's waits read it: every wait of a flight is in the vehicle's
seconds (s since its boot), never in this computer's.

Three kinds (:func:`flight_clock` picks one once connected):

- ``lockstep``: the built-in vehicle in lockstep (``flatuav sim --lockstep``, ``flatuav demo``): this
  client *drives* its clock. Each wait grants the vehicle the time it waits for (SYSTEM_TIME with
  ``time_unix_usec = 0``, ``time_boot_ms`` = the time) and returns when the vehicle says it got
  there; the vehicle holds its clock in between, so nothing the client does (or how busy the machine
  is) changes what the vehicle flies (:mod:`flatuav.hil.vehicle.clock` is the vehicle's side).
- ``vehicle``: any vehicle that stamps its attitude (PX4 SITL and SIH, a real PX4, ``flatuav sim
  --speed N``): waits follow its ATTITUDE_QUATERNION ``time_boot_ms``, which PX4 takes from its
  lockstep clock in SITL, so a simulator slower than real time gets every wait on its own time.
- ``wall``: a vehicle whose attitude stamps do not advance: this computer's clock × ``time_scale``.

Link protocols (the connection, parameter and mission transfers, command acknowledgements) are not
waits of the flight: they run on MAVSDK's own wall-clock timers, and a lockstep vehicle answers
them while its clock is held, so they take no simulated time.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Callable

from flatuav.errors import UploadFailed, called_from_c

POLL_S = 0.05  # longest wall-clock slice of a wait (a signal is handled within it)
STALLED_S = 30.0  # wall s without the vehicle's clock moving, its link alive: the vehicle is stuck
BUILTIN_UID = 0x464C4154  # "FLAT": AUTOPILOT_VERSION.uid of flatuav's built-in vehicle
RELEASE_MS = 0xFFFFFFFF  # SYSTEM_TIME.time_boot_ms that lets go of a lockstep clock
IDENTIFY_S = 1.0  # wall s to wait for AUTOPILOT_VERSION (MAVSDK asks for it on connecting)

__all__ = ["FlightClock", "LockstepClock", "ObservedClock", "flight_clock"]


class FlightClock:
    """The vehicle's time (s since its boot) and waits on it.

    Attributes
    ----------
    kind:
        ``"lockstep"``, ``"vehicle"`` or ``"wall"`` (module docstring).
    """

    kind = "wall"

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
    every other message of the flight (MAVSDK sends them in order from one thread), so a setpoint
    sent before a grant reaches the vehicle before the grant; the vehicle's answer (SYSTEM_TIME
    back, after everything else of that step) tells that MAVSDK's telemetry is as of that time.

    Parameters
    ----------
    system:
        The MAVSDK ``System`` of the vehicle.
    link_lost:
        True once the link is gone (ends a wait with :class:`~flatuav.errors.UploadFailed`).
    """

    kind = "lockstep"

    def __init__(self, system, link_lost: Callable[[], bool] | None = None) -> None:
        from mavsdk.plugins.mavlink_direct.mavlink_direct import MavlinkDirect

        super().__init__(link_lost)
        self._direct = MavlinkDirect(system)
        self._answered_ms = -1
        self._granted_ms = -1
        self._cond = threading.Condition()
        self._closed = False

        @called_from_c
        def on_system_time(message, _user_data) -> None:
            fields = json.loads(message.fields_json)
            if int(fields.get("time_unix_usec", 1)) != 0:
                return
            with self._cond:
                self._answered_ms = max(self._answered_ms, int(fields["time_boot_ms"]))
                self._cond.notify_all()

        self._handle = self._direct.subscribe_message("SYSTEM_TIME", on_system_time)
        self.sleep_until(0.0)  # takes the clock: the vehicle stops and says where it is

    def _grant(self, time_boot_ms: int) -> None:
        from mavsdk.plugins.mavlink_direct.mavlink_direct import MavlinkMessage

        body = json.dumps({"time_unix_usec": 0, "time_boot_ms": time_boot_ms})
        self._direct.send_message(MavlinkMessage("SYSTEM_TIME", 0, 0, 1, 1, body))

    def now_s(self) -> float:
        return max(self._answered_ms, 0) * 1e-3

    def sleep_until(self, t_s: float) -> float:
        target_ms = max(int(math.ceil(t_s * 1000.0 - 1e-6)), 0)
        if target_ms > self._granted_ms or self._answered_ms < 0:
            self._granted_ms = max(self._granted_ms, target_ms)
            self._grant(self._granted_ms)
        moved_at, last = time.monotonic(), self._answered_ms
        with self._cond:
            while self._answered_ms < target_ms:
                self._cond.wait(POLL_S)
                if self._answered_ms != last:
                    moved_at, last = time.monotonic(), self._answered_ms
                elif time.monotonic() - moved_at > POLL_S:
                    self._cond.release()  # a failing check may call into MAVSDK
                    try:
                        self._check_alive(moved_at, self.now_s())
                    finally:
                        self._cond.acquire()
        return self.now_s()

    def close(self) -> None:
        """Let go of the vehicle's clock (it holds it, or runs free, as it was started)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._grant(RELEASE_MS)
        finally:
            self._direct.unsubscribe_message(self._handle)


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


def flight_clock(system, read_s: Callable[[], float], link_lost: Callable[[], bool],
                 time_scale: float = 1.0) -> FlightClock:
    """The clock a flight's waits use on this vehicle: :class:`LockstepClock` for the built-in
    vehicle in lockstep, else :class:`ObservedClock` on its attitude stamps (``read_s``), else
    the wall clock × ``time_scale`` when those do not advance within 0.5 s (wall) of the vehicle's
    time scaled."""
    if is_lockstep_builtin(system):
        return LockstepClock(system, link_lost)
    observed = ObservedClock(read_s, link_lost, time_scale)
    if observed.advances(max(0.5 / time_scale, 0.2)):
        return observed
    return FlightClock(link_lost, time_scale)
