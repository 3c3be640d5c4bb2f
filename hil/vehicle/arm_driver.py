"""The arm as the arm MCU drives it: a trajectory played on the manoeuvre's clock.

Frame: arm angle alpha about body y (FRD), 0 = along body z.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from flatuav.errors import InputError

from .status import Target


@dataclass(frozen=True)
class ArmTrajectory:
    """Arm angle (rad, alpha: tilt from body z about body y) and gripper (0 open, 1 closed) over
    time since the manoeuvre started (s); held at the end values outside the samples."""

    t_s: np.ndarray
    arm_angle_rad: np.ndarray
    gripper: np.ndarray

    def __post_init__(self) -> None:
        t, a, g = (np.asarray(v, dtype=float) for v in (self.t_s, self.arm_angle_rad, self.gripper))
        if t.ndim != 1 or len(t) < 1 or a.shape != t.shape or g.shape != t.shape:
            raise InputError("arm trajectory: t_s, arm_angle_rad and gripper need equal 1-D lengths")
        if not (np.all(np.isfinite(t)) and np.all(np.diff(t) > 0)):
            raise InputError("arm trajectory: t_s must be finite and increasing")
        # NaN (a frame the MCU did not output) holds the previous value, as the servo would.
        a, g = _hold_nan(a), _hold_nan(g)
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "arm_angle_rad", a)
        object.__setattr__(self, "gripper", g)

    def at(self, t_s: float) -> tuple[float, float]:
        """(arm angle rad, gripper) at ``t_s`` s after the start (gripper is the last frame's)."""
        angle = float(np.interp(t_s, self.t_s, self.arm_angle_rad))
        i = int(np.searchsorted(self.t_s, t_s, side="right")) - 1
        return angle, float(self.gripper[max(i, 0)])


def _hold_nan(values: np.ndarray) -> np.ndarray:
    out = values.copy()
    if np.all(np.isnan(out)):
        raise InputError("arm trajectory: no finite sample")
    first = int(np.flatnonzero(~np.isnan(out))[0])
    out[:first] = out[first]
    for i in range(first + 1, len(out)):
        if np.isnan(out[i]):
            out[i] = out[i - 1]
    return out


class ArmDriver:
    """Plays an :class:`ArmTrajectory` from the first OFFBOARD entry (armed, in the air).

    On the real aircraft the arm is not the autopilot's: a companion computer streams the servo
    schedule to the arm MCU (``flatuav servo``), whose pulses move the servos. In the built-in vehicle
    an :class:`ArmTrajectory` stands for what that MCU output (e.g. measured on the pins of the
    firmware running in simavr, :func:`flatuav.firmware_bridge.mcu_playback.pulses_to_arm`), and overrides the arm
    angle and gripper the navigator would command. Its clock starts (plan t = 0) when the vehicle
    enters OFFBOARD armed and in the air, which is when an offboard plan stream starts.
    """

    def __init__(self, trajectory: ArmTrajectory) -> None:
        self.trajectory = trajectory
        self.started_at_s: float | None = None

    def start(self, t_s: float) -> None:
        """Start the clock at vehicle time ``t_s`` (only the first call counts)."""
        if self.started_at_s is None:
            self.started_at_s = t_s

    def apply(self, t_s: float, target: Target) -> Target:
        """``target`` with the arm angle and gripper the MCU outputs now (unchanged before start)."""
        if self.started_at_s is None:
            return target
        angle, gripper = self.trajectory.at(t_s - self.started_at_s)
        return replace(target, arm_angle_rad=angle, gripper=gripper)
