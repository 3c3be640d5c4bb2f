"""Timing of a flat-output path ``t -> u(t)``: time-optimal (TOPP), jerk-smoothed and uniform.
Paths and derivatives in PX4 local NED (x, y, z m; yaw, arm angle rad); time in s. Files:
:mod:`.base` (:class:`Timing`, chain rule, sample columns), :mod:`.topp`, :mod:`.jerk`, :mod:`.uniform`.
"""

from __future__ import annotations

from .base import (
    FlatPath,
    Timing,
    check_path,
    fast_evaluator,
    flat_output_derivatives,
    sample_columns,
    sample_times,
)
from .jerk import smoothed_for_jerk
from .topp import DEFAULT_GRID_POINTS, SAFETY, time_optimal
from .uniform import scaled, slowdown_factor, uniform_scaling

__all__ = [
    "DEFAULT_GRID_POINTS",
    "SAFETY",
    "FlatPath",
    "Timing",
    "check_path",
    "fast_evaluator",
    "flat_output_derivatives",
    "sample_columns",
    "sample_times",
    "scaled",
    "slowdown_factor",
    "smoothed_for_jerk",
    "time_optimal",
    "uniform_scaling",
]
