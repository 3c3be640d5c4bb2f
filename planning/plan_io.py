"""PLAN.json: the plan file every later stage reads (exporter, vehicle, analysis), and its types.
Frames: PX4 local NED about the task's ``home`` (m, m/s, rad), body rates FRD; time s from the
manoeuvre start.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from flatuav.errors import InputError
from flatuav.geodesy import Home, home_from_task
from flatuav.validate import CEILINGS, check_ceiling

from .constraints import ConstraintCheck
from .spec import Obstacle
from .vehicle import VehicleParams

PLAN_FORMAT = "flatuav-plan"
PLAN_VERSION = 1
#: The frames a PLAN.json may state; every reader refuses any other (no reader converts).
PLAN_FRAMES: tuple[str, ...] = ("NED",)

#: Columns every v1 plan has: time, position, velocity, acceleration, yaw, arm angle, gripper.
REQUIRED_COLUMNS: tuple[str, ...] = (
    "t", "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az", "yaw", "arm_angle", "gripper",
)  # fmt: skip
#: Optional columns derived from a required one when a file lacks them: column -> its integral.
DERIVED_COLUMNS: dict[str, str] = {
    "jx": "ax", "jy": "ay", "jz": "az", "yaw_rate": "yaw", "arm_rate": "arm_angle",
}  # fmt: skip
#: Optional columns of the flatness map (written when the plan was made with a vehicle model).
FLATNESS_COLUMNS: tuple[str, ...] = (
    "thrust_n", "qw", "qx", "qy", "qz", "roll", "pitch", "p", "q", "r",
    "rotor_force_1_n", "rotor_force_2_n", "rotor_force_3_n", "rotor_force_4_n",
)  # fmt: skip
#: Every column ``flatuav plan`` writes, in its order.
PLANNER_COLUMNS: tuple[str, ...] = (
    "t", "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az", "jx", "jy", "jz",
    "yaw", "yaw_rate", "arm_angle", "arm_rate", "gripper", *FLATNESS_COLUMNS,
)  # fmt: skip


def derive_columns(samples: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The :data:`DERIVED_COLUMNS` that ``samples`` lacks, as time derivatives of their source.

    ``numpy.gradient(column, t)``: second-order central differences on the (possibly non-uniform)
    sample times inside, first-order one-sided differences at both ends; yaw is unwrapped first.
    Jerk m/s^3 from acceleration, yaw rate and arm rate rad/s from yaw and arm angle.
    """
    t = np.asarray(samples["t"], dtype=float)
    out: dict[str, np.ndarray] = {}
    for name, source in DERIVED_COLUMNS.items():
        if name not in samples:
            col = np.asarray(samples[source], dtype=float)
            out[name] = np.gradient(np.unwrap(col) if source == "yaw" else col, t)
    return out


