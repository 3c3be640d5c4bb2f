"""Open-loop plant: the quadrotor + arm stepped under given rotor forces and arm torque.

Frames: world PX4 local NED, body FRD, quaternion w-first (Hamilton, body FRD -> NED).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from flatuav.errors import InputError
from flatuav.frames import euler_to_quaternion, quaternion_to_euler
from flatuav.planning.vehicle import VehicleParams, load_vehicle

from . import fast_dynamics as fd
from . import model as ref
from .conditions import FlightConditions
from .flight_physics import FlightPhysics


@dataclass(frozen=True)
class VehicleState:
    """Plant state as the rest of flatuav sees it (NED, FRD, SI units)."""

    t_s: float
    position_ned_m: np.ndarray  # (3,) position of the centroid B
    velocity_ned_m_s: np.ndarray  # (3,)
    acceleration_ned_m_s2: np.ndarray  # (3,) kinematic acceleration of B
    quaternion_wxyz: np.ndarray  # (4,) body FRD -> NED, Hamilton, w first
    angular_velocity_frd_rad_s: np.ndarray  # (3,) body rates p, q, r
    arm_angle_rad: float  # alpha, tilt of the arm from body z about body y
    arm_rate_rad_s: float
    rotor_forces_n: np.ndarray  # (4,) F1..F4 actually produced (after motor lag)

    @property
    def euler_rad(self) -> np.ndarray:
        """(roll, pitch, yaw), ZYX, rad."""
        return quaternion_to_euler(self.quaternion_wxyz)


def initial_state(
    mp: ref.ModelParams,
    position_ned_m: Sequence[float] = (0.0, 0.0, 0.0),
    yaw_rad: float = 0.0,
    arm_angle_rad: float = 0.0,
    rotors_spinning: bool = True,
) -> np.ndarray:
    """18-state at rest: level, arm at ``arm_angle_rad``, rotors at hover speed (or stopped)."""
    state = ref.hover_state(mp, position_ned_m, yaw_rad)
    state[6] = arm_angle_rad
    if not rotors_spinning:
        state[14:18] = 0.0
    return state


def state_to_vehicle_state(t_s: float, state: np.ndarray, pdot: np.ndarray, prm: np.ndarray) -> VehicleState:
    """Convert an 18-state (and its pseudo-acceleration) into a :class:`VehicleState`."""
    rot = ref.rotation_body_to_ned(state[0], state[1], state[2])
    w, v = state[7:10], state[10:13]
    acc_body = pdot[3:6] + _cross(w, v)
    return VehicleState(
        t_s=float(t_s),
        position_ned_m=state[3:6].copy(),
        velocity_ned_m_s=rot @ v,
        acceleration_ned_m_s2=rot @ acc_body,
        quaternion_wxyz=euler_to_quaternion(state[0], state[1], state[2]),
        angular_velocity_frd_rad_s=w.copy(),
        arm_angle_rad=float(state[6]),
        arm_rate_rad_s=float(state[13]),
        rotor_forces_n=prm[8] * state[14:18] ** 2,
    )


def pseudo_acceleration(state: np.ndarray, force_cmd: np.ndarray, arm_torque: float,
                        prm: np.ndarray, ext: np.ndarray | None = None) -> np.ndarray:
    """p' (7) at ``state`` under the held inputs (compiled model)."""
    pdot = np.empty(7)
    fd.pseudo_acceleration(state, np.asarray(force_cmd, dtype=float), float(arm_torque),
                           _NO_DISTURBANCE if ext is None else ext, prm, pdot)
    return pdot


_NO_DISTURBANCE = np.zeros(7)  # read only by the kernel


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of two 3-vectors on floats (a tenth of its time: it runs every plant step)."""
    ax, ay, az = a.tolist()
    bx, by, bz = b.tolist()
    return np.array([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx])


def specific_force_frd(state: np.ndarray, force_cmd: np.ndarray, arm_torque: float,
                       prm: np.ndarray, ext: np.ndarray | None = None) -> np.ndarray:
    """Accelerometer reading at B in body FRD, m/s^2 (``(0, 0, -g)`` at rest in hover); ``ext``
    is the external generalized force acting (drag: an accelerometer feels it), or None."""
    pdot = pseudo_acceleration(state, force_cmd, arm_torque, prm, ext)
    g_b = ref.gravity_body(state[0], state[1], prm[10])
    return pdot[3:6] + _cross(state[7:10], state[10:13]) - g_b


def integrate_scipy(state0: np.ndarray, force_cmd: np.ndarray, arm_torque: float, duration_s: float,
                    mp: ref.ModelParams, rtol: float = 1e-10, atol: float = 1e-10) -> np.ndarray:
    """Integrate the reference model with scipy's adaptive RK45 (DOP853) under held inputs."""
    from scipy.integrate import solve_ivp

    state0 = np.asarray(state0, dtype=float).copy()
    if mp.tau_motor <= 0.0:
        state0[14:18] = ref.rotor_speed_command(np.asarray(force_cmd, float), mp)
    sol = solve_ivp(
        lambda _t, y: ref.state_derivative(y, force_cmd, arm_torque, mp),
        (0.0, duration_s), state0, method="DOP853", rtol=rtol, atol=atol,
    )  # fmt: skip
    if not sol.success:
        raise RuntimeError(f"solve_ivp failed: {sol.message}")
    return sol.y[:, -1]


