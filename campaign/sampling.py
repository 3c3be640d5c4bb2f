"""Sampling a run's parameters from (campaign seed, run) alone, so raising ``runs`` keeps every
earlier run; and turning the values into what the backend takes (FlightConditions, gains, limits).
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from flatuav.hil.conditions import FlightConditions
    from flatuav.hil.controllers.gains import Gains
    from flatuav.planning.vehicle import VehicleParams

    from .backend import RunRequest
    from .spec import CampaignSpec, Distribution

__all__ = ["RunInputs", "draw", "run_inputs", "run_seed", "run_vehicle_and_gains", "sample_run"]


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


def run_vehicle_and_gains(request: RunRequest, plan: Any, folder: Path) -> tuple[VehicleParams, Gains]:
    """The vehicle and gains a run's controller assumes: the run's ``vehicle.toml`` (else the
    plan's vehicle, else the default) and ``gains.toml`` (else the defaults), with the sampled
    ``model.*`` and ``gains.*`` values applied. The files are written into ``folder`` to be read.

    Raises
    ------
    flatuav.errors.InputError
        A bad vehicle or gains file (its name in the message).
    """
    import dataclasses

    from flatuav.hil.controllers.gains import load_gains
    from flatuav.planning.vehicle import load_vehicle

    files = request.inputs
    if "vehicle.toml" in files:
        (folder / "vehicle.toml").write_bytes(files["vehicle.toml"])
        vehicle = load_vehicle(folder / "vehicle.toml")
    else:
        vehicle = plan.vehicle if plan.vehicle is not None else load_vehicle()
    if "gains.toml" in files:
        (folder / "gains.toml").write_bytes(files["gains.toml"])
        gains = load_gains(folder / "gains.toml")
    else:
        gains = load_gains()
    values = run_inputs(request.params, request.seed)
    if values.model:
        vehicle = dataclasses.replace(vehicle, **{k: float(v) for k, v in values.model.items()})
    if values.gains:
        gains = gains.with_changes(**{k: float(v) for k, v in values.gains.items()})
    return vehicle, gains