@dataclass(frozen=True)
class PlanLimits:
    """``task.limits``: the bounds the timing respected (SI, NED); ``None`` = not bounded.

    Names as :class:`flatuav.planning.limits.Limits` (climb is ``-vz``, descent ``+vz``).
    """

    speed_m_s: float | None = None
    climb_rate_m_s: float | None = None
    descent_rate_m_s: float | None = None
    accel_m_s2: float | None = None
    jerk_m_s3: float | None = None
    yaw_rate_rad_s: float | None = None
    arm_rate_rad_s: float | None = None
    vx_max_m_s: float | None = None
    vy_max_m_s: float | None = None
    ax_max_m_s2: float | None = None
    ay_max_m_s2: float | None = None

    def to_dict(self) -> dict[str, float]:
        """The PLAN.json block (bounds that are set)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None}

    @classmethod
    def from_limits(cls, limits: Any) -> PlanLimits:
        """The bounds a :class:`flatuav.planning.limits.Limits` set (the planner's, same names)."""
        return cls(**{f.name: getattr(limits, f.name) for f in fields(cls)})

    @classmethod
    def from_dict(cls, table: Any, where: str) -> PlanLimits:
        """Parse ``task.limits`` (``where`` names it in errors): known names, positive numbers."""
        table = _object(table, where)
        known = {f.name for f in fields(cls)}
        for key in table:
            if key not in known:
                raise InputError(f"{where}.{key} is not a known bound (known: {', '.join(sorted(known))})")
        return cls(**{k: _number(v, f"{where}.{k}", positive=True, optional=True) for k, v in table.items()})


@dataclass(frozen=True)
class PlanTiming:
    """``task.timing``: how the plan was timed (durations s)."""

    method: str  #: "topp", "topp-smoothed" or "uniform"
    duration_s: float
    uniform_scaling_duration_s: float | None = None  #: the paper's uniform scaling, same path
    paper_curve_duration_s: float | None = None  #: time-optimal, the paper's own curve
    paper_curve_uniform_scaling_duration_s: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """The PLAN.json block."""
        paper = None
        if self.paper_curve_duration_s is not None:
            paper = {"duration_s": self.paper_curve_duration_s,
                     "uniform_scaling_duration_s": self.paper_curve_uniform_scaling_duration_s}
        return {"method": self.method, "duration_s": self.duration_s,
                "uniform_scaling_duration_s": self.uniform_scaling_duration_s, "paper_curve": paper}

    @classmethod
    def from_dict(cls, table: Any, where: str) -> PlanTiming:
        """Parse ``task.timing`` (``where`` names it in errors)."""
        table = _object(table, where)
        paper = table.get("paper_curve")
        paper = {} if paper is None else _object(paper, f"{where}.paper_curve")
        return cls(
            method=_text(table.get("method"), f"{where}.method"),
            duration_s=_number(table.get("duration_s"), f"{where}.duration_s"),
            uniform_scaling_duration_s=_number(table.get("uniform_scaling_duration_s"),
                                               f"{where}.uniform_scaling_duration_s", optional=True),
            paper_curve_duration_s=_number(paper.get("duration_s"), f"{where}.paper_curve.duration_s",
                                           optional=True),
            paper_curve_uniform_scaling_duration_s=_number(
                paper.get("uniform_scaling_duration_s"),
                f"{where}.paper_curve.uniform_scaling_duration_s", optional=True),
        )


@dataclass(frozen=True, eq=False)
class Task:
    """``task``: what the manoeuvre was asked to do and how the planner met it (NED m, s).

    Every field is optional (``None`` or empty when a file does not give it); PLAN.json keys in
    brackets where they differ from the attribute.

    Attributes
    ----------
    name, mode:
        Task name; ``"paper"`` or ``"optimize"``.
    start_ned_m, end_ned_m:
        (3,) start and end positions [``start``, ``end``].
    grip_point_ned_m, grip_tolerance_m, grip_time_s:
        (3,) vehicle position when the gripper closes [``grip_point``], the task's allowed miss
        (m: what a flight's gripper tip may miss the object by), and when the plan passes it (s
        from the start).
    grip_planning_tolerance_m:
        How close the planned path had to pass the grip point (m, at most ``grip_tolerance_m``;
        the rest of the task's tolerance is left for tracking). An optional key of v1 added after
        the first files were written: a file without it reads as None.
    waypoints_ned_m, waypoint_tolerances_m:
        (k, 3) points to pass [``waypoints``] and their tolerances (m).
    obstacles:
        Spheres and vertical cylinders (:class:`flatuav.planning.spec.Obstacle`).
    clearance_margin_m, clearance_m:
        Margin beyond the arm length; required distance from the vehicle centre to every obstacle.
    home:
        The WGS-84 point of the NED origin (:class:`flatuav.geodesy.Home`: deg, deg, m AMSL);
        PLAN.json stores it as ``{"lat_deg", "lon_deg", "alt_m"}``, checked when the plan is read.
    limits:
        The bounds the timing respected.
    timing:
        Method and durations of the timing.
    grip_miss_m, paper_grip_miss_m:
        Closest approach to the grip point of the plan and of the paper's own curve (m).
    dynamics_1khz:
        The flatness map's thrust, rotor-force and tilt checks on a 1 kHz grid.
    planner:
        The path optimiser's diagnostics (free form).
    extra:
        Keys this version does not know, kept as read and written back after the known ones.
    """

    name: str | None = None
    mode: str | None = None
    start_ned_m: np.ndarray | None = None
    grip_point_ned_m: np.ndarray | None = None
    grip_tolerance_m: float | None = None
    grip_planning_tolerance_m: float | None = None
    end_ned_m: np.ndarray | None = None
    waypoints_ned_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    waypoint_tolerances_m: tuple[float, ...] = ()
    obstacles: tuple[Obstacle, ...] = ()
    clearance_margin_m: float | None = None
    home: Home | None = None
    limits: PlanLimits = field(default_factory=PlanLimits)
    grip_time_s: float | None = None
    clearance_m: float | None = None
    timing: PlanTiming | None = None
    grip_miss_m: float | None = None
    dynamics_1khz: dict[str, ConstraintCheck] = field(default_factory=dict)
    paper_grip_miss_m: float | None = None
    planner: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The PLAN.json ``task`` block (every known key, in the planner's order, then ``extra``)."""

        def vec(v: np.ndarray | None) -> list[float] | None:
            return None if v is None else [float(x) for x in v]

        return {
            "name": self.name,
            "mode": self.mode,
            "start": vec(self.start_ned_m),
            "grip_point": vec(self.grip_point_ned_m),
            "grip_tolerance_m": self.grip_tolerance_m,
            "grip_planning_tolerance_m": self.grip_planning_tolerance_m,
            "end": vec(self.end_ned_m),
            "waypoints": [vec(w) for w in self.waypoints_ned_m],
            "waypoint_tolerances_m": list(self.waypoint_tolerances_m),
            "obstacles": [o.to_dict() for o in self.obstacles],
            "clearance_margin_m": self.clearance_margin_m,
            "home": None if self.home is None else {"lat_deg": self.home.lat_deg,
                                                     "lon_deg": self.home.lon_deg,
                                                     "alt_m": self.home.alt_m},
            "limits": self.limits.to_dict(),
            "grip_time_s": self.grip_time_s,
            "clearance_m": self.clearance_m,
            "timing": None if self.timing is None else self.timing.to_dict(),
            "grip_miss_m": self.grip_miss_m,
            "dynamics_1khz": {k: c.to_dict() for k, c in self.dynamics_1khz.items()},
            "paper_grip_miss_m": self.paper_grip_miss_m,
            "planner": self.planner,
            **self.extra,
        }

    @classmethod
    def from_dict(cls, doc: Any, source: str = "plan") -> Task:
        """Parse a ``task`` block; errors name ``source`` and the field (``task.grip_point``).

        Raises
        ------
        flatuav.errors.InputError
            A field of the wrong type or shape (one line naming it).
        """
        doc = _object(doc, f"{source}: task")

        def at(key: str) -> str:
            return f"{source}: task.{key}"

        def num(key: str, positive: bool = False) -> float | None:
            return _number(doc.get(key), at(key), positive=positive, optional=True)

        def point(key: str) -> np.ndarray | None:
            return _point(doc.get(key), at(key), optional=True)

        waypoints = doc.get("waypoints")
        waypoints = [] if waypoints is None else _list(waypoints, at("waypoints"))
        tolerances = doc.get("waypoint_tolerances_m")
        tolerances = [] if tolerances is None else _list(tolerances, at("waypoint_tolerances_m"))
        obstacles = doc.get("obstacles")
        obstacles = [] if obstacles is None else _list(obstacles, at("obstacles"))
        dynamics = doc.get("dynamics_1khz")
        dynamics = {} if dynamics is None else _object(dynamics, at("dynamics_1khz"))
        planner = doc.get("planner")
        home = doc.get("home")
        tolerance, planning_tolerance = num("grip_tolerance_m", True), num("grip_planning_tolerance_m", True)
        if tolerance is not None and planning_tolerance is not None and planning_tolerance > tolerance:
            raise InputError(f"{at('grip_planning_tolerance_m')} = {planning_tolerance:g} m exceeds "
                             f"task.grip_tolerance_m = {tolerance:g} m")
        known = {"name", "mode", "start", "grip_point", "grip_tolerance_m",
                 "grip_planning_tolerance_m", "end", "waypoints",
                 "waypoint_tolerances_m", "obstacles", "clearance_margin_m", "home", "limits",
                 "grip_time_s", "clearance_m", "timing", "grip_miss_m", "dynamics_1khz",
                 "paper_grip_miss_m", "planner"}  # fmt: skip
        return cls(
            name=_text(doc.get("name"), at("name"), optional=True),
            mode=_text(doc.get("mode"), at("mode"), optional=True),
            start_ned_m=point("start"),
            grip_point_ned_m=point("grip_point"),
            grip_tolerance_m=tolerance,
            grip_planning_tolerance_m=planning_tolerance,
            end_ned_m=point("end"),
            waypoints_ned_m=np.array(
                [_point(w, f"{at('waypoints')}[{i}]") for i, w in enumerate(waypoints)], dtype=float
            ).reshape(-1, 3),
            waypoint_tolerances_m=tuple(
                _number(v, f"{at('waypoint_tolerances_m')}[{i}]", positive=True)
                for i, v in enumerate(tolerances)
            ),
            obstacles=tuple(_obstacle(o, f"{at('obstacles')}[{i}]") for i, o in enumerate(obstacles)),
            clearance_margin_m=num("clearance_margin_m"),
            home=None if home is None else home_from_task({"home": dict(_object(home, at("home")))}, source),
            limits=PlanLimits.from_dict({} if doc.get("limits") is None else doc["limits"], at("limits")),
            grip_time_s=num("grip_time_s"),
            clearance_m=num("clearance_m"),
            timing=None if doc.get("timing") is None else PlanTiming.from_dict(doc["timing"], at("timing")),
            grip_miss_m=num("grip_miss_m"),
            dynamics_1khz={k: ConstraintCheck.from_dict(v, f"{at('dynamics_1khz')}.{k}")
                           for k, v in dynamics.items()},
            paper_grip_miss_m=num("paper_grip_miss_m"),
            planner={} if planner is None else dict(_object(planner, at("planner"))),
            extra={k: v for k, v in doc.items() if k not in known},
        )


@dataclass
class Plan:
    """A planned manoeuvre sampled at ``rate_hz`` (columns: see :data:`REQUIRED_COLUMNS`).

    ``task``, ``constraints`` and ``vehicle`` may be given as PLAN.json mappings; they are parsed
    into :class:`Task`, :class:`~flatuav.planning.constraints.ConstraintCheck` and
    :class:`~flatuav.planning.vehicle.VehicleParams`. Missing :data:`DERIVED_COLUMNS` are added to
    ``samples`` (:func:`derive_columns`) and listed in ``derived_columns``; they are not written.

    Notes
    -----
    Frames and units: positions in metres in PX4's local NED frame (x north, y east, z down, origin at
    the task's ``home``), velocities m/s, accelerations m/s^2, jerk m/s^3, angles rad, body rates rad/s
    in body FRD, forces N, time s from the start of the manoeuvre. The format is in
    docs/concepts/plan-format.md; columnar JSON::

        {"format": "flatuav-plan", "version": 1, "frame": "NED", "rate_hz": 50, "duration_s": 7.6,
         "samples": {"t": [...], "x": [...], ...},       # one array per column, equal lengths
         "constraints": {...}, "spline": {...}, "vehicle": {...}, "task": {...}}
    """

    samples: dict[str, np.ndarray]
    rate_hz: float = 50.0
    frame: str = "NED"
    constraints: dict[str, ConstraintCheck] = field(default_factory=dict)
    spline: dict[str, Any] = field(default_factory=dict)
    vehicle: VehicleParams | None = None
    task: Task = field(default_factory=Task)
    derived_columns: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if isinstance(self.task, Mapping):
            self.task = Task.from_dict(self.task)
        self.constraints = {
            k: c if isinstance(c, ConstraintCheck) else ConstraintCheck.from_dict(c, f"constraints.{k}")
            for k, c in self.constraints.items()
        }
        if isinstance(self.vehicle, Mapping):
            self.vehicle = vehicle_from_dict(self.vehicle, "plan")
        if _derivable(self.samples):
            extra = derive_columns(self.samples)
            if extra:
                self.samples = {**self.samples, **extra}
                self.derived_columns = (*self.derived_columns, *extra)

    @property
    def duration_s(self) -> float:
        """Time of the last sample, s."""
        return float(self.samples["t"][-1])

    @property
    def position_ned_m(self) -> np.ndarray:
        """(N, 3) planned positions, NED metres."""
        return np.column_stack([self.samples["x"], self.samples["y"], self.samples["z"]])

    @property
    def velocity_ned_m_s(self) -> np.ndarray:
        """(N, 3) planned velocities, NED m/s."""
        return np.column_stack([self.samples["vx"], self.samples["vy"], self.samples["vz"]])

    def to_json_dict(self) -> dict[str, Any]:
        """The PLAN.json document as a dict (derived columns left out)."""
        return {
            "format": PLAN_FORMAT,
            "version": PLAN_VERSION,
            "frame": self.frame,
            "rate_hz": self.rate_hz,
            "duration_s": _clean(np.array([self.duration_s]))[0],  # = the written last t
            "samples": {
                k: _clean(np.asarray(v))
                for k, v in self.samples.items()
                if k not in self.derived_columns
            },
            "constraints": _jsonable({k: c.to_dict() for k, c in self.constraints.items()}),
            "spline": _jsonable(self.spline),
            "vehicle": {} if self.vehicle is None else _jsonable(self.vehicle.to_dict()),
            "task": _jsonable(self.task.to_dict()),
        }


def vehicle_from_dict(doc: Mapping[str, Any], source: str) -> VehicleParams | None:
    """Parse a PLAN.json ``vehicle`` block (``None`` when empty): every field of
    :class:`~flatuav.planning.vehicle.VehicleParams`, SI, named in errors (``vehicle.arm_mass_kg``)."""
    if not doc:
        return None
    names = [f.name for f in fields(VehicleParams)]
    for key in doc:
        if key not in names:
            raise InputError(f"{source}: vehicle.{key} is not a vehicle parameter")
    values: dict[str, Any] = {}
    for name in names:
        where = f"{source}: vehicle.{name}"
        if name not in doc:
            raise InputError(f"{where} missing (a vehicle block needs every parameter)")
        values[name] = _text(doc[name], where) if name == "name" else _number(doc[name], where)
    return VehicleParams(**values)


def save_plan(plan: Plan, path: str | Path) -> Path:
    """Write ``plan`` to ``path`` as PLAN.json (compact, floats to 1e-9 relative).

    Raises
    ------
    flatuav.errors.InputError
        A plan no reader would accept (see :func:`validate_samples`, :func:`check_frame`).
    """
    check_frame(plan.frame, str(path))
    validate_samples(plan.samples, str(path))
    text = json.dumps(plan.to_json_dict(), separators=(",", ":"))
    check_ceiling(f"{path}: the plan file's size", len(text), CEILINGS.plan_file_bytes, "bytes",
                  f"{len(plan.samples['t'])} samples at {plan.rate_hz:g} Hz; lower the output rate")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def load_plan(path: str | Path) -> Plan:
    """Read and validate a PLAN.json.

    Missing :data:`DERIVED_COLUMNS` are derived (:func:`derive_columns`).

    Every reader of a plan (export, upload, servo, replay, report) goes through here, so the
    checks below hold for all of them: ``frame`` is one of :data:`PLAN_FRAMES`, and the
    resource ceilings (:data:`flatuav.validate.CEILINGS`: file size before it is parsed, sample
    count before the columns become arrays, duration, distance of any point from the origin).

    Raises
    ------
    flatuav.errors.InputError
        Not JSON, wrong ``format``/``version``/``frame``, a missing required column, unequal column
        lengths, non-finite values, a non-increasing time column, a ``task``/``constraints``/
        ``vehicle`` field of the wrong type (naming it), or a plan above a ceiling.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such plan file")
    check_ceiling(f"{path}: the file's size", path.stat().st_size, CEILINGS.plan_file_bytes, "bytes")
    try:
        doc = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not a PLAN.json (not valid JSON: {exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != PLAN_FORMAT:
        raise InputError(f"{path}: not a flatuav plan (format must be {PLAN_FORMAT!r})")
    if doc.get("version") != PLAN_VERSION:
        raise InputError(f"{path}: plan version {doc.get('version')!r} not supported (want {PLAN_VERSION})")
    check_frame(doc.get("frame", "NED"), str(path))
    raw = doc.get("samples")
    if not isinstance(raw, dict):
        raise InputError(f"{path}: 'samples' must be an object of columns")
    for name, column in raw.items():
        if isinstance(column, list):
            check_ceiling(f"{path}: samples.{name} (number of samples)",
                          len(column), CEILINGS.plan_samples)
    try:
        samples = {k: np.asarray(v, dtype=float) for k, v in raw.items()}
    except (TypeError, ValueError):
        raise InputError(f"{path}: every sample column must be a list of numbers") from None
    validate_samples(samples, str(path))
    source = str(path)
    if doc.get("duration_s") is not None:  # optional; when stated it must be the samples' last t
        stated = _number(doc.get("duration_s"), f"{source}: duration_s")
        last = float(samples["t"][-1])
        step = float(np.max(np.diff(samples["t"])))
        if not abs(stated - last) <= step:
            raise InputError(f"{source}: duration_s is {stated:g} s but the samples end at "
                             f"t = {last:.3f} s (a plan states its last sample time)")
    constraints = _object(doc.get("constraints") or {}, f"{source}: constraints")
    spline = doc.get("spline") or {}
    return Plan(
        samples=samples,
        rate_hz=_number(doc.get("rate_hz", 50.0), f"{source}: rate_hz", positive=True),
        frame=str(doc.get("frame", "NED")),
        constraints={
            k: ConstraintCheck.from_dict(v, f"{source}: constraints.{k}") for k, v in constraints.items()
        },
        spline=dict(_object(spline, f"{source}: spline")),
        vehicle=vehicle_from_dict(_object(doc.get("vehicle") or {}, f"{source}: vehicle"), source),
        task=Task.from_dict(doc.get("task") or {}, source),
    )


def check_frame(frame: Any, source: str) -> str:
    """``frame`` when it is one of :data:`PLAN_FRAMES`; else one line naming the file, the field,
    what was found and what is accepted (a plan in ENU must not be flown as if it were NED)."""
    if not isinstance(frame, str) or frame not in PLAN_FRAMES:
        raise InputError(f"{source}: frame is {_brief(frame)}, accepted: "
                         f"{', '.join(repr(f) for f in PLAN_FRAMES)} (PX4 local NED; no reader "
                         "converts other frames)")
    return frame


def validate_samples(samples: dict[str, np.ndarray], source: str) -> None:
    """Check columns: :data:`REQUIRED_COLUMNS` present, equal lengths, finite, increasing ``t``,
    and the ceilings on sample count, duration and distance from the origin."""
    missing = [c for c in REQUIRED_COLUMNS if c not in samples]
    if missing:
        raise InputError(f"{source}: plan samples lack column(s) {', '.join(missing)}")
    n = len(samples["t"])
    if n < 2:
        raise InputError(f"{source}: plan needs at least 2 samples, has {n}")
    for name, col in samples.items():
        col = np.asarray(col)
        if col.ndim != 1 or len(col) != n:
            raise InputError(f"{source}: column {name!r} has {len(col)} samples, 't' has {n}")
        if not np.all(np.isfinite(col)):
            bad = int(np.flatnonzero(~np.isfinite(col))[0])
            raise InputError(f"{source}: column {name!r} is not finite at sample {bad}")
    if np.any(np.diff(samples["t"]) <= 0):
        bad = int(np.flatnonzero(np.diff(samples["t"]) <= 0)[0])
        raise InputError(f"{source}: 't' must increase, fails at sample {bad + 1}")
    check_ceiling(f"{source}: the number of samples", n, CEILINGS.plan_samples)
    t = np.asarray(samples["t"], dtype=float)
    check_ceiling(f"{source}: the plan's duration (t[-1] - t[0])", float(t[-1] - t[0]),
                  CEILINGS.plan_duration_s, "s")
    check_ceiling(f"{source}: the plan's start time t[0]", abs(float(t[0])),
                  CEILINGS.plan_duration_s, "s")
    reach = np.sqrt(np.asarray(samples["x"], float) ** 2 + np.asarray(samples["y"], float) ** 2
                    + np.asarray(samples["z"], float) ** 2)
    far = int(np.argmax(reach))
    check_ceiling(f"{source}: the distance of sample {far} (x, y, z) from the NED origin",
                  float(reach[far]), CEILINGS.leg_length_m, "m")


def _clean(arr: np.ndarray) -> list:
    return [float(f"{v:.10g}") for v in arr.tolist()]


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _derivable(samples: Mapping[str, Any]) -> bool:
    """True when the derived columns can be computed (time and sources present, equal lengths,
    ``t`` increasing); otherwise :func:`validate_samples` reports what is wrong."""
    try:
        t = np.asarray(samples["t"], dtype=float)
        cols = [np.asarray(samples[c], dtype=float) for c in set(DERIVED_COLUMNS.values())]
    except (KeyError, TypeError, ValueError):
        return False
    return (t.ndim == 1 and len(t) >= 2 and bool(np.all(np.diff(t) > 0))
            and all(c.shape == t.shape for c in cols))


def _brief(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _object(value: Any, where: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise InputError(f"{where} must be an object, got {_brief(value)}")
    return value


def _list(value: Any, where: str) -> list:
    if not isinstance(value, list | tuple):
        raise InputError(f"{where} must be a list, got {_brief(value)}")
    return list(value)


def _text(value: Any, where: str, optional: bool = False) -> str | None:
    if value is None and optional:
        return None
    if not isinstance(value, str):
        raise InputError(f"{where} must be a string, got {_brief(value)}")
    return value


def _number(value: Any, where: str, positive: bool = False, optional: bool = False) -> float | None:
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InputError(f"{where} must be a finite number, got {_brief(value)}")
    if positive and value <= 0:
        raise InputError(f"{where} must be positive, got {value!r}")
    return float(value)


def _point(value: Any, where: str, optional: bool = False) -> np.ndarray | None:
    if value is None and optional:
        return None
    ok = isinstance(value, list | tuple) and len(value) == 3 and all(
        isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in value
    )
    if not ok:
        raise InputError(f"{where} must be [x, y, z] NED m (3 finite numbers), got {_brief(value)}")
    return np.array(value, dtype=float)


def _obstacle(value: Any, where: str) -> Obstacle:
    """An obstacle in its PLAN.json form (:meth:`flatuav.planning.spec.Obstacle.to_dict`)."""
    doc = _object(value, where)
    kind = doc.get("kind")
    radius = _number(doc.get("radius_m"), f"{where}.radius_m")
    if radius < 0:
        raise InputError(f"{where}.radius_m must not be negative, got {radius!r}")
    center = doc.get("center")
    if kind == "sphere":
        return Obstacle("sphere", tuple(_point(center, f"{where}.center")), radius)
    if kind != "cylinder":
        raise InputError(f"{where}.kind must be 'sphere' or 'cylinder', got {_brief(kind)}")
    if not (isinstance(center, list | tuple) and len(center) == 2):
        raise InputError(f"{where}.center must be [x, y] NED m for a cylinder, got {_brief(center)}")
    cx, cy = (_number(c, f"{where}.center") for c in center)
    return Obstacle("cylinder", (cx, cy), radius, _number(doc.get("z_min"), f"{where}.z_min"),
                    _number(doc.get("z_max"), f"{where}.z_max"))
