"""Step-response metrics as plain numpy functions (standalone: no flatuav imports)."""

from __future__ import annotations

import math

import numpy as np


def _fraction(y: np.ndarray, target: float, y0: float | None) -> np.ndarray:
    y = np.asarray(y, dtype=float)
    start = float(y[0]) if y0 is None else float(y0)
    step = float(target) - start
    if step == 0.0:
        raise ValueError("step size is zero (target equals the initial value)")
    return (y - start) / step


def settling_time(t_s: np.ndarray, y: np.ndarray, target: float, band: float = 0.02,
                  y0: float | None = None) -> float:
    """Settling time (s) into ``band`` (fraction of the step) around ``target``; NaN if never."""
    t = np.asarray(t_s, dtype=float)
    frac = _fraction(y, target, y0)
    outside = np.flatnonzero(np.abs(frac - 1.0) > band)
    if outside.size == 0:
        return 0.0
    if outside[-1] == t.size - 1:
        return math.nan
    return float(t[outside[-1] + 1] - t[0])


def overshoot_pct(y: np.ndarray, target: float, y0: float | None = None) -> float:
    """Overshoot beyond ``target`` in the step direction, % of the step size (>= 0)."""
    frac = _fraction(y, target, y0)
    return max(0.0, float(np.max(frac) - 1.0) * 100.0)


def rise_time(t_s: np.ndarray, y: np.ndarray, target: float, y0: float | None = None,
              low: float = 0.1, high: float = 0.9) -> float:
    """Time from the first crossing of ``low`` to that of ``high`` (fractions of the step), s."""
    t = np.asarray(t_s, dtype=float)
    frac = _fraction(y, target, y0)

    def cross(level: float) -> float:
        idx = np.flatnonzero(frac >= level)
        if idx.size == 0:
            return math.nan
        i = int(idx[0])
        if i == 0:
            return float(t[0])
        f0, f1 = frac[i - 1], frac[i]
        return float(t[i - 1] + (level - f0) / (f1 - f0) * (t[i] - t[i - 1]))

    return cross(high) - cross(low)


def step_summary(t_s: np.ndarray, y: np.ndarray, target: float, band: float = 0.02,
                 y0: float | None = None) -> dict[str, float]:
    """``settling_time_s``, ``overshoot_pct``, ``rise_time_s``, ``band`` and ``final_error``.

    Notes
    -----
    Definitions (the paper, section 5.1, speaks of "adjustment time" without a definition):

    - the step goes from ``y0`` (default the first sample) to ``target`` (the commanded value);
    - settling time: the time after ``t[0]`` from which ``|y - target|`` stays within
      ``band * |target - y0|`` (default band 0.02, the 2 % band) until the end of the record; NaN if
      the last sample is still outside;
    - overshoot: largest excursion beyond ``target`` in the step direction, % of the step size;
    - rise time: 10 % to 90 % of the step (first crossings, linear interpolation); NaN if not reached.
    """
    y = np.asarray(y, dtype=float)
    return {
        "settling_time_s": settling_time(t_s, y, target, band, y0),
        "overshoot_pct": overshoot_pct(y, target, y0),
        "rise_time_s": rise_time(t_s, y, target, y0),
        "band": band,
        "final_error": float(target - y[-1]),
    }
