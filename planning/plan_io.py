"""PLAN.json: the plan file every later stage reads (exporter, vehicle, analysis).

The file is columnar JSON::

    {"format": "flatuav-plan", "version": 1, "frame": "NED", "rate_hz": 50, "duration_s": 7.6,
     "samples": {"t": [...], "x": [...], ...},       # one array per column, equal lengths
     "constraints": {...}, "spline": {...}, "vehicle": {...}, "task": {...}}

Frames and units: positions in metres in PX4's local NED frame (x north, y east, z down, origin at
the task's ``home``), velocities m/s, accelerations m/s^2, jerk m/s^3, angles rad, body rates rad/s
in body FRD, forces N, time s from the start of the manoeuvre.

Sample columns (:data:`REQUIRED_COLUMNS` always present, :data:`FLATNESS_COLUMNS` when the plan
was made with a vehicle model):

- ``t`` time, ``x y z`` position, ``vx vy vz`` velocity, ``ax ay az`` acceleration,
  ``jx jy jz`` jerk, ``yaw`` and ``yaw_rate``, ``arm_angle`` (alpha, tilt of the arm from body z
  about body y) and ``arm_rate``, ``gripper`` (0 open, 1 closed).
- ``thrust_n`` collective thrust, ``qw qx qy qz`` attitude quaternion (Hamilton, body FRD to NED,
  PX4's w-first order), ``roll pitch`` (rad), ``p q r`` body rates, ``rotor_force_1_n`` ..
  ``rotor_force_4_n`` (F1..F4 of eq. 4).

``task`` holds what the manoeuvre was asked to do: ``grip_point`` ([x, y, z] NED), ``grip_time_s``,
``waypoints`` (list of [x, y, z]), ``obstacles`` (list of dicts with ``kind`` sphere|cylinder,
``center`` and ``radius_m``, cylinders vertical with ``z_min``/``z_max``), ``home`` (lat_deg,
lon_deg, alt_m AMSL of the NED origin) and ``limits`` (the bounds the timing respected).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flatuav.errors import InputError

PLAN_FORMAT = "flatuav-plan"
PLAN_VERSION = 1

REQUIRED_COLUMNS: tuple[str, ...] = (
    "t", "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az", "jx", "jy", "jz",
    "yaw", "yaw_rate", "arm_angle", "arm_rate", "gripper",
)  # fmt: skip
FLATNESS_COLUMNS: tuple[str, ...] = (
    "thrust_n", "qw", "qx", "qy", "qz", "roll", "pitch", "p", "q", "r",
    "rotor_force_1_n", "rotor_force_2_n", "rotor_force_3_n", "rotor_force_4_n",
)  # fmt: skip


@dataclass
class Plan:
    """A planned manoeuvre sampled at ``rate_hz`` (see the module docstring for columns)."""

    samples: dict[str, np.ndarray]
    rate_hz: float = 50.0
    frame: str = "NED"
    constraints: dict[str, Any] = field(default_factory=dict)
    spline: dict[str, Any] = field(default_factory=dict)
    vehicle: dict[str, Any] = field(default_factory=dict)
    task: dict[str, Any] = field(default_factory=dict)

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
        """The PLAN.json document as a dict."""
        return {
            "format": PLAN_FORMAT,
            "version": PLAN_VERSION,
            "frame": self.frame,
            "rate_hz": self.rate_hz,
            "duration_s": self.duration_s,
            "samples": {k: _clean(np.asarray(v)) for k, v in self.samples.items()},
            "constraints": _jsonable(self.constraints),
            "spline": _jsonable(self.spline),
            "vehicle": _jsonable(self.vehicle),
            "task": _jsonable(self.task),
        }


def save_plan(plan: Plan, path: str | Path) -> Path:
    """Write ``plan`` to ``path`` as PLAN.json (compact, floats to 1e-9 relative)."""
    validate_samples(plan.samples, str(path))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(plan.to_json_dict(), separators=(",", ":")))
    return path


def load_plan(path: str | Path) -> Plan:
    """Read and validate a PLAN.json.

    Raises
    ------
    flatuav.errors.InputError
        Not JSON, wrong ``format``/``version``, a missing column, unequal column lengths,
        non-finite values or a non-increasing time column.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such plan file")
    try:
        doc = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not a PLAN.json (not valid JSON: {exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != PLAN_FORMAT:
        raise InputError(f"{path}: not a flatuav plan (format must be {PLAN_FORMAT!r})")
    if doc.get("version") != PLAN_VERSION:
        raise InputError(f"{path}: plan version {doc.get('version')!r} not supported (want {PLAN_VERSION})")
    raw = doc.get("samples")
    if not isinstance(raw, dict):
        raise InputError(f"{path}: 'samples' must be an object of columns")
    try:
        samples = {k: np.asarray(v, dtype=float) for k, v in raw.items()}
    except (TypeError, ValueError):
        raise InputError(f"{path}: every sample column must be a list of numbers") from None
    validate_samples(samples, str(path))
    return Plan(
        samples=samples,
        rate_hz=float(doc.get("rate_hz", 50.0)),
        frame=str(doc.get("frame", "NED")),
        constraints=doc.get("constraints", {}) or {},
        spline=doc.get("spline", {}) or {},
        vehicle=doc.get("vehicle", {}) or {},
        task=doc.get("task", {}) or {},
    )


def validate_samples(samples: dict[str, np.ndarray], source: str) -> None:
    """Check columns: all required present, equal lengths, finite, strictly increasing ``t``."""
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
