"""Servo calibration of the arm's three servos, read from TOML.
Angles rad in the joint frame (``arm_tilt`` about body y, ``arm_yaw`` about body z, FRD); pulses µs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flatuav.config import get_float, get_str, get_table, load_toml
from flatuav.errors import InputError

#: The absolute pulse range every channel is kept in (paper section 2.3: 0.5-2.5 ms).
PULSE_MIN_US = 500
PULSE_MAX_US = 2500
#: Servo frame rate (20 ms period of the firmware's Timer1).
SERVO_RATE_HZ = 50.0
#: Channel order everywhere (schedule columns, protocol, firmware): 0 tilt, 1 yaw, 2 gripper.
CHANNEL_NAMES: tuple[str, str, str] = ("arm_tilt", "arm_yaw", "gripper")

DEFAULT_CALIBRATION_PATH = Path(__file__).with_name("data") / "servo_calibration.toml"

_JOINT_KEYS = {
    "angle_1_rad", "pulse_1_us", "angle_2_rad", "pulse_2_us", "direction", "neutral_rad",
    "min_angle_rad", "max_angle_rad", "max_slew_rad_s", "safe_angle_rad",
}  # fmt: skip
_GRIPPER_KEYS = {"open_us", "closed_us", "max_slew_us_s", "safe"}
_PULSE_TOLERANCE_US = 0.5  # rounding slack when checking that the limits map into range


@dataclass(frozen=True)
class JointServo:
    """Linear pulse map of one joint servo (angles rad, pulses µs)."""

    name: str
    angle_1_rad: float
    pulse_1_us: float
    angle_2_rad: float
    pulse_2_us: float
    direction: int
    neutral_rad: float
    min_angle_rad: float
    max_angle_rad: float
    max_slew_rad_s: float
    safe_angle_rad: float

    @property
    def us_per_rad(self) -> float:
        """Slope of pulse width over joint angle, µs/rad (sign includes ``direction``)."""
        slope = (self.pulse_2_us - self.pulse_1_us) / (self.angle_2_rad - self.angle_1_rad)
        return slope * self.direction

    def pulse_us(self, joint_angle_rad: np.ndarray | float) -> np.ndarray:
        """Pulse width (float µs, not clamped) for joint angles in rad."""
        servo_angle = self.direction * np.asarray(joint_angle_rad, dtype=float)
        slope = (self.pulse_2_us - self.pulse_1_us) / (self.angle_2_rad - self.angle_1_rad)
        return self.pulse_1_us + slope * (servo_angle - self.angle_1_rad)


@dataclass(frozen=True)
class GripperServo:
    """Open/closed pulse widths of the gripper servo (µs) and its slew limit (µs/s)."""

    open_us: float
    closed_us: float
    max_slew_us_s: float
    safe: str  # "open" or "closed"

    @property
    def safe_us(self) -> float:
        """Pulse width of the safe pose, µs."""
        return self.closed_us if self.safe == "closed" else self.open_us


@dataclass(frozen=True)
class ServoCalibration:
    """Calibration of the three servos; ``source`` names the file for error messages."""

    arm_tilt: JointServo
    arm_yaw: JointServo
    gripper: GripperServo
    source: str = "<calibration>"

    @property
    def safe_pose_us(self) -> tuple[int, int, int]:
        """The pulses (µs) of the safe pose the MCU's link watchdog moves to."""
        pulses = (
            float(self.arm_tilt.pulse_us(self.arm_tilt.safe_angle_rad)),
            float(self.arm_yaw.pulse_us(self.arm_yaw.safe_angle_rad)),
            self.gripper.safe_us,
        )
        return tuple(int(np.clip(round(p), PULSE_MIN_US, PULSE_MAX_US)) for p in pulses)  # type: ignore[return-value]


def _in_range(value: float, where: str) -> None:
    lo, hi = PULSE_MIN_US - _PULSE_TOLERANCE_US, PULSE_MAX_US + _PULSE_TOLERANCE_US
    if not lo <= value <= hi:
        raise InputError(f"{where} gives {value:.1f} us, outside [{PULSE_MIN_US}, {PULSE_MAX_US}] us")


