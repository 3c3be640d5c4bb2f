"""The campaign report's pictures (matplotlib, Agg): the closest approach's distribution against the
tolerance, and each varied parameter against the gripper tip's closest approach (m)."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["figure_approach", "figure_parameters"]

HIT, MISS, FAILED = "#2b8a3e", "#c92a2a", "#862e9c"


def figure_approach(tip_m: np.ndarray, centre_m: np.ndarray, tolerance_m: float | None):
    """Histogram of the gripper tip's (and vehicle centre's) closest approach, m, with the
    tolerance as a line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 3.6))
    tip = np.asarray(tip_m, float)
    centre = np.asarray(centre_m, float)
    finite = np.concatenate([tip[np.isfinite(tip)], centre[np.isfinite(centre)]])
    if finite.size:
        hi = max(float(finite.max()), (tolerance_m or 0.0) * 1.2)
        bins = np.linspace(0.0, hi * 1.02 + 1e-9, 40)
        ax.hist(centre[np.isfinite(centre)], bins=bins, color="#74c0fc", alpha=0.7,
                label="vehicle centre to grip point")
        ax.hist(tip[np.isfinite(tip)], bins=bins, color="#f08c00", alpha=0.7,
                label="gripper tip to object (the verdict)")
    else:
        ax.text(0.5, 0.5, "no closest approach computed", transform=ax.transAxes, ha="center")
    if tolerance_m is not None:
        ax.axvline(tolerance_m, color=MISS, ls="--", lw=1.5,
                   label=f"tolerance {tolerance_m:.3f} m (task.grip_tolerance_m)")
    ax.set_xlabel("closest approach, m (local NED)")
    ax.set_ylabel("runs")
    ax.legend(fontsize=8, loc="upper right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def figure_parameters(names: list[str], values: dict[str, list], tip_m: np.ndarray,
                      success: np.ndarray, failed: np.ndarray, tolerance_m: float | None):
    """One panel per varied parameter: the gripper tip's closest approach of each run against
    the parameter (hits green, misses red, flights that did not finish purple), with the
    success rate per fifth of the parameter's range (right axis)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = max(len(names), 1)
    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.2 * rows), squeeze=False)
    tip = np.asarray(tip_m, float)
    success = np.asarray(success, bool)
    failed = np.asarray(failed, bool)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for ax, name in zip(axes.flat, names, strict=False):
        raw = values[name]
        numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in raw)
        if numeric:
            x = np.asarray(raw, float)
            labels = None
        else:
            labels = sorted({str(v) for v in raw})
            x = np.array([labels.index(str(v)) for v in raw], float)
        for mask, colour, label in ((success, HIT, "hit"), (~success & ~failed, MISS, "miss"),
                                    (failed, FAILED, "did not finish")):
            sel = mask & np.isfinite(tip)
            if sel.any():
                ax.scatter(x[sel], tip[sel], s=9, color=colour, alpha=0.7, label=label)
        if tolerance_m is not None:
            ax.axhline(tolerance_m, color=MISS, ls="--", lw=1)
        ax.set_xlabel(name, fontsize=8)
        ax.set_ylabel("tip closest approach, m", fontsize=8)
        if labels is not None:
            ax.set_xticks(range(len(labels)), labels, fontsize=7)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
        right = ax.twinx()
        edges = np.unique(np.quantile(x, np.linspace(0, 1, 6))) if numeric else None
        if edges is not None and len(edges) > 1:
            which = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, len(edges) - 2)
            centres = [(edges[i] + edges[i + 1]) / 2 for i in range(len(edges) - 1)]
            rates = [success[which == i].mean() * 100 if (which == i).any() else np.nan
                     for i in range(len(edges) - 1)]
            right.plot(centres, rates, "-o", color="#1c7ed6", ms=3, lw=1.2)
        right.set_ylim(-5, 105)
        right.set_ylabel("success per fifth, %", fontsize=7, color="#1c7ed6")
        right.tick_params(labelsize=7, colors="#1c7ed6")
    handles, labels_ = axes.flat[0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels_, loc="upper right", fontsize=8, ncol=3)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    return fig
