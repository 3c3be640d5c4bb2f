"""Velocity against the plan's bounds: vx, vy per axis, climb and descent rates.

Frames: PX4 local NED, m/s; climb rate = -vz, descent rate = +vz.

Limits: from the plan (``task.limits`` first, then ``constraints``; a constraint may be a number
or a dict with ``limit``), matched by key name: a horizontal bound (``*horizontal*``, ``*xy*``
or ``speed*``), ``*climb*``, ``*descent*``/``*descend*``. Without a plan horizontal speed is
checked against the paper's §5.2 value, vx and vy within ±1.5 m/s. The paper also states "v_z
within 3.5 m/s ~ 6 m/s", which cannot be a bound on a hovering grasp (it excludes zero); it is
not checked, the plan's climb/descent limits are.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from analysis.verdicts import Verdict

PAPER_VXY_M_S = 1.5


@dataclass
class VelocityLimits:
    """Bounds in m/s (None: not given) and where they come from."""

    horizontal_axis_m_s: float | None
    climb_m_s: float | None
    descent_m_s: float | None
    source: str


def _limit_value(value: Any) -> float | None:
    if isinstance(value, dict):
        value = value.get("limit", value.get("max"))
    if isinstance(value, int | float) and np.isfinite(value) and value > 0:
        return float(value)
    return None


def _find(tables: list[tuple[str, dict]], pattern: str, exclude: str | None = None
          ) -> tuple[float | None, str]:
    rx = re.compile(pattern, re.I)
    ex = re.compile(exclude, re.I) if exclude else None
    for where, table in tables:
        for key, value in table.items():
            if rx.search(str(key)) and not (ex and ex.search(str(key))):
                v = _limit_value(value)
                if v is not None:
                    return v, f"PLAN.json {where}.{key}"
    return None, ""


def velocity_limits(task: dict | None = None, constraints: dict | None = None) -> VelocityLimits:
    """The velocity bounds of a plan (see the module docstring for the key matching)."""
    tables = []
    if task and isinstance(task.get("limits"), dict):
        tables.append(("task.limits", task["limits"]))
    if constraints and isinstance(constraints, dict):
        tables.append(("constraints", constraints))
    vxy, src_xy = _find(tables, r"horizontal|v_?xy|speed_xy|^speed|^max_speed|^v_max",
                        r"climb|descen|vert|angular|yaw|arm|accel|rotor")
    climb, src_c = _find(tables, r"climb|ascen|v_?up")
    descent, src_d = _find(tables, r"descen|v_?down|sink")
    if vxy is None:
        vxy, src_xy = PAPER_VXY_M_S, "paper §5.2 (±1.5 m/s)"
    sources = "; ".join(s for s in (src_xy, src_c, src_d) if s)
    return VelocityLimits(vxy, climb, descent, sources)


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
    verdicts = []
    if limits.horizontal_axis_m_s is not None:
        src = limits.source.split(";")[0] if limits.source else ""
        verdicts += [
            Verdict.at_most("|vx|", vx, limits.horizontal_axis_m_s, "m/s", src),
            Verdict.at_most("|vy|", vy, limits.horizontal_axis_m_s, "m/s", src),
        ]
    if limits.climb_m_s is not None:
        verdicts.append(Verdict.at_most("climb rate (-vz)", climb, limits.climb_m_s, "m/s",
                                        "PLAN.json"))
    if limits.descent_m_s is not None:
        verdicts.append(Verdict.at_most("descent rate (vz)", descent, limits.descent_m_s, "m/s",
                                        "PLAN.json"))
    return VelocityResult(window_s, vx, vy, climb, descent, horiz, verdicts)
