"""Timing of a geometric path: time-optimal path parametrisation (TOPP) and uniform scaling.

The path is any object with ``evaluate(u, derivative) -> (n, 5)`` flat outputs
``(x, y, z, yaw, arm_angle)`` in PX4 local NED (m, rad) and ``domain = (u0, u1)``, typically a
:class:`flatuav.planning.bspline.BSplineCurve`. A timing is a monotone map ``t -> u(t)`` from
``[0, duration_s]`` onto the domain; velocities follow from the chain rule,
``v = q' u_dot``, ``a = q' u_ddot + q'' u_dot^2``, ``j = q' u_dddot + 3 q'' u_dot u_ddot + q''' u_dot^3``.

Time-optimal timing (:func:`time_optimal`) is the classic numerical-integration / reachability
method on ``x = u_dot^2`` over a grid of ``u``: every velocity bound is an upper bound on ``x``
at a grid point (speed ``|q'|^2 x <= V^2``, climb ``-q'_z sqrt(x) <= V_c``, descent, yaw and arm
rates, per-axis boxes); the acceleration norm ``|q' s + q'' x| <= A`` (``s = u_ddot``) is handled
exactly as the interval of admissible ``s`` for a given ``x`` (the roots of a quadratic), and its
discriminant gives the acceleration limit curve ``x <= A |q'| / |q' x q''|``. A backward pass from
rest at the end and a forward pass from rest at the start, each step keeping ``s`` admissible at
both ends of the step (toppra's "interpolation" discretisation, in closed form), give the
profile; ``u_ddot`` is constant on each grid segment (``x`` linear in ``u``). The profile is then
checked at both nodes and 3 interior points of every segment; where the discretisation overshoots
a bound (the profile clipped to a sharp dip of the limit curve, curvature between nodes) the limit
curve is lowered at that segment's nodes by the overshoot and the passes rerun (local repair, at
most ``max_refinements`` rounds); whatever remains is removed exactly by scaling ``x`` by one
factor ``k < 1`` (speeds scale by ``sqrt(k)``, accelerations by ``k``). The internal bounds are
``1 - 3e-5`` of the limits so that the 1 kHz certification sees no rounding-level overshoot.

With ``jerk_m_s3`` set the bang-bang profile (whose acceleration jumps) is smoothed: ``x(u)`` is
replaced by a least-squares cubic B-spline fit (C2, so ``u_dddot`` is finite and continuous) and
the whole timing is then slowed by the one factor ``k >= 1`` that brings every bound, jerk
included, back inside on a dense grid (speeds scale as 1/k, accelerations 1/k^2, jerk 1/k^3).
Several smoothing widths are tried and the shortest feasible result kept.

:func:`uniform_scaling` is the paper's approach (section 3.2): ``u = t / T`` with the smallest
``T`` for which the worst bound just holds.

Layout: :mod:`flatuav.planning.timing_types` (:class:`Timing`, :class:`FlatPath`),
:mod:`flatuav.planning.timing_topp` (:func:`time_optimal`), :mod:`flatuav.planning.timing_jerk` (the smoothing
for a jerk bound), :mod:`flatuav.planning.timing_uniform` (:func:`uniform_scaling`, time stretching) and
:mod:`flatuav.planning.sampling` (chain rule); this module re-exports the public names.
"""

from __future__ import annotations

from .limits import Limits
from .sampling import flat_output_derivatives, sample_columns, sample_times
from .timing_topp import DEFAULT_GRID_POINTS, SAFETY, time_optimal  # noqa: F401 - constants kept
from .timing_types import FlatPath, Timing
from .timing_uniform import uniform_scaling

__all__ = [
    "FlatPath",
    "Limits",
    "Timing",
    "flat_output_derivatives",
    "sample_columns",
    "sample_times",
    "time_optimal",
    "uniform_scaling",
]
