"""Figures 10-13 of the paper re-drawn from our runs (matplotlib, Agg backend, PNG)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

LABELS = {"smpid": "SM-PID", "pid": "PID", "pid_matched": "PID, SM-PID's gains"}
STYLE = {"smpid": {"color": "tab:blue"}, "pid": {"color": "tab:red", "linestyle": "--"},
         "pid_matched": {"color": "0.5", "linestyle": ":"}}
UNITS = {"roll": "rad", "pitch": "rad", "yaw": "rad", "arm": "rad", "altitude": "m", "x": "m"}


def _save(fig, title: str, path: Path) -> Path:
    """Title the figure, lay it out, write ``path`` (90 dpi) and close it."""
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def figure10(runs: dict, table: dict, targets: dict[str, float], path: Path) -> Path:
    """Step responses of roll, pitch, yaw, arm tilt and altitude, both controllers."""
    fig, axes = plt.subplots(5, 1, figsize=(7, 11), sharex=True)
    for ax, channel in zip(axes, ("roll", "pitch", "yaw", "arm", "altitude"), strict=True):
        for ctrl, run in runs[channel].items():
            ts = table[channel][ctrl]["settling_time_s"]
            ax.plot(run.t_s, run.column(channel), label=f"{LABELS[ctrl]} (settles {ts:.2f} s)", **STYLE[ctrl])
        ax.axhline(targets[channel], color="k", linewidth=0.8, linestyle=":", label="reference")
        ax.set_ylabel(f"{channel} [{UNITS[channel]}]")
        ax.legend(fontsize=7, loc="lower right")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    return _save(fig, "Figure 10: step responses (2 % settling band)", path)


def figure_sine(runs: dict, title: str, path: Path) -> Path:
    """Figures 11/12: arm tilt, pitch, roll, x and altitude under the sinusoidal arm reference."""
    fig, axes = plt.subplots(5, 1, figsize=(7, 11), sharex=True)
    any_run = next(iter(runs.values()))
    arm_ref = np.concatenate([any_run.setpoints[:, 10], any_run.setpoints[-1:, 10]])
    axes[0].plot(any_run.t_s, arm_ref, "k:", label="reference")
    for ctrl, run in runs.items():
        for ax, name in zip(axes, ("arm", "pitch", "roll", "x", "altitude"), strict=True):
            ax.plot(run.t_s, run.column(name), label=LABELS[ctrl], linewidth=0.9, **STYLE[ctrl])
            ax.set_ylabel(f"{name} [{UNITS[name]}]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("time [s]")
    return _save(fig, title, path)


def figure13(runs: dict, plan: dict[str, np.ndarray], path: Path) -> Path:
    """Tracking of the grasp path in the x-height plane from several initial heights."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    for ax, ctrl in zip(axes, ("smpid", "pid"), strict=True):
        ax.plot(plan["x"], -np.asarray(plan["z"]), "k:", linewidth=2, label="plan")
        for off, run in runs[ctrl].items():
            ax.plot(run.states[:, 3], -run.states[:, 5], linewidth=1, label=f"start +{off:g} m")
        ax.set_title(f"{LABELS[ctrl]}")
        ax.set_xlabel("x north [m]")
        ax.set_ylabel("height [m]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    return _save(fig, "Figure 13: tracking the planned grasp from different initial heights", path)
