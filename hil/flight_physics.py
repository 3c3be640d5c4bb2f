"""What :class:`flatuav.hil.conditions.FlightConditions` change in the plant while a flight runs:
the true mass properties, the payload picked up at the grip, wind and drag, the arm's timing.
Frames: world PX4 local NED (z = 0 is the ground), body FRD; SI units.
"""

from __future__ import annotations

import dataclasses
from collections import deque

import numpy as np

from flatuav.planning.vehicle import VehicleParams

from . import model as ref
from .aero import AeroCoefficients, aero_coefficients, aero_generalized_force
from .conditions import FlightConditions
from .wind import WindField, mean_wind_ned

__all__ = ["FlightPhysics", "ArmSchedule", "model_with_payload", "pick_up", "true_model"]

GRIPPER_CLOSED = 0.5  # a gripper command at or above this holds the payload


def true_model(vehicle: VehicleParams, conditions: FlightConditions) -> ref.ModelParams:
    """The plant's physical constants under ``conditions`` (before any payload is held).

    ``mass_scale`` multiplies m1, ``inertia_scale`` Ix, Iy, Iz (about the body's centre of mass),
    ``arm_mass_kg`` replaces m2 and scales J_y with it (the same arm, lighter or heavier), and
    ``com_offset_frd_m`` puts the body's centre of mass off B. The rotors, L and the arm's geometry
    are the vehicle's.
    """
    nominal = ref.ModelParams.from_vehicle(vehicle)
    c = conditions
    m2 = nominal.m2 if c.arm_mass_kg is None else float(c.arm_mass_kg)
    jy = nominal.Jy * (m2 / nominal.m2) if nominal.m2 > 0 else nominal.Jy
    cx, cy, cz = (float(v) for v in c.com_offset_frd_m)
    return dataclasses.replace(
        nominal, m1=nominal.m1 * c.mass_scale, m2=m2, Jy=jy, Ix=nominal.Ix * c.inertia_scale,
        Iy=nominal.Iy * c.inertia_scale, Iz=nominal.Iz * c.inertia_scale, com_x=cx, com_y=cy, com_z=cz)



def model_with_payload(mp: ref.ModelParams, payload_kg: float, tip_distance_m: float) -> ref.ModelParams:
    """The plant holding a point mass ``payload_kg`` at the gripper tip (``tip_distance_m`` from
    the hinge along the arm's axis).

    Eqs. 1-4 have one rigid arm link (mass m2 at R from the hinge, J_y about it). A held payload is
    rigidly part of that link; we model it as a point mass on the link's axis, so it adds its own
    terms to M, C and the gravity of eq. 1 (the same as the arm's point mass, at the tip) and moves
    with the arm's one joint. Folding it into a new (m2, R, J_y) would not be exact: the pair of
    points has the inertia ``mu d^2`` about *both* axes across the arm, and eq. 3's J_y acts about
    the hinge axis only. A payload swinging on its own (a sling) would need a second joint the
    paper's model does not have.
    """
    if payload_kg <= 0.0:
        return mp
    return dataclasses.replace(mp, payload_kg=float(payload_kg), payload_distance=float(tip_distance_m))


def pick_up(state: np.ndarray, before: ref.ModelParams, after: ref.ModelParams) -> np.ndarray:
    """The state just after the gripper closes on a payload at rest: an inelastic capture.

    No external impulse acts (thrust and gravity are finite), and the payload brings no momentum
    (at rest in the world), so the generalized momentum ``h = M p`` of eq. 1 is the same before
    and after: ``M_after p+ = M_before p-``. The configuration and rotor speeds do not jump.
    """
    out = np.array(state, dtype=float)
    alpha = float(state[6])
    h = ref.mass_matrix(alpha, before) @ state[7:14]
    out[7:14] = np.linalg.solve(ref.mass_matrix(alpha, after), h)
    return out


class ArmSchedule:
    """The arm's commands as the servos carry them out: delayed by ``delay_s``.

    Parameters
    ----------
    delay_s : float
        :attr:`FlightConditions.arm_delay_s` (servo latency plus timing offset), s.
    initial : tuple
        (arm angle rad, arm rate rad/s, gripper) the servos hold before any command.

    Notes
    -----
    Two sources: commands as they come (:meth:`command`, the setpoints of a closed loop or the
    built-in vehicle; the delay must then be >= 0, the future being unknown), or a whole schedule
    known in advance (:meth:`follow`, an :class:`flatuav.hil.vehicle.arm_driver.ArmTrajectory`:
    what the arm MCU outputs from a start time; any delay, a negative one moves the arm early).
    """

    def __init__(self, delay_s: float, initial: tuple[float, float, float]) -> None:
        self.delay_s = float(delay_s)
        self.initial = initial
        self.history: deque[tuple[float, tuple[float, float, float]]] = deque()
        self.trajectory = None
        self.started_s = 0.0

    def command(self, t_s: float, angle_rad: float, rate_rad_s: float, gripper: float) -> None:
        """The command given at ``t_s`` (held until the next)."""
        if self.history and t_s < self.history[-1][0]:
            self.history.clear()  # time went back: a reset
        self.history.append((t_s, (angle_rad, rate_rad_s, gripper)))

    def follow(self, trajectory, t_s: float) -> None:
        """From ``t_s`` on, the servos play ``trajectory`` (its time 0 at ``t_s``)."""
        self.trajectory = trajectory
        self.started_s = t_s

    def at(self, t_s: float) -> tuple[float, float, float]:
        """(arm angle rad, arm rate rad/s, gripper) the servos carry out at ``t_s``."""
        when = t_s - self.delay_s
        if self.trajectory is not None:
            local = when - self.started_s
            angle, gripper = self.trajectory.at(local)
            h = 1e-3
            rate = (self.trajectory.at(local + h)[0] - self.trajectory.at(local - h)[0]) / (2 * h)
            return angle, rate, gripper
        chosen = self.initial
        while len(self.history) > 1 and self.history[1][0] <= when + 1e-9:
            self.history.popleft()  # never needed again: time only moves on
        if self.history and self.history[0][0] <= when + 1e-9:
            chosen = self.history[0][1]
        return chosen


