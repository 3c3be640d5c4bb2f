"""Offboard setpoint stream: the plan resampled at 50 Hz, as a CSV and as a timed runner.
Frame: local NED about the plan's ``task.home`` (m, m/s, m/s^2); yaw rad, north = 0, clockwise.
"""

from __future__ import annotations

import csv
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flatuav.errors import InputError
from flatuav.planning.plan_io import Plan
from flatuav.validate import CEILINGS, check_ceiling

OFFBOARD_RATE_HZ = 50.0
LOCKSTEP_AHEAD = 25  # setpoints sent ahead of a lockstep vehicle (0.5 s at 50 Hz: a few kB queued)
LOCKSTEP_WAIT_EVERY = 10  # ... and the stream waits for it every 10 setpoints (LOCKSTEP_AHEAD to 35 ahead)
CSV_COLUMNS = ("t_s", "north_m", "east_m", "down_m", "vn_m_s", "ve_m_s", "vd_m_s",
               "an_m_s2", "ae_m_s2", "ad_m_s2", "yaw_rad")  # fmt: skip
CSV_COMMENT = "# flatuav offboard setpoints, frame: PX4 local NED about task.home (x north, y east, z down); yaw rad from north"


@dataclass
class OffboardStream:
    """Setpoints at a fixed rate: ``t_s`` (N,), ``position_ned_m`` / ``velocity_ned_m_s`` /
    ``acceleration_ned_m_s2`` (N, 3), ``yaw_rad`` (N,)."""

    t_s: np.ndarray
    position_ned_m: np.ndarray
    velocity_ned_m_s: np.ndarray
    acceleration_ned_m_s2: np.ndarray
    yaw_rad: np.ndarray

    def __len__(self) -> int:
        return len(self.t_s)

    def shifted(self, offset_ned_m: np.ndarray) -> OffboardStream:
        """The same stream with ``offset_ned_m`` added to every position (origin change)."""
        return OffboardStream(self.t_s, self.position_ned_m + np.asarray(offset_ned_m, float),
                              self.velocity_ned_m_s, self.acceleration_ned_m_s2, self.yaw_rad)  # fmt: skip


def offboard_stream(plan: Plan, rate_hz: float = OFFBOARD_RATE_HZ) -> OffboardStream:
    """Resample the plan at ``rate_hz`` (linear interpolation; yaw unwrapped first).

    The last setpoint is the plan's last sample, one shorter step after the grid when the plan's
    duration is not a multiple of the period.

    Notes
    -----
    Frame: local NED (x north, y east, z down, metres) about the plan's ``task.home``; velocity m/s,
    acceleration m/s^2, yaw rad (north = 0, clockwise positive, as PX4's ``trajectory_setpoint``).
    MAVSDK 4.x streams these with ``Offboard.set_position_velocity_acceleration_ned(PositionNedYaw,
    VelocityNedYaw, AccelerationNed)`` (yaw in degrees there), which becomes
    SET_POSITION_TARGET_LOCAL_NED (frame 1, LOCAL_NED) with position, velocity, acceleration and yaw.
    """
    if not rate_hz > 0:
        raise InputError(f"offboard rate must be > 0 Hz, got {rate_hz}")
    s = plan.samples
    t = np.asarray(s["t"], dtype=float)
    span = (t[-1] - t[0]) * rate_hz
    check_ceiling(f"the offboard setpoints ({t[-1] - t[0]:g} s at {rate_hz:g} Hz)", span + 1.0,
                  CEILINGS.setpoints)
    count = int(np.floor(span + 1e-9)) + 1
    tq = t[0] + np.arange(count) / rate_hz
    if tq[-1] < t[-1] - 1e-6:  # end exactly on the plan's last sample (one shorter final step)
        tq = np.append(tq, t[-1])

    def col(names: tuple[str, str, str]) -> np.ndarray:
        return np.column_stack([np.interp(tq, t, s[n]) for n in names])

    yaw = np.interp(tq, t, np.unwrap(s["yaw"]))
    yaw = np.arctan2(np.sin(yaw), np.cos(yaw))
    return OffboardStream(tq - t[0], col(("x", "y", "z")), col(("vx", "vy", "vz")), col(("ax", "ay", "az")), yaw)


