"""FlightConditions in the plant, checked against independent oracles: MIL-F-8785C's Dryden formulas
(scale lengths, intensities, spectra), hand-computed drag, hover thrust and torques, and momentum and
energy computed from point-mass kinematics (not from the model's mass matrix).
Frames: world NED (z = 0 the ground), body FRD; SI units.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.signal import welch

from flatuav.errors import InputError
from flatuav.frames import GRAVITY_M_S2 as G
from flatuav.hil import model as ref
from flatuav.hil.aero import (
    aero_coefficients,
    aero_generalized_force,
    expected_drag_acceleration_ned,
)
from flatuav.hil.closed_loop import ClosedLoop, Setpoint
from flatuav.hil.conditions import CONDITION_INFO, FlightConditions
from flatuav.hil.flight_physics import model_with_payload, pick_up, true_model
from flatuav.hil.plant import Plant
from flatuav.hil.vehicle.arm_driver import ArmTrajectory
from flatuav.hil.wind import DrydenTurbulence, WindField, low_altitude_scales, mean_wind_ned
from flatuav.planning.vehicle import load_vehicle

VEHICLE = load_vehicle()
# The default vehicle TOML by hand: m1 1.5 kg, m2 0.2 kg, arm tip 0.30 m, 10-inch rotors.
M1, M2, TIP = 1.5, 0.2, 0.30
K_F = 0.5 * 1.225 * math.pi * 0.127**2 * 0.0113 * 0.127**2  # eq. 4: 1/2 rho A C_T R^2
FT = 0.3048


# -- Dryden turbulence (MIL-F-8785C, low altitude) ------------------------------------------------

def test_low_altitude_scale_lengths_and_intensities_are_mil_f_8785c():
    # h = 50 ft: L_w = 50 ft, L_u = L_v = 50 / (0.177 + 0.000823 * 50)^1.2 ft,
    # sigma_u / sigma_w = 1 / (0.177 + 0.000823 * 50)^0.4 (0.21815^1.2 = 0.160882,
    # 0.21815^0.4 = 0.543879)
    lengths, sigmas = low_altitude_scales(50 * FT, 0.5)
    assert lengths[2] == pytest.approx(50 * FT, rel=1e-9)
    assert lengths[0] == lengths[1] == pytest.approx(50 / 0.160882 * FT, rel=1e-4)
    assert sigmas[0] == sigmas[1] == pytest.approx(0.5 / 0.543879, rel=1e-4)
    assert sigmas[2] == 0.5
    # below 10 ft the 10 ft values (the model's lower bound), above 1000 ft the 1000 ft ones
    assert np.array_equal(low_altitude_scales(0.2, 1.0)[0], low_altitude_scales(10 * FT, 1.0)[0])
    assert low_altitude_scales(2000.0, 1.0)[0] == pytest.approx(low_altitude_scales(1000 * FT, 1.0)[0])


def test_dryden_variances_match_the_intensities():
    rng = np.random.default_rng(7)
    turbulence = DrydenTurbulence(rng)
    lengths, sigmas = np.array([8.0, 6.0, 3.0]), np.array([1.2, 0.9, 0.5])
    step = 0.5  # m of air per step: 1/16 .. 1/6 of the scale lengths
    gusts = np.array([turbulence.step(step, lengths, sigmas) for _ in range(20_000)])
    assert gusts.std(axis=0) == pytest.approx(sigmas, rel=0.06)
    assert (np.abs(gusts.mean(axis=0)) < 0.1 * sigmas).all()


def _dryden_psd(kind: str, sigma: float, length: float, omega_rad_m: np.ndarray) -> np.ndarray:
    """MIL-F-8785C one-sided spatial spectra, per rad/m."""
    x = (length * omega_rad_m) ** 2
    if kind == "u":
        return sigma**2 * 2 * length / math.pi / (1 + x)
    return sigma**2 * length / math.pi * (1 + 3 * x) / (1 + x) ** 2


def test_dryden_spectra_seen_by_a_moving_vehicle_match_mil_f_8785c():
    """Temporal spectra at airspeed V are Phi(omega / V) / V (Taylor), for the gusts the wind field
    gives a vehicle flying north at 8 m/s, 3 m up in calm mean air (u along north)."""
    speed, dt, height, sigma_w = 8.0, 0.02, 3.0, 0.5
    field = WindField(np.zeros(3), sigma_w, np.random.default_rng(11))
    velocity = np.array([speed, 0.0, 0.0])
    wind = np.array([field.update(dt, height, velocity) for _ in range(2**15)])
    lengths, sigmas = low_altitude_scales(height, sigma_w)
    for axis, kind in ((0, "u"), (1, "v"), (2, "w")):
        f_hz, psd_hz = welch(wind[:, axis], fs=1 / dt, nperseg=2**12)
        omega = 2 * math.pi * f_hz / speed  # rad/m
        expected = _dryden_psd(kind, sigmas[axis], lengths[axis], omega) / speed * 2 * math.pi  # per Hz
        # log-spaced bands from the record's resolution to a quarter of Nyquist (aliasing < 3 %)
        edges = np.geomspace(2 * f_hz[1], 0.25 * f_hz[-1], 7)
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            band = (f_hz >= lo) & (f_hz < hi)
            ratio = psd_hz[band].mean() / expected[band].mean()
            assert 0.7 < ratio < 1.4, (kind, lo, hi, ratio)


def test_the_gust_axes_follow_the_mean_wind():
    # a west wind (from 270 deg) moves the air east: u along east, w down
    field = WindField(mean_wind_ned(3.0, 270.0), 0.5, np.random.default_rng(1))
    assert field.mean_ned_m_s == pytest.approx([0.0, 3.0, 0.0], abs=1e-12)
    assert field.axes_ned[:, 0] == pytest.approx([0.0, 1.0, 0.0], abs=1e-12)
    assert field.axes_ned[:, 2] == pytest.approx([0.0, 0.0, 1.0])
    assert mean_wind_ned(2.0, 0.0) == pytest.approx([-2.0, 0.0, 0.0])  # from the north: southward


# -- drag -------------------------------------------------------------------------------------------

@pytest.mark.parametrize("from_deg, axis, sign", [(0.0, 0, -1.0), (90.0, 1, -1.0), (180.0, 0, 1.0)])
def test_steady_wind_drag_on_a_hovering_vehicle_matches_hand_calculation(from_deg, axis, sign):
    speed = 3.0
    plant = Plant(conditions=FlightConditions(wind_mean_m_s=speed, wind_from_deg=from_deg))
    plant.reset((0.0, 0.0, -10.0))
    hover = (M1 + M2) * G / 4
    plant.step(np.full(4, hover), 0.0, 0.001)
    # By hand: each rotor at Omega_h = sqrt(hover / k_F) sees 3 m/s of in-plane air and feels
    # k_d Omega_h 3 m/s, k_d = 2.14 k_F / R (rotorpy's Hummingbird ratio 1.19e-4 * 0.10 / 5.57e-6);
    # the frame c_D 3^2 with c_D = 0.005 (0.225 / 0.17)^2 for x and y.
    omega = math.sqrt(hover / K_F)
    k_d = 1.19e-4 * 0.10 / 5.57e-6 * K_F / 0.127
    drag = 4 * k_d * omega * speed + 0.005 * (0.225 / 0.17) ** 2 * speed**2
    force = plant.external_force[3:6]
    assert force[axis] == pytest.approx(sign * drag, rel=2e-3)  # the rotors slowed in 1 ms
    assert np.abs(np.delete(force, axis)).max() < 1e-9
    assert drag == pytest.approx(1.05, abs=0.02)  # 0.33 N per m/s: 1 N in 3 m/s
    # and the whole vehicle's momentum (point-mass kinematics) grows at that rate (Newton)
    plant.reset((0.0, 0.0, -10.0))
    momentum = []
    for _ in range(2):
        momentum.append(_momenta(*_points(plant.x, plant.model))[0])
        plant.step(np.full(4, hover), 0.0, 0.002)
    rate = (momentum[1] - momentum[0]) / 0.002
    assert rate[axis] == pytest.approx(sign * drag, rel=5e-3)


def test_drag_opposes_the_vehicles_own_motion_in_calm_air_only_when_asked():
    moving = np.array([0.0, 0.0, -10.0])
    for drag, expect in ((None, 0.0), (True, 1.0)):
        plant = Plant(conditions=FlightConditions(aero_drag=drag))
        plant.reset(moving)
        plant.x[10] = 2.0  # 2 m/s forward
        plant.step(np.full(4, (M1 + M2) * G / 4), 0.0, 0.001)
        assert (plant.external_force[3] < -0.5) == bool(expect)


def test_expected_drag_in_a_climb_matches_a_hand_solved_force_balance():
    """Level climb at 1.5 m/s (NED v_z = -1.5), no acceleration: the rotors must carry weight plus
    drag, so Omega = sqrt(m (g + d) / (4 k_F)) and d = (4 k_z Omega 1.5 + c_z 1.5^2) / m, solved by
    hand with brentq (k_z = 4.17 k_F / R, c_z = 0.01 (0.225 / 0.17)^2)."""
    from scipy.optimize import brentq

    m, climb = M1 + M2, 1.5
    k_z = 2.32e-4 * 0.10 / 5.57e-6 * K_F / 0.127
    c_z = 0.01 * (0.225 / 0.17) ** 2

    def residual(d: float) -> float:
        omega = math.sqrt(m * (G + d) / (4 * K_F))
        return (4 * k_z * omega * climb + c_z * climb**2) / m - d

    want = brentq(residual, 0.0, 5.0, xtol=1e-12)
    got = expected_drag_acceleration_ned([[0.0, 0.0, -climb]], [[0.0, 0.0, 0.0]], VEHICLE)
    assert got.shape == (1, 3)
    assert got[0, 2] == pytest.approx(want, rel=1e-6) and want == pytest.approx(0.60, abs=0.02)
    assert abs(got[0, 0]) < 1e-12 and abs(got[0, 1]) < 1e-12  # straight down (NED +z), on the climb


@pytest.mark.parametrize("wind", [None, (1.0, -2.0, 0.3)])
def test_expected_drag_along_a_trajectory_is_the_plants_drag_where_it_flies_it(wind):
    """For 50 random samples (velocity to 4 m/s, acceleration to 3 m/s^2, any yaw), the vehicle put
    in the attitude and rotor speed that make the sample's acceleration with the returned drag
    acting (thrust along -z_b, m |f| shared by 4 rotors; Euler angles from z_b and the yaw) feels,
    through the plant's own per-rotor drag model (``aero_generalized_force``), exactly that drag."""
    rng = np.random.default_rng(7)
    n, m = 50, M1 + M2
    vel = rng.uniform(-4.0, 4.0, (n, 3)) / math.sqrt(3)
    acc = rng.uniform(-3.0, 3.0, (n, 3)) / math.sqrt(3)
    yaw = rng.uniform(-math.pi, math.pi, n)
    got = expected_drag_acceleration_ned(vel, acc, VEHICLE, yaw, wind_ned_m_s=wind, iterations=16)
    assert got.shape == (n, 3)
    coeffs, air = aero_coefficients(VEHICLE), np.zeros(3) if wind is None else np.asarray(wind)
    for k in range(n):
        f = np.array([0.0, 0.0, G]) - acc[k] + got[k]  # thrust's specific force is -f (along -z_b)
        z_b = f / np.linalg.norm(f)
        c, s = math.cos(yaw[k]), math.sin(yaw[k])
        z_level = np.array([c * z_b[0] + s * z_b[1], -s * z_b[0] + c * z_b[1], z_b[2]])  # Rz(-yaw) z_b
        roll, pitch = math.asin(-z_level[1]), math.atan2(z_level[0], z_level[2])
        rot = ref.rotation_body_to_ned(roll, pitch, yaw[k])
        assert rot[:, 2] == pytest.approx(z_b, abs=1e-12)
        state = np.zeros(ref.STATE_SIZE)
        state[0:3] = roll, pitch, yaw[k]
        state[10:13] = rot.T @ vel[k]
        state[14:18] = math.sqrt(m * np.linalg.norm(f) / 4 / K_F)
        force_body = aero_generalized_force(state, air, coeffs, 0.225)[3:6]
        assert rot @ force_body / m == pytest.approx(got[k], abs=1e-9)
    # drag opposes the airspeed
    assert np.all(np.sum(got * (vel - air), axis=1) < 0)


