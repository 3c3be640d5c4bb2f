"""Flight phases from PX4's ``vehicle_status`` (nav_state and arming_state), and their shading.
Times are seconds since boot, as in the reader's frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

#: PX4 ``vehicle_status.nav_state`` values (msg/VehicleStatus.msg, v1.14).
NAV_STATE_NAMES: dict[int, str] = {
    0: "Manual", 1: "Altitude", 2: "Position", 3: "Mission", 4: "Hold", 5: "Return",
    6: "Position slow", 10: "Acro", 12: "Descend", 13: "Termination", 14: "Offboard",
    15: "Stabilized", 17: "Takeoff", 18: "Land", 19: "Follow target", 20: "Precision land",
    21: "Orbit", 22: "VTOL takeoff",
}  # fmt: skip
NAV_STATE_MISSION = 3
NAV_STATE_OFFBOARD = 14
ARMING_STATE_ARMED = 2

#: Shading colours per nav_state (light, so traces stay readable); others get grey.
_PHASE_COLOURS: dict[int, str] = {
    3: "#cfe3ff", 4: "#e8e8e8", 14: "#ffe0b3", 17: "#d5f5d5", 18: "#f5d5e8", 5: "#fff3b0",
    2: "#e0f0f0", 1: "#eae0f5", 0: "#f5e6d5", 15: "#f0f0d0",
}  # fmt: skip


#: PX4 custom_mode (MAVLink HEARTBEAT) -> nav_state, from PX4's src/modules/commander/
#: px4_custom_mode.h: custom_mode = main_mode << 16 | sub_mode << 24.
_MAIN_MODE_NAV = {1: 0, 2: 1, 3: 2, 5: 10, 6: 14, 7: 15}  # MANUAL ALTCTL POSCTL ACRO OFFBOARD STAB
_AUTO_SUB_NAV = {2: 17, 3: 4, 4: 3, 5: 5, 6: 18, 8: 19, 9: 20, 10: 22}  # TAKEOFF LOITER MISSION ...


def nav_state_from_custom_mode(custom_mode: np.ndarray) -> np.ndarray:
    """PX4 nav_state from MAVLink HEARTBEAT ``custom_mode`` (-1 where unknown)."""
    cm = np.asarray(custom_mode, dtype=np.int64)
    main, sub = (cm >> 16) & 0xFF, (cm >> 24) & 0xFF
    out = np.full(cm.shape, -1, dtype=np.int64)
    for m, nav in _MAIN_MODE_NAV.items():
        out[main == m] = nav
    out[(main == 3) & (sub == 1)] = 21  # POSCTL_ORBIT
    for sm, nav in _AUTO_SUB_NAV.items():
        out[(main == 4) & (sub == sm)] = nav
    return out


@dataclass(frozen=True)
class Phase:
    """One stretch of constant nav_state: [start_s, end_s) in seconds since boot."""

    start_s: float
    end_s: float
    nav_state: int
    armed: bool

    @property
    def name(self) -> str:
        """PX4's name for the nav_state ("Mission", "Offboard", ...)."""
        return NAV_STATE_NAMES.get(self.nav_state, f"nav_state {self.nav_state}")

    @property
    def colour(self) -> str:
        """Shading colour for plots."""
        return _PHASE_COLOURS.get(self.nav_state, "#eeeeee")


def phases_from_status(status: pd.DataFrame | None, end_s: float | None = None) -> list[Phase]:
    """Split the log into phases of constant (nav_state, armed).

    Parameters
    ----------
    status:
        ``vehicle_status`` frame (index s since boot) with ``nav_state`` and ``arming_state``.
        None or empty gives no phases.
    end_s:
        End of the last phase (the log's end); default the last status sample.

    Notes
    -----
    Names follow PX4's ``msg/VehicleStatus.msg`` (v1.14–v1.16): NAVIGATION_STATE_* and ARMING_STATE_*
    (ARMED = 2 in every version).
    """
    if status is None or len(status) == 0 or "nav_state" not in status:
        return []
    t = status.index.to_numpy(dtype=float)
    nav = status["nav_state"].to_numpy().astype(int)
    if "arming_state" in status:
        armed = status["arming_state"].to_numpy().astype(int) == ARMING_STATE_ARMED
    else:
        armed = np.zeros(len(t), dtype=bool)
    change = np.flatnonzero((np.diff(nav) != 0) | (np.diff(armed) != 0)) + 1
    starts = np.concatenate([[0], change])
    stops = np.concatenate([change, [len(t)]])
    last = float(end_s) if end_s is not None else float(t[-1])
    phases = []
    for i, j in zip(starts, stops, strict=True):
        stop_s = float(t[j]) if j < len(t) else max(last, float(t[-1]))
        phases.append(Phase(float(t[i]), stop_s, int(nav[i]), bool(armed[i])))
    return phases


def armed_intervals(phases: list[Phase]) -> list[tuple[float, float]]:
    """Merged [start, end] intervals (s) during which the vehicle was armed."""
    out: list[tuple[float, float]] = []
    for p in phases:
        if not p.armed:
            continue
        if out and abs(out[-1][1] - p.start_s) < 1e-9:
            out[-1] = (out[-1][0], p.end_s)
        else:
            out.append((p.start_s, p.end_s))
    return out


def first_phase_start(phases: list[Phase], nav_state: int, armed_only: bool = True) -> float | None:
    """Start time (s) of the first phase with ``nav_state`` (armed, unless told otherwise)."""
    for p in phases:
        if p.nav_state == nav_state and (p.armed or not armed_only):
            return p.start_s
    return None


def shade_phases(ax, phases: list[Phase], label: bool = True) -> None:
    """Shade each armed phase on a matplotlib time axis (x in s since boot), named at the top.

    Disarmed stretches are left white; the nav_state name is written once per phase that is wide
    enough to hold it.
    """
    if not phases:
        return
    from matplotlib.collections import PolyCollection
    from matplotlib.transforms import blended_transform_factory

    x0, x1 = ax.get_xlim()
    span = max(x1 - x0, 1e-9)
    armed = [p for p in phases if p.armed]
    if not armed:
        return
    # one collection for all phases (a long log has hundreds; one axvspan each is slow)
    boxes = [[(p.start_s, 0.0), (p.end_s, 0.0), (p.end_s, 1.0), (p.start_s, 1.0)] for p in armed]
    ax.add_collection(PolyCollection(
        boxes, facecolors=[p.colour for p in armed], edgecolors="none", alpha=0.6, zorder=0,
        transform=blended_transform_factory(ax.transData, ax.transAxes)), autolim=False)
    if label:
        for p in armed:
            if (p.end_s - p.start_s) / span > 0.06:
                ax.text((p.start_s + p.end_s) / 2, 0.98, p.name, transform=ax.get_xaxis_transform(),
                        ha="center", va="top", fontsize=7, color="#555555", clip_on=True)
    ax.set_xlim(x0, x1)
