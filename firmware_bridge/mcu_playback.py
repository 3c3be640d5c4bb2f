"""Play a servo schedule on the simulated arm MCU and measure the pins (or model it in Python).

Time: the plan's clock, measured in the MCU's simulated cycles.
"""

from __future__ import annotations

import subprocess
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import mcu_sim
from .serial_link import LinkError, ServoLink, StreamReport
from .servo import ServoCalibration, ServoSchedule, load_calibration
from .servo_calibration import CHANNEL_NAMES, SERVO_RATE_HZ

PYTHON_DRIVER = "python servo model"
_AMBIGUOUS_US = 100.0  # see the module docstring
_GRIP_RISE_WINDOW_US = 100.0  # the gripper pulse rises 16 µs after OC1A/B


@dataclass
class McuPlayback:
    """What the arm MCU output for a schedule, frame by frame.

    Attributes
    ----------
    driver:
        ``"firmware in simavr (ATmega328P ELF, firmware X.Y, protocol vP)"`` or ``"python servo model"``.
    t_s:
        (N,) time of each frame, s on the plan's clock (measured in simulated cycles for simavr).
    pulses_us:
        (N, 3) float pulse widths, µs, columns tilt, yaw, gripper, measured from the pin edges
        (NaN where a frame was not seen on the pins, e.g. after a link failure).
    scheduled_us:
        (N, 3) the schedule's pulse widths, µs.
    max_error_us:
        Per channel (``CHANNEL_NAMES``), max |measured - scheduled| over the measured frames, µs.
    max_period_error_us:
        Max |OC1A rising-edge interval - 20 000 µs| over the measured frames, µs.
    frames_measured:
        Frames with all three pulses measured.
    report:
        The host's stream report (late / lost / NAKed frames, the MCU's counters); None for the model.
    firmware_version:
        ``"firmware X.Y, protocol vP"`` from the MCU's VERSION reply; None for the model.
    sim_time_s, wall_time_s:
        Simulated seconds the MCU ran, and wall-clock seconds the whole playback took.
    error:
        Why the playback stopped early (link failure, timeout), else None. Frames measured before
        are kept.
    """

    driver: str
    t_s: np.ndarray
    pulses_us: np.ndarray
    scheduled_us: np.ndarray
    max_error_us: dict[str, float] = field(default_factory=dict)
    max_period_error_us: float = 0.0
    frames_measured: int = 0
    report: StreamReport | None = None
    firmware_version: str | None = None
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    error: str | None = None

    @property
    def simulated_firmware(self) -> bool:
        """True when the pulses came from the firmware in simavr."""
        return self.driver != PYTHON_DRIVER

    def matches_schedule(self, tolerance_us: float = 2.0) -> bool:
        """Every frame measured, each pulse within ``tolerance_us`` of the schedule, no error."""
        return (
            self.error is None
            and self.frames_measured == len(self.t_s)
            and all(v <= tolerance_us for v in self.max_error_us.values())
        )


def _max_errors(measured: np.ndarray, scheduled: np.ndarray) -> dict[str, float]:
    err = np.abs(measured - scheduled)
    out = {}
    for c, name in enumerate(CHANNEL_NAMES):
        col = err[:, c][np.isfinite(err[:, c])]
        out[name] = float(col.max()) if col.size else float("nan")
    return out


def python_servo_model(schedule: ServoSchedule, calibration: ServoCalibration | None = None) -> McuPlayback:
    """The MCU as an ideal Python model: every frame output exactly as scheduled.

    For machines without the AVR tools; same result type as :func:`play_schedule_on_simulated_mcu`
    (``driver="python servo model"``, no stream report). ``calibration`` is accepted for symmetry
    (the schedule already went through it).
    """
    del calibration
    scheduled = np.asarray(schedule.pulses_us, dtype=float).reshape(-1, 3)
    t = np.asarray(schedule.t_s, dtype=float)
    n = len(t)
    return McuPlayback(
        driver=PYTHON_DRIVER, t_s=t.copy(), pulses_us=scheduled.copy(), scheduled_us=scheduled,
        max_error_us=dict.fromkeys(CHANNEL_NAMES, 0.0), frames_measured=n,
        sim_time_s=n / SERVO_RATE_HZ, wall_time_s=0.0,
    )  # fmt: skip


