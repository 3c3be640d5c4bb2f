"""Which alignment a plan comparison uses, and where the manoeuvre is in the log.
Frames: PX4 local NED (m), time s since boot.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from .flight_data import FlightData
from .metrics_tracking import manoeuvre_start
from .phases import NAV_STATE_MISSION, NAV_STATE_NAMES, NAV_STATE_OFFBOARD
from .summary import in_air_intervals

#: A point counts as reached when the vehicle enters a ball of this radius around it, m (about
#: PX4's mission acceptance: the item's acceptance radius, 0.3-1 m for our and MAVSDK's missions,
#: and ``NAV_MC_ALT_RAD`` 0.8 m vertically) ...
REACH_RADIUS_M = 1.0
#: ... widened to the closest approach + this margin when the vehicle never came that close
#: (PX4 ends a take-off up to ~0.9 m below its target and holds there), m ...
REACH_MARGIN_M = 0.25
#: ... but never beyond this: farther away the point was not reached, m.
MAX_REACH_RADIUS_M = 3.0
#: A PX4 mission_result "item reached" event belongs to a plan point when the vehicle was within
#: this distance of it at that instant, m.
MISSION_MATCH_M = 3.0

ALIGN_CHOICES = ("time", "geometry")
#: The plan's clock is taken to start where the setpoints leave the plan's first point by this, m.
DEPART_M = 0.05
#: ... and that start is kept only if the setpoints then follow the plan within this RMS, m.
SETPOINT_MATCH_RMS_M = 1.0


@dataclass
class Manoeuvre:
    """The plan's manoeuvre as flown: [start_s, end_s] s since boot and how it was found."""

    start_s: float
    end_s: float
    source: str
    phase: str
    start_distance_m: float  # vehicle to the plan's first point at start_s
    end_distance_m: float  # vehicle to the plan's last point at end_s

    @property
    def duration_s(self) -> float:
        """Flown duration of the manoeuvre, s."""
        return self.end_s - self.start_s


@dataclass
class Alignment:
    """How the plan is put on the log's clock: ``mode`` "time" or "geometry", and why."""

    mode: str
    reason: str
    t0_s: float
    t0_reason: str
    manoeuvre: Manoeuvre | None = None
    notes: list[str] = field(default_factory=list)


def phase_span(fd: FlightData, nav_state: int) -> tuple[float, float] | None:
    """[first start, last end] (s) of the armed phases with ``nav_state``, or None."""
    spans = [(p.start_s, p.end_s) for p in fd.phases if p.nav_state == nav_state and p.armed]
    if not spans:
        return None
    return spans[0][0], spans[-1][1]


