"""The paper's Figures 16–19 (§5.2) from a flight, optionally against its plan (matplotlib, Agg).
Frames: local NED (m, m/s), body FRD; time axes s since boot, shaded by flight phase
(vehicle_status). Missing data gives an axis with a note, never an exception.
"""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import Circle, Rectangle  # noqa: E402

from .attitude import wrap_pi  # noqa: E402
from .flight_data import FlightData  # noqa: E402
from .metrics_velocity import VelocityLimits  # noqa: E402
from .phases import armed_intervals, shade_phases  # noqa: E402
from .plan_align import AlignedPlan  # noqa: E402

MAX_POINTS = 2400  # per trace; the PNG is ~900 px wide, the min/max envelope keeps peaks
FLOWN, SETPOINT, PLAN = "#1f4e9c", "#d9480f", "#2b8a3e"


def decimate(t: np.ndarray, y: np.ndarray, max_points: int = MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """Keep each bucket's min and max sample (in time order) so that at most ``max_points`` remain.

    Notes
    -----
    Long traces are decimated for drawing with a min/max envelope, so peaks survive.
    """
    n = len(t)
    if n <= max_points:
        return t, y
    bucket = int(np.ceil(n / (max_points // 2)))
    m = (n // bucket) * bucket
    yb = y[:m].reshape(-1, bucket)
    yb_safe = np.where(np.isfinite(yb), yb, 0.0)
    base = np.arange(yb.shape[0]) * bucket
    lo, hi = base + np.argmin(yb_safe, axis=1), base + np.argmax(yb_safe, axis=1)
    idx = np.sort(np.concatenate([lo, hi, np.arange(m, n)]))
    return t[idx], y[idx]


def _note(ax, text: str) -> None:
    ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", fontsize=9,
            color="#a61e4d", wrap=True, bbox={"fc": "white", "ec": "#a61e4d", "alpha": 0.9})


#: A stretch without samples longer than this (and than 10 sample periods) is drawn as a break,
#: not a straight line: logging stopped while disarmed, a telemetry dropout, a reboot (s).
GAP_S = 2.0


def _plot(ax, index, values, **kw) -> None:
    t, y = decimate(np.asarray(index, dtype=float), np.asarray(values, dtype=float))
    if len(t) > 2:
        dt = np.diff(t)
        gaps = np.flatnonzero(dt > max(GAP_S, 10 * float(np.median(dt))))
        if len(gaps):
            t = np.insert(t, gaps + 1, np.nan)
            y = np.insert(y, gaps + 1, np.nan)
    ax.plot(t, y, **kw)


def _time_axes(n: int, title: str) -> tuple[Figure, np.ndarray]:
    fig, axes = plt.subplots(n, 1, figsize=(10, 2.3 * n + 0.6), sharex=True, squeeze=False)
    fig.suptitle(title, fontsize=11)
    return fig, axes[:, 0]


def _min_y_span(ax, span: float) -> None:
    """Widen the y range to at least ``span`` so numerical noise does not fill the axis."""
    lo, hi = ax.get_ylim()
    if hi - lo < span:
        mid = (lo + hi) / 2
        ax.set_ylim(mid - span / 2, mid + span / 2)


def _finish_time_axes(fig: Figure, axes, fd: FlightData, plan: AlignedPlan | None,
                      min_span: float = 0.0) -> None:
    span = (fd.start_s, fd.end_s) if fd.end_s > fd.start_s else (0.0, 1.0)
    for ax in axes:
        ax.set_xlim(*span)
        _min_y_span(ax, min_span)
        shade_phases(ax, fd.phases, label=ax is axes[0])
        if plan is not None:
            for edge in plan.window_s:
                ax.axvline(edge, color=PLAN, lw=0.8, ls=":")
            if plan.grip_time_s is not None:
                ax.axvline(plan.grip_time_s, color="#c92a2a", lw=0.8, ls="--",
                           label="grip (plan)" if ax is axes[0] else None)
        ax.grid(True, lw=0.3, alpha=0.6)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper right", fontsize=7, framealpha=0.8)
    axes[-1].set_xlabel("time since boot (s)")
    # fixed margins: tight_layout costs more than drawing the traces
    fig.subplots_adjust(left=0.085, right=0.985, top=1 - 0.45 / fig.get_figheight(),
                        bottom=0.5 / fig.get_figheight(), hspace=0.12)


def figure_attitude(fd: FlightData, plan: AlignedPlan | None = None) -> Figure:
    """Fig. 16: roll, pitch, yaw (deg) with the logged setpoints and the plan's attitude."""
    fig, axes = _time_axes(3, "Fig. 16 — attitude angles (ZYX Euler, body FRD → NED)")
    for ax, name in zip(axes, ("roll", "pitch", "yaw"), strict=True):
        ax.set_ylabel(f"{name} (deg)")
        if fd.attitude is None:
            _note(ax, "no vehicle_attitude in this log")
            continue
        _plot(ax, fd.attitude.index, np.degrees(fd.attitude[name]), color=FLOWN, lw=0.8,
              label=name)
        if fd.attitude_sp is not None:
            _plot(ax, fd.attitude_sp.index, np.degrees(fd.attitude_sp[name]), color=SETPOINT,
                  lw=0.7, ls="--", label=f"{name} setpoint")
        if plan is not None and name in plan.frame:
            ax.plot(plan.frame.index, np.degrees(wrap_pi(plan.frame[name])), color=PLAN, lw=0.8,
                    ls=":", label=f"{name} plan")
    if fd.attitude is not None and fd.attitude_sp is None:
        axes[0].text(0.01, 0.02, "no vehicle_attitude_setpoint: setpoints not drawn",
                     transform=axes[0].transAxes, fontsize=7, color="#a61e4d")
    _finish_time_axes(fig, axes, fd, plan, min_span=2.0)  # deg
    return fig


def takeoff_reference(fd: FlightData) -> np.ndarray | None:
    """Position (NED m) at the first armed sample (else the first sample): the displacement origin."""
    if fd.position is None:
        return None
    t = fd.position.index.to_numpy(float)
    xyz = fd.position[["x", "y", "z"]].to_numpy(float)
    armed = armed_intervals(fd.phases)
    i = 0
    if armed:
        after = np.flatnonzero(t >= armed[0][0])
        i = int(after[0]) if after.size else 0
    return xyz[i]


def figure_displacement(fd: FlightData, plan: AlignedPlan | None = None) -> Figure:
    """Fig. 17: x, y, z (m, NED) relative to the take-off point, with the plan's on the same origin."""
    fig, axes = _time_axes(3, "Fig. 17 — displacement relative to take-off (local NED)")
    ref = takeoff_reference(fd)
    for k, (ax, name) in enumerate(zip(axes, ("x (north)", "y (east)", "z (down)"), strict=True)):
        ax.set_ylabel(f"{name} (m)")
        if fd.position is None or ref is None:
            _note(ax, "no vehicle_local_position in this log")
            continue
        col = "xyz"[k]
        _plot(ax, fd.position.index, fd.position[col] - ref[k], color=FLOWN, lw=0.8, label="flown")
        if fd.position_sp is not None:
            _plot(ax, fd.position_sp.index, fd.position_sp[col] - ref[k], color=SETPOINT, lw=0.7,
                  ls="--", label="setpoint")
        if plan is not None:
            ax.plot(plan.frame.index, plan.frame[col] - ref[k], color=PLAN, lw=1.0, ls=":",
                    label="plan")
    _finish_time_axes(fig, axes, fd, plan, min_span=1.0)  # m
    return fig


def figure_speed(fd: FlightData, plan: AlignedPlan | None = None,
                 limits: VelocityLimits | None = None) -> Figure:
    """Fig. 18: vx, vy, vz (m/s, NED) with the plan's velocities and bounds."""
    fig, axes = _time_axes(3, "Fig. 18 — velocity (local NED)")
    for k, (ax, col) in enumerate(zip(axes, ("vx", "vy", "vz"), strict=True)):
        ax.set_ylabel(f"{col} (m/s)")
        if fd.position is None or col not in fd.position:
            _note(ax, f"no vehicle_local_position.{col} in this log")
            continue
        _plot(ax, fd.position.index, fd.position[col], color=FLOWN, lw=0.8, label="flown")
        if plan is not None:
            ax.plot(plan.frame.index, plan.frame[col], color=PLAN, lw=1.0, ls=":", label="plan")
        if limits is not None:
            axis_bound = (limits.vx_m_s, limits.vy_m_s, None)[k]
            if axis_bound is not None:
                for sign in (-1, 1):
                    ax.axhline(sign * axis_bound, color="#868e96", lw=0.8,
                               ls="-.", label="bound" if sign > 0 else None)
            if k == 2 and limits.climb_m_s is not None:
                ax.axhline(-limits.climb_m_s, color="#868e96", lw=0.8, ls="-.", label="climb bound")
            if k == 2 and limits.descent_m_s is not None:
                ax.axhline(limits.descent_m_s, color="#868e96", lw=0.8, ls="--",
                           label="descent bound")
    _finish_time_axes(fig, axes, fd, plan, min_span=1.0)  # m/s
    return fig


def manoeuvre_direction(xy: np.ndarray) -> np.ndarray:
    """Unit horizontal direction (north, east) of a path: start → end, else its principal axis."""
    d = xy[-1] - xy[0]
    if np.linalg.norm(d) > 1e-6 * max(1.0, float(np.ptp(xy))):
        return d / np.linalg.norm(d)
    centred = xy - xy.mean(axis=0)
    if not np.any(centred):
        return np.array([1.0, 0.0])
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    return vt[0]


def figure_trajectory(fd: FlightData, plan: AlignedPlan | None = None) -> Figure:
    """Fig. 19: planned vs flown path, top view and the manoeuvre's vertical plane.

    Notes
    -----
    Fig. 19: planned vs flown path: top view (east right, north up) and the vertical plane of the
    manoeuvre (distance along its horizontal direction vs height = −z), with the grip point and
    obstacles.
    """
    fig, (top, side) = plt.subplots(1, 2, figsize=(11, 4.8))
    fig.suptitle("Fig. 19 — planned vs flown trajectory (local NED; height = −z)", fontsize=11)
    top.set_xlabel("east y (m)")
    top.set_ylabel("north x (m)")
    side.set_ylabel("height −z (m)")
    if fd.position is None:
        for ax in (top, side):
            _note(ax, "no vehicle_local_position in this log")
        fig.subplots_adjust(left=0.07, right=0.98, top=0.9, bottom=0.12, wspace=0.25)
        return fig
    t = fd.position.index.to_numpy(float)
    xyz = fd.position[["x", "y", "z"]].to_numpy(float)
    armed = armed_intervals(fd.phases)
    if armed:
        sel = np.zeros(len(t), bool)
        for a, b in armed:
            sel |= (t >= a) & (t <= b)
        if sel.sum() >= 2:
            t, xyz = t[sel], xyz[sel]
    if plan is not None:
        ref_xy = plan.position_ned_m[:, :2]
        origin = plan.position_ned_m[0]
        w = (t >= plan.window_s[0]) & (t <= plan.window_s[1])
    else:
        ref_xy = xyz[:, :2]
        origin = xyz[0]
        w = np.ones(len(t), bool)
    u = manoeuvre_direction(ref_xy)
    side.set_xlabel(f"distance along manoeuvre, heading {np.degrees(np.arctan2(u[1], u[0])) % 360:.0f}° (m)")

    def along(p: np.ndarray) -> np.ndarray:
        return (p[..., :2] - origin[:2]) @ u

    step = max(1, len(t) // MAX_POINTS)
    faint = {"lw": 0.5, "alpha": 0.35} if plan is not None else {"lw": 1.0}
    top.plot(xyz[::step, 1], xyz[::step, 0], color=FLOWN,
             label="flown (armed)" if armed else "flown", **faint)
    side.plot(along(xyz[::step]), -xyz[::step, 2], color=FLOWN, **faint)
    if plan is not None and w.any():
        top.plot(xyz[w, 1], xyz[w, 0], color=FLOWN, lw=1.2, label="flown (plan window)")
        side.plot(along(xyz[w]), -xyz[w, 2], color=FLOWN, lw=1.2)
    top.plot(xyz[0, 1], xyz[0, 0], "o", color=FLOWN, ms=4)
    if plan is not None:
        p = plan.position_ned_m
        top.plot(p[:, 1], p[:, 0], color=PLAN, lw=1.4, ls="--", label="plan")
        side.plot(along(p), -p[:, 2], color=PLAN, lw=1.4, ls="--")
        if plan.waypoints_ned_m is not None and len(plan.waypoints_ned_m):
            wp = np.atleast_2d(plan.waypoints_ned_m)
            top.plot(wp[:, 1], wp[:, 0], "s", color=PLAN, ms=4, mfc="none", label="waypoints")
            side.plot(along(wp), -wp[:, 2], "s", color=PLAN, ms=4, mfc="none")
        if plan.grip_point_ned_m is not None:
            g = plan.grip_point_ned_m
            top.plot(g[1], g[0], "*", color="#c92a2a", ms=12, label="grip point")
            side.plot(along(g), -g[2], "*", color="#c92a2a", ms=12)
        for ob in plan.obstacles:
            c, r = np.asarray(ob["center"], float), float(ob.get("radius_m", 0.0))
            style = {"fc": "#adb5bd", "ec": "#495057", "alpha": 0.5}
            top.add_patch(Circle((c[1], c[0]), r, **style))
            if ob.get("kind") == "cylinder":
                z_lo = -float(ob["z_max"])  # a cylinder's center is (x, y); z_min < z_max
                z_hi = -float(ob["z_min"])
                side.add_patch(Rectangle((along(c) - r, z_lo), 2 * r, z_hi - z_lo, **style))
            else:
                side.add_patch(Circle((along(c), -c[2]), r, **style))
    else:
        side.text(0.01, 0.02, "no plan given: flown path only", transform=side.transAxes,
                  fontsize=8, color="#a61e4d")
    top.set_aspect("equal", adjustable="datalim")
    side.set_aspect("equal", adjustable="datalim")
    for ax in (top, side):
        ax.grid(True, lw=0.3, alpha=0.6)
    top.legend(loc="best", fontsize=7, framealpha=0.8)
    fig.subplots_adjust(left=0.07, right=0.98, top=0.9, bottom=0.12, wspace=0.25)
    return fig


def render(fig: Figure, fmt: str = "png", dpi: int = 90) -> bytes:
    """The figure as PNG or SVG bytes; the figure is closed afterwards."""
    buf = io.BytesIO()
    if fmt == "png":  # zlib level 3: a third of the encoding time of the default, ~10 % larger
        fig.savefig(buf, format="png", dpi=dpi, pil_kwargs={"compress_level": 3})
    else:
        fig.savefig(buf, format=fmt, dpi=dpi, metadata={"Date": None} if fmt == "svg" else None)
    plt.close(fig)
    return buf.getvalue()


def save_figure(fig: Figure, stem: str | Path, dpi: int = 110) -> list[Path]:
    """Write ``stem.png`` and ``stem.svg``; returns the paths; the figure is closed."""
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    out = []
    for fmt in ("png", "svg"):
        path = stem.with_suffix(f".{fmt}")
        fig.savefig(path, format=fmt, dpi=dpi)
        out.append(path)
    plt.close(fig)
    return out


def path_direction_at(path_ned: np.ndarray, point: np.ndarray, span_m: float = 1.0) -> np.ndarray:
    """Unit horizontal direction (north, east) of ``path_ned`` near its closest sample to ``point``
    (over about ``span_m`` of path either side); the whole path's direction if that is vertical."""
    xy = np.asarray(path_ned, float)[:, :2]
    k = int(np.argmin(np.linalg.norm(np.asarray(path_ned, float) - point, axis=1)))
    steps = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path_ned, axis=0), axis=1))])
    near = np.flatnonzero(np.abs(steps - steps[k]) <= span_m)
    d = xy[near[-1]] - xy[near[0]]
    if np.linalg.norm(d) < 1e-6:
        return manoeuvre_direction(xy)
    return d / np.linalg.norm(d)


