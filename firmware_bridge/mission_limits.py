"""Refuse plans that break the vehicle's limits, before anything is sent to a vehicle.
Frames: the plan's local NED (z down), body angles rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flatuav.frames import GRAVITY_M_S2
from flatuav.planning.plan_io import Plan
from flatuav.planning.vehicle import VehicleParams


@dataclass
class LimitViolation:
    """One broken limit: what, the worst value, the bound, and when (s)."""

    what: str
    value: float
    bound: float
    t_s: float

    def __str__(self) -> str:
        return f"{self.what} {self.value:.3f} exceeds {self.bound:.3f} at t = {self.t_s:.2f} s"


def _worst(values: np.ndarray, bound: float | None, what: str, t: np.ndarray, slack: float) -> LimitViolation | None:
    if bound is None or not math.isfinite(bound):
        return None
    excess = values - bound * (1.0 + slack) - 1e-9
    if not np.any(excess > 0):
        return None
    i = int(np.argmax(values))
    return LimitViolation(what, float(values[i]), float(bound), float(t[i]))


def check_plan_limits(
    plan: Plan,
    vehicle: VehicleParams | None = None,
    autopilot_params: dict[str, float] | None = None,
    slack: float = 0.01,
    ground_margin_m: float = 0.05,
) -> list[LimitViolation]:
    """Every broken limit of ``plan`` (empty list = fine). See Notes.

    Notes
    -----
    Frames: the plan's local NED (z down), body angles rad. Checked, sample by sample:

    - the plan's own kinematic bounds, ``task.limits`` (the :class:`flatuav.planning.limits.Limits` fields
      ``speed_m_s``, ``climb_rate_m_s`` (= -vz), ``descent_rate_m_s`` (= +vz), ``accel_m_s2`` (norm),
      optional ``vx_max_m_s``/``vy_max_m_s``/``ax_max_m_s2``/``ay_max_m_s2``/``arm_rate_rad_s``);
    - the airframe (:func:`flatuav.planning.vehicle.load_vehicle`): tilt of the thrust vector
      (``arccos`` of its down component; from ``roll``/``pitch`` when the plan has them, else from the
      acceleration: thrust direction ∝ g·e_z − a in NED) against ``max_tilt_rad``, collective thrust
      ``m (g e_z - a)`` against 4 × ``max_rotor_force_n`` and each ``rotor_force_i_n`` against the rotor
      range when present, arm angle and rate against the arm limits;
    - altitude: the plan must stay at or above home (-z >= -``ground_margin_m``);
    - optionally the autopilot's own limits read from its parameters (PX4 names: ``MPC_XY_VEL_MAX``,
      ``MPC_Z_VEL_MAX_UP``, ``MPC_Z_VEL_MAX_DN``, ``MPC_TILTMAX_AIR`` in deg).

    Each bound gets a relative slack of ``slack`` (1 % default) for the planner's sampling.
    """
    s = plan.samples
    t = np.asarray(s["t"], dtype=float)
    vel = plan.velocity_ned_m_s
    acc = np.column_stack([s["ax"], s["ay"], s["az"]])
    speed = np.linalg.norm(vel, axis=1)
    found: list[LimitViolation | None] = []
    limits = plan.task.limits

    def lim(key: str) -> float | None:
        return getattr(limits, key)

    found += [
        _worst(speed, lim("speed_m_s"), "plan speed |v| (m/s, task.limits.speed_m_s)", t, slack),
        _worst(-vel[:, 2], lim("climb_rate_m_s"), "climb rate (m/s, task.limits.climb_rate_m_s)", t, slack),
        _worst(vel[:, 2], lim("descent_rate_m_s"), "descent rate (m/s, task.limits.descent_rate_m_s)", t, slack),
        _worst(np.linalg.norm(acc, axis=1), lim("accel_m_s2"), "acceleration |a| (m/s^2, task.limits.accel_m_s2)", t, slack),
        _worst(np.abs(vel[:, 0]), lim("vx_max_m_s"), "|vx| (m/s, task.limits.vx_max_m_s)", t, slack),
        _worst(np.abs(vel[:, 1]), lim("vy_max_m_s"), "|vy| (m/s, task.limits.vy_max_m_s)", t, slack),
        _worst(np.abs(acc[:, 0]), lim("ax_max_m_s2"), "|ax| (m/s^2, task.limits.ax_max_m_s2)", t, slack),
        _worst(np.abs(acc[:, 1]), lim("ay_max_m_s2"), "|ay| (m/s^2, task.limits.ay_max_m_s2)", t, slack),
        _worst(np.abs(s["arm_rate"]), lim("arm_rate_rad_s"), "arm rate (rad/s, task.limits.arm_rate_rad_s)", t, slack),
        _worst(s["z"], ground_margin_m, "depth below home z (m; the plan must stay above home)", t, 0.0),
    ]
    if "roll" in s and "pitch" in s:
        tilt = np.arccos(np.clip(np.cos(s["roll"]) * np.cos(s["pitch"]), -1.0, 1.0))
    else:
        thrust_dir = np.array([0.0, 0.0, GRAVITY_M_S2]) - acc  # specific thrust, NED, points "down" at hover
        tilt = np.arccos(np.clip(thrust_dir[:, 2] / np.maximum(np.linalg.norm(thrust_dir, axis=1), 1e-9), -1.0, 1.0))
    if vehicle is not None:
        specific = np.linalg.norm(np.array([0.0, 0.0, GRAVITY_M_S2]) - acc, axis=1)
        found += [
            _worst(np.degrees(tilt), math.degrees(vehicle.max_tilt_rad), "tilt (deg, vehicle max_tilt)", t, slack),
            _worst(vehicle.total_mass_kg * specific, 4.0 * vehicle.max_rotor_force_n, "collective thrust (N, 4 x max rotor force)", t, slack),
            _worst(s["arm_angle"], vehicle.arm_max_angle_rad, "arm angle (rad, vehicle arm max)", t, slack),
            _worst(-np.asarray(s["arm_angle"]), -vehicle.arm_min_angle_rad, "-arm angle (rad, vehicle arm min)", t, slack),
            _worst(np.abs(s["arm_rate"]), vehicle.arm_max_rate_rad_s, "arm rate (rad/s, vehicle arm max rate)", t, slack),
        ]
        for k in range(1, 5):
            name = f"rotor_force_{k}_n"
            if name in s:
                found.append(_worst(s[name], vehicle.max_rotor_force_n, f"rotor force F{k} (N, vehicle max)", t, slack))
    if autopilot_params:
        horiz = np.linalg.norm(vel[:, :2], axis=1)
        p = autopilot_params
        found += [
            _worst(horiz, p.get("MPC_XY_VEL_MAX"), "horizontal speed (m/s, autopilot MPC_XY_VEL_MAX)", t, slack),
            _worst(-vel[:, 2], p.get("MPC_Z_VEL_MAX_UP"), "climb rate (m/s, autopilot MPC_Z_VEL_MAX_UP)", t, slack),
            _worst(vel[:, 2], p.get("MPC_Z_VEL_MAX_DN"), "descent rate (m/s, autopilot MPC_Z_VEL_MAX_DN)", t, slack),
            _worst(np.degrees(tilt), p.get("MPC_TILTMAX_AIR"), "tilt (deg, autopilot MPC_TILTMAX_AIR)", t, slack),
        ]
    return [v for v in found if v is not None]
