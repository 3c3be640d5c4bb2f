"""Sampling a run's parameters from (campaign seed, run) alone, so raising ``runs`` keeps every
earlier run; and turning the values into what the backend takes (FlightConditions, gains, limits).
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from flatuav.hil.conditions import FlightConditions

    from .spec import CampaignSpec, Distribution

__all__ = ["RunInputs", "draw", "run_inputs", "run_seed", "sample_run"]


def run_seed(seed: int, run: int) -> int:
    """Run ``run``'s own seed (a 31-bit integer) from the campaign seed: numpy's ``SeedSequence``
    with the run number as spawn key, so it depends on nothing else (not on ``runs``, not on the
    other parameters)."""
    import numpy as np

    state = np.random.SeedSequence(entropy=seed, spawn_key=(run,)).generate_state(1)
    return int(state[0]) >> 1


def _uniform01(run_seed_value: int, name: str) -> float:
    """One uniform draw in [0, 1) for parameter ``name`` of a run: each parameter has its own
    stream, so adding a parameter to ``[vary]`` does not change the others' values."""
    import numpy as np

    rng = np.random.default_rng(np.random.SeedSequence([run_seed_value, zlib.crc32(name.encode())]))
    return float(rng.random())


def draw(dist: Distribution, u: float) -> Any:
    """The value of ``dist`` at the uniform draw ``u`` in [0, 1) (inverse CDF)."""
    if dist.kind == "fixed":
        return dist.args[0]
    if dist.kind == "uniform":
        lo, hi = dist.args
        return lo + (hi - lo) * u
    if dist.kind == "choice":
        return dist.args[min(int(u * len(dist.args)), len(dist.args) - 1)]
    from scipy.special import ndtr, ndtri

    mean, sd = dist.args
    a = 0.0 if math.isinf(dist.low) else float(ndtr((dist.low - mean) / sd))
    b = 1.0 if math.isinf(dist.high) else float(ndtr((dist.high - mean) / sd))
    p = a + (b - a) * u
    value = mean + sd * float(ndtri(min(max(p, 1e-300), 1.0 - 1e-16)))
    return min(max(value, dist.low), dist.high)  # rounding only: the CDF is already truncated


def sample_run(spec: CampaignSpec, run: int) -> tuple[int, dict[str, Any]]:
    """(run seed, {parameter name: value}) of run ``run`` (0-based)."""
    seed = run_seed(spec.seed, run)
    return seed, {name: draw(dist, _uniform01(seed, name)) for name, dist in spec.vary.items()}


@dataclass
class RunInputs:
    """A run's values sorted by where they go (see :data:`flatuav.campaign.params.TARGETS`)."""

    conditions: FlightConditions
    gains: dict[str, float] = field(default_factory=dict)
    model: dict[str, float] = field(default_factory=dict)
    limits: dict[str, float] = field(default_factory=dict)
    px4: dict[str, float] = field(default_factory=dict)


def run_inputs(values: dict[str, Any], seed: int) -> RunInputs:
    """Sort sampled values by target; the conditions get the run's seed.

    Raises
    ------
    flatuav.errors.InputError
        A value FlightConditions refuses (cannot happen for a validated spec).
    """
    from flatuav.hil.conditions import FlightConditions

    from .params import lookup

    fields: dict[str, Any] = {"seed": seed}
    com = [0.0, 0.0, 0.0]
    out = RunInputs(conditions=None)  # type: ignore[arg-type]
    for name, value in values.items():
        param = lookup(name)
        if param.target == "conditions":
            if param.field.startswith("com_offset_frd_m["):
                com[int(param.field[-2])] = float(value)
                fields["com_offset_frd_m"] = tuple(com)
            else:
                fields[param.field] = float(value)
        else:
            getattr(out, param.target)[param.field] = value
    out.conditions = FlightConditions(**fields)
    return out