def _positions(fd: FlightData, window: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    t = fd.position.index.to_numpy(float)
    sel = (t >= window[0]) & (t <= window[1])
    return t[sel], fd.position[["x", "y", "z"]].to_numpy(float)[sel]


def _entries(inside: np.ndarray) -> np.ndarray:
    """Indices where ``inside`` turns true (index 0 counts when it starts true)."""
    prev = np.concatenate([[False], inside[:-1]])
    return np.flatnonzero(inside & ~prev)


def _reach_radius(dist: np.ndarray) -> float | None:
    closest = float(np.min(dist))
    radius = max(REACH_RADIUS_M, closest + REACH_MARGIN_M)
    return radius if radius <= MAX_REACH_RADIUS_M else None


def by_position(t: np.ndarray, xyz: np.ndarray, first: np.ndarray, last: np.ndarray,
                phase: str) -> tuple[Manoeuvre | None, str]:
    """Manoeuvre from positions: first entry into the first point's ball, last entry into the
    last point's ball (so a closed loop, first point = last point, ends when it comes back).

    Returns the manoeuvre (None if not found) and a sentence saying what was found or not.
    """
    if len(t) < 2:
        return None, f"{phase}: fewer than 2 position samples"
    d_first = np.linalg.norm(xyz - first, axis=1)
    d_last = np.linalg.norm(xyz - last, axis=1)
    r_first, r_last = _reach_radius(d_first), _reach_radius(d_last)
    if r_first is None:
        return None, (f"{phase}: the vehicle never came within {MAX_REACH_RADIUS_M:g} m of the "
                      f"plan's first point (closest {np.min(d_first):.2f} m)")
    if r_last is None:
        return None, (f"{phase}: the vehicle never came within {MAX_REACH_RADIUS_M:g} m of the "
                      f"plan's last point (closest {np.min(d_last):.2f} m)")
    i0 = int(_entries(d_first <= r_first)[0])
    i1 = int(_entries(d_last <= r_last)[-1])
    if i1 <= i0:
        return None, (f"{phase}: the vehicle did not reach the plan's last point after its first "
                      "point")
    source = (f"flown position: entered {r_first:.2f} m of the plan's first point at "
              f"{t[i0]:.2f} s, last entered {r_last:.2f} m of its last point at {t[i1]:.2f} s")
    return Manoeuvre(float(t[i0]), float(t[i1]), source, phase, float(d_first[i0]),
                     float(d_last[i1])), source


def by_mission_progress(reached: pd.Series, t: np.ndarray, xyz: np.ndarray, first: np.ndarray,
                        last: np.ndarray, window: tuple[float, float],
                        phase: str) -> tuple[Manoeuvre | None, str]:
    """Manoeuvre from PX4's ``mission_result.seq_reached``: the first item PX4 accepted near the
    plan's first point, to the last item it accepted near the plan's last point."""
    times = reached.index.to_numpy(float)
    seq = reached.to_numpy(int)
    new = np.concatenate([[True], seq[1:] != seq[:-1]]) & (seq >= 0)
    sel = new & (times >= window[0] - 0.5) & (times <= window[1] + 0.5)
    ev_t, ev_seq = times[sel], seq[sel]
    if len(ev_t) < 2 or len(t) < 2:
        return None, f"{phase}: fewer than 2 mission items reached (mission_result)"
    pos = np.column_stack([np.interp(ev_t, t, xyz[:, k]) for k in range(3)])
    d_first = np.linalg.norm(pos - first, axis=1)
    d_last = np.linalg.norm(pos - last, axis=1)
    starts = np.flatnonzero(d_first <= MISSION_MATCH_M)
    if starts.size == 0:
        return None, (f"{phase}: no mission item was reached within {MISSION_MATCH_M:g} m of the "
                      "plan's first point (mission_result)")
    i0 = int(starts[0])
    ends = np.flatnonzero((d_last <= MISSION_MATCH_M) & (np.arange(len(ev_t)) > i0))
    if ends.size == 0:
        return None, (f"{phase}: no mission item after item {ev_seq[i0]} was reached within "
                      f"{MISSION_MATCH_M:g} m of the plan's last point (mission_result)")
    i1 = int(ends[-1])
    source = (f"PX4 mission progress (mission_result.seq_reached): item {ev_seq[i0]} reached at "
              f"{ev_t[i0]:.2f} s ({d_first[i0]:.2f} m from the plan's first point) to item "
              f"{ev_seq[i1]} at {ev_t[i1]:.2f} s ({d_last[i1]:.2f} m from its last point)")
    return Manoeuvre(float(ev_t[i0]), float(ev_t[i1]), source, phase, float(d_first[i0]),
                     float(d_last[i1])), source


def find_manoeuvre(fd: FlightData, plan_xyz: np.ndarray, window: tuple[float, float],
                   phase: str) -> tuple[Manoeuvre | None, list[str]]:
    """The manoeuvre inside ``window``: by PX4's mission progress when logged, else by position.

    Parameters
    ----------
    plan_xyz:
        (M, 3) planned positions in the log's NED frame (already shifted), m.
    """
    if fd.position is None:
        return None, [f"{phase}: no vehicle_local_position"]
    t, xyz = _positions(fd, window)
    first, last = plan_xyz[0], plan_xyz[-1]
    said = []
    if fd.mission_reached is not None and len(fd.mission_reached):
        m, text = by_mission_progress(fd.mission_reached, t, xyz, first, last, window, phase)
        if m is not None:
            return m, []
        said.append(text + "; using the flown positions")
    m, text = by_position(t, xyz, first, last, phase)
    return m, ([] if m is not None else said + [text])


def t0_from_setpoints(fd: FlightData, plan_t: np.ndarray, plan_xyz: np.ndarray,
                      window: tuple[float, float]) -> tuple[float, str] | None:
    """Log time of plan t = 0 from the position setpoints of an Offboard flight, or None.

    The setpoints may first bring the vehicle to the plan's first point and hold it there before
    the plan's clock starts. The plan starts at rest, so its clock is found where the setpoints,
    having reached the plan's first point, leave it by :data:`DEPART_M`, minus the plan time at
    which the plan itself has moved that far. Kept only if the setpoints then follow the plan
    within :data:`SETPOINT_MATCH_RMS_M` RMS.
    """
    sp = fd.position_sp
    if sp is None or len(sp) < 2:
        return None
    t = sp.index.to_numpy(float)
    sel = (t >= window[0]) & (t <= window[1])
    if sel.sum() < 2:
        return None
    t, xyz = t[sel], sp[["x", "y", "z"]].to_numpy(float)[sel]
    d = np.linalg.norm(xyz - plan_xyz[0], axis=1)
    at = np.flatnonzero(d <= DEPART_M)
    plan_d = np.linalg.norm(plan_xyz - plan_xyz[0], axis=1)
    plan_moves = np.flatnonzero(plan_d > DEPART_M)
    if at.size == 0 or plan_moves.size == 0:
        return None
    leaves = np.flatnonzero((d > DEPART_M) & (np.arange(len(d)) > at[0]))
    if leaves.size == 0:
        return None
    k, j = int(leaves[0]), int(plan_moves[0])
    # interpolate both crossings of DEPART_M
    u = (DEPART_M - d[k - 1]) / max(d[k] - d[k - 1], 1e-12)
    t_leave = t[k - 1] + u * (t[k] - t[k - 1])
    v = (DEPART_M - plan_d[j - 1]) / max(plan_d[j] - plan_d[j - 1], 1e-12) if j > 0 else 0.0
    tau = plan_t[j - 1] + v * (plan_t[j] - plan_t[j - 1]) if j > 0 else plan_t[0]
    t0 = float(t_leave - tau)
    inside = (plan_t + t0 >= t[0]) & (plan_t + t0 <= t[-1])
    if inside.sum() < 2:
        return None
    sp_at = np.column_stack([np.interp(plan_t[inside] + t0, t, xyz[:, c]) for c in range(3)])
    rms = float(np.sqrt(np.mean(np.sum((sp_at - plan_xyz[inside]) ** 2, axis=1))))
    if rms > SETPOINT_MATCH_RMS_M:
        return None
    return t0, (f"the position setpoints leave the plan's first point at {t_leave:.2f} s "
                f"(the plan does at t = {tau:.2f} s) and then follow the plan within "
                f"{rms:.3f} m RMS")


def choose_alignment(fd: FlightData, plan_xyz: np.ndarray, offset_s: float | None = None,
                     align: str | None = None, plan_t: np.ndarray | None = None) -> Alignment:
    """Decide the alignment from the log's flight modes (``vehicle_status.nav_state``).

    Order: ``--align time`` or a given ``offset_s``: time. ``--align geometry``: the manoeuvre in
    the Mission phase, else Offboard, else the time in the air. Automatic: an Offboard phase in
    which the plan's first and last points are reached → time, from the Offboard start; else a
    Mission phase in which they are → geometry; else time from the Offboard, Mission or arming
    start (as before), with a note why the manoeuvre was not found. For time alignment in an
    Offboard phase, plan t = 0 comes from the setpoints when they show it
    (:func:`t0_from_setpoints`, needs ``plan_t``), else the Offboard start.

    Notes
    -----
    An Offboard flight follows the plan's setpoints on
    the plan's clock, so the plan is compared at equal times ("time"). A Mission flight is flown by PX4
    between waypoints on its own timing, so it is compared by geometry ("geometry") over the
    manoeuvre: from reaching the plan's first point to reaching its last. The manoeuvre is found from
    PX4's own mission progress (``mission_result.seq_reached``: the times PX4 accepted each item) when
    it is logged, else from the flown positions (entering a ball around each point).
    """
    if align is not None and align not in ALIGN_CHOICES:
        raise ValueError(f"align must be one of {ALIGN_CHOICES}, got {align!r}")
    t_start, t_reason = manoeuvre_start(fd.phases, offset_s, fd.start_s)
    if align == "time" or (align is None and offset_s is not None):
        why = "asked for (--align time)" if align == "time" else "a plan start was given (--offset)"
        return Alignment("time", why, t_start, t_reason)
    spans = {s: phase_span(fd, s) for s in (NAV_STATE_OFFBOARD, NAV_STATE_MISSION)}
    notes: list[str] = []
    found: dict[int, Manoeuvre] = {}
    for state, span in spans.items():
        if span is not None:
            m, why_not = find_manoeuvre(fd, plan_xyz, span, f"{NAV_STATE_NAMES[state]} phase")
            notes += why_not
            if m is not None:
                found[state] = m
    if align == "geometry":
        m = found.get(NAV_STATE_MISSION) or found.get(NAV_STATE_OFFBOARD)
        if m is None:
            air, _ = in_air_intervals(fd)
            if air:
                m, why_not = find_manoeuvre(fd, plan_xyz, (air[0][0], air[-1][1]), "time in the air")
                notes += why_not
        if m is not None:
            return Alignment("geometry", "asked for (--align geometry)", m.start_s,
                             f"reaching the plan's first point ({m.source})", m)
        return Alignment("time", "asked for geometry, but the manoeuvre was not found in the log",
                         t_start, t_reason, None, notes)
    if NAV_STATE_OFFBOARD in found:
        m = found[NAV_STATE_OFFBOARD]
        if plan_t is not None:
            from_sp = t0_from_setpoints(fd, plan_t, plan_xyz, spans[NAV_STATE_OFFBOARD])
            if from_sp is not None:
                t_start, t_reason = from_sp
        return Alignment("time", "the plan was flown in Offboard (vehicle_status.nav_state 14): "
                         "the vehicle followed the plan's setpoints on the plan's clock, so flown and "
                         "planned positions are compared at equal times", t_start, t_reason, m)
    if NAV_STATE_MISSION in found:
        m = found[NAV_STATE_MISSION]
        return Alignment("geometry", "the plan was flown as a Mission (vehicle_status.nav_state 3): "
                         "the autopilot flies from waypoint to waypoint on its own timing, so the flight is "
                         "compared by geometry, from reaching the plan's first point to reaching "
                         "its last", m.start_s, f"reaching the plan's first point ({m.source})", m)
    if spans[NAV_STATE_MISSION] is not None and spans[NAV_STATE_OFFBOARD] is None:
        notes.append("manoeuvre not found in the Mission phase: compared by time from the "
                     "Mission start, which PX4 does not keep (the time-aligned error is not "
                     "meaningful)")
    return Alignment("time", "no Offboard or Mission phase in which the plan was flown; compared "
                     "at equal times", t_start, t_reason, None, notes)
