"""A smooth position reference moving towards a target (what PX4's position-mode smoothing does).
Frame: local NED, metres, seconds.
"""

from __future__ import annotations

import math

import numpy as np


class ReferenceMover:
    """Position/velocity/acceleration reference in local NED chasing a target point.

    Notes
    -----
    The autopilot does not hand a far waypoint to the position controller as a step: it moves a
    reference point towards it with bounded speed and acceleration (PX4 uses jerk-limited trajectories,
    ``PositionSmoothing``; here a simpler acceleration-limited profile: speed ``min(v_max,
    sqrt(2 a d))`` towards the target, separately bounded horizontally and vertically). The reference's
    position, velocity and acceleration are the feed-forward setpoint of the paper's controller.
    Frame: local NED, metres, seconds.
    """

    def __init__(self, position_ned_m: np.ndarray, accel_limit_m_s2: float = 3.0) -> None:
        self.position = np.array(position_ned_m, dtype=float)
        self.velocity = np.zeros(3)
        self.acceleration = np.zeros(3)
        self.accel_limit = accel_limit_m_s2

    def reset(self, position_ned_m: np.ndarray) -> None:
        self.position = np.array(position_ned_m, dtype=float)
        self.velocity = np.zeros(3)
        self.acceleration = np.zeros(3)

    def step(
        self,
        target_ned_m: np.ndarray,
        dt_s: float,
        horizontal_speed_m_s: float,
        up_speed_m_s: float,
        down_speed_m_s: float,
    ) -> None:
        """Advance by ``dt_s`` towards ``target_ned_m`` under the speed limits (m/s)."""
        delta = np.asarray(target_ned_m, dtype=float) - self.position
        desired = np.zeros(3)
        dist_h = math.hypot(delta[0], delta[1])
        if dist_h > 1e-6:
            speed = min(horizontal_speed_m_s, math.sqrt(2.0 * self.accel_limit * 0.7 * dist_h))
            desired[:2] = delta[:2] / dist_h * speed
        dist_v = abs(delta[2])
        if dist_v > 1e-6:
            limit = down_speed_m_s if delta[2] > 0 else up_speed_m_s
            speed = min(limit, math.sqrt(2.0 * self.accel_limit * 0.7 * dist_v))
            desired[2] = math.copysign(speed, delta[2])
        dv = desired - self.velocity
        dv_norm = float(np.linalg.norm(dv))
        max_dv = self.accel_limit * dt_s
        if dv_norm > max_dv:
            dv *= max_dv / dv_norm
        self.acceleration = dv / dt_s if dt_s > 0 else np.zeros(3)
        self.velocity = self.velocity + dv
        step = self.velocity * dt_s
        # never overshoot the target along an axis
        for axis in range(3):
            if abs(step[axis]) > abs(delta[axis]) and np.sign(step[axis]) == np.sign(delta[axis]):
                step[axis] = delta[axis]
        self.position = self.position + step

    def at(self, target_ned_m: np.ndarray, tol_m: float = 1e-3) -> bool:
        return bool(np.linalg.norm(np.asarray(target_ned_m) - self.position) < tol_m)
