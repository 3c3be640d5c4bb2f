"""Flight phases from PX4's ``vehicle_status`` (nav_state and arming_state), and their shading.
Times are seconds since boot, as in the reader's frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from flatuav.logs.flight_modes import NAV_STATE_NAMES

NAV_STATE_MISSION = 3
NAV_STATE_OFFBOARD = 14
ARMING_STATE_ARMED = 2

#: Shading colours per nav_state (light, so traces stay readable); others get grey.
_PHASE_COLOURS: dict[int, str] = {
    3: "#cfe3ff", 4: "#e8e8e8", 14: "#ffe0b3", 17: "#d5f5d5", 18: "#f5d5e8", 5: "#fff3b0",
    2: "#e0f0f0", 1: "#eae0f5", 0: "#f5e6d5", 15: "#f0f0d0",
}  # fmt: skip


@dataclass(frozen=True)
class Phase:
    """One stretch of constant flight mode: [start_s, end_s) in seconds since boot.

    ``mode`` is the autopilot's own name of the mode (ArduPilot ``AUTO``, PX4 ``Mission``; empty when
    the log gives only PX4's nav_state); ``nav_state`` is PX4's, or the PX4 nav_state the mode is
    related to (:data:`flatuav.logs.flight_modes.ARDUPILOT_NAV_STATE`; -1: no PX4 equivalent).
    """

    start_s: float
    end_s: float
    nav_state: int
    armed: bool
    mode: str = ""

    @property
    def name(self) -> str:
        """The autopilot's name for the mode ("AUTO", "Mission", "Offboard", ...)."""
        return self.mode or NAV_STATE_NAMES.get(self.nav_state, f"nav_state {self.nav_state}")

    @property
    def colour(self) -> str:
        """Shading colour for plots."""
        return _PHASE_COLOURS.get(self.nav_state, "#eeeeee")


def phases_from_status(status: pd.DataFrame | None, end_s: float | None = None) -> list[Phase]:
    """Split the log into phases of constant (flight mode, nav_state, armed).

    Parameters
    ----------
    status:
        ``vehicle_status`` frame (index s since boot) with ``nav_state`` and ``arming_state``, and
        ``flight_mode`` (the autopilot's mode names) for a MAVLink or DataFlash log.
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
    modes = status["flight_mode"].astype(str).to_numpy() if "flight_mode" in status else None
    changed = (np.diff(nav) != 0) | (np.diff(armed) != 0)
    if modes is not None:
        changed |= modes[1:] != modes[:-1]
    change = np.flatnonzero(changed) + 1
    starts = np.concatenate([[0], change])
    stops = np.concatenate([change, [len(t)]])
    last = float(end_s) if end_s is not None else float(t[-1])
    phases = []
    for i, j in zip(starts, stops, strict=True):
        stop_s = float(t[j]) if j < len(t) else max(last, float(t[-1]))
        phases.append(Phase(float(t[i]), stop_s, int(nav[i]), bool(armed[i]),
                            str(modes[i]) if modes is not None else ""))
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