# -- mass properties and the payload ----------------------------------------------------------------

def test_a_scaled_mass_needs_its_own_hover_thrust():
    cond = FlightConditions(mass_scale=1.2)
    weight = (1.2 * M1 + M2) * G
    plant = Plant(conditions=cond)
    plant.reset((0.0, 0.0, -10.0))
    assert plant.step(np.full(4, weight / 4), 0.0, 0.05).acceleration_ned_m_s2 == pytest.approx(0, abs=1e-9)
    nominal_thrust = (M1 + M2) * G
    plant.reset((0.0, 0.0, -10.0))
    plant.x[14:18] = math.sqrt(nominal_thrust / 4 / K_F)
    acc = plant.step(np.full(4, nominal_thrust / 4), 0.0, 0.001).acceleration_ned_m_s2
    assert acc[2] == pytest.approx(G * (1 - nominal_thrust / weight), rel=1e-3)
    # The SM-PID, assuming the nominal mass, finds the true hover thrust through its integrator.
    loop = ClosedLoop(conditions=cond)
    loop.reset((0.0, 0.0, -10.0))
    loop.step(Setpoint(position_ned_m=(0.0, 0.0, -10.0)), 30.0)
    assert loop.hold[0:4].sum() == pytest.approx(weight, rel=2e-3)
    assert loop.state.position_ned_m[2] == pytest.approx(-10.0, abs=0.01)


