"""The timing of a path: :class:`Timing` (``t -> u(t)``) and the :class:`FlatPath` it times.

A :class:`Timing` is what :mod:`flatuav.planning.timing_topp` and :mod:`flatuav.planning.timing_uniform` build and
what :mod:`flatuav.planning.sampling` and :mod:`flatuav.planning.certify` read: the nodes of the timing and a
piecewise polynomial ``u(t)`` with its first three time derivatives. Paths are in PX4 local NED
(x, y, z m; yaw, arm angle rad); time in s from the manoeuvre start. The method is described in
:mod:`flatuav.planning.timing`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from scipy.interpolate import BPoly, PPoly

from flatuav.errors import InputError


class FlatPath(Protocol):
    """A geometric path of flat outputs (x, y, z, yaw, arm_angle) over ``u`` in ``domain``."""

    @property
    def domain(self) -> tuple[float, float]: ...

    def evaluate(self, u: np.ndarray, derivative: int = 0) -> np.ndarray: ...


@dataclass(frozen=True)
class Timing:
    """A timing ``t -> u(t)`` of a path, ``t`` in ``[0, duration_s]`` seconds.

    Attributes
    ----------
    duration_s:
        Total time, s.
    grid_u:
        Path parameters of the nodes of the timing.
    sdot:
        ``u_dot`` at the nodes, 1/s.
    t_grid:
        Time of each node, s.
    method:
        ``"topp"``, ``"topp-smoothed"`` or ``"uniform"``.
    poly:
        Piecewise polynomial ``u(t)`` (scipy ``PPoly``/``BPoly``, called as ``poly(t, nu)``).
    info:
        Diagnostics (grid size, tightening factors, slow-down factor...).
    """

    duration_s: float
    grid_u: np.ndarray
    sdot: np.ndarray
    t_grid: np.ndarray
    method: str
    poly: PPoly | BPoly = field(repr=False)
    info: dict = field(default_factory=dict)

    def _eval(self, t: np.ndarray | float, nu: int) -> np.ndarray:
        tt = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), 0.0, self.duration_s)
        return np.asarray(self.poly(tt, nu))

    def u(self, t: np.ndarray | float) -> np.ndarray:
        """Path parameter at times ``t`` (s), clipped into the domain."""
        u0, u1 = self.grid_u[0], self.grid_u[-1]
        return np.clip(self._eval(t, 0), u0, u1)

    def u_dot(self, t: np.ndarray | float) -> np.ndarray:
        """``du/dt`` at ``t``, 1/s."""
        return self._eval(t, 1)

    def u_ddot(self, t: np.ndarray | float) -> np.ndarray:
        """``d2u/dt2`` at ``t``, 1/s^2 (piecewise constant for plain TOPP)."""
        return self._eval(t, 2)

    def u_dddot(self, t: np.ndarray | float) -> np.ndarray:
        """``d3u/dt3`` at ``t``, 1/s^3 (0 inside the segments of plain TOPP and uniform timing)."""
        return self._eval(t, 3)

    @property
    def piecewise_constant_uddot(self) -> bool:
        """True when ``u_ddot`` is constant between nodes (plain TOPP, uniform)."""
        return self.method in ("topp", "uniform")


def _check_path(path: FlatPath, name: str = "path") -> tuple[float, float]:
    try:
        u0, u1 = (float(v) for v in path.domain)
    except (AttributeError, TypeError, ValueError):
        raise InputError(f"{name}: needs a domain (u0, u1) and evaluate(u, derivative)") from None
    if not (math.isfinite(u0) and math.isfinite(u1) and u1 > u0):
        raise InputError(f"{name}: domain must be finite and increasing, got ({u0}, {u1})")
    return u0, u1
