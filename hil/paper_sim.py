"""The paper's simulations of section 5.1 (Figures 10-13) on our plant, SM-PID vs PID.
Frames: NED (start hovering at rest, z = -5 m), body FRD; plant 1 kHz RK4, controller 50 Hz.
What the paper leaves open and what we chose: ``hil/MODEL.md``, "The paper's simulations".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flatuav.planning.vehicle import VehicleParams, load_vehicle

from .controllers.core import (
    INFO_NAMES,
    SETPOINT_SIZE,
    SP_ACC,
    SP_ARM,
    SP_ARM_RATE,
    SP_ATT_MODE,
    SP_PITCH,
    SP_POS,
    SP_ROLL,
    SP_VEL,
    SP_YAW,
    initial_controller_state,
)
from .controllers.gains import Gains, load_gains, matched_pid_gains
from .fast_loop import run_closed_loop
from .metrics_step import step_summary
from .model import ModelParams
from .plant import initial_state

CONTROL_RATE_HZ = 50.0
PHYSICS_RATE_HZ = 1000.0
HOVER_Z_NED_M = -5.0
STEP_DURATION_S = 12.0
SINE_DURATION_S = 20.0
SINE_FREQ_RAD_S = 1.2 * math.pi
SINE_AMPLITUDE_RAD = 1.0
SETTLING_BAND = 0.02
HEIGHT_OFFSETS_M = (0.0, 1.0, 2.0, 3.0)
TRACKING_HOLD_S = 5.0  # Figure 13 runs hold the plan's last point this long after its end

# The paper's settling ("adjustment") times, section 5.1, seconds.
PAPER_SETTLING_S = {
    "smpid": {"roll": 3.2, "pitch": 3.2, "yaw": 4.0, "arm": 2.5, "altitude": 5.5},
    "pid": {"roll": 6.0, "pitch": 6.0, "yaw": 6.4, "arm": 7.2, "altitude": 5.5},
}
STEP_SIZES = {"roll": 0.2, "pitch": 0.2, "yaw": 0.5, "arm": 0.5, "altitude": 1.0}
CONTROLLERS = ("smpid", "pid", "pid_matched")
# "pid_matched": the PID baseline with the SM-PID's equivalent gains (hil.controllers.gains.
# matched_pid_gains), separating what the gains do from what the sliding-mode/model terms do.


@dataclass
class SimRun:
    """One closed-loop run sampled at the control rate."""

    controller: str
    t_s: np.ndarray  # (n + 1,)
    states: np.ndarray  # (n + 1, 18) plant state (hil.model layout)
    setpoints: np.ndarray  # (n, SETPOINT_SIZE)
    force_cmd: np.ndarray  # (n, 4)
    arm_torque: np.ndarray  # (n,)
    info: np.ndarray  # (n, INFO_SIZE), columns INFO_NAMES
    disturbance: np.ndarray  # (n, 7)

    def column(self, name: str) -> np.ndarray:
        """A state signal by name: roll, pitch, yaw, x, y, z, arm, altitude (= -z)."""
        idx = {"roll": 0, "pitch": 1, "yaw": 2, "x": 3, "y": 4, "z": 5, "arm": 6}
        if name == "altitude":
            return -self.states[:, 5]
        return self.states[:, idx[name]]

    def info_column(self, name: str) -> np.ndarray:
        """A controller diagnostic (see :data:`flatuav.hil.controllers.core.INFO_NAMES`)."""
        return self.info[:, INFO_NAMES.index(name)]


class PaperSim:
    """Runs the experiments for one vehicle and gain set."""

    def __init__(self, vehicle: VehicleParams | None = None, gains: Gains | None = None) -> None:
        self.vehicle = vehicle if vehicle is not None else load_vehicle()
        self.gains = gains if gains is not None else load_gains()
        self.model = ModelParams.from_vehicle(self.vehicle)
        self.prm = self.model.as_array()

    def run(self, controller: str, setpoints: np.ndarray, disturbance: np.ndarray | None = None,
            position_ned_m=(0.0, 0.0, HOVER_Z_NED_M), yaw_rad: float = 0.0,
            plant_model: ModelParams | None = None) -> SimRun:
        """Closed-loop run over the given per-period setpoints (layout ``SP_*``).

        ``plant_model`` (default: the controller's own model) lets the plant differ from what the
        controller assumes (robustness runs).
        """
        kind = 0 if controller == "smpid" else 1
        gains = matched_pid_gains(self.gains) if controller == "pid_matched" else self.gains
        n = setpoints.shape[0]
        dist = np.zeros((n, 7)) if disturbance is None else disturbance
        plant = self.model if plant_model is None else plant_model
        x0 = initial_state(plant, position_ned_m, yaw_rad)
        steps = int(round(PHYSICS_RATE_HZ / CONTROL_RATE_HZ))
        states, force, torque, info, _cs = run_closed_loop(
            kind, np.ascontiguousarray(setpoints), np.ascontiguousarray(dist), x0,
            initial_controller_state(self.prm), gains.as_array(), self.prm,
            1.0 / PHYSICS_RATE_HZ, steps, plant.as_array(),
        )  # fmt: skip
        t = np.arange(n + 1) / CONTROL_RATE_HZ
        return SimRun(controller, t, states, setpoints, force, torque, info, dist)


def hold_setpoints(n: int, position_ned_m=(0.0, 0.0, HOVER_Z_NED_M)) -> np.ndarray:
    """(n, SETPOINT_SIZE) setpoints holding a position, yaw 0, arm down."""
    sp = np.zeros((n, SETPOINT_SIZE))
    sp[:, SP_POS : SP_POS + 3] = position_ned_m
    return sp


def step_setpoints(channel: str, duration_s: float = STEP_DURATION_S) -> tuple[np.ndarray, float]:
    """Setpoints of the Figure 10 step on ``channel``; returns (setpoints, target)."""
    n = int(round(duration_s * CONTROL_RATE_HZ))
    sp = hold_setpoints(n)
    size = STEP_SIZES[channel]
    if channel in ("roll", "pitch"):
        sp[:, SP_ATT_MODE] = 1.0
        sp[:, SP_ROLL if channel == "roll" else SP_PITCH] = size
        return sp, size
    if channel == "yaw":
        sp[:, SP_YAW] = size
        return sp, size
    if channel == "arm":
        sp[:, SP_ARM] = size
        return sp, size
    sp[:, SP_POS + 2] = HOVER_Z_NED_M - size
    return sp, -HOVER_Z_NED_M + size


def sine_setpoints(duration_s: float = SINE_DURATION_S) -> np.ndarray:
    """Figure 11/12 setpoints: hold position, arm ``A sin(1.2 pi t)`` with its rate."""
    n = int(round(duration_s * CONTROL_RATE_HZ))
    sp = hold_setpoints(n)
    t = np.arange(n) / CONTROL_RATE_HZ
    sp[:, SP_ARM] = SINE_AMPLITUDE_RAD * np.sin(SINE_FREQ_RAD_S * t)
    sp[:, SP_ARM_RATE] = SINE_AMPLITUDE_RAD * SINE_FREQ_RAD_S * np.cos(SINE_FREQ_RAD_S * t)
    return sp


def disturbance_fig12(n: int) -> np.ndarray:
    """(n, 7) external generalized force of Figure 12 (see hil/MODEL.md, "The paper's simulations")."""
    t = np.arange(n) / CONTROL_RATE_HZ
    dist = np.zeros((n, 7))
    wave = 0.1 * (np.sin(2 * np.pi * 0.5 * t + 0.3) + 0.5 * np.sin(2 * np.pi * 1.7 * t))
    dist[:, 0] = wave
    dist[:, 1] = wave
    dist[:, 2] = 0.02 * np.sin(2 * np.pi * 0.3 * t)
    dist[(t >= 4.0) & (t < 5.0), 3] = 2.0
    return dist


def plan_setpoints(plan_samples: dict[str, np.ndarray], height_offset_m: float = 0.0,
                   hold_s: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Setpoints from PLAN.json-style columns (resampled to 50 Hz, NED), holding the last point
    for ``hold_s`` more seconds, and the start position ``height_offset_m`` above the plan's
    first point."""
    t = np.asarray(plan_samples["t"], float)
    tc = np.arange(0.0, t[-1] + hold_s + 1e-9, 1.0 / CONTROL_RATE_HZ)
    tp = np.clip(tc, t[0], t[-1])
    sp = np.zeros((tc.size, SETPOINT_SIZE))
    cols = {SP_POS: "x", SP_POS + 1: "y", SP_POS + 2: "z", SP_VEL: "vx", SP_VEL + 1: "vy",
            SP_VEL + 2: "vz", SP_ACC: "ax", SP_ACC + 1: "ay", SP_ACC + 2: "az", SP_YAW: "yaw",
            SP_ARM: "arm_angle", SP_ARM_RATE: "arm_rate"}  # fmt: skip
    for idx, name in cols.items():
        if name in plan_samples:
            sp[:, idx] = np.interp(tp, t, np.asarray(plan_samples[name], float))
    after = tc > t[-1]
    sp[after, SP_VEL : SP_VEL + 3] = 0.0
    sp[after, SP_ACC : SP_ACC + 3] = 0.0
    sp[after, SP_ARM_RATE] = 0.0
    start = np.array([plan_samples["x"][0], plan_samples["y"][0], plan_samples["z"][0] - height_offset_m])
    return sp, start


def step_experiments(sim: PaperSim) -> tuple[dict[str, dict[str, SimRun]], dict]:
    """Figure 10: ``runs[channel][controller]`` and the metrics table."""
    runs: dict[str, dict[str, SimRun]] = {}
    table: dict[str, dict[str, dict[str, float]]] = {}
    for channel in STEP_SIZES:
        sp, target = step_setpoints(channel)
        runs[channel] = {}
        table[channel] = {}
        for ctrl in CONTROLLERS:
            run = sim.run(ctrl, sp)
            runs[channel][ctrl] = run
            metrics = step_summary(run.t_s, run.column(channel), target, SETTLING_BAND)
            metrics["paper_settling_time_s"] = PAPER_SETTLING_S.get(ctrl, {}).get(channel)
            table[channel][ctrl] = metrics
    return runs, table


def fluctuation(run: SimRun, name: str, after_s: float = 5.0, reference: np.ndarray | None = None) -> dict:
    """Peak-to-peak and RMS of a signal (minus ``reference``) after ``after_s``."""
    sig = run.column(name)
    if reference is not None:
        sig = sig - reference
    keep = run.t_s >= after_s
    seg = sig[keep]
    return {"peak_to_peak": float(np.ptp(seg)), "rms": float(np.sqrt(np.mean(seg**2)))}


def sine_experiments(sim: PaperSim, disturbed: bool) -> tuple[dict[str, SimRun], dict]:
    """Figure 11 (``disturbed=False``) or 12: runs per controller and fluctuation figures."""
    sp = sine_setpoints()
    dist = disturbance_fig12(sp.shape[0]) if disturbed else None
    runs, table = {}, {}
    for ctrl in CONTROLLERS:
        run = sim.run(ctrl, sp, dist)
        runs[ctrl] = run
        arm_ref = np.concatenate([sp[:, SP_ARM], sp[-1:, SP_ARM]])
        table[ctrl] = {
            "pitch": fluctuation(run, "pitch"),
            "roll": fluctuation(run, "roll"),
            "x": fluctuation(run, "x"),
            "altitude": fluctuation(run, "altitude", reference=np.full(run.t_s.size, -HOVER_Z_NED_M)),
            "arm_tracking_error": fluctuation(run, "arm", reference=arm_ref),
        }
    return runs, table


def tracking_experiments(sim: PaperSim, plan_samples: dict[str, np.ndarray]) -> tuple[dict, dict]:
    """Figure 13: ``runs[controller][offset]`` and RMS / final tracking errors."""
    runs: dict[str, dict[float, SimRun]] = {}
    table: dict[str, dict[str, dict[str, float]]] = {}
    for ctrl in ("smpid", "pid"):
        runs[ctrl], table[ctrl] = {}, {}
        for off in HEIGHT_OFFSETS_M:
            sp, start = plan_setpoints(plan_samples, off, TRACKING_HOLD_S)
            run = sim.run(ctrl, sp, position_ned_m=tuple(start), yaw_rad=float(sp[0, SP_YAW]))
            runs[ctrl][off] = run
            ref = np.vstack([sp[:, SP_POS : SP_POS + 3], sp[-1:, SP_POS : SP_POS + 3]])
            err = np.linalg.norm(run.states[:, 3:6] - ref, axis=1)
            within = np.flatnonzero(err > 0.1)
            table[ctrl][f"{off:g}"] = {
                "rms_error_m": float(np.sqrt(np.mean(err**2))),
                "max_error_m": float(np.max(err)),
                "final_error_m": float(err[-1]),
                "time_to_within_0.1m_s": float(run.t_s[within[-1] + 1]) if within.size and within[-1] + 1 < err.size else (0.0 if within.size == 0 else math.nan),
            }
    return runs, table


# Robustness (the paper: "robust to external disturbance and parameters"): the plant's arm is
# heavier and its pitch/roll inertia larger than the controllers assume.
MISMATCH = {"m2": 1.5, "Ix": 1.3, "Iy": 1.3, "Jy": 1.5}


def mismatched_model(model: ModelParams, factors: dict[str, float] = MISMATCH) -> ModelParams:
    """``model`` with some parameters scaled (``factors``: name -> factor)."""
    values = dict(model.__dict__)
    for name, factor in factors.items():
        values[name] = values[name] * factor
    return ModelParams(**values)


def robustness_experiments(sim: PaperSim) -> dict:
    """Figure 10 steps and the Figure 12 run on the mismatched plant (:data:`MISMATCH`)."""
    plant = mismatched_model(sim.model)
    table: dict = {"factors": MISMATCH, "steps": {}, "figure12": {}}
    for channel in STEP_SIZES:
        sp, target = step_setpoints(channel)
        table["steps"][channel] = {}
        for ctrl in CONTROLLERS:
            run = sim.run(ctrl, sp, plant_model=plant)
            table["steps"][channel][ctrl] = step_summary(run.t_s, run.column(channel), target, SETTLING_BAND)
    sp = sine_setpoints()
    dist = disturbance_fig12(sp.shape[0])
    for ctrl in CONTROLLERS:
        run = sim.run(ctrl, sp, dist, plant_model=plant)
        table["figure12"][ctrl] = {n: fluctuation(run, n) for n in ("pitch", "roll", "x")}
    return table
