"""Reference (readable numpy) model of the quadrotor with its one-joint arm (paper section 2.1, eq. 1).
Frames: world PX4 local NED, body FRD at the centroid B, ZYX Euler; see ``hil/MODEL.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flatuav.frames import GRAVITY_M_S2, euler_to_rotation_floats
from flatuav.planning.vehicle import VehicleParams

STATE_SIZE = 18
IDX_EULER = slice(0, 3)
IDX_POS = slice(3, 6)
IDX_ALPHA = 6
IDX_RATES = slice(7, 10)
IDX_VEL_BODY = slice(10, 13)
IDX_ALPHA_RATE = 13
IDX_ROTOR = slice(14, 18)

# Layout of the float64 parameter vector used by the compiled code (hil.fast_dynamics).
PARAM_NAMES: tuple[str, ...] = (
    "m1", "m2", "L", "Ra", "Ix", "Iy", "Iz", "Jy", "kF", "K", "g",
    "omega_min", "omega_max", "tau_motor", "arm_max_torque", "com_x", "com_y", "com_z",
    "payload_kg", "payload_distance",
)  # fmt: skip
P_M1, P_M2, P_L, P_RA, P_IX, P_IY, P_IZ, P_JY, P_KF, P_K, P_G = range(11)
P_OMIN, P_OMAX, P_TAU, P_TMAX = range(11, 15)
P_COM = slice(15, 18)  # the quadrotor body's centre of mass relative to B, body FRD, m
P_PAYLOAD, P_PAYLOAD_DIST = 18, 19  # a point mass held on the arm's axis, kg, and its distance, m


@dataclass(frozen=True)
class ModelParams:
    """The plant's physical constants (SI), taken from :class:`flatuav.planning.vehicle.VehicleParams`."""

    m1: float  # quadrotor mass, kg
    m2: float  # arm mass, kg
    L: float  # centroid to motor, m (eq. 4)
    Ra: float  # hinge to arm centre of mass, m (the R of eqs. 2-3)
    Ix: float
    Iy: float
    Iz: float
    Jy: float  # arm inertia about its hinge beyond m2 Ra^2 (eq. 3)
    kF: float  # rotor force per speed squared, N s^2 (eq. 4: 1/2 rho A C_T R^2, A = pi R^2)
    K: float  # yaw torque per unit rotor-force difference C_Q/C_T, m (eq. 4)
    g: float
    omega_min: float
    omega_max: float
    tau_motor: float  # first-order motor time constant, s (0: instantaneous)
    arm_max_torque: float  # |T| limit, N m
    #: The quadrotor body's centre of mass relative to B (rotor centroid and arm hinge), body FRD,
    #: m; Ix, Iy, Iz are about that centre. The paper (eqs. 1-3) has it at B: (0, 0, 0).
    com_x: float = 0.0
    com_y: float = 0.0
    com_z: float = 0.0
    #: A point mass held on the arm's axis (the gripper's payload), kg, at this distance from the
    #: hinge, m (the paper's model has none: 0).
    payload_kg: float = 0.0
    payload_distance: float = 0.0

    @classmethod
    def from_vehicle(cls, vehicle: VehicleParams) -> ModelParams:
        """Model constants of a vehicle TOML (:func:`flatuav.planning.vehicle.load_vehicle`)."""
        return cls(
            m1=vehicle.quadrotor_mass_kg,
            m2=vehicle.arm_mass_kg,
            L=vehicle.rotor_arm_length_m,
            Ra=vehicle.arm_com_distance_m,
            Ix=vehicle.ix_kg_m2,
            Iy=vehicle.iy_kg_m2,
            Iz=vehicle.iz_kg_m2,
            Jy=vehicle.arm_jy_kg_m2,
            kF=vehicle.rotor_force_per_speed_sq,
            K=vehicle.yaw_moment_ratio_m,
            g=GRAVITY_M_S2,
            omega_min=vehicle.min_rotor_speed_rad_s,
            omega_max=vehicle.max_rotor_speed_rad_s,
            tau_motor=vehicle.motor_time_constant_s,
            arm_max_torque=vehicle.arm_max_torque_n_m,
        )

    def as_array(self) -> np.ndarray:
        """The float64 vector in :data:`PARAM_NAMES` order (for the compiled code)."""
        return np.array([getattr(self, n) for n in PARAM_NAMES], dtype=np.float64)

    @property
    def total_mass(self) -> float:
        """m1 + m2 (+ a held payload), kg."""
        return self.m1 + self.m2 + self.payload_kg

    @property
    def com_offset(self) -> np.ndarray:
        """(3,) the body's centre of mass relative to B, body FRD, m."""
        return np.array([self.com_x, self.com_y, self.com_z])