def test_inertia_scale_and_arm_mass():
    cond = FlightConditions(inertia_scale=1.3, arm_mass_kg=0.3)
    mp = true_model(VEHICLE, cond)
    assert (mp.Ix, mp.Iy, mp.Iz) == pytest.approx((1.3 * 0.0142, 1.3 * 0.0142, 1.3 * 0.025))
    assert (mp.m1, mp.m2, mp.Jy) == pytest.approx((M1, 0.3, 0.001 * 0.3 / 0.2))
    # Yaw torque at rest, arm straight down (on the yaw axis): r' = U4 / Iz_true, no other motion.
    plant = Plant(conditions=cond)
    plant.reset((0.0, 0.0, -10.0))
    hover = (M1 + 0.3) * G / 4
    k = VEHICLE.yaw_moment_ratio_m
    delta = 0.2  # N more on rotors 1 and 3, less on 2 and 4: U4 = 4 K delta
    forces = np.array([hover + delta, hover - delta, hover + delta, hover - delta])
    plant.x[14:18] = np.sqrt(forces / K_F)
    pdot = ref.pseudo_acceleration(plant.x[0:7], plant.x[7:14], ref.mixer(forces, mp), 0.0, mp)
    assert pdot[2] == pytest.approx(4 * k * delta / (1.3 * 0.025), rel=1e-12)
    assert np.abs(np.delete(pdot, 2)).max() < 1e-12


