"""A verdict: one measured value checked against one limit, for the report and SUMMARY.json."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any


@dataclass
class Verdict:
    """``value`` (in ``unit``) checked against ``limit``; ``passed`` None when not checkable."""

    name: str
    value: float
    limit: float
    unit: str
    passed: bool | None
    source: str = ""  # where the limit comes from ("paper §5.2", "PLAN.json task.limits", ...)
    detail: str = ""
    bound: str = "max"  # "max": value <= limit passes; "min": value >= limit passes

    @classmethod
    def at_least(cls, name: str, value: float, limit: float, unit: str, source: str = "",
                 detail: str = "") -> Verdict:
        """Pass when ``value >= limit`` (None when value is not finite)."""
        ok = None if not math.isfinite(value) else bool(value >= limit - 1e-12)
        return cls(name, float(value), float(limit), unit, ok, source, detail, "min")

    @classmethod
    def at_most(cls, name: str, value: float, limit: float, unit: str, source: str = "",
                detail: str = "") -> Verdict:
        """Pass when ``value <= limit`` (None when value is not finite)."""
        ok = None if not math.isfinite(value) else bool(value <= limit + 1e-12)
        return cls(name, float(value), float(limit), unit, ok, source, detail)

    @property
    def relation(self) -> str:
        """"≤" or "≥": how ``value`` must stand to ``limit``."""
        return "≥" if self.bound == "min" else "≤"

    @property
    def label(self) -> str:
        """"PASS", "FAIL" or "n/a"."""
        return "n/a" if self.passed is None else ("PASS" if self.passed else "FAIL")

    def to_json(self) -> dict[str, Any]:
        """JSON-safe dict (NaN → None)."""
        d = asdict(self)
        for k in ("value", "limit"):
            if not math.isfinite(d[k]):
                d[k] = None
        d["verdict"] = self.label
        return d
