"""Figures of a plan: the equivalents of the paper's Figure 5(b) (path) and Figure 7 (speed and
acceleration), as PNG files (matplotlib, Agg backend).

Frame: the path figure is drawn in the vertical plane x (north, m) – height (``-z``, m, up), as
the paper draws it; obstacles are shown as their cut through that plane (y = 0 for the paper's
scenario). Time axes in s from the start of the manoeuvre.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from planning.planner import PlanResult


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def path_figure(result: PlanResult, out_png: Path) -> Path:
    """Figure 5(b): path in the x–height plane with control points, grip point and obstacles."""
    plt = _pyplot()
    from matplotlib.patches import Circle, Rectangle

    spec = result.spec
    fig, ax = plt.subplots(figsize=(7.0, 4.2), dpi=110)
    u = np.linspace(0.0, 1.0, 1001)
    clearance = float(result.plan.task.get("clearance_m", 0.0))
    for k, obs in enumerate(spec.obstacles):
        label = "obstacle" if k == 0 else None
        clabel = "eq. 18 clearance" if k == 0 else None
        if obs.kind == "sphere":
            cx, _, cz = obs.center_ned_m
            ax.add_patch(Circle((cx, -cz), obs.radius_m, color="0.55", alpha=0.6, label=label))
            ax.add_patch(
                Circle(
                    (cx, -cz),
                    obs.radius_m + clearance,
                    fill=False,
                    ls=":",
                    color="0.3",
                    label=clabel,
                )
            )
        else:
            cx = obs.center_ned_m[0]
            top, bottom = -obs.z_min_m, -obs.z_max_m
            ax.add_patch(
                Rectangle(
                    (cx - obs.radius_m, bottom),
                    2 * obs.radius_m,
                    top - bottom,
                    color="0.55",
                    alpha=0.6,
                    label=label,
                )
            )
            ax.add_patch(
                Rectangle(
                    (cx - obs.radius_m - clearance, bottom - clearance),
                    2 * (obs.radius_m + clearance),
                    top - bottom + 2 * clearance,
                    fill=False,
                    ls=":",
                    color="0.3",
                    label=clabel,
                )
            )
    if result.paper_curve is not None:
        pp = result.paper_curve.evaluate(u)
        ax.plot(
            pp[:, 0],
            -pp[:, 2],
            "--",
            color="tab:orange",
            lw=1.4,
            label="paper's curve (fixed control points)",
        )
        cp = result.paper_curve.control_points
        ax.plot(
            cp[:, 0],
            -cp[:, 2],
            "s",
            color="tab:orange",
            ms=5,
            mfc="none",
            label="paper's control points",
        )
    p = result.curve.evaluate(u)
    ax.plot(p[:, 0], -p[:, 2], color="tab:blue", lw=2.0, label=f"planned path ({spec.mode})")
    if spec.mode == "optimize":
        cp = result.curve.control_points
        ax.plot(cp[:, 0], -cp[:, 2], "o:", color="tab:blue", ms=4, lw=0.8, label="control points")
    gx, _, gz = spec.grip_ned_m
    ax.plot(
        [gx],
        [-gz],
        "*",
        color="tab:red",
        ms=13,
        label=f"grip point (tol. {spec.grip_tolerance_m:g} m)",
    )
    for w in spec.waypoints:
        ax.plot([w.position_ned_m[0]], [-w.position_ned_m[2]], "D", color="tab:green", ms=6)
    ax.plot(
        [spec.start_ned_m[0], spec.end_ned_m[0]],
        [-spec.start_ned_m[2], -spec.end_ned_m[2]],
        "k^",
        ms=7,
        label="start / end",
    )
    ax.set_xlabel("x north (m)")
    ax.set_ylabel("height = -z (m)")
    ax.set_title(f"{spec.name}: path (cf. paper Fig. 5(b))")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper center", ncol=2)
    fig.tight_layout()
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png)
    plt.close(fig)
    return out_png


def speed_figure(result: PlanResult, out_png: Path) -> Path:
    """Figure 7: speed (with climb/descent) and acceleration over time, with limit lines."""
    from planning.timing import flat_output_derivatives

    plt = _pyplot()
    lim = result.limits
    fig, (ax_v, ax_a) = plt.subplots(2, 1, figsize=(7.0, 5.2), dpi=110, sharex=False)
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
    fig.tight_layout()
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png)
    plt.close(fig)
    return out_png


def write_figures(result: PlanResult, out_dir: Path) -> list[Path]:
    """Both figures into ``out_dir``: ``plan_path.png`` and ``plan_speed.png``."""
    out_dir = Path(out_dir)
    return [
        path_figure(result, out_dir / "plan_path.png"),
        speed_figure(result, out_dir / "plan_speed.png"),
    ]
