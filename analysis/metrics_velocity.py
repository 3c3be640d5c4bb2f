"""Velocity against the plan's bounds: vx, vy per axis, climb and descent rates.
Frames: PX4 local NED, m/s; climb rate = -vz, descent rate = +vz.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

if TYPE_CHECKING:  # pragma: no cover
    from flatuav.planning.constraints import ConstraintCheck
    from flatuav.planning.plan_io import PlanLimits

from .verdicts import Verdict

PAPER_VXY_M_S = 1.5


@dataclass
class VelocityLimits:
    """Bounds in m/s (None: not given) and where each comes from."""

    vx_m_s: float | None = PAPER_VXY_M_S
    vy_m_s: float | None = PAPER_VXY_M_S
    speed_m_s: float | None = None
    climb_m_s: float | None = None
    descent_m_s: float | None = None
    sources: dict[str, str] = field(default_factory=dict)

    @property
    def horizontal_axis_m_s(self) -> float | None:
        """The per-axis bound drawn on the vx/vy plots (the larger of the two)."""
        vals = [v for v in (self.vx_m_s, self.vy_m_s) if v is not None]
        return max(vals) if vals else None


def velocity_limits(limits: PlanLimits | None = None,
                    constraints: Mapping[str, ConstraintCheck] | None = None) -> VelocityLimits:
    """The velocity bounds of a plan (``task.limits``, then a constraint of the same name, see
    Notes); the paper's ±1.5 m/s default.

    Notes
    -----
    Limits: from the plan's ``task.limits`` (written by ``planning.limits.Limits``: ``vx_max_m_s``,
    ``vy_max_m_s`` per axis, ``speed_m_s`` on the 3-D norm, ``climb_rate_m_s``, ``descent_rate_m_s``),
    then a ``constraints`` entry of that name (its ``limit``). vx and vy are checked per axis against the
    plan's ``vx_max_m_s``/``vy_max_m_s`` when given, else against the paper's §5.2 value, ±1.5 m/s.
    The paper also states "v_z within 3.5 m/s ~ 6 m/s", which cannot be a bound on a hovering grasp
    (it excludes zero); it is not checked, the plan's climb/descent limits are.
    """
    lim = VelocityLimits(sources={"vx": "paper §5.2", "vy": "paper §5.2"})
    for attr, key in (("vx_m_s", "vx_max_m_s"), ("vy_m_s", "vy_max_m_s"), ("speed_m_s", "speed_m_s"),
                      ("climb_m_s", "climb_rate_m_s"), ("descent_m_s", "descent_rate_m_s")):
        check = (constraints or {}).get(key)
        found = [("task.limits", None if limits is None else getattr(limits, key)),
                 ("constraints", None if check is None else check.limit)]
        for where, value in found:
            if value is not None and np.isfinite(value) and value > 0:
                setattr(lim, attr, value)
                lim.sources[attr.removesuffix("_m_s")] = f"PLAN.json {where}.{key}"
                break
    return lim


@dataclass
class VelocityResult:
    """Max speeds in the window (m/s) and their verdicts."""

    window_s: tuple[float, float]
    max_abs_vx: float
    max_abs_vy: float
    max_climb: float
    max_descent: float
    max_horizontal: float
    verdicts: list[Verdict]


def velocity_metrics(position: pd.DataFrame, window_s: tuple[float, float],
                     limits: VelocityLimits) -> VelocityResult | None:
    """Velocity extremes of ``position`` (columns ``vx vy vz``) in ``window_s`` and verdicts.

    Returns None when the frame has no velocity columns or no sample in the window.
    """
    if not all(c in position for c in ("vx", "vy", "vz")):
        return None
    t = position.index.to_numpy(dtype=float)
    sel = (t >= window_s[0]) & (t <= window_s[1])
    if not np.any(sel):
        return None
    v = position[["vx", "vy", "vz"]].to_numpy(dtype=float)[sel]
    vx, vy = float(np.nanmax(np.abs(v[:, 0]))), float(np.nanmax(np.abs(v[:, 1])))
    climb = float(max(0.0, np.nanmax(-v[:, 2])))
    descent = float(max(0.0, np.nanmax(v[:, 2])))
    horiz = float(np.nanmax(np.hypot(v[:, 0], v[:, 1])))
    speed = float(np.nanmax(np.linalg.norm(v, axis=1)))
    src = limits.sources
    checks = [("|vx|", vx, limits.vx_m_s, "vx"), ("|vy|", vy, limits.vy_m_s, "vy"),
              ("speed |v|", speed, limits.speed_m_s, "speed"),
              ("climb rate (-vz)", climb, limits.climb_m_s, "climb"),
              ("descent rate (vz)", descent, limits.descent_m_s, "descent")]
    verdicts = [Verdict.at_most(name, value, limit, "m/s", src.get(key, ""))
                for name, value, limit, key in checks if limit is not None]
    return VelocityResult(window_s, vx, vy, climb, descent, horiz, verdicts)