def _frames_from_trace(trace, scheduled: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) measured pulses (µs, NaN if unseen) and (N,) OC1A rise cycles (-1 if unseen)."""
    n = len(scheduled)
    nan = (np.full((n, 3), np.nan), np.full(n, -1, dtype=np.int64))
    tilt = trace.pulses(mcu_sim.PINS["tilt"])
    safe = trace.edges.get(mcu_sim.PINS["safe"], [])  # the first record is the level at reset
    falls = [c for (_, was), (c, level) in zip(safe, safe[1:], strict=False) if was == 1 and level == 0]
    if not falls or len(tilt) == 0:
        return nan
    start = falls[0]
    rises = tilt[:, 0]
    first = int(np.searchsorted(rises, start, side="right"))
    deciders = [first]
    if first > 0 and start - rises[first - 1] < _AMBIGUOUS_US * mcu_sim.CYCLES_PER_US:
        deciders.append(first - 1)
    yaw = {int(r): int(w) for r, w in trace.pulses(mcu_sim.PINS["yaw"])}
    grip = trace.pulses(mcu_sim.PINS["gripper"])
    best = nan
    best_err = np.inf
    for decider in deciders:
        idx = decider + 1 + np.arange(n)
        ok = idx < len(tilt)
        meas = np.full((n, 3), np.nan)
        cyc = np.full(n, -1, dtype=np.int64)
        rows = tilt[idx[ok]]
        cyc[ok] = rows[:, 0]
        meas[ok, 0] = rows[:, 1] / mcu_sim.CYCLES_PER_US
        meas[ok, 1] = [yaw.get(int(r), np.nan) / mcu_sim.CYCLES_PER_US for r in rows[:, 0]]
        if len(grip):
            g = np.clip(np.searchsorted(grip[:, 0], rows[:, 0]), 0, len(grip) - 1)
            near = (grip[g, 0] >= rows[:, 0]) & (grip[g, 0] - rows[:, 0] <= _GRIP_RISE_WINDOW_US * mcu_sim.CYCLES_PER_US)
            meas[ok, 2] = np.where(near, grip[g, 1] / mcu_sim.CYCLES_PER_US, np.nan)
        err = np.abs(meas - scheduled)
        score = np.nanmax(err) if np.isfinite(err).any() else np.inf
        if score < best_err:
            best, best_err = (meas, cyc), score
    return best


def play_schedule_on_simulated_mcu(
    schedule: ServoSchedule,
    calibration: ServoCalibration | None = None,
    progress: Callable[[int, int], None] | None = None,
    *,
    slowdown: float | None = None,
    timeout_s: float | None = None,
) -> McuPlayback:
    """Stream a schedule to the real firmware running in simavr and measure the pins.

    Used by ``flatuav servo --simulate`` and ``flatuav demo``. :func:`play_schedule_on_simulated_mcu` starts the real firmware ELF in simavr behind a
    pseudo-terminal, connects :class:`~flatuav.firmware_bridge.serial_link.ServoLink` over pyserial, says
    hello, sends the calibration's safe pose, streams the schedule on the MCU's own 20 ms clock, stops
    the simulator and reads every frame's three pulse widths back from the recorded pin edges.

    Which pin period carries schedule frame 0: the firmware clears PD4 (the safe-pose indicator) in
    ``pwm_sched_start()``, right after setting ``playing`` (the MCU boots in the safe pose, so that is
    PD4's first falling edge). The first Timer1 overflow (= OC1A rising edge) serviced after that
    decides frame 0, which the pins output one period later (``servo_pwm.c``: decided at overflow n,
    latched 2.6 ms in, output from overflow n + 1). An overflow that fell inside the start's atomic
    block is serviced just before PD4 falls, so when a rising edge lies less than 100 µs before the
    PD4 edge both readings are measured and the one closer to the schedule is kept (the only place a
    choice is made; a one-frame shift of a moving schedule is thousands of µs off, not a few).

    Time: ``t_s`` of a measured frame is the schedule's first time plus the simulated time between
    that frame's OC1A rising edge and frame 0's (16 MHz cycles); the plan's clock, not the host's.

    Parameters
    ----------
    schedule:
        The 50 Hz, 3-channel pulse schedule (:func:`flatuav.firmware_bridge.servo.servo_schedule`).
    calibration:
        Its servo calibration (``None``: the packaged default); its safe pose is sent first.
    progress:
        Called as ``progress(frames_played, n_frames)`` while streaming.
    slowdown:
        Simulated time runs this many times slower than the wall clock (default
        :data:`flatuav.firmware_bridge.mcu_sim.SLOWDOWN`, env ``FLATUAV_SIM_SLOWDOWN``, 2): a playback
        takes about ``slowdown x duration`` plus ~1 s. Results do not depend on it.
    timeout_s:
        Hard limit on the whole playback (default 2 x the expected wall time + 30 s): the simulator
        is stopped (SIGTERM, SIGKILL 3 s later) and the frames measured so far are returned with
        ``error`` set.

    Returns
    -------
    McuPlayback
        Measured pulses per frame; ``error`` says why if the stream stopped early.

    Raises
    ------
    firmware_bridge.mcu_sim.McuSimUnavailable
        No AVR tool chain / simavr here (see :func:`flatuav.firmware_bridge.mcu_sim.tools_available`).
    RuntimeError
        The firmware or harness failed to build or start.
    """
    cal = calibration if calibration is not None else load_calibration(None)
    scheduled = np.asarray(schedule.pulses_us, dtype=float).reshape(-1, 3)
    n = len(scheduled)
    wall0 = time.monotonic()
    mcu_sim.build()  # before the clock of the timeout starts: a first build takes a few seconds
    report = version = error = None
    timed_out = threading.Event()
    with tempfile.TemporaryDirectory(prefix="flatuav-mcu-") as tmp:
        mcu = mcu_sim.SimMcu(Path(tmp), slowdown=slowdown)
        limit = timeout_s if timeout_s is not None else 2 * mcu.wall(n / SERVO_RATE_HZ) + 30.0

        def hard_kill() -> None:
            # SIGTERM first: the harness then flushes its trace (the frames so far are kept);
            # SIGKILL if it does not exit (simavr 1.6's uart_pty thread can hang)
            timed_out.set()
            if mcu.proc.poll() is None:
                mcu.proc.terminate()
                try:
                    mcu.proc.wait(timeout=3)
                except subprocess.TimeoutExpired:
                    mcu.proc.kill()

        killer = threading.Timer(limit, hard_kill)
        killer.daemon = True
        killer.start()
        try:
            with ServoLink(mcu.pty) as link:
                info = link.hello(boot_wait_s=1.0)
                version = f"firmware {info.firmware[0]}.{info.firmware[1]}, protocol v{info.protocol}"
                link.set_safe_pose(cal.safe_pose_us)
                if n:
                    report = link.stream_schedule(scheduled.astype(int).tolist(), on_progress=progress)
        except LinkError as exc:
            error = str(exc)
        finally:
            killer.cancel()
            trace = mcu.stop()
        if timed_out.is_set():
            error = f"simulated MCU killed after the {limit:.0f} s timeout" + (f" ({error})" if error else "")
    measured, rise_cycles = _frames_from_trace(trace, scheduled)
    t = np.asarray(schedule.t_s, dtype=float).copy()  # nominal where a frame was not seen
    seen = rise_cycles >= 0
    if seen.any():
        k0 = int(np.argmax(seen))
        t0 = float(schedule.t_s[0]) + k0 / SERVO_RATE_HZ
        t[seen] = t0 + (rise_cycles[seen] - rise_cycles[k0]) / mcu_sim.F_CPU_HZ
    consecutive = seen[1:] & seen[:-1]
    periods = np.diff(rise_cycles)[consecutive] / mcu_sim.CYCLES_PER_US
    done = mcu.done_cycles if mcu.done_cycles is not None else trace.last_cycle
    complete = np.all(np.isfinite(measured), axis=1)
    return McuPlayback(
        driver=f"firmware in simavr (ATmega328P ELF, {version or 'version unknown'})",
        t_s=t, pulses_us=measured, scheduled_us=scheduled, max_error_us=_max_errors(measured, scheduled),
        max_period_error_us=float(np.max(np.abs(periods - 1e6 / SERVO_RATE_HZ))) if periods.size else float("nan"),
        frames_measured=int(complete.sum()), report=report, firmware_version=version,
        sim_time_s=done / mcu_sim.F_CPU_HZ, wall_time_s=time.monotonic() - wall0, error=error,
    )  # fmt: skip


def pulses_to_arm(playback: McuPlayback, calibration: ServoCalibration | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What the arm does under the measured pulses: the servo calibration inverted.

    Parameters
    ----------
    playback:
        Measured (or modelled) pulses per frame.
    calibration:
        The calibration the schedule was made with (``None``: the packaged default).

    Returns
    -------
    t_s : (N,) s, the playback's frame times.
    arm_angle_rad : (N,) alpha (tilt of the arm from body z about body y, FRD), rad, from channel 0
        through the tilt servo's calibration line (``direction`` included). Frames not measured
        hold the previous angle (the tilt servo's ``neutral_rad`` before the first).
    gripper_closed : (N,) float, 1.0 where channel 2 is nearer ``closed_us`` than ``open_us``, else
        0.0 (held like the angle where not measured).
    """
    cal = calibration if calibration is not None else load_calibration(None)
    servo = cal.arm_tilt
    tilt_us = np.asarray(playback.pulses_us, dtype=float)[:, 0]
    grip_us = np.asarray(playback.pulses_us, dtype=float)[:, 2]
    slope = (servo.pulse_2_us - servo.pulse_1_us) / (servo.angle_2_rad - servo.angle_1_rad)
    servo_angle = servo.angle_1_rad + (tilt_us - servo.pulse_1_us) / slope
    angle = servo.direction * servo_angle  # servo angle = direction x joint angle, direction = +-1
    g = cal.gripper
    closed = np.where(np.abs(grip_us - g.closed_us) < np.abs(grip_us - g.open_us), 1.0, 0.0)
    closed[~np.isfinite(grip_us)] = np.nan

    def hold(x: np.ndarray, initial: float) -> np.ndarray:
        bad = ~np.isfinite(x)
        if not bad.any():
            return x
        idx = np.where(~bad, np.arange(len(x)), -1)
        np.maximum.accumulate(idx, out=idx)
        return np.where(idx >= 0, x[np.maximum(idx, 0)], initial)

    initial_grip = 1.0 if g.safe == "closed" else 0.0
    return np.asarray(playback.t_s, dtype=float).copy(), hold(angle, servo.neutral_rad), hold(closed, initial_grip)
