"""The campaign's statistics: the success rate with its Wilson 95 % interval, and what drives
failure (each varied parameter against the runs' outcome and their gripper-tip closest approach).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Influence", "Rate", "influence", "wilson_interval"]

Z_95 = 1.959963984540054  # the standard normal's 97.5 % quantile


@dataclass(frozen=True)
class Rate:
    """``successes`` of ``n`` with the Wilson 95 % interval (fractions)."""

    successes: int
    n: int
    low: float
    high: float

    @property
    def value(self) -> float:
        return self.successes / self.n if self.n else math.nan

    def text(self) -> str:
        """``93.5 % (187/200; 95 % interval 89.2-96.2 %)``."""
        if not self.n:
            return "no run yet"
        return (f"{100 * self.value:.1f} % ({self.successes}/{self.n}; 95 % interval "
                f"{100 * self.low:.1f}-{100 * self.high:.1f} %)")


def wilson_interval(successes: int, n: int, z: float = Z_95) -> Rate:
    """The Wilson score interval of a binomial proportion (95 % by default).

    Notes
    -----
    ``(p + z^2/2n ± z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)`` with ``p = successes / n``
    (Wilson 1927). Unlike the normal approximation it stays inside [0, 1] and is not empty at
    0 or n successes, which is where a grasp campaign usually is.
    """
    if n <= 0:
        return Rate(0, 0, math.nan, math.nan)
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return Rate(successes, n, max(0.0, centre - half), min(1.0, centre + half))


@dataclass(frozen=True)
class Influence:
    """How one parameter goes with the outcome.

    Attributes
    ----------
    name:
        The parameter.
    rho:
        Spearman's rank correlation with the gripper tip's closest approach (positive: larger
        values, farther from the object); nan when it cannot be computed.
    auc:
        For numeric parameters with both hits and misses: the probability that a miss had a larger
        value than a hit (Mann-Whitney U / (n_miss n_hit)); 0.5 = no effect. nan otherwise.
    score:
        The ranking score: ``|rho|`` (for a choice of texts, the correlation ratio of the
        approach's ranks across the choices).
    """

    name: str
    rho: float
    auc: float
    score: float


def _ranks(values: np.ndarray) -> np.ndarray:
    from scipy.stats import rankdata

    return rankdata(values)


def influence(name: str, values: list, tip_m: np.ndarray, success: np.ndarray) -> Influence:
    """The :class:`Influence` of one parameter over the runs with a closest approach.

    ``values``: the parameter per run; ``tip_m``: gripper-tip closest approach per run (m, nan
    where not computed); ``success``: the grasp per run.
    """
    numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)
    tip_m = np.asarray(tip_m, float)
    success = np.asarray(success, bool)
    good = np.isfinite(tip_m)
    rho = auc = math.nan
    if numeric:
        x = np.asarray(values, float)
        sel = good & np.isfinite(x)
        if sel.sum() >= 3 and np.ptp(x[sel]) > 0 and np.ptp(tip_m[sel]) > 0:
            rho = float(np.corrcoef(_ranks(x[sel]), _ranks(tip_m[sel]))[0, 1])
        miss, hit = x[~success & np.isfinite(x)], x[success & np.isfinite(x)]
        if len(miss) and len(hit):
            ranks = _ranks(np.concatenate([miss, hit]))
            u = ranks[: len(miss)].sum() - len(miss) * (len(miss) + 1) / 2
            auc = float(u / (len(miss) * len(hit)))
        score = abs(rho) if math.isfinite(rho) else 0.0
        return Influence(name, rho, auc, score)
    labels = np.asarray([str(v) for v in values])
    sel = good
    if sel.sum() >= 3:
        r = _ranks(tip_m[sel])
        groups = [r[labels[sel] == g] for g in np.unique(labels[sel])]
        total = ((r - r.mean()) ** 2).sum()
        between = sum(len(g) * (g.mean() - r.mean()) ** 2 for g in groups if len(g))
        eta = math.sqrt(between / total) if total > 0 else math.nan
        return Influence(name, math.nan, math.nan, eta if math.isfinite(eta) else 0.0)
    return Influence(name, math.nan, math.nan, 0.0)
