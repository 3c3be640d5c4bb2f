"""One entry of a PLAN.json ``constraints`` block (the schema of :mod:`flatuav.planning.certify`).

An entry is ``{"kind", "limit", "max", "margin", "where", "holds", "method", "units"}``: ``kind``
``"upper"`` or ``"lower"``, ``max`` the worst value (the minimum for a lower bound), ``margin`` how
far inside the bound it stays (negative: violated), ``where`` the time of the worst value (s).
:mod:`flatuav.planning.certify`, :mod:`flatuav.planning.flatness` and :mod:`flatuav.planning.planner` all build them here.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["constraint_entry", "worst_sample_entry"]


def constraint_entry(
    kind: str,
    limit: float,
    worst: float,
    where: float,
    units: str,
    method: str,
    *,
    strict: bool = False,
) -> dict[str, Any]:
    """The entry of a bound whose worst value ``worst`` occurs at time ``where`` (s).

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
    return {
        "kind": kind,
        "limit": float(limit),
        "max": float(worst),
        "margin": float(margin),
        "where": float(where),
        "holds": bool(holds),
        "method": method,
        "units": units,
    }


def worst_sample_entry(
    kind: str,
    limit: float,
    values: np.ndarray,
    t: np.ndarray,
    units: str,
    method: str,
    *,
    strict: bool = False,
) -> dict[str, Any]:
    """:func:`constraint_entry` of the worst of per-sample ``values`` at sample times ``t`` (s):
    the largest value for an upper bound, the smallest for a lower one (first one on ties)."""
    values = np.asarray(values, dtype=float)
    i = int(np.argmax(values)) if kind == "upper" else int(np.argmin(values))
    return constraint_entry(kind, limit, values[i], t[i], units, method, strict=strict)
