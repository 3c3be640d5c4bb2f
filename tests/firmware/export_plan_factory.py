"""Synthetic grasp plans for the exporter/upload tests (local NED about a Zurich home).

A smooth path: hover at 2 m, a curved approach to a grip point 1.2 m up, the gripper closing
at the grip time, a climb-away; or a zig-zag with many corners (for mission capacity tests).
Columns follow planning.plan_io (velocity/acceleration/jerk by differentiating the position).
"""

from __future__ import annotations

import numpy as np

from flatuav.geodesy import Home
from flatuav.planning.plan_io import REQUIRED_COLUMNS, Plan, PlanLimits, Task

HOME = {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_m": 488.0}


def _columns(t: np.ndarray, pos: np.ndarray, yaw: np.ndarray, gripper: np.ndarray) -> dict[str, np.ndarray]:
    vel = np.gradient(pos, t, axis=0)
    acc = np.gradient(vel, t, axis=0)
    jerk = np.gradient(acc, t, axis=0)
    cols = {"t": t}
    for k, axis in enumerate("xyz"):
        cols[axis] = pos[:, k]
        cols[f"v{axis}"] = vel[:, k]
        cols[f"a{axis}"] = acc[:, k]
        cols[f"j{axis}"] = jerk[:, k]
    cols["yaw"] = yaw
    cols["yaw_rate"] = np.gradient(yaw, t)
    cols["arm_angle"] = 0.6 * np.sin(np.pi * t / t[-1])
    cols["arm_rate"] = np.gradient(cols["arm_angle"], t)
    cols["gripper"] = gripper
    assert set(REQUIRED_COLUMNS) <= set(cols)
    return cols


def grasp_plan(duration_s: float = 8.0, rate_hz: float = 50.0, scale: float = 1.0) -> Plan:
    """Curved approach to a grip point, gripper closes at mid-time, climb away (NED metres)."""
    t = np.arange(0.0, duration_s + 1e-9, 1.0 / rate_hz)
    s = t / duration_s
    # minimum-jerk time law, a curved path in x/y, a dip to the grip height at s = 0.5
    u = 10 * s**3 - 15 * s**4 + 6 * s**5
    x = scale * 6.0 * u
    y = scale * 2.0 * np.sin(np.pi * u)
    z = -2.0 + 0.8 * np.exp(-(((u - 0.5) / 0.15) ** 2)) - 0.5 * u
    yaw = 0.5 * np.sin(np.pi * u)
    grip_index = int(np.argmin(np.abs(u - 0.5)))
    gripper = (np.arange(len(t)) >= grip_index).astype(float)
    task = Task(
        home=Home(**HOME),
        grip_point_ned_m=np.array([x[grip_index], y[grip_index], z[grip_index]]),
        grip_time_s=float(t[grip_index]),
        limits=PlanLimits(speed_m_s=4.0, climb_rate_m_s=3.0, descent_rate_m_s=3.0, accel_m_s2=5.0),
    )
    return Plan(samples=_columns(t, np.column_stack([x, y, z]), yaw, gripper), rate_hz=rate_hz, task=task)


def zigzag_plan(corners: int = 40, leg_m: float = 2.0, speed_m_s: float = 1.0, rate_hz: float = 50.0) -> Plan:
    """A zig-zag with ``corners`` sharp corners at 2 m height: RDP must keep every corner."""
    vertices = np.array([[i * 0.5, (i % 2) * leg_m, -2.0] for i in range(corners + 1)])
    seg = np.diff(vertices, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    total = float(seg_len.sum())
    t = np.arange(0.0, total / speed_m_s + 1e-9, 1.0 / rate_hz)
    dist = t * speed_m_s
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    pos = np.column_stack([np.interp(dist, cum, vertices[:, k]) for k in range(3)])
    return Plan(samples=_columns(t, pos, np.zeros_like(t), np.zeros_like(t)), rate_hz=rate_hz,
                task=Task(home=Home(**HOME)))


def wiggle_plan(periods: int = 200, amplitude_m: float = 0.3, wavelength_m: float = 1.0,
                speed_m_s: float = 0.5, rate_hz: float = 10.0) -> Plan:
    """A long sinusoidal weave at 2 m height (gentle: |a| ~ 2 m/s^2) with many waypoints."""
    length = periods * wavelength_m
    t = np.arange(0.0, length / speed_m_s + 1e-9, 1.0 / rate_hz)
    x = speed_m_s * t
    y = amplitude_m * np.sin(2 * np.pi * x / wavelength_m)
    pos = np.column_stack([x, y, np.full_like(t, -2.0)])
    return Plan(samples=_columns(t, pos, np.zeros_like(t), np.zeros_like(t)), rate_hz=rate_hz,
                task=Task(home=Home(**HOME)))
