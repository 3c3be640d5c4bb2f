"""Who advances the built-in vehicle's lockstep clock: nobody (it runs free) or the client that
drives it with SYSTEM_TIME grants, as PX4's lockstep waits for its simulator (:class:`ClockGate`).
Times: simulated s since boot."""

from __future__ import annotations

from dataclasses import dataclass

RELEASE_MS = 0xFFFFFFFF  # SYSTEM_TIME.time_boot_ms that lets go of the clock
LOCKSTEP_EPOCH_US = 1_577_836_800_000_000  # the simulated real-time clock at boot: 2020-01-01 UTC, µs
DRIVER_SILENT_S = 3.0  # wall s without a datagram from the driver before the clock is let go
_EPS_S = 1e-6  # grants are whole ms; the vehicle's clock is a sum of control periods


@dataclass
class ClockGate:
    """The lockstep clock's state: who drives it and how far it may run.

    Notes
    -----
    The protocol (``docs/concepts/simulated-clock.md``), on the vehicle's MAVLink links:

    - a client sends SYSTEM_TIME with ``time_unix_usec = 0`` (no wall-clock time: a ground station's
      SYSTEM_TIME carries one and is ignored) and ``time_boot_ms = T``: the vehicle may step until its
      clock reaches T (it stops at the first control step at or past T). The first grant makes that
      client the clock's driver; from then on the vehicle steps only on its grants;
    - once it has reached a grant, the vehicle answers with SYSTEM_TIME to the driver, after every
      other message of that step, so a client that reads its telemetry after the answer sees the
      vehicle as it is at that time: ``time_boot_ms`` is its clock, ``time_unix_usec`` its simulated
      real-time clock, :data:`LOCKSTEP_EPOCH_US` + its time since boot (MAVSDK keeps that one as
      ``Telemetry.unix_epoch_time``);
    - ``time_boot_ms = 0xFFFFFFFF`` lets go of the clock (as does a driver silent for
      :data:`DRIVER_SILENT_S` of wall time): the vehicle runs free again, unless it was started to
      wait for a client (``wait_for_client``), which then holds its clock until the next grant.

    Parameters
    ----------
    wait_for_client:
        True: the clock runs only on a client's grants, from t = 0 and after the client lets go
        (every flight is then the same to the control step, whatever the machine does). False:
        it runs free (as fast as the CPU allows) while no client drives it.

    Attributes
    ----------
    driver:
        Name of the link (``api``, ``gcs``) of the client that drives the clock, or None.
    granted_s:
        How far the driver lets the clock run (s since boot).
    answer_due:
        A grant has not been answered yet (the vehicle answers once it stops).
    """

    wait_for_client: bool = False
    driver: str | None = None
    granted_s: float = 0.0
    answer_due: bool = False

    def grant(self, link: str, time_unix_usec: int, time_boot_ms: int) -> bool:
        """Apply a SYSTEM_TIME received on ``link``; False when it is not a clock message."""
        if time_unix_usec != 0:
            return False  # a ground station's wall-clock time (PX4 would set its RTC from it)
        if time_boot_ms == RELEASE_MS:
            self.release()
            return True
        if self.driver != link:
            self.driver, self.granted_s = link, 0.0
        self.granted_s = max(self.granted_s, time_boot_ms * 1e-3)
        self.answer_due = True
        return True

    def release(self) -> None:
        """Nobody drives the clock any more."""
        self.driver, self.granted_s, self.answer_due = None, 0.0, False

    def may_step(self, t_s: float) -> bool:
        """Whether the vehicle may take its next control step from time ``t_s`` (s)."""
        if self.driver is None:
            return not self.wait_for_client
        return t_s < self.granted_s - _EPS_S
