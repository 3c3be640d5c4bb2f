"""Controller gains from TOML (``hil/data/default_gains.toml`` documents every default)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from importlib import resources
from pathlib import Path

import numpy as np

from flatuav.config import get_float, get_table, load_toml

DEFAULT_GAINS_TOML = "default_gains.toml"

GAIN_NAMES: tuple[str, ...] = (
    "pos_kp", "pos_ki", "pos_kd", "pos_i_max", "max_tilt_rad",
    "arm_kp", "arm_ki", "arm_kd", "arm_i_max",
    "sm_epsilon", "sm_k", "sm_phi", "sm_i_max",
    "sm_alt_d", "sm_alt_c", "sm_roll_d", "sm_roll_c", "sm_pitch_d", "sm_pitch_c",
    "sm_yaw_d", "sm_yaw_c",
    "pid_i_max",
    "pid_alt_kp", "pid_alt_ki", "pid_alt_kd", "pid_roll_kp", "pid_roll_ki", "pid_roll_kd",
    "pid_pitch_kp", "pid_pitch_ki", "pid_pitch_kd", "pid_yaw_kp", "pid_yaw_ki", "pid_yaw_kd",
    "pos_dob_bw", "pos_dob_max",
)  # fmt: skip
G = {name: i for i, name in enumerate(GAIN_NAMES)}


@dataclass(frozen=True)
class Gains:
    """All gains (field names as :data:`GAIN_NAMES`; SI units, angles rad).

    Notes
    -----
    The compiled controller (:mod:`flatuav.hil.controllers.core`) takes the gains as one float64 vector in
    :data:`GAIN_NAMES` order; :class:`Gains` is the readable form.
    """

    pos_kp: float
    pos_ki: float
    pos_kd: float
    pos_i_max: float
    max_tilt_rad: float
    arm_kp: float
    arm_ki: float
    arm_kd: float
    arm_i_max: float
    sm_epsilon: float
    sm_k: float
    sm_phi: float
    sm_i_max: float
    sm_alt_d: float
    sm_alt_c: float
    sm_roll_d: float
    sm_roll_c: float
    sm_pitch_d: float
    sm_pitch_c: float
    sm_yaw_d: float
    sm_yaw_c: float
    pid_i_max: float
    pid_alt_kp: float
    pid_alt_ki: float
    pid_alt_kd: float
    pid_roll_kp: float
    pid_roll_ki: float
    pid_roll_kd: float
    pid_pitch_kp: float
    pid_pitch_ki: float
    pid_pitch_kd: float
    pid_yaw_kp: float
    pid_yaw_ki: float
    pid_yaw_kd: float
    pos_dob_bw: float = 0.0
    pos_dob_max: float = 4.0

    def as_array(self) -> np.ndarray:
        """float64 vector in :data:`GAIN_NAMES` order."""
        return np.array([getattr(self, n) for n in GAIN_NAMES], dtype=np.float64)

    def with_changes(self, **changes: float) -> Gains:
        """A copy with some gains replaced."""
        return replace(self, **changes)

    def to_dict(self) -> dict[str, float]:
        """Plain dict (for summaries and log metadata)."""
        return asdict(self)


def load_gains(path: str | Path | None = None) -> Gains:
    """Read gains from a TOML file (``None``: the shipped ``hil/data/default_gains.toml``).

    Raises
    ------
    flatuav.errors.InputError
        A missing table or field, a non-number, or a negative gain (naming file and field).
    """
    if path is None:
        ref = resources.files("flatuav.hil.data").joinpath(DEFAULT_GAINS_TOML)
        with resources.as_file(ref) as real:
            return _parse(load_toml(real), DEFAULT_GAINS_TOML)
    return _parse(load_toml(path), str(path))


def _parse(doc: dict, src: str) -> Gains:
    def num(table: str, key: str, default: float | None = None, strict: bool = False) -> float:
        tbl = get_table(doc, table, src, required=default is None)
        return get_float(tbl, key, src, table, default=default, minimum=0.0, strict_min=strict)

    values: dict[str, float] = {
        "pos_kp": num("position", "kp"),
        "pos_ki": num("position", "ki"),
        "pos_kd": num("position", "kd"),
        "pos_i_max": num("position", "integral_limit", 2.0),
        "max_tilt_rad": math.radians(num("position", "max_tilt_deg", 30.0, strict=True)),
        "arm_kp": num("arm", "kp"),
        "arm_ki": num("arm", "ki"),
        "arm_kd": num("arm", "kd"),
        "arm_i_max": num("arm", "integral_limit", 0.5),
        "sm_epsilon": num("smpid", "epsilon", 0.01),
        "sm_k": num("smpid", "k", 3.0),
        "sm_phi": num("smpid", "boundary_layer", 0.0),
        "sm_i_max": num("smpid", "integral_limit", 1.0),
        "pid_i_max": num("pid", "integral_limit", 1.0),
        "pos_dob_bw": num("position", "observer_bandwidth_rad_s", 0.0),
        "pos_dob_max": num("position", "observer_limit_m_s2", 4.0),
    }
    for axis in ("altitude", "roll", "pitch", "yaw"):
        short = "alt" if axis == "altitude" else axis
        values[f"sm_{short}_d"] = num(f"smpid.{axis}", "d")
        values[f"sm_{short}_c"] = num(f"smpid.{axis}", "c")
        for g in ("kp", "ki", "kd"):
            values[f"pid_{short}_{g}"] = num(f"pid.{axis}", g)
    return Gains(**values)


def matched_pid_gains(gains: Gains) -> Gains:
    """PID gains equal to the SM-PID's equivalent PID on the error.

    Eliminating s from ``s' = -k s`` (the reaching law without its epsilon term) with
    ``s = e' + d e + c int(e)`` gives ``e'' = -(d + k) e' - (c + k d) e - k c int(e)``: a PID with
    ``kp = c + k d``, ``ki = k c``, ``kd = d + k``. With these gains the PID baseline differs from
    the SM-PID only by the epsilon sgn(s) term and the model terms of the equivalent control.
    """
    k = gains.sm_k
    changes: dict[str, float] = {}
    for axis in ("alt", "roll", "pitch", "yaw"):
        d, c = getattr(gains, f"sm_{axis}_d"), getattr(gains, f"sm_{axis}_c")
        changes[f"pid_{axis}_kp"] = c + k * d
        changes[f"pid_{axis}_ki"] = k * c
        changes[f"pid_{axis}_kd"] = d + k
    return gains.with_changes(pid_i_max=gains.sm_i_max, **changes)
