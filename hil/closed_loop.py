"""Closed loop: plant (1 kHz RK4) + SM-PID or PID controller (50 Hz), stepped by setpoints.
Frames: NED world, body FRD, quaternions w-first (body FRD -> NED).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flatuav.errors import InputError
from flatuav.planning.vehicle import VehicleParams, load_vehicle

from .conditions import FlightConditions
from .controllers.core import (
    INFO_NAMES,
    INFO_SIZE,
    KIND_PID,
    KIND_SMPID,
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
from .controllers.gains import Gains, load_gains
from .fast_loop import advance
from .flight_physics import ArmSchedule, FlightPhysics
from .model import ModelParams
from .plant import VehicleState, initial_state, pseudo_acceleration, state_to_vehicle_state

__all__ = ["ClosedLoop", "Setpoint", "VehicleState", "CONTROLLER_KINDS", "setpoint_vector"]

CONTROLLER_KINDS = {"smpid": KIND_SMPID, "pid": KIND_PID}


@dataclass(frozen=True)
class Setpoint:
    """What the controller should track (NED, SI units).

    ``acceleration_ned_m_s2`` is feed-forward (the plan's acceleration). ``roll_rad`` /
    ``pitch_rad``, when both given, switch the horizontal loop off and command the attitude
    directly (used by the paper's attitude step responses).
    """

    position_ned_m: Sequence[float] = (0.0, 0.0, 0.0)
    velocity_ned_m_s: Sequence[float] = (0.0, 0.0, 0.0)
    acceleration_ned_m_s2: Sequence[float] = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0
    arm_angle_rad: float = 0.0
    gripper: float = 0.0
    arm_rate_rad_s: float = 0.0
    roll_rad: float | None = None
    pitch_rad: float | None = None


def setpoint_vector(sp: Setpoint) -> np.ndarray:
    """The compiled controller's setpoint layout (``hil.controllers.core.SP_*``)."""
    vec = np.zeros(SETPOINT_SIZE)
    vec[SP_POS : SP_POS + 3] = sp.position_ned_m
    vec[SP_VEL : SP_VEL + 3] = sp.velocity_ned_m_s
    vec[SP_ACC : SP_ACC + 3] = sp.acceleration_ned_m_s2
    vec[SP_YAW] = sp.yaw_rad
    vec[SP_ARM] = sp.arm_angle_rad
    vec[SP_ARM_RATE] = sp.arm_rate_rad_s
    if sp.roll_rad is not None and sp.pitch_rad is not None:
        vec[SP_ROLL] = sp.roll_rad
        vec[SP_PITCH] = sp.pitch_rad
        vec[SP_ATT_MODE] = 1.0
    if not np.all(np.isfinite(vec)):
        raise InputError(f"setpoint has non-finite values: {sp}")
    return vec


@dataclass
class ControllerOutput:
    """The last controller outputs (for logs): attitude setpoint, U1..U4, T, surfaces."""

    values: dict[str, float] = field(default_factory=dict)
    rotor_force_cmd_n: np.ndarray = field(default_factory=lambda: np.zeros(4))
    arm_torque_n_m: float = 0.0


class ClosedLoop:
    """Plant + controller.

    Parameters
    ----------
    vehicle : VehicleParams | str | Path | None
        Vehicle parameters or a vehicle TOML path (``None``: the default 1.5 kg + 0.2 kg).
    gains : Gains | str | Path | None
        Gains or a gains TOML (``None``: ``hil/data/default_gains.toml``).
    controller : {"smpid", "pid"}
        Sliding-mode PID (the paper's) or the PID baseline.
    physics_rate_hz, control_rate_hz : float
        RK4 rate (default 1000) and controller rate (default 50, the paper's 0.02 s); the
        physics rate must be a whole multiple of the control rate.
    conditions : FlightConditions or None
        What differs from the nominal vehicle and calm air in this flight (the controller keeps
        assuming ``vehicle``): :class:`flatuav.hil.conditions.FlightConditions`. ``None`` or the
        nominal conditions fly exactly the paper's plant. Sensor errors do not apply (the
        controller reads the true state).

    Notes
    -----
    This is what the built-in vehicle (``flatuav sim``) runs. Frames: NED world, body FRD,
    quaternions w-first (body FRD -> NED). The controller runs at ``control_rate_hz`` (the paper's
    0.02 s period) with its outputs held between runs; the physics at ``physics_rate_hz``.

    Under conditions, at each control instant: the arm's commands are those the servos carry out
    then (delayed by the servo latency and the arm timing offset; the setpoints' or, after
    :meth:`follow_arm`, a schedule's), the payload is taken when the gripper they carry out
    closes (:meth:`flatuav.hil.flight_physics.FlightPhysics.grip`), and the wind's drag is
    evaluated and held for the period. The ground is z = 0 (the wind's height reference).
    """

    def __init__(
        self,
        vehicle: VehicleParams | str | Path | None = None,
        gains: Gains | str | Path | None = None,
        controller: str = "smpid",
        physics_rate_hz: float = 1000.0,
        control_rate_hz: float = 50.0,
        conditions: FlightConditions | None = None,
    ) -> None:
        if controller not in CONTROLLER_KINDS:
            raise InputError(f"controller must be one of {', '.join(CONTROLLER_KINDS)}, got {controller!r}")
        ratio = physics_rate_hz / control_rate_hz if control_rate_hz > 0 else float("nan")
        if not math.isfinite(ratio) or ratio < 1 or abs(ratio - round(ratio)) > 1e-9:
            raise InputError(
                f"physics_rate_hz ({physics_rate_hz}) must be a whole multiple of control_rate_hz ({control_rate_hz})"
            )
        if vehicle is None or isinstance(vehicle, str | Path):
            vehicle = load_vehicle(vehicle)
        if gains is None or isinstance(gains, str | Path):
            gains = load_gains(gains)
        self.vehicle = vehicle
        self.gains = gains
        self.controller = controller
        self.kind = CONTROLLER_KINDS[controller]
        self.model = ModelParams.from_vehicle(vehicle)
        self.prm = self.model.as_array()
        self.gain_vec = gains.as_array()
        self.physics_dt = 1.0 / physics_rate_hz
        self.steps_per_control = int(round(ratio))
        self.disturbance = np.zeros(7)
        self.conditions = conditions if conditions is not None else FlightConditions()
        #: None for the nominal flight (the paper's plant, unchanged code path)
        self.physics = None if self.conditions.is_nominal else FlightPhysics(vehicle, self.conditions)
        self.arm: ArmSchedule | None = None
        self._aero = np.zeros(7)
        self.reset()
        self.step(Setpoint(), 0.0)  # compile (or load) the loop now, not in a real-time caller's
        # first step: compiling stalls the built-in vehicle's thread for seconds (link lost)

    def reset(self, position_ned_m: Sequence[float] = (0.0, 0.0, 0.0), yaw_rad: float = 0.0,
              arm_angle_rad: float = 0.0) -> VehicleState:
        """Hovering at rest at ``position_ned_m`` (rotors at the true hover speed), controller
        cleared, no payload held, the arm's servos holding ``arm_angle_rad``."""
        if self.physics is not None:
            self.physics.reset()
            self.arm = self.physics.start_arm((float(arm_angle_rad), 0.0, 0.0))
        plant = self.plant_model
        self.x = initial_state(plant, position_ned_m, yaw_rad, arm_angle_rad)
        self.cs = initial_controller_state(self.prm)
        self.hold = np.zeros(5)
        self.hold[0:4] = plant.total_mass * plant.g / 4.0
        self.info = np.zeros(INFO_SIZE)
        self.step_counter = 0
        self._aero = np.zeros(7)
        return self.state

    @property
    def plant_model(self) -> ModelParams:
        """The physical constants the plant integrates now (:attr:`model` is what the controller
        assumes; they differ under conditions, and once a payload is held)."""
        return self.model if self.physics is None else self.physics.model

    @property
    def prm_plant(self) -> np.ndarray:
        return self.prm if self.physics is None else self.physics.prm

    def follow_arm(self, trajectory) -> None:
        """From now on the arm's servos play ``trajectory`` (an
        :class:`flatuav.hil.vehicle.arm_driver.ArmTrajectory`, its t = 0 now), delayed by the
        conditions' servo latency and arm timing offset (a negative total moves it early),
        instead of the setpoints' arm angle, rate and gripper: what the arm MCU outputs."""
        if self.arm is None:
            self.arm = ArmSchedule(self.conditions.arm_delay_s, (float(self.x[6]), 0.0, 0.0))
        self.arm.follow(trajectory, self.t_s)

    @property
    def t_s(self) -> float:
        """Simulated time since reset, s."""
        return self.step_counter * self.physics_dt

    def step(self, setpoint: Setpoint, duration_s: float) -> VehicleState:
        """Track ``setpoint`` for ``duration_s`` (rounded to whole physics steps, >= 0)."""
        if not math.isfinite(duration_s) or duration_s < 0:
            raise InputError(f"duration_s must be a finite number >= 0, got {duration_s!r}")
        n = int(round(duration_s / self.physics_dt))
        vec = setpoint_vector(setpoint)
        if self.physics is None and self.arm is None:  # the paper's plant, as it always was
            self.step_counter = advance(
                self.kind, vec, self.disturbance, self.x, self.cs, self.gain_vec, self.prm,
                self.physics_dt, self.steps_per_control, self.step_counter, n, self.hold, self.info,
                self.prm,
            )  # fmt: skip
            return self.state
        if self.arm is not None and self.arm.trajectory is None:
            command = (setpoint.arm_angle_rad, setpoint.arm_rate_rad_s, setpoint.gripper)
            if self.conditions.arm_delay_s < 0.0 and n > 0 and self.arm.history \
                    and self.arm.history[-1][1] != command:
                raise InputError(f"an arm timing offset of {self.conditions.arm_timing_offset_s:g} s "
                                 "(arm early) moves the arm before its command: give the arm's "
                                 "schedule with ClosedLoop.follow_arm")
            self.arm.command(self.t_s, *command)
        spc = self.steps_per_control
        while n > 0:
            chunk = min(n, spc - self.step_counter % spc)
            if self.step_counter % spc == 0:  # a control instant
                self._apply_conditions(vec, setpoint.gripper)
            self.step_counter = advance(
                self.kind, vec, self.disturbance + self._aero, self.x, self.cs, self.gain_vec,
                self.prm, self.physics_dt, spc, self.step_counter, chunk, self.hold, self.info,
                self.prm_plant,
            )  # fmt: skip
            n -= chunk
        return self.state

    def _apply_conditions(self, vec: np.ndarray, gripper: float) -> None:
        """At a control instant: the arm commands the servos carry out now, the payload, the air."""
        t = self.t_s
        if self.arm is not None:
            angle, rate, gripper = self.arm.at(t)
            vec[SP_ARM], vec[SP_ARM_RATE] = angle, rate
        if self.physics is not None:
            self.physics.grip(self.x, gripper, t)
            self._aero = self.physics.aero_force(self.x, self.physics_dt * self.steps_per_control)

    @property
    def state(self) -> VehicleState:
        """The current :class:`VehicleState`."""
        ext = self.disturbance + self._aero
        pdot = pseudo_acceleration(self.x, self.hold[0:4], self.hold[4], self.prm_plant, ext)
        return state_to_vehicle_state(self.t_s, self.x, pdot, self.prm_plant)

    @property
    def output(self) -> ControllerOutput:
        """The last controller outputs (desired roll/pitch/yaw, U1..U4, T, surfaces)."""
        return ControllerOutput(
            values={name: float(v) for name, v in zip(INFO_NAMES, self.info, strict=True)},
            rotor_force_cmd_n=self.hold[0:4].copy(),
            arm_torque_n_m=float(self.hold[4]),
        )

    def specific_force_frd(self) -> np.ndarray:
        """Accelerometer reading at B (body FRD, m/s^2) under the held inputs."""
        from .plant import specific_force_frd

        return specific_force_frd(self.x, self.hold[0:4], self.hold[4], self.prm_plant,
                                  self.disturbance + self._aero)
