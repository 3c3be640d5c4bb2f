"""One checked bound of a plan (:class:`ConstraintCheck`, an entry of PLAN.json ``constraints``).

Values in the entry's ``units`` (SI, NED); ``where_s`` is s from the manoeuvre start.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from flatuav.errors import InputError

__all__ = ["ConstraintCheck", "constraint_entry", "worst_sample_entry"]


@dataclass(frozen=True)
class ConstraintCheck:
    """The verdict on one bound; JSON ``{"kind", "limit", "max", "margin", "where", "holds",
    "method", "units"}`` plus ``hull_bound``/``hull_holds`` (and ``obstacle``) where checked.

    Attributes
    ----------
    kind:
        ``"upper"`` (``worst <= limit``) or ``"lower"`` (``worst >= limit``).
    limit, worst, margin:
        The bound, the worst value found (JSON ``max``; the minimum for a lower bound) and how far
        inside the bound it stays (negative: violated), all in ``units``.
    where_s:
        Time of the worst value, s.
    holds:
        The verdict of the dense check.
    method, units:
        How it was checked; the unit of ``limit``/``worst``/``margin`` (e.g. ``"m/s"``).
    hull_bound, hull_holds:
        Convex-hull bound and its verdict (:mod:`flatuav.planning.certify`), ``None`` if not checked.
    obstacle:
        The obstacle of a clearance entry (PLAN.json form: ``kind``, ``center``, ``radius_m``...).
    """

    kind: str
    limit: float
    worst: float
    margin: float
    where_s: float
    holds: bool
    method: str = ""
    units: str = ""
    hull_bound: float | None = None
    hull_holds: bool | None = None
    obstacle: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        """The PLAN.json entry (``hull_*``/``obstacle`` only when set)."""
        out: dict[str, Any] = {
            "kind": self.kind,
            "limit": self.limit,
            "max": self.worst,
            "margin": self.margin,
            "where": self.where_s,
            "holds": self.holds,
            "method": self.method,
            "units": self.units,
        }
        if self.hull_bound is not None or self.hull_holds is not None:
            out.update(hull_bound=self.hull_bound, hull_holds=self.hull_holds)
        if self.obstacle is not None:
            out["obstacle"] = self.obstacle
        return out

    @classmethod
    def from_dict(cls, entry: Any, where: str) -> ConstraintCheck:
        """Parse a PLAN.json entry; ``where`` names it in errors (e.g. ``"constraints.speed"``).

        Raises
        ------
        flatuav.errors.InputError
            Not an object, ``kind`` not upper/lower, a number field missing or not a number.
        """
        if not isinstance(entry, Mapping):
            raise InputError(f"{where} must be an object, got {entry!r}")
        if entry.get("kind") not in ("upper", "lower"):
            raise InputError(f"{where}.kind must be 'upper' or 'lower', got {entry.get('kind')!r}")

        def number(key: str, optional: bool = False) -> float | None:
            value = entry.get(key)
            if value is None and optional:
                return None
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise InputError(f"{where}.{key} must be a number, got {value!r}")
            return float(value)

        def flag(key: str, optional: bool = False) -> bool | None:
            value = entry.get(key)
            if value is None and optional:
                return None
            if not isinstance(value, bool):
                raise InputError(f"{where}.{key} must be true or false, got {value!r}")
            return value

        obstacle = entry.get("obstacle")
        if obstacle is not None and not isinstance(obstacle, Mapping):
            raise InputError(f"{where}.obstacle must be an object, got {obstacle!r}")
        limit = number("limit")
        worst = number("max")
        margin = entry.get("margin")
        return cls(
            kind=entry["kind"],
            limit=limit,
            worst=worst,
            margin=number("margin") if margin is not None else (
                limit - worst if entry["kind"] == "upper" else worst - limit
            ),
            where_s=math.nan if entry.get("where") is None else number("where"),
            holds=flag("holds"),
            method=str(entry.get("method", "")),
            units=str(entry.get("units", "")),
            hull_bound=number("hull_bound", optional=True),
            hull_holds=flag("hull_holds", optional=True),
            obstacle=None if obstacle is None else dict(obstacle),
        )


def constraint_entry(
    kind: str,
    limit: float,
    worst: float,
    where: float,
    units: str,
    method: str,
    *,
    strict: bool = False,
) -> ConstraintCheck:
    """The check of a bound whose worst value ``worst`` occurs at time ``where`` (s).

    Parameters
    ----------
    kind:
        ``"upper"`` (``worst <= limit``) or ``"lower"`` (``worst >= limit``).
    limit, worst:
        The bound and the worst value found, in ``units``.
    where:
        Time of the worst value, s.
    units, method:
        Texts stored in the entry.
    strict:
        ``holds`` needs a positive margin (``>``), not only a non-negative one.
    """
    margin = limit - worst if kind == "upper" else worst - limit
    holds = margin > 0 if strict else margin >= 0
    return ConstraintCheck(
        kind=kind,
        limit=float(limit),
        worst=float(worst),
        margin=float(margin),
        where_s=float(where),
        holds=bool(holds),
        method=method,
        units=units,
    )


def worst_sample_entry(
    kind: str,
    limit: float,
    values: np.ndarray,
    t: np.ndarray,
    units: str,
    method: str,
    *,
    strict: bool = False,
) -> ConstraintCheck:
    """:func:`constraint_entry` of the worst of per-sample ``values`` at sample times ``t`` (s):
    the largest value for an upper bound, the smallest for a lower one (first one on ties)."""
    values = np.asarray(values, dtype=float)
    i = int(np.argmax(values)) if kind == "upper" else int(np.argmin(values))
    return constraint_entry(kind, limit, values[i], t[i], units, method, strict=strict)
