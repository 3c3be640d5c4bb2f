"""The task spec (TOML) of ``flatuav plan``: what to grasp, where, under which bounds.
Frame: PX4 local NED about the task's ``[home]`` (m), height = ``-z``; TOML angles in degrees.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flatuav.config import get_float, get_str, get_table, get_vector, load_toml
from flatuav.errors import InputError

from .bspline import validate_knots
from .limits import Limits

MODES = ("paper", "optimize")
OBJECTIVES = ("length", "time")
#: Default planning tolerance of the grip point (mode "optimize"), m: a tenth of the task's
#: ``grip_tolerance_m``, at most this, so that the rest of the task's tolerance is left for tracking.
GRIP_PLANNING_TOLERANCE_MAX_M = 0.005


@dataclass(frozen=True)
class Waypoint:
    """A point the path must pass within ``tolerance_m`` (NED, m)."""

    position_ned_m: tuple[float, float, float]
    tolerance_m: float
    name: str = "waypoint"


@dataclass(frozen=True)
class Obstacle:
    """A sphere (``center`` 3-D) or a vertical cylinder (``center`` x, y and ``z_min_m..z_max_m``).

    All NED metres; for a cylinder ``z_min_m < z_max_m`` (z down: ``z_min_m`` is its top).
    """

    kind: str
    center_ned_m: tuple[float, ...]
    radius_m: float
    z_min_m: float = -math.inf
    z_max_m: float = math.inf

    def distance_m(self, points_ned_m: np.ndarray) -> np.ndarray:
        """Distance from each of ``(n, 3)`` points to the obstacle surface (negative inside)."""
        p = np.asarray(points_ned_m, dtype=float).reshape(-1, 3)
        if self.kind == "sphere":
            return np.linalg.norm(p - np.asarray(self.center_ned_m), axis=1) - self.radius_m
        radial = np.hypot(p[:, 0] - self.center_ned_m[0], p[:, 1] - self.center_ned_m[1])
        dr = radial - self.radius_m
        dz = np.maximum(self.z_min_m - p[:, 2], p[:, 2] - self.z_max_m)
        outside = np.hypot(np.maximum(dr, 0.0), np.maximum(dz, 0.0))
        return np.where((dr > 0) | (dz > 0), outside, np.maximum(dr, dz))

    def to_dict(self) -> dict[str, Any]:
        """PLAN.json form (``kind``, ``center``, ``radius_m`` and for cylinders ``z_min``/``z_max``)."""
        out: dict[str, Any] = {
            "kind": self.kind,
            "center": list(self.center_ned_m),
            "radius_m": self.radius_m,
        }
        if self.kind == "cylinder":
            out.update(z_min=self.z_min_m, z_max=self.z_max_m)
        return out


@dataclass(frozen=True)
class ProfileSpec:
    """Yaw and arm-angle profile: yaw from ``yaw_start`` to ``yaw_end``; the arm goes from
    ``arm_stowed`` to ``arm_grip`` (at the grip point, where the gripper closes) and back."""

    yaw_start_rad: float = 0.0
    yaw_end_rad: float = 0.0
    arm_stowed_rad: float = math.radians(75.0)
    arm_grip_rad: float = 0.0


@dataclass(frozen=True)
class PathSpec:
    """Geometry settings of ``[path]``."""

    degree: int = 3
    control_points_ned_m: tuple[tuple[float, float, float], ...] = ()  # interior points
    knots: tuple[float, ...] | None = None
    n_control_points: int | None = None
    rest_derivatives: int = 0
    objective: str = "length"
    collocation_points: int = 60
    smoothing: float = 1.0


@dataclass(frozen=True)
class TaskSpec:
    """A parsed task TOML (see the module docstring for the frame)."""

    source: str
    name: str
    mode: str
    start_ned_m: tuple[float, float, float]
    grip_ned_m: tuple[float, float, float]
    grip_tolerance_m: float
    end_ned_m: tuple[float, float, float]
    path: PathSpec
    waypoints: tuple[Waypoint, ...]
    obstacles: tuple[Obstacle, ...]
    arm_length_m: float | None  # None: the vehicle's arm_length_m
    clearance_margin_m: float
    min_height_m: float | None
    limits: Limits
    profile: ProfileSpec
    vehicle_path: Path | None  # None: the shipped default vehicle
    home: dict[str, float]
    output_rate_hz: float = 50.0
    #: How close the planned path must pass the grip point, m (<= ``grip_tolerance_m``); None:
    #: :func:`default_grip_planning_tolerance_m`. Read it through :attr:`planning_tolerance_m`.
    grip_planning_tolerance_m: float | None = None

    @property
    def planning_tolerance_m(self) -> float:
        """How close the planned path must pass the grip point, m (given or default)."""
        if self.grip_planning_tolerance_m is not None:
            return self.grip_planning_tolerance_m
        return default_grip_planning_tolerance_m(self.mode, self.grip_tolerance_m)

    def control_polygon_ned_m(self) -> np.ndarray:
        """``(n, 3)``: start, the ``[path]`` control points, end."""
        return np.array([self.start_ned_m, *self.path.control_points_ned_m, self.end_ned_m])


def default_grip_planning_tolerance_m(mode: str, grip_tolerance_m: float) -> float:
    """The planning tolerance of the grip point when the task gives none, m.

    Mode "optimize": a tenth of the task's ``grip_tolerance_m``, at most
    :data:`GRIP_PLANNING_TOLERANCE_MAX_M` (5 mm), so the plan passes (almost) through the grip
    point and the task's tolerance is left for tracking. Mode "paper": the path is fixed by its
    control points and cannot aim, so only the task's tolerance is checked.
    """
    if mode == "paper":
        return grip_tolerance_m
    return min(GRIP_PLANNING_TOLERANCE_MAX_M, 0.1 * grip_tolerance_m)


def _int(
    tbl: Mapping[str, Any], key: str, src: str, table: str, default: int, lo: int, hi: int
) -> int:
    where = f"{src}: [{table}].{key}"
    if key not in tbl:
        return default
    value = tbl[key]
    if isinstance(value, bool) or not isinstance(value, int):
        raise InputError(f"{where} must be an integer, got {value!r}")
    if not lo <= value <= hi:
        raise InputError(f"{where} must be between {lo} and {hi}, got {value}")
    return value


def _point(tbl: Mapping[str, Any], key: str, src: str, table: str) -> tuple[float, float, float]:
    x, y, z = get_vector(tbl, key, src, table, length=3)
    return (x, y, z)


def _tables(doc: Mapping[str, Any], key: str, src: str) -> list[dict]:
    """An array of tables (``[[key]]``), possibly absent."""
    if key not in doc:
        return []
    value = doc[key]
    if not isinstance(value, list) or not all(isinstance(v, Mapping) for v in value):
        raise InputError(f"{src}: {key} must be an array of tables ([[{key}]])")
    return [dict(v) for v in value]


def _check_keys(tbl: Mapping[str, Any], allowed: set[str], src: str, table: str) -> None:
    unknown = sorted(set(tbl) - allowed)
    if unknown:
        raise InputError(
            f"{src}: [{table}] has unknown field {unknown[0]!r} (known: {', '.join(sorted(allowed))})"
        )


def _parse_path(doc: Mapping[str, Any], src: str, mode: str) -> PathSpec:
    tbl = get_table(doc, "path", src, required=mode == "paper")
    _check_keys(
        tbl,
        {"degree", "control_points", "knots", "n_control_points", "rest_derivatives", "objective",
         "collocation_points", "smoothing"},
        src,
        "path",
    )  # fmt: skip
    degree = _int(tbl, "degree", src, "path", 3, 1, 7)
    cps: list[tuple[float, float, float]] = []
    if "control_points" in tbl:
        raw = tbl["control_points"]
        if not isinstance(raw, list):
            raise InputError(f"{src}: [path].control_points must be a list of [x, y, z] points")
        for i in range(len(raw)):
            cps.append(
                _point({f"control_points[{i}]": raw[i]}, f"control_points[{i}]", src, "path")
            )
    elif mode == "paper":
        raise InputError(f"{src}: [path].control_points is missing (mode 'paper' needs them)")
    knots = None
    if "knots" in tbl:
        knots = tuple(get_vector(tbl, "knots", src, "path"))
    n_ctrl = None
    if "n_control_points" in tbl:
        if mode == "paper":
            raise InputError(f"{src}: [path].n_control_points only applies to mode 'optimize'")
        n_ctrl = _int(tbl, "n_control_points", src, "path", 0, degree + 1, 40)
    return PathSpec(
        degree=degree,
        control_points_ned_m=tuple(cps),
        knots=knots,
        n_control_points=n_ctrl,
        rest_derivatives=_int(tbl, "rest_derivatives", src, "path", 0, 0, 2),
        objective=get_str(tbl, "objective", src, "path", default="length", choices=OBJECTIVES),
        collocation_points=_int(tbl, "collocation_points", src, "path", 60, 10, 400),
        smoothing=get_float(tbl, "smoothing", src, "path", default=1.0, minimum=0.0, maximum=100.0),
    )


def _parse_obstacle(tbl: dict, i: int, src: str) -> Obstacle:
    table = f"obstacles[{i}]"
    kind = get_str(tbl, "kind", src, table, choices=("sphere", "cylinder"))
    radius = get_float(tbl, "radius_m", src, table, minimum=0.0, strict_min=True)
    if kind == "sphere":
        _check_keys(tbl, {"kind", "center", "radius_m"}, src, table)
        return Obstacle("sphere", _point(tbl, "center", src, table), radius)
    _check_keys(tbl, {"kind", "center", "radius_m", "z_min_m", "z_max_m"}, src, table)
    cx, cy = get_vector(tbl, "center", src, table, length=2)
    z_min = get_float(tbl, "z_min_m", src, table)
    z_max = get_float(tbl, "z_max_m", src, table)
    if not z_min < z_max:
        raise InputError(f"{src}: [{table}].z_min_m ({z_min:g}) must be below z_max_m ({z_max:g})")
    return Obstacle("cylinder", (cx, cy), radius, z_min, z_max)


def parse_task(doc: Mapping[str, Any], src: str, base_dir: Path | None = None) -> TaskSpec:
    """Build a :class:`TaskSpec` from a parsed TOML document (``src`` names it in errors)."""
    _check_keys(
        doc,
        {"task", "path", "waypoints", "obstacles", "clearance", "limits", "profile", "home"},
        src,
        "top level",
    )
    task = get_table(doc, "task", src)
    _check_keys(
        task,
        {"name", "mode", "start", "grip", "grip_tolerance_m", "grip_planning_tolerance_m", "end",
         "vehicle", "output_rate_hz", "min_height_m"},
        src,
        "task",
    )  # fmt: skip
    mode = get_str(task, "mode", src, "task", choices=MODES)
    start = _point(task, "start", src, "task")
    grip = _point(task, "grip", src, "task")
    end = _point(task, "end", src, "task")
    grip_tol = get_float(
        task, "grip_tolerance_m", src, "task", default=0.05, minimum=0.0, strict_min=True,
        maximum=10.0,
    )
    plan_tol = None
    if "grip_planning_tolerance_m" in task:
        plan_tol = get_float(task, "grip_planning_tolerance_m", src, "task", minimum=0.0,
                             strict_min=True)
        if plan_tol > grip_tol:
            raise InputError(
                f"{src}: [task].grip_planning_tolerance_m = {plan_tol:g} m exceeds "
                f"grip_tolerance_m = {grip_tol:g} m: the plan may use at most the task's "
                "tolerance (what it leaves is for tracking)"
            )
    rate = get_float(task, "output_rate_hz", src, "task", default=50.0, minimum=1.0, maximum=1000.0)
    vehicle_path: Path | None = None
    if "vehicle" in task:
        raw = Path(get_str(task, "vehicle", src, "task"))
        candidates = [raw] if raw.is_absolute() else [(base_dir or Path.cwd()) / raw, raw]
        found = next((c for c in candidates if c.is_file()), None)
        if found is None:
            raise InputError(f"{src}: [task].vehicle file {str(raw)!r} not found")
        vehicle_path = found
    min_height = None
    if "min_height_m" in task:
        min_height = get_float(task, "min_height_m", src, "task")

    path = _parse_path(doc, src, mode)

    waypoints = []
    for i, tbl in enumerate(_tables(doc, "waypoints", src)):
        table = f"waypoints[{i}]"
        _check_keys(tbl, {"position", "tolerance_m", "name"}, src, table)
        waypoints.append(
            Waypoint(
                _point(tbl, "position", src, table),
                get_float(
                    tbl, "tolerance_m", src, table, default=0.1, minimum=0.0, strict_min=True
                ),
                get_str(tbl, "name", src, table, default=f"waypoint {i}"),
            )
        )
    obstacles = [_parse_obstacle(t, i, src) for i, t in enumerate(_tables(doc, "obstacles", src))]

    clearance = get_table(doc, "clearance", src, required=False)
    _check_keys(clearance, {"arm_length_m", "margin_m"}, src, "clearance")
    arm_length = None
    if "arm_length_m" in clearance:
        arm_length = get_float(clearance, "arm_length_m", src, "clearance", minimum=0.0)
    margin = get_float(clearance, "margin_m", src, "clearance", default=0.1, minimum=0.0)

    limits = Limits.from_table(get_table(doc, "limits", src, required=False), src)

    prof = get_table(doc, "profile", src, required=False)
    _check_keys(prof, {"yaw_deg", "yaw_end_deg", "arm_stowed_deg", "arm_grip_deg"}, src, "profile")
    yaw0 = get_float(prof, "yaw_deg", src, "profile", default=0.0, minimum=-360.0, maximum=360.0)
    profile = ProfileSpec(
        yaw_start_rad=math.radians(yaw0),
        yaw_end_rad=math.radians(
            get_float(
                prof, "yaw_end_deg", src, "profile", default=yaw0, minimum=-360.0, maximum=360.0
            )
        ),
        arm_stowed_rad=math.radians(
            get_float(
                prof, "arm_stowed_deg", src, "profile", default=75.0, minimum=-180.0, maximum=180.0
            )
        ),
        arm_grip_rad=math.radians(
            get_float(
                prof, "arm_grip_deg", src, "profile", default=0.0, minimum=-180.0, maximum=180.0
            )
        ),
    )

    home_tbl = get_table(doc, "home", src, required=False)
    _check_keys(home_tbl, {"lat_deg", "lon_deg", "alt_m"}, src, "home")
    home = {
        "lat_deg": get_float(
            home_tbl, "lat_deg", src, "home", default=47.397742, minimum=-90.0, maximum=90.0
        ),
        "lon_deg": get_float(
            home_tbl, "lon_deg", src, "home", default=8.545594, minimum=-180.0, maximum=180.0
        ),
        "alt_m": get_float(
            home_tbl, "alt_m", src, "home", default=488.0, minimum=-500.0, maximum=9000.0
        ),
    }

    spec = TaskSpec(
        source=src,
        name=get_str(task, "name", src, "task", default=Path(src).stem),
        mode=mode,
        start_ned_m=start,
        grip_ned_m=grip,
        grip_tolerance_m=grip_tol,
        end_ned_m=end,
        path=path,
        waypoints=tuple(waypoints),
        obstacles=tuple(obstacles),
        arm_length_m=arm_length,
        clearance_margin_m=margin,
        min_height_m=min_height,
        limits=limits,
        profile=profile,
        vehicle_path=vehicle_path,
        home=home,
        output_rate_hz=rate,
        grip_planning_tolerance_m=plan_tol,
    )
    check_consistency(spec)
    return spec


def clearance_m(spec: TaskSpec, vehicle_arm_length_m: float) -> float:
    """Eq. 18 clearance: distance the vehicle centre keeps from every obstacle surface, m."""
    arm = vehicle_arm_length_m if spec.arm_length_m is None else spec.arm_length_m
    return arm + spec.clearance_margin_m


def check_consistency(spec: TaskSpec, vehicle_arm_length_m: float = 0.0) -> None:
    """Reject tasks whose requirements cannot all hold (one line naming the fields).

    Checks: coincident consecutive control points; a user knot vector of the wrong shape; start,
    end, grip or a waypoint below ``min_height_m`` or inside an obstacle's clearance (eq. 18, with
    the arm length known once the vehicle is read); a grip point on the start or end; enough
    control points in mode 'optimize' for the rest conditions.
    """
    src = spec.source
    poly = spec.control_polygon_ned_m()
    steps = np.linalg.norm(np.diff(poly, axis=0), axis=1)
    if spec.path.control_points_ned_m and np.any(steps < 1e-9):
        i = int(np.flatnonzero(steps < 1e-9)[0])
        names = [
            "[task].start",
            *[f"[path].control_points[{k}]" for k in range(len(poly) - 2)],
            "[task].end",
        ]
        raise InputError(
            f"{src}: {names[i + 1]} coincides with {names[i]} (control points must be distinct)"
        )
    if spec.mode == "paper":
        n_ctrl = len(poly)
        if n_ctrl <= spec.path.degree:
            raise InputError(
                f"{src}: [path].control_points: {n_ctrl} control points (with start and end) are too few "
                f"for degree {spec.path.degree}, need {spec.path.degree + 1}"
            )
    else:
        n_ctrl = n_control_points(spec)
        need = 2 * (1 + spec.path.rest_derivatives) + 1
        if n_ctrl < need or n_ctrl <= spec.path.degree:
            raise InputError(
                f"{src}: [path].n_control_points = {n_ctrl} is too few: rest conditions of order "
                f"{spec.path.rest_derivatives} at both ends plus the grip need at least {max(need, spec.path.degree + 1)}"
            )
    if spec.path.knots is not None:
        validate_knots(spec.path.knots, spec.path.degree, n_ctrl, f"{src}: [path].knots")
    points = [
        ("[task].start", spec.start_ned_m),
        ("[task].grip", spec.grip_ned_m),
        ("[task].end", spec.end_ned_m),
    ]
    points += [
        (f"[waypoints[{i}]].position", w.position_ned_m) for i, w in enumerate(spec.waypoints)
    ]
    for name, point in points:
        if spec.min_height_m is not None and -point[2] < spec.min_height_m - 1e-12:
            raise InputError(
                f"{src}: {name} is at height {-point[2]:g} m, below [task].min_height_m = {spec.min_height_m:g} "
                "(unreachable)"
            )
        for k, obs in enumerate(spec.obstacles):
            gap = float(obs.distance_m(np.asarray(point))[0])
            need = clearance_m(spec, vehicle_arm_length_m)
            if gap <= need:
                raise InputError(
                    f"{src}: {name} is {gap:.3g} m from [obstacles[{k}]] but eq. 18 needs more than "
                    f"{need:.3g} m (arm length + margin): unreachable"
                )
    d_start = float(np.linalg.norm(np.subtract(spec.grip_ned_m, spec.start_ned_m)))
    d_end = float(np.linalg.norm(np.subtract(spec.grip_ned_m, spec.end_ned_m)))
    if min(d_start, d_end) < 1e-6:
        raise InputError(f"{src}: [task].grip coincides with the start or end point")


def n_control_points(spec: TaskSpec) -> int:
    """Control points of the optimised curve: ``[path].n_control_points`` or, by default, the
    given control points plus start and end (at least 10)."""
    if spec.path.n_control_points is not None:
        return spec.path.n_control_points
    return max(10, len(spec.path.control_points_ned_m) + 2)


def load_task(path: str | Path) -> TaskSpec:
    """Read and validate a task TOML file (frame and units: the module header and Notes).

    Notes
    -----
    Frame: every position is PX4 local NED (x north, y east, z down, metres) with its origin at the
    task's ``[home]``; height is ``-z``. The paper's x–height plane (section 3.2) maps to x = the
    paper's x, y = 0, z = -height. Angles in the TOML are degrees (``*_deg``), stored here in radians.

    The grip point is the position of the vehicle (its centre, the flat output x, y, z) when the
    gripper closes: the paper calls (7, 0.5) the "gripping position" of the vehicle in the same plane
    as its start and end positions, so we read it that way (not as the gripper tip, which hangs an arm
    length below).

    Every bad input raises :class:`flatuav.errors.InputError` naming the file and the field. See
    docs/reference/file-formats.md (task spec) for the complete format; ``examples/paper_grasp.toml`` is an instance.
    """
    path = Path(path)
    return parse_task(load_toml(path), str(path), base_dir=path.parent)
