"""Figures of a plan: the paper's Figure 5(b) (path) and Figure 7 (speed and acceleration), as PNG.
Frame: the vertical plane x (north, m) – height (``-z``, m, up); time axes s from the manoeuvre start.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from .planner import PlanResult


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, out_png: Path) -> Path:
    """Lay out, write ``out_png`` (creating its folder) and close the figure."""
    fig.tight_layout()
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png)
    plt.close(fig)
    return out_png


def path_figure(result: PlanResult, out_png: Path) -> Path:
    """Figure 5(b): the path in the x–height plane with control points, grip point and obstacles;
    a second panel shows the top view (x north, y east) when the path leaves a vertical plane."""
    plt = _pyplot()
    spec = result.spec
    u = np.linspace(0.0, 1.0, 1001)
    p = result.curve.evaluate(u)
    lateral = float(np.ptp(p[:, 1])) > 1e-6 or any(o.kind == "cylinder" for o in spec.obstacles)
    if lateral:
        fig, (ax, ax_top) = plt.subplots(2, 1, figsize=(7.0, 7.0), dpi=90, height_ratios=(3, 2))
    else:
        fig, ax = plt.subplots(figsize=(7.0, 4.2), dpi=90)
        ax_top = None
    clearance = result.plan.task.clearance_m or 0.0
    _draw_view(ax, result, p, clearance, vertical=True)
    ax.set_title(f"{spec.name}: path in the x-height plane (cf. paper Fig. 5(b))")
    ax.legend(fontsize=7, loc="upper center", ncol=2)
    if ax_top is not None:
        _draw_view(ax_top, result, p, clearance, vertical=False)
        ax_top.set_title("top view")
    return _save(plt, fig, out_png)


def _draw_view(ax, result: PlanResult, p: np.ndarray, clearance: float, vertical: bool) -> None:
    """One projection: ``vertical`` x–height (height = -z), else x–y (top view)."""
    from matplotlib.patches import Circle, Rectangle

    spec = result.spec

    def proj(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pts = np.atleast_2d(points)
        return (pts[:, 0], -pts[:, 2]) if vertical else (pts[:, 0], pts[:, 1])

    for k, obs in enumerate(spec.obstacles):
        label = "obstacle" if k == 0 else None
        clabel = "eq. 18 clearance" if k == 0 else None
        style = {"fill": False, "ls": ":", "color": "0.3", "label": clabel}
        if obs.kind == "sphere" or not vertical:
            cx, cy = obs.center_ned_m[0], obs.center_ned_m[1]
            cv = -obs.center_ned_m[2] if obs.kind == "sphere" and vertical else cy
            ax.add_patch(Circle((cx, cv), obs.radius_m, color="0.55", alpha=0.6, label=label))
            ax.add_patch(Circle((cx, cv), obs.radius_m + clearance, **style))
        else:
            cx, r = obs.center_ned_m[0], obs.radius_m
            top, bottom = -obs.z_min_m, -obs.z_max_m
            ax.add_patch(
                Rectangle(
                    (cx - r, bottom), 2 * r, top - bottom, color="0.55", alpha=0.6, label=label
                )
            )
            ax.add_patch(
                Rectangle(
                    (cx - r - clearance, bottom - clearance),
                    2 * (r + clearance),
                    top - bottom + 2 * clearance,
                    **style,
                )
            )
    if result.paper_curve is not None:
        pp = result.paper_curve.evaluate(np.linspace(0.0, 1.0, 1001))
        ax.plot(
            *proj(pp),
            "--",
            color="tab:orange",
            lw=1.4,
            label="paper's curve (fixed control points)",
        )
        ax.plot(
            *proj(result.paper_curve.control_points),
            "s",
            color="tab:orange",
            ms=5,
            mfc="none",
            label="paper's control points",
        )
    ax.plot(*proj(p), color="tab:blue", lw=2.0, label=f"planned path ({spec.mode})")
    if spec.mode == "optimize":
        ax.plot(
            *proj(result.curve.control_points),
            "o:",
            color="tab:blue",
            ms=4,
            lw=0.8,
            label="control points",
        )
    ax.plot(
        *proj(np.array(spec.grip_ned_m)),
        "*",
        color="tab:red",
        ms=13,
        label=f"grip point (plan within {spec.planning_tolerance_m:g} m, task {spec.grip_tolerance_m:g} m)",
    )
    for i, w in enumerate(spec.waypoints):
        ax.plot(
            *proj(np.array(w.position_ned_m)),
            "D",
            color="tab:green",
            ms=6,
            label="waypoint" if i == 0 else None,
        )
    ax.plot(*proj(np.array([spec.start_ned_m, spec.end_ned_m])), "k^", ms=7, label="start / end")
    ax.set_xlabel("x north (m)")
    ax.set_ylabel("height = -z (m)" if vertical else "y east (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)


def speed_figure(result: PlanResult, out_png: Path) -> Path:
    """Figure 7: speed (with climb/descent) and acceleration over time, with limit lines."""
    from .timing import flat_output_derivatives

    plt = _pyplot()
    lim = result.limits
    fig, (ax_v, ax_a) = plt.subplots(2, 1, figsize=(7.0, 5.2), dpi=90, sharex=False)
    for timing, style, name in (
        (result.timing, "-", "time-optimal"),
        (result.uniform, "--", "uniform scaling (paper)"),
    ):
        t = np.linspace(0.0, timing.duration_s, 2001)
        d = flat_output_derivatives(result.curve, timing, t)
        v, a = d["velocity"][:, :3], d["acceleration"][:, :3]
        ax_v.plot(
            t,
            np.linalg.norm(v, axis=1),
            style,
            color="tab:blue",
            label=f"|v| {name} ({timing.duration_s:.2f} s)",
        )
        ax_v.plot(t, -v[:, 2], style, color="tab:green", lw=1.0, label=f"climb rate -vz {name}")
        ax_a.plot(t, np.linalg.norm(a, axis=1), style, color="tab:purple", label=f"|a| {name}")
    ax_v.axhline(lim.speed_m_s, color="tab:red", ls=":", label=f"speed limit {lim.speed_m_s:g} m/s")
    ax_v.axhline(
        -lim.descent_rate_m_s,
        color="tab:orange",
        ls=":",
        label=f"descent limit {lim.descent_rate_m_s:g} m/s",
    )
    if lim.climb_rate_m_s <= 2 * lim.speed_m_s:
        ax_v.axhline(
            lim.climb_rate_m_s,
            color="tab:olive",
            ls=":",
            label=f"climb limit {lim.climb_rate_m_s:g} m/s",
        )
    ax_a.axhline(
        lim.accel_m_s2, color="tab:red", ls=":", label=f"acceleration limit {lim.accel_m_s2:g} m/s²"
    )
    for ax in (ax_v, ax_a):
        ax.axvline(result.grip_time_s, color="0.4", lw=0.8, ls="-.")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    ax_v.set_ylabel("m/s")
    ax_v.set_title("(a) speed (cf. paper Fig. 7); dash-dot: grip time")
    ax_a.set_ylabel("m/s²")
    ax_a.set_xlabel("t (s)")
    ax_a.set_title("(b) acceleration")
    return _save(plt, fig, out_png)


def write_figures(result: PlanResult, out_dir: Path) -> list[Path]:
    """Both figures into ``out_dir``: ``plan_path.png`` and ``plan_speed.png``.

    Notes
    -----
    Drawn with matplotlib's Agg backend.

    Frame: the path figure is drawn in the vertical plane x (north, m) – height (``-z``, m, up), as
    the paper draws it; obstacles are shown as their cut through that plane (y = 0 for the paper's
    scenario). Time axes in s from the start of the manoeuvre.
    """
    out_dir = Path(out_dir)
    return [
        path_figure(result, out_dir / "plan_path.png"),
        speed_figure(result, out_dir / "plan_speed.png"),
    ]