class FlightPhysics:
    """The plant's side of one flight under :class:`FlightConditions`.

    Holds the true model (the plant's ``prm``; the controllers keep the nominal one), the payload
    (:meth:`grip`), the air (:meth:`aero_force`) and the arm's timing (:attr:`arm`).

    Parameters
    ----------
    vehicle : VehicleParams
        The nominal vehicle (what the controller assumes).
    conditions : FlightConditions
        This flight's conditions.

    Notes
    -----
    The wind force is evaluated by the owner once per step it takes (the closed loop's control
    period, 20 ms; the PX4 bridge's lockstep step, 4 ms) and held over the RK4 sub-steps of that
    step; drag changes on the scale of seconds (m / (4 k_d Omega) ~ 5 s here), the Dryden field
    on the scale of L / V (> 1 s at these heights).
    """

    def __init__(self, vehicle: VehicleParams, conditions: FlightConditions) -> None:
        c = conditions
        self.vehicle = vehicle
        self.conditions = c
        self.empty_model = true_model(vehicle, c)
        self.model = self.empty_model
        self.prm = self.model.as_array()
        self.payload_model = (model_with_payload(self.empty_model, c.payload_mass_kg, vehicle.arm_length_m)
                              if c.payload_mass_kg > 0.0 else None)
        self.holding = False
        self.gripped_at_s: float | None = None
        self.drag: AeroCoefficients | None = aero_coefficients(vehicle) if c.drag_on else None
        self.wind: WindField | None = None
        if c.air_moves or c.drag_on:
            rng = np.random.default_rng([c.seed, 19])  # its own stream: not the sensors'
            self.wind = WindField(mean_wind_ned(c.wind_mean_m_s, c.wind_from_deg), c.turbulence_m_s, rng)
        self.wind_ned_m_s = np.zeros(3)
        self.arm: ArmSchedule | None = None

    def start_arm(self, initial: tuple[float, float, float]) -> ArmSchedule | None:
        """A fresh :class:`ArmSchedule` (None when the arm is on time) for a flight from rest."""
        self.arm = ArmSchedule(self.conditions.arm_delay_s, initial) \
            if self.conditions.arm_delay_s != 0.0 else None
        return self.arm

    @property
    def has_aero(self) -> bool:
        return self.drag is not None

    def aero_force(self, state: np.ndarray, dt_s: float) -> np.ndarray:
        """Advance the air by ``dt_s`` and return the drag's generalized force (7) at ``state``
        (zeros without drag). Height above ground is ``-z``."""
        if self.wind is None:
            return np.zeros(7)
        rot = ref.rotation_body_to_ned(state[0], state[1], state[2])
        velocity = rot @ state[10:13]
        self.wind_ned_m_s = self.wind.update(dt_s, -float(state[5]), velocity)
        if self.drag is None:
            return np.zeros(7)
        return aero_generalized_force(state, self.wind_ned_m_s, self.drag, self.model.L)

    def grip(self, state: np.ndarray, gripper: float, t_s: float) -> bool:
        """Take or release the payload as the gripper closes or opens; ``state`` changes in place
        at a pickup (:func:`pick_up`). Returns True when the model changed (refresh ``prm``)."""
        if self.payload_model is None:
            return False
        closed = gripper >= GRIPPER_CLOSED
        if closed == self.holding:
            return False
        if closed:
            state[:] = pick_up(state, self.empty_model, self.payload_model)
            self.model, self.gripped_at_s = self.payload_model, t_s
        else:  # released: it leaves with the tip's velocity, the vehicle's velocities do not jump
            self.model = self.empty_model
        self.holding = closed
        self.prm = self.model.as_array()
        return True

    def reset(self) -> None:
        """Back to the start of a flight: no payload held (the air keeps its state)."""
        self.model = self.empty_model
        self.prm = self.model.as_array()
        self.holding = False
        self.gripped_at_s = None
