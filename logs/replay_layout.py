"""The replay's layout (Rerun blueprint): 3D scene first, linked time panels beside it."""

from __future__ import annotations

import numpy as np
import rerun.blueprint as rrb
from rerun.encodings import TimeRange, TimeRangeBoundary

TIMELINE = "time"


def _has(entities, prefix: str) -> bool:
    return any(path == prefix or path.startswith(prefix + "/") for path in entities)


def _time_axis(time_range_s) -> rrb.TimeAxis:
    if time_range_s is None:
        return rrb.TimeAxis(link="LinkToGlobal")
    t0, t1 = time_range_s
    return rrb.TimeAxis(link="LinkToGlobal", view_range=TimeRange(
        start=TimeRangeBoundary.absolute(seconds=t0), end=TimeRangeBoundary.absolute(seconds=t1)))


#: (panel title with units, origin, contents or None for ``$origin/**``, y range or None)
PANELS: dict[str, list[tuple[str, str, str | None, tuple[float, float] | None]]] = {
    "flight": [
        ("roll, pitch vs setpoint (deg)", "plots/attitude", None, None),
        ("yaw vs setpoint (deg)", "plots/yaw", None, (-180.0, 180.0)),
        ("body rates p q r vs setpoint (deg/s, FRD)", "plots/rates", None, None),
        ("motors and thrust setpoint (0..1)", "plots/motors", None, None),
    ],
    "position": [
        *[(f"{a} (m, NED): flown, setpoint, plan", f"plots/position/{a}", None, None)
          for a in "xyz"],
        ("tracking error (m); gripper tip to object (m)", "plots", "$origin/tracking/**|$origin/grip/**", None),
    ],
    "velocity": [(f"v{a} (m/s, NED): flown, setpoint, plan", f"plots/velocity/{a}", None, None)
                 for a in "xyz"],
    "arm": [
        ("arm angle alpha vs setpoint, plan (deg, about body y)", "plots/arm/angle", None, None),
        ("gripper (0 open .. 1 closed)", "plots/arm/gripper", None, (-0.05, 1.05)),
        ("arm joint torque (N m)", "plots/arm/torque", None, None),
        ("servo pulses vs setpoint (µs)", "plots/arm/servo", None, None),
    ],
    "power & EKF": [
        ("battery voltage (V)", "plots/battery", "$origin/voltage", None),
        ("battery remaining (%)", "plots/battery", "$origin/remaining", None),
        ("EKF2 innovation test ratios (< 1 passes)", "plots/estimator", None, None),
    ],
}


def _panel_has_data(entities, origin: str, contents: str | None) -> bool:
    if contents is None:
        return _has(entities, origin)
    paths = [c.strip().replace("$origin", "/" + origin).lstrip("/").removesuffix("/**")
             for c in contents.split("|")]
    return any(_has(entities, p) for p in paths)


def _opening_eye(bounds, follow: bool) -> rrb.EyeControls3D | None:
    """Orbit camera looking at the middle of the flown path and plan from the side of its longer
    horizontal span, above (NED: up is -z), far enough to see all of it; optionally tracking the
    vehicle."""
    if bounds is None:
        return rrb.EyeControls3D(tracking_entity="world/vehicle") if follow else None
    low, high = np.asarray(bounds[0], dtype=float), np.asarray(bounds[1], dtype=float)
    centre = (low + high) / 2
    extent = max(float(np.max(high - low)), 2.0)
    span = high - low
    side = [-0.35, -1.0, -0.45] if span[0] >= span[1] else [-1.0, 0.35, -0.45]
    position = centre + extent * np.array(side)  # across the longer horizontal span
    return rrb.EyeControls3D(kind="Orbital", position=position.tolist(),
                             look_target=centre.tolist(), eye_up=[0.0, 0.0, -1.0],
                             tracking_entity="world/vehicle" if follow else None)


def replay_blueprint(summary, follow: bool = False) -> rrb.Blueprint:
    """The layout for what ``summary`` (a :class:`~.replay.ReplaySummary`) holds.

    Parameters
    ----------
    summary:
        What the replay logged: ``entities`` (path -> samples) and ``time_range_s``.
    follow:
        Start with the 3D camera tracking ``world/vehicle`` (the user can toggle it in the view).

    Notes
    -----
    Made from what a replay logged (:class:`~.replay.ReplaySummary`): a panel whose entities got no
    data (no arm, no plan, no battery ...) is left out. Every time panel links its time axis to the
    global one and shows the whole log (absolute view range), so all panels show the same window.
    """
    entities = summary.entities
    axis = _time_axis(summary.time_range_s)
    eye = _opening_eye(summary.scene_bounds, follow)
    title = ("3D scene (NED, m): plan red, flown green, grip point yellow, object magenta"
             if summary.has_plan else "3D scene (NED, m): flown path green, vehicle FRD axes")
    scene = rrb.Spatial3DView(name=title,
                              origin="world", eye_controls=eye)
    left: list = [scene]
    shares = [6.0]
    if _has(entities, "plots/mode"):
        left.append(rrb.StateTimelineView(name="flight mode and arming (vehicle_status)",
                                          origin="plots/mode", time_view=axis))
        shares.append(1.6)
    if _has(entities, "log"):
        left.append(rrb.TextLogView(name="PX4 messages", origin="log"))
        shares.append(1.3)
    tabs = []
    for tab, panels in PANELS.items():
        views = [rrb.TimeSeriesView(
            name=title, origin=origin, contents=(contents or "$origin/**").split("|"), axis_x=axis,
            axis_y=rrb.ScalarAxis(range=y_range) if y_range else None,
            plot_legend=rrb.PlotLegend(corner="LeftTop"))
            for title, origin, contents, y_range in panels
            if _panel_has_data(entities, origin, contents)]
        if views:
            tabs.append(rrb.Vertical(*views, name=tab))
    root = rrb.Horizontal(rrb.Vertical(*left, row_shares=shares),
                          *([rrb.Tabs(*tabs, active_tab=0)] if tabs else []),
                          column_shares=[3, 2] if tabs else None)
    return rrb.Blueprint(root, rrb.BlueprintPanel(state="collapsed"),
                         rrb.SelectionPanel(state="collapsed"),
                         rrb.TimePanel(state="collapsed", timeline=TIMELINE))