def _rk4_numpy(deriv, x: np.ndarray, force: np.ndarray, torque: float, dt: float, mp) -> np.ndarray:
    k1 = deriv(x, force, torque, mp)
    k2 = deriv(x + 0.5 * dt * k1, force, torque, mp)
    k3 = deriv(x + 0.5 * dt * k2, force, torque, mp)
    k4 = deriv(x + dt * k3, force, torque, mp)
    return x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


class Plant:
    """The open-loop plant for the HIL bridge: set rotor forces + arm torque, step, read state.

    This is what the PX4 HIL bridge drives (PX4 computes the motor commands; we integrate the
    physics and produce sensor values). Frames: world PX4 local NED, body FRD, quaternion w-first
    (Hamilton, body FRD -> NED). Physics: :mod:`flatuav.hil.model` (reference) / :mod:`flatuav.hil.fast_dynamics`
    (compiled, used here), fixed-step RK4 at ``physics_rate_hz`` (default 1 kHz), or scipy's
    adaptive ``solve_ivp`` (``integrator="scipy"``, for checking).

    Parameters
    ----------
    vehicle : VehicleParams | None
        Vehicle parameters (``None``: :func:`flatuav.planning.vehicle.load_vehicle` default,
        1.5 kg quadrotor + 0.2 kg arm).
    physics_rate_hz : float
        Fixed RK4 step rate (default 1 kHz).
    integrator : {"rk4", "scipy"}
        ``"scipy"`` uses adaptive ``solve_ivp`` on the reference model (slow; for checking).
    model : {"full", "simplified"}
        ``"full"``: eq. 1 (compiled); ``"simplified"``: the paper's small-angle eqs. 5-7
        (:mod:`flatuav.hil.model_simplified`, numpy RK4, slow; for comparison near hover).
    conditions : FlightConditions or None
        This flight's :class:`flatuav.hil.conditions.FlightConditions` (full model, RK4 only):
        the true mass properties, the payload (taken by :meth:`grip`) and the wind's drag, which
        is evaluated at the start of each :meth:`step` and held over it. ``None`` or the nominal
        conditions: the paper's plant. :attr:`model` and :attr:`prm` are the true constants now.
    """

    def __init__(self, vehicle: VehicleParams | None = None, physics_rate_hz: float = 1000.0,
                 integrator: str = "rk4", model: str = "full",
                 conditions: FlightConditions | None = None) -> None:
        if physics_rate_hz <= 0 or not math.isfinite(physics_rate_hz):
            raise InputError(f"physics_rate_hz must be a positive number, got {physics_rate_hz}")
        if integrator not in ("rk4", "scipy"):
            raise InputError(f"integrator must be 'rk4' or 'scipy', got {integrator!r}")
        if model not in ("full", "simplified"):
            raise InputError(f"model must be 'full' or 'simplified', got {model!r}")
        self.model_kind = model
        self.vehicle = vehicle if vehicle is not None else load_vehicle()
        self.conditions = conditions if conditions is not None else FlightConditions()
        self.physics = None if self.conditions.is_nominal else FlightPhysics(self.vehicle, self.conditions)
        if self.physics is not None and (model != "full" or integrator != "rk4"):
            raise InputError("flight conditions need the full model and the rk4 integrator")
        self.model = ref.ModelParams.from_vehicle(self.vehicle) if self.physics is None else self.physics.model
        self.prm = self.model.as_array()
        self.aero = np.zeros(7)
        self.dt = 1.0 / physics_rate_hz
        self.integrator = integrator
        self.t_s = 0.0
        self.x = initial_state(self.model)
        self.force_cmd = np.full(4, self.model.total_mass * self.model.g / 4.0)
        self.arm_torque = 0.0
        self.disturbance = np.zeros(7)

    def reset(self, position_ned_m: Sequence[float] = (0.0, 0.0, 0.0), yaw_rad: float = 0.0,
              arm_angle_rad: float = 0.0, rotors_spinning: bool = True) -> VehicleState:
        """Put the vehicle at rest (level; rotors at hover speed or stopped); t = 0; no payload."""
        if self.physics is not None:
            self.physics.reset()
            self.model, self.prm = self.physics.model, self.physics.prm
        self.aero = np.zeros(7)
        self.x = initial_state(self.model, position_ned_m, yaw_rad, arm_angle_rad, rotors_spinning)
        self.t_s = 0.0
        hover = self.model.total_mass * self.model.g / 4.0
        self.force_cmd = np.full(4, hover if rotors_spinning else 0.0)
        self.arm_torque = 0.0
        return self.state

    def step(self, rotor_forces_n: Sequence[float], arm_torque_n_m: float, duration_s: float,
             disturbance: Sequence[float] | None = None) -> VehicleState:
        """Hold commanded rotor forces F1..F4 (N, eq. 4 numbering) and arm torque T (N m) for
        ``duration_s`` (rounded to whole physics steps, at least one); returns the new state.

        ``disturbance`` is an optional external generalized force (7, see hil.fast_dynamics).
        """
        force = np.asarray(rotor_forces_n, dtype=float)
        if force.shape != (4,) or not np.all(np.isfinite(force)):
            raise InputError(f"rotor_forces_n must be 4 finite numbers, got {rotor_forces_n!r}")
        if not math.isfinite(arm_torque_n_m):
            raise InputError(f"arm_torque_n_m must be finite, got {arm_torque_n_m!r}")
        self.advance(force, float(arm_torque_n_m), duration_s, disturbance)
        return self.state

    def advance(self, rotor_forces_n: np.ndarray, arm_torque_n_m: float, duration_s: float,
                disturbance: Sequence[float] | None = None) -> None:
        """:meth:`step` without checking its inputs and without building the new
        :class:`VehicleState` (a caller that reads only what it needs: the HIL bridge's 4 ms step).

        ``rotor_forces_n`` must be a (4,) float array of finite forces (N) and ``arm_torque_n_m`` a
        finite float (N m); the plant holds them (it keeps the array).
        """
        force = rotor_forces_n
        self.force_cmd = force
        self.arm_torque = arm_torque_n_m
        self.disturbance = np.zeros(7) if disturbance is None else np.asarray(disturbance, float)
        n = max(1, int(round(duration_s / self.dt)))
        ext = self.disturbance
        if self.physics is not None:
            self.aero = self.physics.aero_force(self.x, n * self.dt)
            ext = self.disturbance + self.aero
        if self.model_kind == "simplified":
            from .model_simplified import simplified_state_derivative

            for _ in range(n):
                self.x = _rk4_numpy(simplified_state_derivative, self.x, force, self.arm_torque, self.dt, self.model)
        elif self.integrator == "scipy":
            if np.any(self.disturbance):
                raise InputError("the scipy integrator does not take a disturbance")
            self.x = integrate_scipy(self.x, force, self.arm_torque, n * self.dt, self.model)
        else:
            fd.rk4_steps(self.x, force, self.arm_torque, ext, self.dt, n, self.prm)
        self.t_s += n * self.dt

    def grip(self, gripper: float) -> bool:
        """The gripper's state now (0 open, 1 closed): closing takes the conditions' payload
        (a momentum-conserving pickup, :func:`flatuav.hil.flight_physics.pick_up`), opening
        releases it. Returns True when the plant's constants changed."""
        if self.physics is None or not self.physics.grip(self.x, gripper, self.t_s):
            return False
        self.model, self.prm = self.physics.model, self.physics.prm
        return True

    @property
    def external_force(self) -> np.ndarray:
        """The external generalized force acting now (7): the caller's disturbance plus drag."""
        return self.disturbance + self.aero

    @property
    def state(self) -> VehicleState:
        """The current :class:`VehicleState`."""
        pdot = pseudo_acceleration(self.x, self.force_cmd, self.arm_torque, self.prm, self.external_force)
        return state_to_vehicle_state(self.t_s, self.x, pdot, self.prm)

    def specific_force_frd(self) -> np.ndarray:
        """Accelerometer reading at B, body FRD m/s^2, under the current inputs and forces."""
        return specific_force_frd(self.x, self.force_cmd, self.arm_torque, self.prm, self.external_force)