def _points(state: np.ndarray, mp: ref.ModelParams, payload_moves: bool = True):
    """(mass kg, world position, world velocity) of each point mass, by kinematics alone (the
    body's centre of mass, the arm's, a held payload at the tip), and the world angular momentum
    of the bodies' own inertias (the body's diag(I), the arm's J_y about the hinge axis)."""
    rot = ref.rotation_body_to_ned(*state[0:3])
    pos_b, w, v_b = state[3:6], state[7:10], rot @ state[10:13]
    alpha, beta = state[6], state[13]
    c = np.array([mp.com_x, mp.com_y, mp.com_z])
    arm = np.array([math.sin(alpha), 0.0, math.cos(alpha)])
    darm = np.array([math.cos(alpha), 0.0, -math.sin(alpha)])

    def on_arm(distance: float) -> tuple[np.ndarray, np.ndarray]:
        return pos_b + rot @ (distance * arm), v_b + rot @ (np.cross(w, distance * arm) + distance * darm * beta)

    out = [(mp.m1, pos_b + rot @ c, v_b + rot @ np.cross(w, c)), (mp.m2, *on_arm(mp.Ra))]
    if mp.payload_kg:
        r, v = on_arm(mp.payload_distance)
        out.append((mp.payload_kg, r, v if payload_moves else np.zeros(3)))
    own = rot @ (np.array([mp.Ix, mp.Iy, mp.Iz]) * w + mp.Jy * (w[1] + beta) * np.array([0.0, 1.0, 0.0]))
    return out, own


