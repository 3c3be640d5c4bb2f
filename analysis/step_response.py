"""Step-response metrics of a recorded response (simulation experiments, ``flatuav paper-sim``).

Definitions (stated because the paper gives none, §4 and Figs. 9–14 only show curves):

- the step goes from ``initial`` (default: the first sample) to ``final`` (default: the mean of
  the last 5 % of samples, i.e. the value actually reached);
- rise time: first crossing of 10 % to first crossing of 90 % of the step;
- overshoot: peak beyond ``final`` in the step direction, in % of the step size (0 if none);
- settling time: time after ``t[0]`` from which the response stays within ``band`` (fraction of
  the step size, default 2 %) of ``final`` until the end; NaN if it never settles;
- steady-state error: ``target - final`` when a target is given.

Units follow the input (s for time; the signal's unit for errors).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class StepMetrics:
    """Step-response figures; NaN where undefined (e.g. never settles)."""

    rise_time_s: float
    overshoot_pct: float
    settling_time_s: float
    settling_band: float
    peak_time_s: float
    final_value: float
    steady_state_error: float


def step_metrics(t_s: np.ndarray, y: np.ndarray, target: float | None = None,
                 initial: float | None = None, final: float | None = None,
                 band: float = 0.02) -> StepMetrics:
    """Rise time, overshoot, settling time (``band`` of the step) of the response ``y(t)``.

    Parameters
    ----------
    t_s, y:
        Sample times (s, increasing) and response, same length >= 2.
    target:
        Commanded value; used for ``final`` when ``final`` is None and for the steady-state error.
    initial, final:
        Step start and end values (defaults: first sample; ``target`` or the last-5 % mean).
    band:
        Settling band as a fraction of the step size (0.02 = 2 %).
    """
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.shape != y.shape or t.size < 2:
        raise ValueError("t_s and y must be 1-D arrays of the same length >= 2")
    y0 = float(y[0]) if initial is None else float(initial)
    tail = y[-max(1, len(y) // 20):]
    reached = float(np.mean(tail))
    yf = float(final) if final is not None else (float(target) if target is not None else reached)
    step = yf - y0
    nan = float("nan")
    if step == 0:
        return StepMetrics(nan, 0.0, 0.0, band, nan, reached,
                           (float(target) - reached) if target is not None else nan)
    frac = (y - y0) / step  # 0 at start, 1 at final, in the step direction

    def first_cross(level: float) -> float:
        idx = np.flatnonzero(frac >= level)
        if idx.size == 0:
            return nan
        i = int(idx[0])
        if i == 0:
            return float(t[0])
        f0, f1 = frac[i - 1], frac[i]
        return float(t[i - 1] + (level - f0) / (f1 - f0) * (t[i] - t[i - 1]))

    rise = first_cross(0.9) - first_cross(0.1)
    peak_i = int(np.argmax(frac))
    overshoot = max(0.0, float(frac[peak_i] - 1.0) * 100.0)
    outside = np.flatnonzero(np.abs(frac - 1.0) > band)
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] == len(t) - 1:
        settling = nan
    else:
        settling = float(t[outside[-1] + 1] - t[0])
    sse = (float(target) - reached) if target is not None else nan
    return StepMetrics(rise, overshoot, settling, band, float(t[peak_i] - t[0]), reached, sse)
