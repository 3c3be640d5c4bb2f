"""The campaign spec (TOML): every key validated, one line naming what is wrong, nothing started.
Frames: the task's (PX4 local NED); parameter units as in :mod:`flatuav.campaign.params`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flatuav.errors import InputError

from .backend import BACKENDS, backend_entry
from .params import Parameter, lookup

__all__ = ["CampaignSpec", "Distribution", "load_spec", "parse_spec", "parse_vary"]

CAMPAIGN_KEYS = {"task", "backend", "runs", "seed", "px4", "controller", "vehicle", "gains",
                 "timeout_s", "wall_timeout_s", "hold_s", "hover_s", "drag_feedforward"}
MAX_RUNS = 1_000_000
CONTROLLERS = ("smpid", "pid")
#: Simulated seconds the vehicle hovers at the plan's first point before the plan starts, when
#: [campaign].hover_s is not given. A longer hover lets the SM-PID find a steady wind before the
#: manoeuvre (docs/reference/campaign.md, "Results of the example campaigns").
DEFAULT_HOVER_S = 3.0
DEFAULT_HOLD_S = 2.0


@dataclass(frozen=True)
class Distribution:
    """How one parameter is drawn.

    Attributes
    ----------
    kind:
        ``fixed``, ``uniform``, ``normal`` (truncated to ``[min, max]``) or ``choice``.
    args:
        ``fixed``: (value,); ``uniform``: (low, high); ``normal``: (mean, sd); ``choice``: the values.
    low, high:
        The truncation of a normal (``-inf`` / ``inf`` when unbounded).
    """

    kind: str
    args: tuple
    low: float = -math.inf
    high: float = math.inf

    @property
    def support(self) -> tuple[float, float] | None:
        """The smallest and largest value it can draw (None for a choice of texts)."""
        if self.kind == "fixed":
            return (self.args[0], self.args[0]) if _is_number(self.args[0]) else None
        if self.kind == "uniform":
            return self.args[0], self.args[1]
        if self.kind == "normal":
            return self.low, self.high
        if all(_is_number(v) for v in self.args):
            return min(self.args), max(self.args)
        return None

    @property
    def varies(self) -> bool:
        """False for a fixed value (or a choice of one)."""
        return self.kind not in ("fixed",) and not (self.kind == "choice" and len(set(self.args)) == 1)

    def to_json(self) -> Any:
        """The TOML form as plain data (fingerprints, RUN.json)."""
        if self.kind == "fixed":
            return self.args[0]
        doc: dict[str, Any] = {self.kind: list(self.args)}
        if self.kind == "normal":
            if math.isfinite(self.low):
                doc["min"] = self.low
            if math.isfinite(self.high):
                doc["max"] = self.high
        return doc

    def text(self) -> str:
        """The TOML form as text: ``{ uniform = [0, 3] }``."""
        doc = self.to_json()
        if not isinstance(doc, dict):
            return repr(doc)
        return "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in doc.items()) + " }"


def _toml_value(value: Any) -> str:
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, str):
        return f'"{value}"'
    return f"{value:g}" if isinstance(value, float) else str(value)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


@dataclass(frozen=True)
class CampaignSpec:
    """A parsed, validated campaign spec.

    Attributes
    ----------
    source:
        The spec file.
    task:
        The task TOML or PLAN.json (resolved against the spec's folder, or a packaged example).
    task_kind:
        ``"toml"`` or ``"plan"``.
    backend, runs, seed:
        ``[campaign]`` as given.
    px4:
        The PX4 build named by the spec (or ``--px4``), or None.
    controller:
        ``smpid`` or ``pid`` (closed-loop).
    vehicle, gains:
        Vehicle and gains TOML files, or None (the task's / the default).
    timeout_s:
        Longest flight in simulated seconds (None: 3 x the plan's duration + 60 s).
    wall_timeout_s:
        The wall-clock watchdog (None: 4 x the simulated timeout + 120 s).
    hold_s:
        Simulated seconds the vehicle holds the plan's last point after its end (closed-loop).
    hover_s:
        Simulated seconds the vehicle hovers at the plan's first point before the plan starts
        (closed-loop: exactly; builtin: settled within 0.5 m for this long).
    drag_feedforward:
        Backend px4: the pilot adds the drag the vehicle model predicts at the plan's velocity
        (through still air) to PX4's acceleration setpoints whenever the plant has drag
        (:func:`flatuav.campaign.px4_flight.run_px4_flight`); False: the plan's acceleration alone.
    vary:
        Parameter name -> :class:`Distribution`, in the spec's order.
    """

    source: Path
    task: Path
    task_kind: str
    backend: str
    runs: int
    seed: int
    px4: Path | None = None
    controller: str = "smpid"
    vehicle: Path | None = None
    gains: Path | None = None
    timeout_s: float | None = None
    wall_timeout_s: float | None = None
    hold_s: float = DEFAULT_HOLD_S
    hover_s: float = DEFAULT_HOVER_S
    vary: dict[str, Distribution] = field(default_factory=dict)
    drag_feedforward: bool = True

    @property
    def parameters(self) -> dict[str, Parameter]:
        """The :class:`Parameter` of each ``[vary]`` name."""
        return {name: lookup(name) for name in self.vary}

    @property
    def varied(self) -> list[str]:
        """The names whose values differ between runs (not fixed)."""
        return [name for name, d in self.vary.items() if d.varies]

    @property
    def plans_per_run(self) -> bool:
        """True when each run is planned anew (a plan limit or a vehicle-file field varies)."""
        return self.task_kind == "toml" and any(
            lookup(n).target in ("limits", "model") for n in self.vary)

    def settings(self) -> dict[str, Any]:
        """What defines the campaign's runs, as plain data (its fingerprint compares this)."""
        return {
            "task": str(self.task), "backend": self.backend, "seed": self.seed,
            "px4": None if self.px4 is None else str(self.px4), "controller": self.controller,
            "vehicle": None if self.vehicle is None else str(self.vehicle),
            "gains": None if self.gains is None else str(self.gains),
            "timeout_s": self.timeout_s, "wall_timeout_s": self.wall_timeout_s,
            "hold_s": self.hold_s, "hover_s": self.hover_s,
            "vary": {name: d.to_json() for name, d in self.vary.items()},
            # px4 only (its runs before the feed-forward existed were flown without it: a folder
            # of theirs is refused, not resumed with it)
            **({"drag_feedforward": self.drag_feedforward} if self.backend == "px4" else {}),
        }


def load_spec(path: str | Path, px4: Path | None = None) -> CampaignSpec:
    """Read and validate a campaign spec; ``px4`` (``--px4``) overrides ``[campaign].px4``.

    Raises
    ------
    flatuav.errors.InputError
        Anything wrong, in one line naming the file, the key and what is wrong.
    """
    from flatuav.config import load_toml

    path = Path(path)
    return parse_spec(load_toml(path), path, px4)


def parse_spec(doc: dict[str, Any], source: Path, px4: Path | None = None) -> CampaignSpec:
    """Validate a parsed campaign TOML (see :func:`load_spec`)."""
    src = str(source)
    extra = sorted(set(doc) - {"campaign", "vary"})
    if extra:
        raise InputError(f"{src}: unknown table or key {extra[0]!r} (a campaign spec has "
                         "[campaign] and [vary])")
    if not isinstance(doc.get("campaign"), dict):
        raise InputError(f"{src}: missing table [campaign]")
    camp = doc["campaign"]
    unknown = sorted(set(camp) - CAMPAIGN_KEYS)
    if unknown:
        raise InputError(f"{src}: [campaign].{unknown[0]} is not a campaign key (known: "
                         f"{', '.join(sorted(CAMPAIGN_KEYS))})")
    base = source.parent

    backend = _text(camp, "backend", src, default="closed-loop")
    entry = backend_entry(backend)
    if entry is None:
        raise InputError(f"{src}: [campaign].backend = {backend!r} is not a backend (choose "
                         f"{', '.join(BACKENDS)})")
    why = entry.available()
    if why is not None:
        ready = [n for n, e in BACKENDS.items() if e.available() is None]
        raise InputError(f"{src}: [campaign].backend = {backend!r}: {why}"
                         + (f" (available here: {', '.join(ready)})" if ready else ""))
    runs = _integer(camp, "runs", src, 1, MAX_RUNS, required=True)
    seed = _integer(camp, "seed", src, 0, 2**32 - 1, default=0)
    task, task_kind = _task(camp, src, base)
    controller = _text(camp, "controller", src, default="smpid")
    if controller not in CONTROLLERS:
        raise InputError(f"{src}: [campaign].controller = {controller!r} is not one of "
                         f"{', '.join(CONTROLLERS)}")
    for key in ("controller", "hover_s", "hold_s", "drag_feedforward"):
        if key in camp and key not in entry.options:
            takers = [n for n, e in BACKENDS.items() if key in e.options]
            why = " flies its own controller" if key in ("controller", "drag_feedforward") \
                else " has its own rule"
            raise InputError(f"{src}: [campaign].{key} is for backend{'s' * (len(takers) > 1)} "
                             f"{' and '.join(takers)} (backend {backend}{why})")
    vehicle = _file(camp, "vehicle", src, base)
    gains = _file(camp, "gains", src, base)
    if gains is not None and "gains" not in entry.targets:
        raise InputError(f"{src}: [campaign].gains: backend {backend} does not fly flatuav's "
                         "controller")
    px4_dir = px4 if px4 is not None else _path(camp, "px4", src, base)
    if entry.needs_px4 and px4_dir is None:
        raise InputError(f"{src}: backend {backend} needs a PX4 build: set [campaign].px4 or "
                         "pass --px4 (a px4_sitl_default folder, the same path on every worker)")
    if not entry.needs_px4 and "px4" in camp:
        raise InputError(f"{src}: [campaign].px4 is for backend px4 (this campaign flies "
                         f"{backend})")
    if not entry.needs_px4 and px4 is not None:
        raise InputError(f"--px4 is for backend px4 ({src} flies {backend})")
    timeout = _number(camp, "timeout_s", src, 1.0, 86400.0)
    wall = _number(camp, "wall_timeout_s", src, 1.0, 7 * 86400.0)
    hold = _number(camp, "hold_s", src, 0.0, 600.0)
    hover = _number(camp, "hover_s", src, 0.0, 600.0)
    drag_ff = camp.get("drag_feedforward", True)
    if not isinstance(drag_ff, bool):
        raise InputError(f"{src}: [campaign].drag_feedforward must be true or false, got {drag_ff!r}")
    vary = parse_vary(doc.get("vary", {}), src, entry)
    spec = CampaignSpec(source=source, task=task, task_kind=task_kind, backend=backend,
                        runs=runs, seed=seed, px4=px4_dir, controller=controller,
                        vehicle=vehicle, gains=gains, timeout_s=timeout, wall_timeout_s=wall,
                        hold_s=DEFAULT_HOLD_S if hold is None else hold,
                        hover_s=DEFAULT_HOVER_S if hover is None else hover, vary=vary,
                        drag_feedforward=drag_ff)
    limits = [n for n in vary if lookup(n).target == "limits"]
    if limits and task_kind != "toml":
        raise InputError(f"{src}: [vary].{limits[0]!r} varies a plan limit: each run is planned "
                         f"anew, so [campaign].task must be a task TOML, not the plan {task.name}")
    entry.run_check(spec)
    return spec


def _text(tbl: dict, key: str, src: str, default: str | None = None) -> str:
    value = tbl.get(key, default)
    if value is None:
        raise InputError(f"{src}: [campaign].{key} is missing")
    if not isinstance(value, str) or not value:
        raise InputError(f"{src}: [campaign].{key} must be a non-empty text, got {value!r}")
    return value


def _integer(tbl: dict, key: str, src: str, low: int, high: int, default: int | None = None,
             required: bool = False) -> int:
    if key not in tbl:
        if required:
            raise InputError(f"{src}: [campaign].{key} is missing")
        return default
    value = tbl[key]
    if isinstance(value, bool) or not isinstance(value, int):
        raise InputError(f"{src}: [campaign].{key} must be a whole number, got {value!r}")
    if not low <= value <= high:
        raise InputError(f"{src}: [campaign].{key} = {value} is outside {low}..{high}")
    return value


def _number(tbl: dict, key: str, src: str, low: float, high: float) -> float | None:
    if key not in tbl:
        return None
    value = tbl[key]
    if not _is_number(value) or not math.isfinite(value):
        raise InputError(f"{src}: [campaign].{key} must be a number, got {value!r}")
    if not low <= value <= high:
        raise InputError(f"{src}: [campaign].{key} = {value:g} is outside {low:g}..{high:g} s")
    return float(value)


def _path(tbl: dict, key: str, src: str, base: Path) -> Path | None:
    if key not in tbl:
        return None
    raw = Path(_text(tbl, key, src)).expanduser()
    return raw if raw.is_absolute() else base / raw


def _file(tbl: dict, key: str, src: str, base: Path) -> Path | None:
    path = _path(tbl, key, src, base)
    if path is not None and not path.is_file():
        raise InputError(f"{src}: [campaign].{key} file {str(tbl[key])!r} not found "
                         f"(looked for {path})")
    return path


def _task(tbl: dict, src: str, base: Path) -> tuple[Path, str]:
    raw = _text(tbl, "task", src)
    path = Path(raw).expanduser()
    path = path if path.is_absolute() else base / path
    if not path.is_file():
        from flatuav.examples import EXAMPLE_NAMES, example_path

        if raw.removesuffix(".toml") in EXAMPLE_NAMES:
            path = example_path(raw)
        else:
            raise InputError(f"{src}: [campaign].task {raw!r} not found (looked for {path}; "
                             f"packaged examples: {', '.join(EXAMPLE_NAMES)})")
    suffix = path.suffix.lower()
    if suffix == ".toml":
        return path, "toml"
    if suffix == ".json":
        return path, "plan"
    raise InputError(f"{src}: [campaign].task {raw!r} is neither a task TOML nor a PLAN.json")


def parse_vary(table: Any, src: str, entry) -> dict[str, Distribution]:
    """``[vary]`` checked against the parameter table and what backend ``entry`` can vary."""
    if not isinstance(table, dict):
        raise InputError(f"{src}: [vary] must be a table of \"parameter\" = distribution")
    out = {}
    for name, value in _flatten(table):
        param = lookup(name)
        where = f'{src}: [vary]."{name}"'
        if param is None:
            raise InputError(f"{where} is not a parameter ({_suggest(name)})")
        why = entry.why_not(param)
        if why is not None:
            raise InputError(f"{where}: {why}")
        out[name] = _distribution(value, param, where)
    return out


def _suggest(name: str) -> str:
    """The parameters of the same group (``wind.*``), else the closest name, else where the table is."""
    from difflib import get_close_matches

    from .params import PARAMETERS

    group = [p for p in PARAMETERS if p.split(".")[0] == name.split(".")[0]]
    if group and len(group) <= 8:
        return f"{name.split('.')[0]}.* parameters: {', '.join(group)}"
    near = get_close_matches(name, list(PARAMETERS), n=1, cutoff=0.6)
    if near:
        return f"did you mean {near[0]!r}?"
    return "see the parameter table in docs/reference/campaign.md"


def _flatten(table: dict, prefix: str = "") -> list[tuple[str, Any]]:
    """``"wind.mean_m_s" = ...`` and ``[vary.wind] mean_m_s = ...`` alike (a distribution is a
    table with one of the distribution keys)."""
    out = []
    for key, value in table.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict) and not set(value) & {"uniform", "normal", "choice"} and value:
            out += _flatten(value, f"{name}.")
        else:
            out.append((name, value))
    return out


def _distribution(value: Any, param: Parameter, where: str) -> Distribution:
    if _is_number(value):
        problem = param.check(value)
        if problem:
            raise InputError(f"{where} = {value!r}: {problem}; {param.name} must be in "
                             f"{param.range_text}")
        return Distribution("fixed", (float(value) if not param.integer else int(value),))
    if not isinstance(value, dict):
        raise InputError(f"{where} = {value!r} is neither a number nor a distribution "
                         "({ uniform = [lo, hi] }, { normal = [mean, sd], min = .., max = .. }, "
                         "{ choice = [...] })")
    kinds = [k for k in ("uniform", "normal", "choice") if k in value]
    if len(kinds) != 1:
        raise InputError(f"{where}: give exactly one of uniform, normal, choice (got "
                         f"{', '.join(sorted(value)) or 'none'})")
    kind = kinds[0]
    allowed = {kind} | ({"min", "max"} if kind == "normal" else set())
    unknown = sorted(set(value) - allowed)
    if unknown:
        hint = " (min/max bound a normal only)" if unknown[0] in ("min", "max") else ""
        raise InputError(f"{where}: unknown key {unknown[0]!r} in a {kind} distribution{hint}")
    args = value[kind]
    if not isinstance(args, list) or not args:
        raise InputError(f"{where}: {kind} takes a list, got {args!r}")
    if kind == "choice":
        for v in args:
            problem = param.check(v)
            if problem:
                raise InputError(f"{where}: choice value {v!r}: {problem}; {param.name} must be "
                                 f"in {param.range_text}")
        return Distribution("choice", tuple(args))
    if len(args) != 2 or not all(_is_number(a) and math.isfinite(a) for a in args):
        form = "[low, high]" if kind == "uniform" else "[mean, sd]"
        raise InputError(f"{where}: {kind} takes two finite numbers {form}, got {args!r}")
    a, b = float(args[0]), float(args[1])
    if kind == "uniform":
        if not a < b:
            raise InputError(f"{where}: uniform = [{a:g}, {b:g}] needs low < high (a fixed value "
                             "is written as a plain number)")
        dist = Distribution("uniform", (a, b))
    else:
        if not b > 0:
            raise InputError(f"{where}: normal = [{a:g}, {b:g}] needs a standard deviation > 0")
        low, high = (_bound(value, k, where) for k in ("min", "max"))
        low = -math.inf if low is None else low
        high = math.inf if high is None else high
        if not low < high:
            raise InputError(f"{where}: min {low:g} must be below max {high:g}")
        if not (low <= a <= high) and ((a - high) / b > 6 or (low - a) / b > 6):
            raise InputError(f"{where}: [min, max] = [{low:g}, {high:g}] is more than 6 standard "
                             f"deviations from the mean {a:g}: almost no draw would fall there")
        dist = Distribution("normal", (a, b), low, high)
    lo, hi = dist.support
    for end in (lo, hi):
        problem = param.check(end) if math.isfinite(end) else (
            None if (end < 0 and param.low is None) or (end > 0 and param.high is None)
            else f"{end:g} is unbounded")
        if problem:
            bound = " with min/max" if kind == "normal" else ""
            raise InputError(f"{where} = {dist.text()} can reach {end:g}: {param.name} must be "
                             f"in {param.range_text}; bound it{bound} (values are never clipped)")
    return dist


def _bound(value: dict, key: str, where: str) -> float | None:
    if key not in value:
        return None
    v = value[key]
    if not _is_number(v) or not math.isfinite(v):
        raise InputError(f"{where}: {key} must be a finite number, got {v!r}")
    return float(v)