def write_offboard_csv(stream: OffboardStream, path: str | Path) -> Path:
    """Write the stream as CSV (see Notes for the columns).

    Notes
    -----
    The CSV has one header line of column names with units and a ``#`` comment line before it naming
    the frame: ``t_s, north_m, east_m, down_m, vn_m_s, ve_m_s, vd_m_s, an_m_s2, ae_m_s2, ad_m_s2,
    yaw_rad``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = np.column_stack([stream.t_s, stream.position_ned_m, stream.velocity_ned_m_s,
                            stream.acceleration_ned_m_s2, stream.yaw_rad])  # fmt: skip
    with path.open("w", newline="") as fh:
        fh.write(CSV_COMMENT + "\n")
        writer = csv.writer(fh)
        writer.writerow(CSV_COLUMNS)
        writer.writerows([f"{v:.6f}" for v in row] for row in data)
    return path


def read_offboard_csv(path: str | Path) -> OffboardStream:
    """Read a CSV written by :func:`write_offboard_csv`.

    Raises
    ------
    flatuav.errors.InputError
        Wrong header or a non-numeric cell.
    """
    path = Path(path)
    lines = [ln for ln in path.read_text().splitlines() if ln and not ln.startswith("#")]
    if not lines or tuple(lines[0].split(",")) != CSV_COLUMNS:
        raise InputError(f"{path}: offboard CSV header must be {','.join(CSV_COLUMNS)}")
    try:
        data = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]], dtype=float).reshape(-1, len(CSV_COLUMNS))
    except ValueError as exc:
        raise InputError(f"{path}: offboard CSV has a non-numeric cell ({exc})") from None
    return OffboardStream(data[:, 0], data[:, 1:4], data[:, 4:7], data[:, 7:10], data[:, 10])


@dataclass
class JitterStats:
    """Timing of a stream run: send-time error against the schedule and the intervals, ms."""

    count: int
    period_ms: float
    mean_interval_ms: float
    max_late_ms: float
    p99_late_ms: float
    std_interval_ms: float
    time_base: str = "wall clock"  # or "vehicle clock": what the figures are measured on

    def summary(self) -> str:
        """One line for the console."""
        return (f"{self.count} setpoints at {1000 / self.period_ms:.1f} Hz: interval {self.mean_interval_ms:.3f} "
                f"± {self.std_interval_ms:.3f} ms, lateness p99 {self.p99_late_ms:.3f} ms, max {self.max_late_ms:.3f} ms "
                f"({self.time_base})")  # fmt: skip


def jitter_stats(send_times_s: np.ndarray, scheduled_s: np.ndarray, period_s: float) -> JitterStats:
    """Jitter figures from measured send times and their scheduled times (both seconds)."""
    sent = np.asarray(send_times_s, dtype=float)
    late_ms = (sent - np.asarray(scheduled_s, dtype=float)) * 1e3
    intervals = np.diff(sent) * 1e3 if len(sent) > 1 else np.array([period_s * 1e3])
    return JitterStats(
        count=len(sent),
        period_ms=period_s * 1e3,
        mean_interval_ms=float(np.mean(intervals)),
        max_late_ms=float(np.max(late_ms)) if len(late_ms) else 0.0,
        p99_late_ms=float(np.percentile(late_ms, 99)) if len(late_ms) else 0.0,
        std_interval_ms=float(np.std(intervals)),
    )


def run_stream(
    stream: OffboardStream,
    send: Callable[[int], None],
    time_scale: float = 1.0,
    progress: Callable[[int, int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    clock: Callable[[], float] | None = None,
) -> JitterStats:
    """Call ``send(i)`` for every setpoint on its schedule and measure the timing.

    Parameters
    ----------
    stream:
        The setpoints; ``send`` gets the index into it.
    send:
        Sends setpoint ``i`` (e.g. MAVSDK ``set_position_velocity_acceleration_ned``).
    time_scale:
        Speed-up of the receiving simulation: the wall-clock period is ``1 / (rate * time_scale)``.
    progress:
        Called as ``progress(i + 1, len(stream))`` after each send.
    should_stop:
        Polled before each send; True ends the run early.
    clock:
        The receiver's clock (s): a :class:`flatuav.firmware_bridge.flight_clock.FlightClock`
        (its ``sleep_until`` waits; a lockstep one drives the vehicle's clock), or a callable read
        by polling (e.g. :class:`VehicleClock`). When given, setpoint ``i`` is sent when that clock
        has advanced ``t_s[i]`` since the start, so a simulation that runs slower than
        ``time_scale`` (PX4 SITL's lockstep on a loaded machine) still gets the plan on its own
        time base; ``time_scale`` then only sets the polling step. None: the wall clock.

    Returns
    -------
    JitterStats
        Lateness of each send against its schedule (absolute schedule, so errors do not add up)
        and the spread of the intervals; on ``clock``'s time base when one is given.
    """
    if not time_scale > 0:
        raise InputError(f"time scale must be > 0, got {time_scale}")
    if clock is not None and hasattr(clock, "sleep_until"):
        return _run_on_flight_clock(stream, send, clock, progress, should_stop)
    if clock is not None:
        return _run_on_clock(stream, send, clock, time_scale, progress, should_stop)
    period = (float(stream.t_s[1] - stream.t_s[0]) if len(stream) > 1 else 1 / OFFBOARD_RATE_HZ) / time_scale
    sent = np.zeros(len(stream))
    start = time.perf_counter()
    scheduled = start + stream.t_s / time_scale
    done = 0
    for i in range(len(stream)):
        if should_stop is not None and should_stop():
            break
        delay = scheduled[i] - time.perf_counter()
        if delay > 0.002:
            time.sleep(delay - 0.0015)
        while time.perf_counter() < scheduled[i]:
            pass
        sent[i] = time.perf_counter()
        send(i)
        done = i + 1
        if progress is not None:
            progress(done, len(stream))
    return jitter_stats(sent[:done], scheduled[:done], period)


def _run_on_clock(stream: OffboardStream, send: Callable[[int], None], clock: Callable[[], float], time_scale: float,
                  progress: Callable[[int, int], None] | None,
                  should_stop: Callable[[], bool] | None) -> JitterStats:  # fmt: skip
    """:func:`run_stream` paced by the receiver's ``clock`` instead of the wall clock."""
    period = float(stream.t_s[1] - stream.t_s[0]) if len(stream) > 1 else 1 / OFFBOARD_RATE_HZ
    poll_s = min(0.002, period / 4) / time_scale
    start = clock()
    scheduled = start + (stream.t_s - stream.t_s[0])
    sent = np.zeros(len(stream))
    done = 0
    for i in range(len(stream)):
        if should_stop is not None and should_stop():
            break
        now = _wait_for(clock, float(scheduled[i]), poll_s, time_scale, should_stop)
        if now is None:
            break
        sent[i] = now
        send(i)
        done = i + 1
        if progress is not None:
            progress(done, len(stream))
    stats = jitter_stats(sent[:done], scheduled[:done], period)
    stats.time_base = "vehicle clock"
    return stats


def _run_on_flight_clock(stream: OffboardStream, send: Callable[[int], None], clock,
                         progress: Callable[[int, int], None] | None,
                         should_stop: Callable[[], bool] | None) -> JitterStats:
    """:func:`run_stream` on a :class:`~flatuav.firmware_bridge.flight_clock.FlightClock`: each
    setpoint is sent when the vehicle's time reaches its own.

    On a lockstep clock the stream is sent ahead, :data:`LOCKSTEP_AHEAD` steps and up to
    :data:`LOCKSTEP_WAIT_EVERY` more: the grant of step ``i``'s time, then its setpoint; the vehicle handles the setpoint once it has stepped
    there (and holds its clock until the next grant), so every control step gets its own setpoint
    while the vehicle never waits for a round trip to this client. Elsewhere: wait, then send.
    ``should_stop`` is polled every 20 ms of wall time."""
    period = float(stream.t_s[1] - stream.t_s[0]) if len(stream) > 1 else 1 / OFFBOARD_RATE_HZ
    start = clock.now_s()
    scheduled = start + (stream.t_s - stream.t_s[0])
    sent = np.zeros(len(stream))
    done = 0
    checked = time.perf_counter()
    ahead = clock.kind == "lockstep"
    for i in range(len(stream)):
        if should_stop is not None and time.perf_counter() - checked > 0.02:
            checked = time.perf_counter()
            if should_stop():
                break
        if ahead:
            clock.grant(float(scheduled[i]))
            if i >= LOCKSTEP_AHEAD and i % LOCKSTEP_WAIT_EVERY == 0:  # wait seldom: the vehicle
                clock.wait(float(scheduled[i - LOCKSTEP_AHEAD]))  # shares this process's Python
            sent[i] = scheduled[i]  # handled by the vehicle at exactly its time
        else:
            sent[i] = clock.sleep_until(float(scheduled[i]))
        send(i)
        done = i + 1
        if progress is not None:
            progress(done, len(stream))
    if ahead and done:
        clock.wait(float(scheduled[done - 1]))
    stats = jitter_stats(sent[:done], scheduled[:done], period)
    stats.time_base = {"lockstep": "vehicle clock, lockstep", "vehicle": "vehicle clock"}.get(clock.kind, "wall clock")
    return stats


def _wait_for(clock: Callable[[], float], target_s: float, poll_s: float, time_scale: float,
              should_stop: Callable[[], bool] | None) -> float | None:
    """Sleep until ``clock()`` reaches ``target_s``; its reading then, or None when ``should_stop``
    (polled every 20 ms wall, so a vehicle whose clock stalls with its link is noticed) says stop."""
    now, checked = clock(), time.perf_counter()
    while now < target_s:
        time.sleep(min(poll_s, (target_s - now) / time_scale))
        now = clock()
        if should_stop is not None and time.perf_counter() - checked > 0.02:
            checked = time.perf_counter()
            if should_stop():
                return None
    return now


class VehicleClock:
    """A receiver's clock read from its message timestamps, extrapolated between messages.

    ``read_s`` returns the newest timestamp heard (s; e.g. PX4's ATTITUDE ``time_boot_ms``). Between
    two messages the clock runs on at ``time_scale`` × the wall clock for at most
    ``max_extrapolation_s`` (so it stops with a stalled vehicle) and it never runs backwards.
    """

    def __init__(self, read_s: Callable[[], float], time_scale: float = 1.0, max_extrapolation_s: float = 0.1) -> None:
        self._read_s = read_s
        self._time_scale = time_scale
        self._max_extrapolation_s = max_extrapolation_s
        self._heard_s = read_s()
        self._heard_at = time.perf_counter()
        self._last_s = self._heard_s

    def __call__(self) -> float:
        heard = self._read_s()
        wall = time.perf_counter()
        if heard != self._heard_s:
            self._heard_s, self._heard_at = heard, wall
        ahead = min((wall - self._heard_at) * self._time_scale, self._max_extrapolation_s)
        self._last_s = max(self._last_s, self._heard_s + ahead)
        return self._last_s

    def advances(self, wait_s: float) -> bool:
        """True if a timestamp newer than the last one this clock used is heard within ``wait_s``
        wall seconds (the vehicle's messages are live)."""
        deadline = time.perf_counter() + wait_s
        while True:
            if self._read_s() > self._heard_s:
                return True
            if time.perf_counter() >= deadline:
                return False
            time.sleep(0.01)