def figure_grasp(grasp, plan: AlignedPlan, floor_m: float | None = None,
                 ground_down_m: float = 0.0) -> Figure:
    """The grasp box's picture: top view and side view near the grip point (local NED, m).

    Planned path, flown vehicle centre and gripper tip, the grip point (star), the object (the
    planned gripper tip at the grip, ×) with the task's tolerance circle around it (the verdict is
    the tip's closest approach to it), and each closest approach marked by a line to its target,
    all on the source the verdict was taken on (``grasp.source``; the plan moved into that
    source's frame). Side view: distance along the planned path's direction at the grip vs −z,
    with the take-off point's level (``ground_down_m``, z NED in the estimate's frame) and the
    plan's floor above it.
    """
    fig, (top, side) = plt.subplots(1, 2, figsize=(9.0, 3.4))
    g = np.asarray(grasp.grip_point_ned_m, float)
    obj = np.asarray(grasp.object_ned_m, float)
    reach = [0.0] + [a.distance_m for a in (grasp.centre, grasp.tip) if a is not None]
    half = float(np.clip(1.6 * max(reach) + 0.3, 0.8, 12.0))
    u = path_direction_at(plan.position_ned_m, g)

    def along(p: np.ndarray) -> np.ndarray:
        return (np.asarray(p)[..., :2] - g[:2]) @ u

    shift = grasp.decided_by.plan_offset_ned_m  # the estimate's frame -> the deciding source's
    p = plan.position_ned_m + shift
    ground_down_m = ground_down_m + float(shift[2])
    centre, tip = grasp.flown_centre, grasp.flown_tip
    top.plot(p[:, 1], p[:, 0], color=PLAN, lw=1.4, ls="--", label="plan (centre)")
    side.plot(along(p), -p[:, 2], color=PLAN, lw=1.4, ls="--")
    top.plot(centre[:, 1], centre[:, 0], color=FLOWN, lw=1.2, label="flown centre")
    side.plot(along(centre), -centre[:, 2], color=FLOWN, lw=1.2)
    if tip is not None:
        top.plot(tip[:, 1], tip[:, 0], color=SETPOINT, lw=1.0, label="gripper tip")
        side.plot(along(tip), -tip[:, 2], color=SETPOINT, lw=1.0)
    if grasp.tolerance_m:
        top.add_patch(Circle((obj[1], obj[0]), grasp.tolerance_m, fill=False, ec="#862e9c",
                             ls=":", lw=0.9))
        side.add_patch(Circle((float(along(obj)), -obj[2]), grasp.tolerance_m, fill=False,
                              ec="#862e9c", ls=":", lw=0.9))
    top.plot(g[1], g[0], "*", color="#c92a2a", ms=13, label="grip point", zorder=5)
    side.plot(0.0, -g[2], "*", color="#c92a2a", ms=13, zorder=5)
    top.plot(obj[1], obj[0], "x", color="#862e9c", ms=8, mew=2, label="object (planned tip)",
             zorder=5)
    side.plot(along(obj), -obj[2], "x", color="#862e9c", ms=8, mew=2, zorder=5)
    for a, target, colour, name in ((grasp.centre, g, FLOWN, "centre"),
                                    (grasp.tip, obj, SETPOINT, "tip")):
        if a is None:
            continue
        q = a.position_ned_m
        top.plot([target[1], q[1]], [target[0], q[0]], color=colour, lw=1.6, zorder=6)
        top.plot(q[1], q[0], "o", color=colour, ms=5, zorder=6)
        side.plot([along(target), along(q)], [-target[2], -q[2]], color=colour, lw=1.6, zorder=6)
        side.plot(along(q), -q[2], "o", color=colour, ms=5, zorder=6)
        side.annotate(f"{name} {a.distance_m:.3f} m", (along(q), -q[2]), fontsize=7,
                      color=colour, xytext=(4, 4 if name == "centre" else -10),
                      textcoords="offset points")
    if floor_m is not None:
        side.axhline(floor_m - ground_down_m, color="#868e96", lw=1.0, ls="-.",
                     label="plan's floor")
        side.legend(loc="upper right", fontsize=7, framealpha=0.8)
    side.axhline(-ground_down_m, color="#495057", lw=0.8)  # take-off level
    top.set_xlim(g[1] - half, g[1] + half)
    top.set_ylim(g[0] - half, g[0] + half)
    side.set_xlim(-half, half)
    side.set_ylim(-g[2] - half, -g[2] + half)
    for ax in (top, side):
        ax.set_aspect("equal", adjustable="box")
        ax.grid(True, lw=0.3, alpha=0.6)
    top.set_xlabel("east y (m)")
    top.set_ylabel("north x (m)")
    top.set_title(f"top view near the grip point (NED, {grasp.source})", fontsize=9)
    heading = np.degrees(np.arctan2(u[1], u[0])) % 360
    side.set_xlabel(f"along the planned path at the grip, heading {heading:.0f}° (m)")
    side.set_ylabel("−z (m)")
    side.set_title("side view (solid line: take-off level)", fontsize=9)
    top.legend(loc="upper left", fontsize=6.5, framealpha=0.8)
    fig.subplots_adjust(left=0.08, right=0.98, top=0.9, bottom=0.15, wspace=0.3)
    return fig