def _momenta(points, own):
    linear = sum(m * v for m, _, v in points)
    angular = sum(m * np.cross(r, v) for m, r, v in points) + own
    return linear, angular


def _energy(state: np.ndarray, mp: ref.ModelParams, potential: bool = True) -> float:
    """Kinetic (+ potential, NED: -m g z) energy by point-mass kinematics, J."""
    points, _ = _points(state, mp)
    kinetic = sum(0.5 * m * v @ v for m, _, v in points) + 0.5 * (
        mp.Ix * state[7] ** 2 + mp.Iy * state[8] ** 2 + mp.Iz * state[9] ** 2
        + mp.Jy * (state[8] + state[13]) ** 2)
    return kinetic - G * sum(m * r[2] for m, r, _ in points) * potential


def test_payload_pickup_conserves_momentum_and_loses_energy():
    """The gripper closes on a payload at rest while the vehicle flies, tumbles and swings its
    arm: the world's linear and angular momentum of vehicle + arm + payload are what they were
    (the payload at rest adds none), by point-mass kinematics; kinetic energy drops (inelastic)."""
    payload = 0.05
    mp0 = true_model(VEHICLE, FlightConditions(com_offset_frd_m=(0.01, -0.005, 0.02)))
    rng = np.random.default_rng(5)
    state = np.concatenate([rng.normal(0, 0.3, 3), [1.0, -2.0, -3.0], [0.4], rng.normal(0, 1.0, 7),
                            np.full(4, 800.0)])
    mp1 = model_with_payload(mp0, payload, TIP)
    before = _momenta(*_points(state, mp1, payload_moves=False))  # the payload still at rest
    after_state = pick_up(state, mp0, mp1)
    assert np.array_equal(after_state[0:7], state[0:7])  # no jump in the configuration
    after = _momenta(*_points(after_state, mp1))
    assert after[0] == pytest.approx(before[0], abs=1e-12)
    assert after[1] == pytest.approx(before[1], abs=1e-12)
    assert _energy(after_state, mp1, potential=False) < _energy(state, mp0, potential=False)


def test_a_payload_taken_in_hover_pulls_the_vehicle_down_by_its_weight():
    plant = Plant(conditions=FlightConditions(payload_mass_kg=0.05))
    plant.reset((0.0, 0.0, -10.0))
    hover = np.full(4, (M1 + M2) * G / 4)
    assert plant.step(hover, 0.0, 0.01).acceleration_ned_m_s2 == pytest.approx(0, abs=1e-9)
    assert plant.grip(1.0) and not plant.grip(1.0)
    assert plant.model.total_mass == pytest.approx(M1 + M2 + 0.05)
    acc = plant.step(hover, 0.0, 0.001).acceleration_ned_m_s2
    assert acc[2] == pytest.approx(G * 0.05 / (M1 + M2 + 0.05), rel=1e-6)
    assert plant.grip(0.0) and plant.model.total_mass == pytest.approx(M1 + M2)  # released


# -- centre of mass offset --------------------------------------------------------------------------

