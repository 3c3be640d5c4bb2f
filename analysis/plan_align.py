"""Put a PLAN.json on the log's clock and in the log's local frame.
Frames: plan local NED at its ``task.home`` -> log local NED at the estimator origin; time s since boot.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from flatuav.geodesy import Home
from flatuav.planning.plan_io import Plan

#: Beyond this the plan's home and the log's origin are taken as different sites (no shift), m.
MAX_HOME_SHIFT_M = 1000.0


@dataclass
class AlignedPlan:
    """A plan on the log clock: ``frame`` indexed by s since boot, columns x y z vx vy vz [...]."""

    frame: pd.DataFrame
    t0_s: float
    t0_reason: str
    shift_ned_m: np.ndarray
    grip_point_ned_m: np.ndarray | None
    grip_time_s: float | None  # log time of the grip
    obstacles: list[dict[str, Any]]
    waypoints_ned_m: np.ndarray | None
    notes: list[str] = field(default_factory=list)
    time_scale: float = 1.0  # log seconds per plan second (geometry alignment: the time stretch)

    @property
    def window_s(self) -> tuple[float, float]:
        """(start, end) of the plan in log time, s since boot."""
        return float(self.frame.index[0]), float(self.frame.index[-1])

    @property
    def t_rel_s(self) -> np.ndarray:
        """Plan times from manoeuvre start (the plan's own ``t``), s."""
        return (self.frame.index.to_numpy(float) - self.t0_s) / self.time_scale

    @property
    def position_ned_m(self) -> np.ndarray:
        """(M, 3) planned positions in the log's local NED, m."""
        return self.frame[["x", "y", "z"]].to_numpy(float)


def _enu_to_ned(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def home_shift_ned(plan_home: Home | None,
                   log_origin: tuple[float, float, float] | None) -> np.ndarray | None:
    """NED offset (m) of the plan's home in the log's local frame, or None if either is unknown.

    ``log_origin`` is the log's local origin (lat deg, lon deg, alt m AMSL)."""
    if log_origin is None or plan_home is None:
        return None
    import pymap3d

    n, e, d = pymap3d.geodetic2ned(plan_home.lat_deg, plan_home.lon_deg, plan_home.alt_m, *log_origin)
    return np.array([n, e, d], dtype=float)


def align_plan(plan: Plan, t0_s: float, t0_reason: str,
               log_origin: tuple[float, float, float] | None = None,
               time_scale: float = 1.0,
               home_down_m: float | None = None) -> AlignedPlan | None:
    """The plan in log time and the log's frame; None (with no partial result) for unknown frames.

    Parameters
    ----------
    plan:
        From :func:`flatuav.planning.plan_io.load_plan`.
    t0_s:
        Log time (s since boot) of plan t = 0.
    log_origin:
        (lat deg, lon deg, alt m) of the log's local NED origin, if known.
    time_scale:
        Plan time is stretched by this factor on the log clock (geometry alignment of a mission
        flight: flown / planned duration, so the plan's overlays span the flown manoeuvre);
        velocities are divided by it. 1 for time alignment.
    home_down_m:
        If given, z (NED, m) in the log's frame of the plan's origin, replacing the vertical part
        of the home shift: a mission's altitudes are relative to the vehicle's home (the take-off
        point), whatever the plan's home altitude says.

    Notes
    -----
    Time: plan ``t`` (s from the manoeuvre start) + ``t0`` (log time of the start, s since boot).
    Frame: the plan is local NED at its ``task.home``; the log is local NED at the estimator origin
    (``vehicle_local_position.ref_lat/ref_lon/ref_alt``). When both are known and differ, the plan is
    shifted by the NED offset of its home in the log's frame (pymap3d, WGS-84). A plan in ENU is
    converted (x_ned = y_enu, y_ned = x_enu, z_ned = -z_enu); any other frame is not compared, with a
    note. Obstacles and the grip point get the same shift. Homes more than 1 km apart mean another
    site (a SITL default origin, say): then no shift is applied and a note says so.
    """
    frame_name = str(plan.frame).upper()
    if frame_name not in ("NED", "ENU"):
        return None
    notes: list[str] = []
    s = plan.samples
    pos = plan.position_ned_m
    vel = plan.velocity_ned_m_s
    conv = (lambda v: v) if frame_name == "NED" else _enu_to_ned
    if frame_name == "ENU":
        pos, vel = _enu_to_ned(pos), _enu_to_ned(vel)
        notes.append("plan frame ENU converted to NED")
    task = plan.task
    shift = home_shift_ned(task.home, log_origin)
    if shift is not None and np.linalg.norm(shift) > MAX_HOME_SHIFT_M:
        notes.append(f"plan home is {np.linalg.norm(shift) / 1000:.0f} km from the log's local "
                     "origin (another site): compared as if both origins were the same point")
        shift = None
    if shift is None:
        shift = np.zeros(3)
    if home_down_m is not None:
        if abs(shift[2] - home_down_m) > 1e-3:
            notes.append(f"plan heights taken above the take-off point (mission altitudes are "
                         f"relative to home): vertical shift D {home_down_m:.2f} m instead of "
                         f"{shift[2]:.2f} m from the home altitudes")
        shift = np.array([shift[0], shift[1], home_down_m])
    if np.linalg.norm(shift) > 1e-3:
        notes.append("plan shifted by its home's offset in the log frame: "
                     f"N {shift[0]:.2f} m, E {shift[1]:.2f} m, D {shift[2]:.2f} m")
    t_log = np.asarray(s["t"], dtype=float) * time_scale + t0_s
    vel = vel / time_scale
    cols = {"x": pos[:, 0] + shift[0], "y": pos[:, 1] + shift[1], "z": pos[:, 2] + shift[2],
            "vx": vel[:, 0], "vy": vel[:, 1], "vz": vel[:, 2]}
    for name in ("roll", "pitch", "yaw", "gripper", "arm_angle"):
        if name in s:
            cols[name] = np.asarray(s[name], dtype=float)
    df = pd.DataFrame(cols, index=pd.Index(t_log, name="t_s"))
    grip = task.grip_point_ned_m
    grip_ned = conv(grip) + shift if grip is not None else None
    grip_t = task.grip_time_s
    obstacles = []
    for o in task.obstacles:
        ob = o.to_dict()
        n = len(o.center_ned_m)  # 2 for a vertical cylinder (x, y), 3 for a sphere
        centre = np.zeros(3)
        centre[:n] = o.center_ned_m
        ob["center"] = (conv(centre) + shift)[:n].tolist()
        if o.kind == "cylinder":
            z_lo, z_hi = (-o.z_max_m, -o.z_min_m) if frame_name == "ENU" else (o.z_min_m, o.z_max_m)
            ob["z_min"], ob["z_max"] = z_lo + shift[2], z_hi + shift[2]
        obstacles.append(ob)
    wps = task.waypoints_ned_m
    wps_ned = conv(wps) + shift if len(wps) else None
    return AlignedPlan(df, t0_s, t0_reason, shift, grip_ned,
                       float(grip_t) * time_scale + t0_s if grip_t is not None else None,
                       obstacles, wps_ned, notes, time_scale)