def _joint(tbl: dict, name: str, src: str) -> JointServo:
    table = f"servos.{name}"
    unknown = sorted(set(tbl) - _JOINT_KEYS)
    if unknown:
        raise InputError(f"{src}: [{table}] unknown field(s) {', '.join(unknown)}")

    def num(key: str, **kw: float | bool) -> float:
        return get_float(tbl, key, src, table, **kw)  # type: ignore[arg-type]

    a1, a2 = num("angle_1_rad"), num("angle_2_rad")
    p1 = num("pulse_1_us", minimum=PULSE_MIN_US, maximum=PULSE_MAX_US)
    p2 = num("pulse_2_us", minimum=PULSE_MIN_US, maximum=PULSE_MAX_US)
    if abs(a2 - a1) < 1e-6:
        raise InputError(f"{src}: [{table}].angle_2_rad must differ from angle_1_rad")
    if p1 == p2:
        raise InputError(f"{src}: [{table}].pulse_2_us must differ from pulse_1_us")
    direction = num("direction")
    if direction not in (1.0, -1.0):
        raise InputError(f"{src}: [{table}].direction must be 1 or -1, got {direction:g}")
    lo, hi = num("min_angle_rad"), num("max_angle_rad")
    if not lo < hi:
        raise InputError(f"{src}: [{table}].min_angle_rad must be < max_angle_rad")
    if hi - lo > 2 * math.pi:
        raise InputError(f"{src}: [{table}] mechanical range exceeds one turn (2 pi rad)")
    neutral = num("neutral_rad", default=0.0)
    safe = num("safe_angle_rad", default=neutral)
    for key, value in (("neutral_rad", neutral), ("safe_angle_rad", safe)):
        if not lo <= value <= hi:
            raise InputError(f"{src}: [{table}].{key} = {value:g} outside [min_angle_rad, max_angle_rad]")
    servo = JointServo(
        name=name, angle_1_rad=a1, pulse_1_us=p1, angle_2_rad=a2, pulse_2_us=p2,
        direction=int(direction), neutral_rad=neutral, min_angle_rad=lo, max_angle_rad=hi,
        max_slew_rad_s=num("max_slew_rad_s", minimum=0.0, strict_min=True),
        safe_angle_rad=safe,
    )  # fmt: skip
    for key, angle in (("min_angle_rad", lo), ("max_angle_rad", hi)):
        _in_range(float(servo.pulse_us(angle)), f"{src}: [{table}].{key}")
    return servo


def _gripper(tbl: dict, src: str) -> GripperServo:
    table = "servos.gripper"
    unknown = sorted(set(tbl) - _GRIPPER_KEYS)
    if unknown:
        raise InputError(f"{src}: [{table}] unknown field(s) {', '.join(unknown)}")
    rng = {"minimum": PULSE_MIN_US, "maximum": PULSE_MAX_US}
    return GripperServo(
        open_us=get_float(tbl, "open_us", src, table, **rng),
        closed_us=get_float(tbl, "closed_us", src, table, **rng),
        max_slew_us_s=get_float(tbl, "max_slew_us_s", src, table, minimum=0.0, strict_min=True),
        safe=get_str(tbl, "safe", src, table, default="closed", choices=("open", "closed")),
    )


def calibration_from_dict(doc: dict, source: str = "<calibration>") -> ServoCalibration:
    """Build and validate a :class:`ServoCalibration` from a parsed TOML document."""
    servos = get_table(doc, "servos", source)
    unknown = sorted(set(servos) - set(CHANNEL_NAMES))
    if unknown:
        raise InputError(f"{source}: unknown servo table(s) {', '.join('[servos.' + u + ']' for u in unknown)}")
    return ServoCalibration(
        arm_tilt=_joint(get_table(doc, "servos.arm_tilt", source), "arm_tilt", source),
        arm_yaw=_joint(get_table(doc, "servos.arm_yaw", source), "arm_yaw", source),
        gripper=_gripper(get_table(doc, "servos.gripper", source), source),
        source=source,
    )


def load_calibration(path: str | Path | None = None) -> ServoCalibration:
    """Read the servo calibration TOML (``None``: the packaged default).

    Raises
    ------
    flatuav.errors.InputError
        Missing file, malformed TOML, a missing/unknown/wrong field, or limits whose pulse widths
        fall outside [500, 2500] µs.

    Notes
    -----
    The file (default ``firmware_bridge/data/servo_calibration.toml``) has three tables,
    ``[servos.arm_tilt]``, ``[servos.arm_yaw]`` and ``[servos.gripper]`` (see the default file for the
    field meanings). Angles are in rad, joint frame: ``arm_tilt`` is alpha of PLAN.json (tilt of the arm
    from body z about body y, body FRD), ``arm_yaw`` the arm's rotation about body z. Pulse widths are in
    microseconds. Every calibration whose commands could leave [500, 2500] µs is rejected with
    :class:`flatuav.errors.InputError`.
    """
    path = Path(path) if path is not None else DEFAULT_CALIBRATION_PATH
    return calibration_from_dict(load_toml(path), str(path))
