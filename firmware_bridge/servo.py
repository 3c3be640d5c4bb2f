"""Servo PWM schedule: from a plan's arm angle and gripper command to three 50 Hz servo channels.
Frames: joint angles rad (``arm_tilt`` = alpha about body y, FRD); pulses µs, 20 ms period.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flatuav.errors import InputError

from .servo_calibration import (
    CHANNEL_NAMES,
    DEFAULT_CALIBRATION_PATH,
    PULSE_MAX_US,
    PULSE_MIN_US,
    SERVO_RATE_HZ,
    GripperServo,
    JointServo,
    ServoCalibration,
    calibration_from_dict,
    load_calibration,
)

__all__ = [
    "CHANNEL_NAMES", "DEFAULT_CALIBRATION_PATH", "PULSE_MAX_US", "PULSE_MIN_US", "SERVO_RATE_HZ",
    "MAX_SCHEDULE_FRAMES", "GripperServo", "JointServo", "ServoCalibration", "ServoSchedule",
    "calibration_from_dict", "load_calibration", "servo_schedule", "schedule_from_arrays",
    "joint_pulses_us", "write_schedule_csv", "read_schedule_csv",
]  # fmt: skip

#: Longest schedule accepted: 24 h at 50 Hz (the protocol's frame index is 32-bit anyway).
MAX_SCHEDULE_FRAMES = 24 * 3600 * 50
CSV_HEADER = ("t_s", "arm_tilt_us", "arm_yaw_us", "gripper_us")


@dataclass
class ServoSchedule:
    """Three-channel servo pulse schedule at 50 Hz.

    Attributes
    ----------
    t_s:
        (N,) sample times, s from the start of the plan (step exactly 1/50 s).
    pulses_us:
        (N, 3) uint16 pulse widths in µs, columns :data:`CHANNEL_NAMES`; all in [500, 2500].
    limited:
        Per channel, how many samples were changed by the mechanical limits or the slew limit.
    """

    t_s: np.ndarray
    pulses_us: np.ndarray
    limited: dict[str, int] = field(default_factory=dict)

    @property
    def rate_hz(self) -> float:
        """Sample rate, Hz (always 50)."""
        return SERVO_RATE_HZ

    def __len__(self) -> int:
        return int(self.pulses_us.shape[0])


def _limit_rate(values: np.ndarray, max_step: float) -> tuple[np.ndarray, int]:
    """Sequential rate limit: each sample moves at most ``max_step`` from the previous output."""
    out = values.copy()
    changed = 0
    for i in range(1, len(out)):
        step = out[i] - out[i - 1]
        if step > max_step:
            out[i] = out[i - 1] + max_step
            changed += 1
        elif step < -max_step:
            out[i] = out[i - 1] - max_step
            changed += 1
    return out, changed


def _to_pulses(pulse_float: np.ndarray) -> np.ndarray:
    # NaN cannot survive here (callers replace it) but clip first so the cast is always defined.
    safe = np.nan_to_num(pulse_float, nan=float(PULSE_MIN_US), posinf=PULSE_MAX_US, neginf=PULSE_MIN_US)
    return np.clip(np.rint(safe), PULSE_MIN_US, PULSE_MAX_US).astype(np.uint16)


def joint_pulses_us(angles_rad: np.ndarray, servo: JointServo, rate_hz: float = SERVO_RATE_HZ) -> tuple[np.ndarray, int]:
    """Pulse widths (uint16 µs) for a 50 Hz sequence of joint angles.

    Non-finite angles hold the previous command (the servo's ``neutral_rad`` at the start); the
    result is clamped to the mechanical limits, rate limited to ``max_slew_rad_s`` and clipped to
    [500, 2500] µs. Returns the pulses and how many samples the limits changed.
    """
    angles = np.asarray(angles_rad, dtype=float).copy()
    bad = ~np.isfinite(angles)
    if bad.any():
        # hold the last finite value (neutral before the first one)
        idx = np.where(~bad, np.arange(len(angles)), -1)
        np.maximum.accumulate(idx, out=idx)
        angles = np.where(idx >= 0, angles[np.maximum(idx, 0)], servo.neutral_rad)
    clamped = np.clip(angles, servo.min_angle_rad, servo.max_angle_rad)
    limited, n_slew = _limit_rate(clamped, servo.max_slew_rad_s / rate_hz)
    n_changed = int(np.count_nonzero(clamped != angles)) + n_slew + int(bad.sum())
    return _to_pulses(servo.pulse_us(limited)), n_changed


def _gripper_pulses_us(closed: np.ndarray, servo: GripperServo, rate_hz: float) -> tuple[np.ndarray, int]:
    target = np.where(closed, servo.closed_us, servo.open_us).astype(float)
    limited, n_slew = _limit_rate(target, servo.max_slew_us_s / rate_hz)
    return _to_pulses(limited), n_slew


def _column(samples: dict[str, Any], name: str, n: int, source: str) -> np.ndarray:
    try:
        col = np.asarray(samples[name], dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{source}: column {name!r} must be numbers") from None
    if col.ndim != 1 or len(col) != n:
        raise InputError(f"{source}: column {name!r} has {col.size} samples, 't' has {n}")
    return col


def schedule_from_arrays(
    t_s: np.ndarray,
    arm_tilt_rad: np.ndarray,
    gripper: np.ndarray,
    calibration: ServoCalibration,
    arm_yaw_rad: np.ndarray | None = None,
    source: str = "<plan>",
) -> ServoSchedule:
    """The 50 Hz schedule for sampled joint commands (see :func:`servo_schedule`).

    Parameters
    ----------
    t_s:
        (M,) strictly increasing finite sample times, s.
    arm_tilt_rad, arm_yaw_rad:
        (M,) joint angles, rad (``arm_yaw_rad=None``: hold the yaw servo at neutral).
    gripper:
        (M,) gripper command, >= 0.5 closed, else open (NaN counts as open).
    """
    t = np.asarray(t_s, dtype=float)
    if t.ndim != 1 or len(t) < 1:
        raise InputError(f"{source}: 't' must be a non-empty list of times")
    if not np.all(np.isfinite(t)):
        raise InputError(f"{source}: 't' must be finite")
    if len(t) > 1 and np.any(np.diff(t) <= 0):
        raise InputError(f"{source}: 't' must increase")
    n_in = len(t)
    tilt = _column({"arm_angle": arm_tilt_rad}, "arm_angle", n_in, source)
    grip = _column({"gripper": gripper}, "gripper", n_in, source)
    yaw = None if arm_yaw_rad is None else _column({"arm_yaw": arm_yaw_rad}, "arm_yaw", n_in, source)

    span = t[-1] - t[0]
    if not np.isfinite(span) or span * SERVO_RATE_HZ >= MAX_SCHEDULE_FRAMES:
        raise InputError(f"{source}: plan lasts {span:g} s, longer than the 24 h a schedule may hold")
    n = int(np.floor(span * SERVO_RATE_HZ + 1e-9)) + 1
    t_out = t[0] + np.arange(n) / SERVO_RATE_HZ

    def resample(col: np.ndarray) -> np.ndarray:
        finite = np.isfinite(col)
        if n_in == 1:
            return np.full(n, col[0])
        # interpolate on the finite samples; NaN where no finite sample exists
        if not finite.any():
            return np.full(n, np.nan)
        with np.errstate(all="ignore"):
            return np.interp(t_out, t[finite], np.clip(col[finite], -1e12, 1e12))

    tilt_pulses, n_tilt = joint_pulses_us(resample(tilt), calibration.arm_tilt)
    if yaw is None:
        yaw_pulses, n_yaw = joint_pulses_us(np.full(n, calibration.arm_yaw.neutral_rad), calibration.arm_yaw)
    else:
        yaw_pulses, n_yaw = joint_pulses_us(resample(yaw), calibration.arm_yaw)
    hold = np.clip(np.searchsorted(t, t_out + 1e-9, side="right") - 1, 0, n_in - 1)
    with np.errstate(invalid="ignore"):
        closed = np.nan_to_num(grip[hold], nan=0.0) >= 0.5
    grip_pulses, n_grip = _gripper_pulses_us(closed, calibration.gripper, SERVO_RATE_HZ)
    pulses = np.column_stack([tilt_pulses, yaw_pulses, grip_pulses]).astype(np.uint16)
    limited = dict(zip(CHANNEL_NAMES, (n_tilt, n_yaw, n_grip), strict=True))
    return ServoSchedule(t_s=t_out, pulses_us=pulses, limited=limited)


def servo_schedule(plan: Any, calibration: ServoCalibration | None = None) -> ServoSchedule:
    """Three-channel 50 Hz pulse schedule of a plan.

    Parameters
    ----------
    plan:
        A :class:`flatuav.planning.plan_io.Plan` (uses ``samples['t']``, ``['arm_angle']`` (alpha, rad),
        ``['gripper']`` (0 open / 1 closed) and ``['arm_yaw']`` (rad) when present).
    calibration:
        Servo calibration (``None``: the packaged default).

    Returns
    -------
    ServoSchedule
        ``t_s`` (N,) at 50 Hz and ``pulses_us`` (N, 3) uint16 in [500, 2500] µs.

    Raises
    ------
    flatuav.errors.InputError
        A missing column, unequal lengths, non-finite or non-increasing time.

    Notes
    -----
    Paper section 2.3: three servos, rotating the arm about body y (forward/backward) and about body z,
    and a gripper; an MCU generates 0.5-2.5 ms pulses at 5 V. The paper also says "the time difference
    between adjacent pulses is 2 ms", which cannot be the period (a 2.5 ms pulse does not fit in 2 ms);
    we take the standard 20 ms servo period (50 Hz), as the task statement does.

    Channels (same order in the CSV, the serial protocol and the firmware):

    0. ``arm_tilt`` — alpha of PLAN.json (``arm_angle``, tilt of the arm from body z about body y, FRD).
    1. ``arm_yaw`` — the arm's rotation about body z. The paper's planner has only alpha, so this servo
       holds its calibrated ``neutral_rad`` unless the plan carries an ``arm_yaw`` column (rad).
    2. ``gripper`` — ``closed_us`` while the plan's ``gripper`` >= 0.5, else ``open_us``
       (zero-order hold of the plan's samples).

    Per sample, each joint angle is clamped to the servo's mechanical limits, then rate limited to
    ``max_slew_rad_s`` (the gripper to ``max_slew_us_s``), mapped through the calibration line, rounded
    to whole µs and finally clipped to [500, 2500] µs, so a pulse outside that range can never come out
    of this module whatever the input. The first sample is commanded as planned (where the servo stands
    before the schedule is unknown); the slew limit applies from there on. Schedules are sampled at exactly 50 Hz (the firmware's 20 ms PWM
    period), from the plan's first to its last time stamp; joint angles are linearly interpolated.
    """
    calibration = calibration if calibration is not None else load_calibration(None)
    samples = getattr(plan, "samples", None)
    if not isinstance(samples, dict):
        raise InputError("plan: has no samples")
    for name in ("t", "arm_angle", "gripper"):
        if name not in samples:
            raise InputError(f"plan: samples lack column {name!r}")
    t = np.asarray(samples["t"], dtype=float)
    return schedule_from_arrays(
        t, samples["arm_angle"], samples["gripper"], calibration,
        arm_yaw_rad=samples.get("arm_yaw"), source="plan",
    )  # fmt: skip


def write_schedule_csv(schedule: ServoSchedule, path: str | Path) -> Path:
    """Write the schedule as CSV: header ``t_s,arm_tilt_us,arm_yaw_us,gripper_us``, t to 1 ms."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(CSV_HEADER)
        for t, row in zip(schedule.t_s, schedule.pulses_us, strict=True):
            writer.writerow([f"{t:.3f}", int(row[0]), int(row[1]), int(row[2])])
    return path


def read_schedule_csv(path: str | Path) -> ServoSchedule:
    """Read a schedule CSV written by :func:`write_schedule_csv`.

    Raises
    ------
    flatuav.errors.InputError
        Wrong header, a non-integer pulse or one outside [500, 2500] µs, times not at 50 Hz.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such schedule file")
    try:
        lines = path.read_text().splitlines()
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text file") from None
    rows = list(csv.reader(lines))
    if not rows or tuple(c.strip() for c in rows[0]) != CSV_HEADER:
        raise InputError(f"{path}: header must be {','.join(CSV_HEADER)}")
    t_list: list[float] = []
    pulses: list[list[int]] = []
    for lineno, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        if len(row) != 4:
            raise InputError(f"{path}: line {lineno}: expected 4 values, got {len(row)}")
        try:
            t_list.append(float(row[0]))
            values = [int(v) for v in row[1:]]
        except ValueError:
            raise InputError(f"{path}: line {lineno}: not numbers: {','.join(row)}") from None
        for name, v in zip(CHANNEL_NAMES, values, strict=True):
            if not PULSE_MIN_US <= v <= PULSE_MAX_US:
                raise InputError(f"{path}: line {lineno}: {name} {v} us outside [{PULSE_MIN_US}, {PULSE_MAX_US}]")
        pulses.append(values)
    if not pulses:
        raise InputError(f"{path}: no samples")
    t = np.asarray(t_list)
    if len(t) > 1 and np.any(np.abs(np.diff(t) - 1 / SERVO_RATE_HZ) > 1.5e-3):
        raise InputError(f"{path}: t_s must step by 0.020 s (50 Hz)")
    return ServoSchedule(t_s=t, pulses_us=np.asarray(pulses, dtype=np.uint16), limited={})