def skew(vec: np.ndarray) -> np.ndarray:
    """Cross-product matrix: ``skew(a) @ b == a x b``."""
    return np.array([[0.0, -vec[2], vec[1]], [vec[2], 0.0, -vec[0]], [-vec[1], vec[0], 0.0]])


def rotation_body_to_ned(phi: float, theta: float, psi: float) -> np.ndarray:
    """``R = Rz(psi) Ry(theta) Rx(phi)``: body FRD vector -> NED vector (PX4 ZYX Euler)."""
    return np.array(euler_to_rotation_floats(float(phi), float(theta), float(psi))).reshape(3, 3)


def euler_rate_matrix(phi: float, theta: float) -> np.ndarray:
    """W with ``(phi', theta', psi') = W (p, q, r)`` for ZYX Euler angles (singular at theta=±90°)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, tt = math.cos(theta), math.tan(theta)
    return np.array([[1.0, sf * tt, cf * tt], [0.0, cf, -sf], [0.0, sf / ct, cf / ct]])


def arm_com_body(alpha: float, mp: ModelParams) -> np.ndarray:
    """Arm centre of mass relative to B in body FRD, m."""
    return mp.Ra * np.array([math.sin(alpha), 0.0, math.cos(alpha)])


def arm_point_jacobian(alpha: float, distance_m: float) -> np.ndarray:
    """(3, 7) map from pseudo-velocities p to the velocity (body FRD) of the point of the arm's
    axis ``distance_m`` from the hinge."""
    r = distance_m * np.array([math.sin(alpha), 0.0, math.cos(alpha)])
    d = distance_m * np.array([math.cos(alpha), 0.0, -math.sin(alpha)])  # d r / d alpha
    return np.hstack([-skew(r), np.eye(3), d[:, None]])


def arm_com_jacobian(alpha: float, mp: ModelParams) -> np.ndarray:
    """(3, 7) map from pseudo-velocities p to the arm CoM velocity in body FRD."""
    return arm_point_jacobian(alpha, mp.Ra)


def body_com_jacobian(mp: ModelParams) -> np.ndarray:
    """(3, 7) map from pseudo-velocities p to the velocity of the body's centre of mass (B + c),
    body FRD: ``v + w x c``."""
    return np.hstack([-skew(mp.com_offset), np.eye(3), np.zeros((3, 1))])


def mass_matrix(alpha: float, mp: ModelParams) -> np.ndarray:
    """M(q) of eq. 1 (7x7, symmetric positive definite): ``T = 1/2 p^T M p``.

    Quadrotor rigid body (diag(Ix, Iy, Iz) about its centre of mass, m1 at ``c`` =
    :attr:`ModelParams.com_offset` from B; the paper's c = 0 gives eq. 3), arm point mass m2 at
    ``r_a(alpha)`` plus the arm's own inertia J_y about the hinge, rotating at ``q + b`` (eq. 3's
    J_y terms), and a held payload: a point mass on the arm's axis.
    """
    jac = arm_com_jacobian(alpha, mp)
    body = body_com_jacobian(mp)
    mass = np.zeros((7, 7))
    mass[0:3, 0:3] = np.diag([mp.Ix, mp.Iy, mp.Iz])
    mass += mp.m1 * body.T @ body
    mass += mp.m2 * jac.T @ jac
    if mp.payload_kg:
        tip = arm_point_jacobian(alpha, mp.payload_distance)
        mass += mp.payload_kg * tip.T @ tip
    e_hinge = np.zeros(7)
    e_hinge[1] = 1.0
    e_hinge[6] = 1.0
    mass += mp.Jy * np.outer(e_hinge, e_hinge)
    return mass


def mass_matrix_dalpha(alpha: float, mp: ModelParams) -> np.ndarray:
    """dM/d alpha (7x7), analytic."""
    out = np.zeros((7, 7))
    for mass, distance in ((mp.m2, mp.Ra), (mp.payload_kg, mp.payload_distance)):
        if not mass:
            continue
        r = distance * np.array([math.sin(alpha), 0.0, math.cos(alpha)])
        d = distance * np.array([math.cos(alpha), 0.0, -math.sin(alpha)])
        jac = arm_point_jacobian(alpha, distance)
        djac = np.hstack([-skew(d), np.zeros((3, 3)), -r[:, None]])  # d(d)/d alpha = -r
        out += mass * (djac.T @ jac + jac.T @ djac)
    return out


def gravity_body(phi: float, theta: float, g: float) -> np.ndarray:
    """Gravity acceleration in body FRD: ``R^T (0, 0, g)``, m/s^2."""
    return g * np.array(
        [-math.sin(theta), math.sin(phi) * math.cos(theta), math.cos(phi) * math.cos(theta)]
    )


def mixer(rotor_forces_n: np.ndarray, mp: ModelParams) -> np.ndarray:
    """Eq. 4: (U1, U2, U3, U4) from F1..F4 [N]. U1..U3 in N, U4 in N m."""
    f1, f2, f3, f4 = rotor_forces_n
    return np.array([f1 + f2 + f3 + f4, f2 - f4, f1 - f3, mp.K * (f1 - f2 + f3 - f4)])


def inverse_mixer(u1: float, u2: float, u3: float, u4: float, mp: ModelParams) -> np.ndarray:
    """Inverse of eq. 4: F1..F4 [N] giving (U1, U2, U3, U4)."""
    yaw = u4 / mp.K
    return np.array(
        [
            0.25 * (u1 + yaw) + 0.5 * u3,
            0.25 * (u1 - yaw) + 0.5 * u2,
            0.25 * (u1 + yaw) - 0.5 * u3,
            0.25 * (u1 - yaw) - 0.5 * u2,
        ]
    )


def generalized_forces(q: np.ndarray, u_inputs: np.ndarray, arm_torque: float, mp: ModelParams) -> np.ndarray:
    """Generalized forces Q (7): gravity, rotors and arm torque; the paper's ``F = -Q`` (eq. 2).

    ``u_inputs`` is (U1, U2, U3, U4) of eq. 4; ``arm_torque`` is T (N m) on the arm, reacting on
    the body through the relative coordinate alpha.
    """
    phi, theta, alpha = q[0], q[1], q[6]
    g_b = gravity_body(phi, theta, mp.g)
    r = arm_com_body(alpha, mp)
    d = mp.Ra * np.array([math.cos(alpha), 0.0, -math.sin(alpha)])
    u1, u2, u3, u4 = u_inputs
    tau_w = np.array([mp.L * u2, mp.L * u3, u4]) + np.cross(r, mp.m2 * g_b) \
        + np.cross(mp.com_offset, mp.m1 * g_b)
    f_v = np.array([0.0, 0.0, -u1]) + mp.total_mass * g_b
    tau_b = arm_torque + mp.m2 * float(g_b @ d)
    if mp.payload_kg:  # the held payload's weight on the arm's axis
        r_p = mp.payload_distance * np.array([math.sin(alpha), 0.0, math.cos(alpha)])
        d_p = mp.payload_distance * np.array([math.cos(alpha), 0.0, -math.sin(alpha)])
        tau_w = tau_w + np.cross(r_p, mp.payload_kg * g_b)
        tau_b += mp.payload_kg * float(g_b @ d_p)
    return np.concatenate([tau_w, f_v, [tau_b]])


def bias_forces(q: np.ndarray, p: np.ndarray, mp: ModelParams) -> np.ndarray:
    """``C(q, p) p`` of eq. 1 (7): gyroscopic, Coriolis and centrifugal terms (Euler-Poincare)."""
    alpha = q[6]
    mass = mass_matrix(alpha, mp)
    dmass = mass_matrix_dalpha(alpha, mp)
    h = mass @ p
    w, v, b = p[0:3], p[3:6], p[6]
    c = dmass @ p * b
    c[0:3] += np.cross(w, h[0:3]) + np.cross(v, h[3:6])
    c[3:6] += np.cross(w, h[3:6])
    c[6] -= 0.5 * float(p @ dmass @ p)
    return c


def pseudo_acceleration(
    q: np.ndarray,
    p: np.ndarray,
    u_inputs: np.ndarray,
    arm_torque: float,
    mp: ModelParams,
    external: np.ndarray | None = None,
) -> np.ndarray:
    """p' solving ``M p' + C p + F = 0`` (eq. 1) with ``F = -Q`` (``external`` added to Q)."""
    rhs = generalized_forces(q, u_inputs, arm_torque, mp) - bias_forces(q, p, mp)
    if external is not None:
        rhs = rhs + external
    return np.linalg.solve(mass_matrix(q[6], mp), rhs)


def rotor_speed_command(rotor_force_cmd_n: np.ndarray, mp: ModelParams) -> np.ndarray:
    """Rotor speeds (rad/s) that give the commanded forces, saturated to the speed limits."""
    omega = np.sqrt(np.maximum(rotor_force_cmd_n, 0.0) / mp.kF)
    return np.clip(omega, mp.omega_min, mp.omega_max)


def state_derivative(
    state: np.ndarray,
    rotor_force_cmd_n: np.ndarray,
    arm_torque: float,
    mp: ModelParams,
    external: np.ndarray | None = None,
) -> np.ndarray:
    """d(state)/dt for the 18-state vector (see Notes).

    The rotors follow ``Omega' = (Omega_cmd - Omega) / tau`` with ``Omega_cmd`` from
    :func:`rotor_speed_command`; their forces ``F_i = kF Omega_i^2`` (eq. 4) drive the body. With
    ``tau = 0`` the caller keeps the rotor states at the command (derivative 0 here).
    ``external`` (7) is an extra generalized force added to Q (disturbance), or ``None``.

    Notes
    -----
    This is the test oracle for the compiled model in :mod:`flatuav.hil.fast_dynamics`; it is written for
    clarity, not speed. See ``hil/MODEL.md`` for the derivation and every convention.

    Frames: world = PX4 local NED (x north, y east, z down); body = FRD (x forward, y right, z down)
    with its origin at the quadrotor centroid B. Euler angles are PX4's ZYX (yaw psi, pitch theta,
    roll phi): ``R = Rz(psi) Ry(theta) Rx(phi)`` rotates body FRD vectors into NED.

    Generalized coordinates (eq. 1) ``q = (phi, theta, psi, x, y, z, alpha)``; pseudo-velocities
    ``p = (p, q, r, u, v, w, b)`` = body rates (FRD, rad/s), velocity of B in body FRD (m/s) and the
    arm rate ``b = d alpha/dt``. The arm is a rigid pendulum hinged at B about body y, its centre of
    mass at ``r_a = R_a (sin alpha, 0, cos alpha)`` in body FRD (alpha = 0: hanging straight down,
    alpha > 0: swung forward), with inertia ``J_y`` about its hinge axis beyond ``m2 R_a^2`` (as in
    eq. 3). Rotors are a "+" layout: rotor 1 front (+x), 2 left (-y), 3 back, 4 right; roll torque
    ``L U2``, pitch torque ``L U3``, yaw torque ``U4`` (eq. 4, ``K = C_Q/C_T`` in metres).

    The equations of motion are the Euler-Poincare (Hamel) equations for body quasi-velocities,
    with kinetic energy ``T = 1/2 p^T M(alpha) p`` and momentum ``h = M p``::

        d/dt h_w + w x h_w + v x h_v = tau_w
        d/dt h_v + w x h_v           = f_v
        d/dt h_b - dT/d alpha        = tau_b

    which is eq. 1, ``M(q) p' + C(q, p) p + F(p, q, u) = 0``, with ``F = -(generalized forces)``.

    State vector (18 floats, :data:`STATE_SIZE`): ``q`` (7), ``p`` (7), rotor speeds Omega_1..4
    (rad/s, first-order lag towards the command, saturated to the vehicle's speed limits).
    """
    q, p, omega = state[0:7], state[7:14], state[14:18]
    torque = float(np.clip(arm_torque, -mp.arm_max_torque, mp.arm_max_torque))
    forces = mp.kF * omega**2
    pdot = pseudo_acceleration(q, p, mixer(forces, mp), torque, mp, external)
    rot = rotation_body_to_ned(q[0], q[1], q[2])
    qdot = np.concatenate([euler_rate_matrix(q[0], q[1]) @ p[0:3], rot @ p[3:6], [p[6]]])
    if mp.tau_motor > 0.0:
        omega_dot = (rotor_speed_command(rotor_force_cmd_n, mp) - omega) / mp.tau_motor
    else:
        omega_dot = np.zeros(4)
    return np.concatenate([qdot, pdot, omega_dot])


def rk4_step(
    state: np.ndarray,
    rotor_force_cmd_n: np.ndarray,
    arm_torque: float,
    dt: float,
    mp: ModelParams,
    external: np.ndarray | None = None,
) -> np.ndarray:
    """One classical Runge-Kutta step of :func:`state_derivative` (inputs held over the step)."""
    if mp.tau_motor <= 0.0:
        state = state.copy()
        state[14:18] = rotor_speed_command(rotor_force_cmd_n, mp)
    args = (rotor_force_cmd_n, arm_torque, mp, external)
    k1 = state_derivative(state, *args)
    k2 = state_derivative(state + 0.5 * dt * k1, *args)
    k3 = state_derivative(state + 0.5 * dt * k2, *args)
    k4 = state_derivative(state + dt * k3, *args)
    return state + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def kinetic_energy(state: np.ndarray, mp: ModelParams) -> float:
    """``1/2 p^T M p``, J."""
    p = state[7:14]
    return 0.5 * float(p @ mass_matrix(state[6], mp) @ p)


def potential_energy(state: np.ndarray, mp: ModelParams) -> float:
    """Gravitational potential (NED: ``-m g z_down``) of quadrotor and arm, J."""
    rot = rotation_body_to_ned(state[0], state[1], state[2])
    arm_z = state[5] + float(rot[2] @ arm_com_body(state[6], mp))
    body_z = state[5] + float(rot[2] @ mp.com_offset)
    payload_z = state[5] + mp.payload_distance * float(
        rot[2] @ np.array([math.sin(state[6]), 0.0, math.cos(state[6])]))
    return -mp.g * (mp.m1 * body_z + mp.m2 * arm_z + mp.payload_kg * payload_z)


def specific_force_frd(state: np.ndarray, pdot: np.ndarray, mp: ModelParams) -> np.ndarray:
    """What an accelerometer at B measures, body FRD m/s^2: ``v' + w x v - g_body``.

    At rest in hover this is ``(0, 0, -g)``, as PX4's sensor_accel reads.
    """
    w, v = state[7:10], state[10:13]
    return pdot[3:6] + np.cross(w, v) - gravity_body(state[0], state[1], mp.g)


def hover_state(mp: ModelParams, position_ned_m=(0.0, 0.0, 0.0), yaw_rad: float = 0.0) -> np.ndarray:
    """Level hover with the arm hanging down and the rotors at the hover speed."""
    state = np.zeros(STATE_SIZE)
    state[2] = yaw_rad
    state[3:6] = position_ned_m
    state[14:18] = math.sqrt(mp.total_mass * mp.g / 4.0 / mp.kF)
    return state
