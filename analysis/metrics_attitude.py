"""Attitude metrics: Euler angles against their setpoints, max tilt, the paper's §5.2 check.
Frames: ZYX Euler of body FRD -> local NED; rad internally, degrees in verdicts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from .attitude import wrap_pi
from .verdicts import Verdict

#: The paper's §5.2 bounds, degrees.
PAPER_ROLL_PITCH_DEG = 1.0
PAPER_YAW_DEG = 4.0


def hold_at(times_s: np.ndarray, series: pd.DataFrame) -> np.ndarray:
    """Zero-order hold of ``series`` at ``times_s`` (NaN before its first sample), shape (N, k)."""
    t_src = series.index.to_numpy(dtype=float)
    idx = np.searchsorted(t_src, times_s, side="right") - 1
    values = series.to_numpy(dtype=float)
    out = values[np.clip(idx, 0, len(values) - 1)].copy()
    out[idx < 0] = np.nan
    return out


@dataclass
class AttitudeResult:
    """Attitude over a window: max |angle|, max |deviation| from the reference, max tilt (deg)."""

    window_s: tuple[float, float]
    reference: str
    max_abs_deg: dict[str, float]
    max_dev_deg: dict[str, float]
    rms_dev_deg: dict[str, float]
    max_tilt_deg: float
    verdicts: list[Verdict]


def attitude_metrics(attitude: pd.DataFrame, window_s: tuple[float, float],
                     setpoint: pd.DataFrame | None = None, plan_rpy: pd.DataFrame | None = None,
                     roll_pitch_limit_deg: float = PAPER_ROLL_PITCH_DEG,
                     yaw_limit_deg: float = PAPER_YAW_DEG,
                     limit_source: str = "paper §5.2") -> AttitudeResult | None:
    """Attitude deviations in ``window_s`` and the roll/pitch/yaw verdicts.

    Parameters
    ----------
    attitude:
        Columns ``roll pitch yaw tilt`` (rad), index s since boot.
    window_s:
        (start, end) of the grasp, s since boot.
    setpoint:
        Logged attitude setpoint, columns ``roll pitch yaw`` (rad), held between samples.
    plan_rpy:
        Planned ``roll pitch yaw`` (rad) indexed by log time (already aligned), used when there
        is no logged setpoint.

    Returns
    -------
    AttitudeResult or None
        None when no attitude sample falls into the window.

    Notes
    -----
    The paper (§5.2, Fig. 16): during the grasp "the change of the attitude angle ... fluctuating
    within ±1°, and the maximum deviation of the yaw angle is about ±4°". It does not say from what
    the change is measured. flatuav checks the deviation from the commanded attitude: the logged
    ``vehicle_attitude_setpoint`` when present, else the plan's roll/pitch/yaw columns, else (no
    reference at all) roll and pitch from zero and yaw from its value at the window start. The
    reference used is named in each verdict. Angles in rad internally, degrees in verdicts.
    """
    t = attitude.index.to_numpy(dtype=float)
    sel = (t >= window_s[0]) & (t <= window_s[1])
    if not np.any(sel):
        return None
    t_in = t[sel]
    angles = attitude[["roll", "pitch", "yaw"]].to_numpy(dtype=float)[sel]
    ref = None
    reference = ""
    if setpoint is not None and len(setpoint):
        ref = hold_at(t_in, setpoint[["roll", "pitch", "yaw"]])
        reference = "logged setpoint (vehicle_attitude_setpoint)"
    if (ref is None or not np.any(np.isfinite(ref[:, 0]))) and plan_rpy is not None:
        ref = np.column_stack([np.interp(t_in, plan_rpy.index.to_numpy(float),
                                         plan_rpy[c].to_numpy(float), left=np.nan, right=np.nan)
                               for c in ("roll", "pitch", "yaw")])
        reference = "plan (PLAN.json roll/pitch/yaw)"
    if ref is None or not np.any(np.isfinite(ref[:, 0])):
        ref = np.zeros_like(angles)
        ref[:, 2] = angles[0, 2]
        reference = "zero roll/pitch, yaw at window start (no setpoint or plan)"
    dev = wrap_pi(angles - ref)
    names = ("roll", "pitch", "yaw")
    deg = np.degrees
    max_abs = {n: float(deg(np.nanmax(np.abs(wrap_pi(angles[:, k]))))) for k, n in enumerate(names)}
    finite = np.isfinite(dev)
    max_dev = {n: float(deg(np.max(np.abs(dev[finite[:, k], k])))) if finite[:, k].any()
               else float("nan") for k, n in enumerate(names)}
    rms_dev = {n: float(deg(np.sqrt(np.mean(dev[finite[:, k], k] ** 2)))) if finite[:, k].any()
               else float("nan") for k, n in enumerate(names)}
    tilt = float(deg(np.nanmax(attitude["tilt"].to_numpy(float)[sel]))) if "tilt" in attitude \
        else float("nan")
    detail = f"deviation from {reference}"
    verdicts = [
        Verdict.at_most("roll deviation", max_dev["roll"], roll_pitch_limit_deg, "deg",
                        limit_source, detail),
        Verdict.at_most("pitch deviation", max_dev["pitch"], roll_pitch_limit_deg, "deg",
                        limit_source, detail),
        Verdict.at_most("yaw deviation", max_dev["yaw"], yaw_limit_deg, "deg", limit_source,
                        detail),
    ]
    return AttitudeResult(window_s, reference, max_abs, max_dev, rms_dev, tilt, verdicts)
