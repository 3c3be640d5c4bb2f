"""Kinematic bounds the timing of a plan must respect (speed, climb, descent, acceleration, ...).
Frame: PX4 local NED (x north, y east, z down); climb is ``-vz``, descent ``+vz``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any

from flatuav.config import get_float
from flatuav.errors import InputError
from flatuav.validate import CEILINGS

__all__ = ["Limits"]

_OPTIONAL = (
    "jerk_m_s3",
    "yaw_rate_rad_s",
    "arm_rate_rad_s",
    "vx_max_m_s",
    "vy_max_m_s",
    "ax_max_m_s2",
    "ay_max_m_s2",
)


@dataclass(frozen=True)
class Limits:
    """Bounds on the timed trajectory (SI units, NED).

    Parameters
    ----------
    speed_m_s:
        Bound on the 3-D speed ``|v|``.
    climb_rate_m_s:
        Bound on the climb rate ``-vz``.
    descent_rate_m_s:
        Bound on the descent rate ``+vz``.
    accel_m_s2:
        Bound on the norm of the acceleration ``|a|`` (kinematic, gravity not included).
    jerk_m_s3:
        Optional bound on ``|j|``; when given the timing is smoothed (see
        :func:`flatuav.planning.timing.time_optimal`).
    yaw_rate_rad_s, arm_rate_rad_s:
        Optional bounds on ``|d yaw/dt|`` and ``|d alpha/dt|``.
    vx_max_m_s, vy_max_m_s, ax_max_m_s2, ay_max_m_s2:
        Optional per-axis horizontal bounds ``|vx|``, ``|vy|``, ``|ax|``, ``|ay|``.

    Notes
    -----
    Frame: PX4 local NED (x north, y east, z down). Climb is upward motion, ``-vz``; descent is
    ``+vz``. The paper (section 3.2) gives 4 m/s descent, 10 m/s climb and 5 m/s^2 acceleration, and
    eq. 18 bounds the speed by 4 m/s; these are the defaults. Acceleration and jerk bounds apply to the
    Euclidean norm of the 3-D vector (the paper writes ``v_i < 4``, ``dv_i < 5`` without saying norm or
    per axis; the norm is the stricter, frame-independent reading).
    """

    speed_m_s: float = 4.0
    climb_rate_m_s: float = 10.0
    descent_rate_m_s: float = 4.0
    accel_m_s2: float = 5.0
    jerk_m_s3: float | None = None
    yaw_rate_rad_s: float | None = None
    arm_rate_rad_s: float | None = None
    vx_max_m_s: float | None = None
    vy_max_m_s: float | None = None
    ax_max_m_s2: float | None = None
    ay_max_m_s2: float | None = None

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None and f.name in _OPTIONAL:
                continue
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise InputError(f"limits: {f.name} must be a number, got {value!r}")
            if not math.isfinite(value) or value <= 0:
                raise InputError(f"limits: {f.name} must be positive and finite, got {value!r}")
            if value > CEILINGS.bound_value:
                raise InputError(f"limits: {f.name} = {value:g} is above the ceiling of "
                                 f"{CEILINGS.bound_value:g} (leave an optional bound out instead)")
            object.__setattr__(self, f.name, float(value))

    @classmethod
    def from_table(
        cls, table: Mapping[str, Any], source: str, table_name: str = "limits"
    ) -> Limits:
        """Read ``[limits]`` of a TOML document; keys are the field names, all optional.

        Raises
        ------
        flatuav.errors.InputError
            An unknown key, a wrong type, NaN/inf or a non-positive value, naming the field.
        """
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(table) - known)
        if unknown:
            raise InputError(
                f"{source}: [{table_name}].{unknown[0]} is not a known bound "
                f"(known: {', '.join(sorted(known))})"
            )
        values: dict[str, float] = {}
        for name in known:
            if name in table:
                values[name] = get_float(
                    table, name, source, table_name, minimum=0.0, strict_min=True,
                    maximum=CEILINGS.bound_value,
                )
        return cls(**values)

    def velocity_column_bounds(self) -> list[tuple[int, float]]:
        """The optional bounds on one flat-output velocity column that are set, as
        ``(column, bound)``: columns of ``(x, y, z, yaw, arm angle)``, so 3 yaw rate (rad/s),
        4 arm rate (rad/s), 0 ``|vx|`` and 1 ``|vy|`` (m/s)."""
        pairs = (
            (3, self.yaw_rate_rad_s),
            (4, self.arm_rate_rad_s),
            (0, self.vx_max_m_s),
            (1, self.vy_max_m_s),
        )
        return [(column, bound) for column, bound in pairs if bound is not None]

    def acceleration_column_bounds(self) -> list[tuple[int, float]]:
        """The per-axis acceleration bounds that are set, as ``(column, bound)``: 0 ``|ax|``,
        1 ``|ay|`` (m/s^2)."""
        pairs = ((0, self.ax_max_m_s2), (1, self.ay_max_m_s2))
        return [(column, bound) for column, bound in pairs if bound is not None]

    def to_dict(self) -> dict[str, float | None]:
        """Plain dict (for PLAN.json's ``task.limits``)."""
        return asdict(self)