def test_a_forward_centre_of_mass_needs_a_nose_up_torque_to_hover_level():
    cx = 0.02
    plant = Plant(conditions=FlightConditions(com_offset_frd_m=(cx, 0.0, 0.0)))
    plant.reset((0.0, 0.0, -10.0))
    hover = (M1 + M2) * G / 4
    # by hand: L (F1 - F3) = cx m1 g balances the body's weight ahead of B
    trim = cx * M1 * G / (2 * 0.225)
    forces = np.array([hover + trim, hover, hover - trim, hover])
    plant.x[14:18] = np.sqrt(forces / K_F)
    state = plant.step(forces, 0.0, 0.001)
    assert np.abs(state.acceleration_ned_m_s2).max() < 1e-9
    assert np.abs(state.angular_velocity_frd_rad_s).max() < 1e-9
    plant.reset((0.0, 0.0, -10.0))  # symmetric thrust: the nose drops (pitch rate < 0)
    assert plant.step(np.full(4, hover), 0.0, 0.05).angular_velocity_frd_rad_s[1] < -0.05


@pytest.mark.parametrize("cond", [FlightConditions(com_offset_frd_m=(0.03, -0.02, 0.04)),
                                  FlightConditions(com_offset_frd_m=(0.01, 0.0, 0.0), payload_mass_kg=0.08)])
def test_energy_is_conserved_with_an_offset_centre_of_mass_and_a_held_payload(cond):
    """Rotors off, tumbling and swinging in free fall: kinetic + potential energy by point-mass
    kinematics stays constant (checks M, the bias and the gravity terms of the offset and of the
    payload in the compiled plant)."""
    plant = Plant(vehicle=dataclasses.replace(VEHICLE, motor_time_constant_s=0.0), conditions=cond)
    plant.reset((0.0, 0.0, -50.0), rotors_spinning=False)
    plant.grip(1.0)
    plant.x[7:14] = [1.5, -0.8, 2.0, 0.3, -0.2, 0.1, 1.2]
    e0 = _energy(plant.x, plant.model)
    for _ in range(100):
        plant.step(np.zeros(4), 0.0, 0.01)
    assert _energy(plant.x, plant.model) == pytest.approx(e0, abs=1e-7 * abs(e0))


# -- the arm's timing -------------------------------------------------------------------------------

def _arm_step_response(cond: FlightConditions | None, follow: bool = False) -> np.ndarray:
    loop = ClosedLoop(conditions=cond)
    loop.reset((0.0, 0.0, -10.0))
    hold = (0.0, 0.0, -10.0)
    angles = []
    if follow:  # the MCU's schedule: 0.5 rad from t = 1 s, the gripper closes at t = 1.5 s
        loop.follow_arm(ArmTrajectory(np.array([0.0, 0.999, 1.0, 1.5, 4.0]),
                                      np.array([0.0, 0.0, 0.5, 0.5, 0.5]), np.array([0, 0, 0, 1.0, 1.0])))
    for k in range(150):
        t = k * 0.02
        angle = 0.5 if t >= 1.0 else 0.0
        loop.step(Setpoint(position_ned_m=hold, arm_angle_rad=angle, gripper=float(t >= 1.5)), 0.02)
        angles.append(loop.x[6])
    return np.array(angles), loop


@pytest.mark.parametrize("cond", [FlightConditions(servo_latency_s=0.1),
                                  FlightConditions(servo_latency_s=0.06, arm_timing_offset_s=0.04)])
def test_servo_latency_delays_the_arm_by_exactly_its_value(cond):
    nominal, _ = _arm_step_response(None)
    late, loop = _arm_step_response(cond)
    assert np.abs(late[5:] - nominal[:-5]).max() < 1e-4  # 0.1 s = 5 control periods later
    assert np.abs(nominal[50:55]).max() > 1e-3 > np.abs(late[50:55]).max()


def test_a_negative_timing_offset_moves_the_arm_early_on_its_schedule():
    on_time, _ = _arm_step_response(None, follow=True)
    early, _ = _arm_step_response(FlightConditions(arm_timing_offset_s=-0.1), follow=True)
    assert np.abs(early[:-5] - on_time[5:]).max() < 1e-4  # 0.1 s = 5 control periods earlier
    _, loop = _arm_step_response(FlightConditions(arm_timing_offset_s=-0.1, payload_mass_kg=0.01), follow=True)
    assert loop.physics.gripped_at_s == pytest.approx(1.4, abs=1e-9)  # 1.5 s - 0.1 s
    with pytest.raises(InputError, match="moves the arm before its command"):
        _arm_step_response(FlightConditions(arm_timing_offset_s=-0.1))
    # a hold (the same command throughout) is fine: there is nothing to move early
    loop = ClosedLoop(conditions=FlightConditions(arm_timing_offset_s=-0.1))
    loop.reset((0.0, 0.0, -10.0))
    loop.step(Setpoint(position_ned_m=(0.0, 0.0, -10.0), arm_angle_rad=0.2), 5.0)
    assert loop.x[6] == pytest.approx(0.2, abs=0.02)


def test_the_payload_is_taken_when_the_delayed_gripper_closes():
    _, loop = _arm_step_response(FlightConditions(payload_mass_kg=0.05, servo_latency_s=0.04))
    assert loop.physics.gripped_at_s == pytest.approx(1.54, abs=1e-9)
    assert loop.plant_model.total_mass == pytest.approx(M1 + M2 + 0.05)
    assert loop.model.total_mass == pytest.approx(M1 + M2)  # what the controller assumes


# -- the nominal flight, and the contract --------------------------------------------------------------

def test_nominal_conditions_fly_the_paper_plant_bit_for_bit():
    a, b = ClosedLoop(), ClosedLoop(conditions=FlightConditions(seed=42))
    assert b.physics is None and Plant(conditions=FlightConditions(seed=3)).physics is None
    for loop in (a, b):
        loop.reset((0.0, 0.0, -5.0), 0.2, 0.1)
        for k in range(100):
            loop.step(Setpoint(position_ned_m=(0.01 * k, 0.0, -5.5), arm_angle_rad=0.3, yaw_rad=0.4), 0.02)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.hold, b.hold)


def test_condition_info_covers_every_field_and_bad_values_are_refused():
    names = {f.name for f in dataclasses.fields(FlightConditions)} - {"seed"}
    assert names == set(CONDITION_INFO)
    with pytest.raises(InputError, match="aero_drag"):
        FlightConditions(aero_drag=1)
    with pytest.raises(InputError, match="payload_mass_kg"):
        FlightConditions(payload_mass_kg=-0.1)
    with pytest.raises(InputError, match="rk4"):
        Plant(integrator="scipy", conditions=FlightConditions(mass_scale=1.1))


def test_rotor_drag_damps_the_vehicles_rotation():
    """Hand calculation: a yaw rate gives each hub an in-plane speed w_z L, so a torque
    -4 k_d Omega w_z L^2; a roll rate moves the two hubs on the y axis along z at w_x L, so a
    torque -2 k_z Omega w_x L^2 (rotorpy's local airspeeds v + w x r)."""
    plant = Plant(conditions=FlightConditions(aero_drag=True))
    plant.reset((0.0, 0.0, -10.0))
    omega = math.sqrt((M1 + M2) * G / 4 / K_F)
    plant.x[14:18] = omega
    plant.x[7], plant.x[9] = 0.3, 1.0  # roll and yaw rate, rad/s
    plant.step(np.full(4, (M1 + M2) * G / 4), 0.0, 0.001)
    k_d = 1.19e-4 * 0.10 / 5.57e-6 * K_F / 0.127
    k_z = 2.32e-4 * 0.10 / 5.57e-6 * K_F / 0.127
    torque = plant.aero[0:3]
    assert torque[2] == pytest.approx(-4 * k_d * omega * 1.0 * 0.225**2, rel=1e-9)
    assert torque[0] == pytest.approx(-2 * k_z * omega * 0.3 * 0.225**2, rel=1e-9)
