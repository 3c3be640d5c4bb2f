"""Physics of the plant model (hil.model reference, hil.fast_dynamics compiled, hil.plant)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flatuav.hil import fast_dynamics as fd
from flatuav.hil import model as ref
from flatuav.hil.plant import Plant, initial_state, integrate_scipy
from flatuav.planning.vehicle import load_vehicle

MP = ref.ModelParams.from_vehicle(load_vehicle())
PRM = MP.as_array()
# Frame map ours (FRD body, alpha about +y_FRD) -> the paper's (z up, alpha about its y): the
# signs of (p, q, r, u, v, w, b); see hil/MODEL.md.
PAPER_SIGNS = np.diag([1.0, -1.0, -1.0, 1.0, -1.0, -1.0, -1.0])


def paper_mass_matrix(a: float) -> np.ndarray:
    """Eq. 3 as printed."""
    m, r, m2 = MP.total_mass, MP.Ra, MP.m2
    c, s = math.cos(a), math.sin(a)
    jy = MP.Jy + m2 * r * r
    return np.array([
        [MP.Ix + m2 * r * r * c * c, 0, -m2 * r * r * c * s, 0, m2 * r * c, 0, 0],
        [0, MP.Iy + jy, 0, -m2 * r * c, 0, m2 * r * s, jy],
        [-m2 * r * r * c * s, 0, MP.Iz + m2 * r * r * s * s, 0, m2 * r * s, 0, 0],
        [0, -m2 * r * c, 0, m, 0, 0, -m2 * r * c],
        [m2 * r * c, 0, -m2 * r * s, 0, m, 0, 0],
        [0, m2 * r * s, 0, 0, 0, m, m2 * r * s],
        [0, jy, 0, -m2 * r * c, 0, m2 * r * s, jy],
    ])  # fmt: skip


def numba_derivative(state, force_cmd, torque, ext=None):
    out, pdot, om = np.empty(18), np.empty(7), np.empty(4)
    fd.rotor_speed_command(np.asarray(force_cmd, float), PRM, om)
    fd.derivative(state, om, torque, np.zeros(7) if ext is None else ext, PRM, out, pdot)
    return out


@pytest.mark.parametrize("alpha", np.linspace(-math.pi, math.pi, 25))
def test_mass_matrix_symmetric_positive_definite(alpha):
    mass = ref.mass_matrix(alpha, MP)
    assert np.allclose(mass, mass.T, atol=0.0)
    assert np.linalg.eigvalsh(mass).min() > 1e-4
    upper = np.empty(28)
    from flatuav.hil.model_generated import mass_upper

    mass_upper(math.sin(alpha), math.cos(alpha), PRM, upper)
    iu = np.triu_indices(7)
    assert np.allclose(mass[iu], upper, atol=1e-14)


@pytest.mark.parametrize("alpha_paper", [0.0, 0.4, -1.1, 2.0])
def test_mass_matrix_matches_eq3_except_its_asymmetric_entry(alpha_paper):
    ours = PAPER_SIGNS @ ref.mass_matrix(-alpha_paper, MP) @ PAPER_SIGNS
    diff = ours - paper_mass_matrix(alpha_paper)
    # eq. 3 prints M[2, 4] = +m2 R S_alpha while M[4, 2] = -m2 R S_alpha: a symmetric M (and
    # our derivation) has -m2 R S_alpha in both places. Everything else agrees exactly.
    assert diff[2, 4] == pytest.approx(-2 * MP.m2 * MP.Ra * math.sin(alpha_paper), abs=1e-12)
    diff[2, 4] = 0.0
    assert np.abs(diff).max() < 1e-12


def test_gravity_terms_match_eq2_with_sphi_in_row_3():
    phi, theta, alpha = 0.2, 0.3, 0.4  # paper frame
    q = np.array([phi, -theta, -0.1, 0, 0, 0, -alpha])  # ours
    f_ours = -PAPER_SIGNS @ ref.generalized_forces(q, np.zeros(4), 0.0, MP)
    g, m2, r, m = MP.g, MP.m2, MP.Ra, MP.total_mass
    ca, sa, ct, st, cf, sf = (math.cos(alpha), math.sin(alpha), math.cos(theta), math.sin(theta),
                              math.cos(phi), math.sin(phi))  # fmt: skip
    eq2 = np.array([
        g * m2 * r * ca * ct * sf,
        g * m2 * r * (ct * cf * sa + ca * st),
        -g * m2 * r * ct * sa * sf,  # eq. 2 prints S_theta here; the derivation gives S_phi
        -g * m * st,
        g * m * ct * sf,
        g * m * ct * cf,
        g * m2 * r * (ct * cf * sa + ca * st),
    ])  # fmt: skip
    assert np.allclose(f_ours, eq2, atol=1e-12)


def test_compiled_equals_reference():
    rng = np.random.default_rng(3)
    for _ in range(30):
        state = rng.normal(scale=0.6, size=18)
        state[14:18] = rng.uniform(300, 1200, 4)
        cmd, torque = rng.uniform(0.5, 9.0, 4), float(rng.normal(scale=0.4))
        ext = rng.normal(size=7)
        want = ref.state_derivative(state, cmd, torque, MP, ext)
        assert np.allclose(numba_derivative(state, cmd, torque, ext), want, rtol=1e-9, atol=1e-9)
        out = state.copy()
        fd.rk4_step(state, cmd, torque, ext, 1e-3, PRM, out)
        assert np.allclose(out, ref.rk4_step(state, cmd, torque, 1e-3, MP, ext), rtol=1e-10, atol=1e-10)


def test_hover_equilibrium_with_arm_down():
    plant = Plant()
    plant.reset((1.0, -2.0, -5.0), yaw_rad=0.7)
    hover = MP.total_mass * MP.g / 4.0
    s = plant.step([hover] * 4, 0.0, 5.0)
    assert np.allclose(s.position_ned_m, [1.0, -2.0, -5.0], atol=1e-9)
    assert np.allclose(s.euler_rad, [0.0, 0.0, 0.7], atol=1e-9)
    assert abs(s.arm_angle_rad) < 1e-9
    assert np.allclose(plant.specific_force_frd(), [0, 0, -MP.g], atol=1e-9)


def test_free_fall_rotors_off():
    plant = Plant()
    plant.reset((0.0, 0.0, -50.0), rotors_spinning=False)
    s = plant.step([0.0] * 4, 0.0, 2.0)
    assert s.position_ned_m[2] == pytest.approx(-50.0 + 0.5 * MP.g * 4.0, abs=1e-9)
    assert s.velocity_ned_m_s[2] == pytest.approx(2.0 * MP.g, abs=1e-9)
    assert np.allclose(s.acceleration_ned_m_s2, [0, 0, MP.g], atol=1e-9)
    assert np.allclose(plant.specific_force_frd(), 0.0, atol=1e-9)


def swinging_state() -> np.ndarray:
    state = initial_state(MP, (0, 0, -10), 0.3, arm_angle_rad=1.0, rotors_spinning=False)
    state[7:14] = [0.3, -0.2, 0.5, 0.4, -0.1, 0.2, 1.5]  # tumbling, moving, arm swinging
    return state


def energy(state: np.ndarray) -> float:
    return ref.kinetic_energy(state, MP) + ref.potential_energy(state, MP)


def test_energy_conserved_arm_swinging_rotors_off():
    state = swinging_state()
    e0 = energy(state)
    traj = fd.simulate_open_loop(state, np.zeros((3000, 4)), np.zeros(3000), 1e-3, PRM)
    drift = max(abs(energy(s) - e0) for s in traj[::100])
    assert drift < 1e-7 * max(1.0, abs(e0))
    # the test can fail: without the Coriolis/gyroscopic terms C(q, p) p energy is not conserved
    x = state.copy()
    bad = []
    for k in range(1000):
        q = x[0:7]
        pdot = np.linalg.solve(ref.mass_matrix(q[6], MP), ref.generalized_forces(q, np.zeros(4), 0.0, MP))
        xd = ref.state_derivative(x, np.zeros(4), 0.0, MP)
        xd[7:14] = pdot
        x = x + 1e-3 * xd
        if k % 100 == 0:
            bad.append(abs(energy(x) - e0))
    assert max(bad) > 100 * max(drift, 1e-9)


def test_momentum_conserved_without_gravity():
    mp0 = ref.ModelParams(**{**MP.__dict__, "g": 0.0})
    prm0 = mp0.as_array()
    state = swinging_state()
    traj = fd.simulate_open_loop(state, np.zeros((2000, 4)), np.full(2000, 0.05), 1e-3, prm0)

    def momentum(s):
        rot = ref.rotation_body_to_ned(s[0], s[1], s[2])
        h = ref.mass_matrix(s[6], mp0) @ s[7:14]
        lin = rot @ h[3:6]
        ang = rot @ h[0:3] + np.cross(s[3:6], lin)  # about the NED origin
        return np.concatenate([lin, ang])

    m0 = momentum(traj[0])
    for s in traj[::200]:
        assert np.allclose(momentum(s), m0, atol=1e-8)
    # with the arm torque off as well (gravity balanced out), kinetic energy is conserved
    free = fd.simulate_open_loop(state, np.zeros((2000, 4)), np.zeros(2000), 1e-3, prm0)
    ke0 = ref.kinetic_energy(free[0], mp0)
    assert max(abs(ref.kinetic_energy(s, mp0) - ke0) for s in free[::200]) < 1e-9


def test_rotor_saturation_and_lag():
    plant = Plant()
    plant.reset((0, 0, -10))
    s = plant.step([100.0, -5.0, 100.0, -5.0], 0.0, 0.5)
    fmax = MP.kF * MP.omega_max**2
    fmin = MP.kF * MP.omega_min**2
    assert np.all(s.rotor_forces_n <= fmax + 1e-9)
    assert np.all(s.rotor_forces_n >= fmin - 1e-9)
    assert s.rotor_forces_n[0] == pytest.approx(fmax, rel=1e-5)
    # first-order lag: after one time constant the speed has gone 63 % of the way
    plant.reset((0, 0, -10))
    omega0 = plant.x[14]
    omega_cmd = MP.omega_max
    plant.step([fmax] * 4, 0.0, MP.tau_motor)
    frac = (plant.x[14] - omega0) / (omega_cmd - omega0)
    assert frac == pytest.approx(1 - math.exp(-1), abs=1e-6)


def test_rk4_agrees_with_adaptive_scipy():
    state = swinging_state()
    state[14:18] = [600, 700, 650, 720]
    cmd, torque = np.array([4.0, 4.5, 4.2, 3.9]), 0.1
    plant = Plant()
    plant.x = state.copy()
    plant.step(cmd, torque, 1.0)
    exact = integrate_scipy(state, cmd, torque, 1.0, MP)
    assert np.allclose(plant.x, exact, rtol=1e-7, atol=1e-7)


def test_generated_module_is_up_to_date():
    pytest.importorskip("sympy")
    from flatuav.hil import model_codegen

    assert model_codegen.generate() == model_codegen.OUT_PATH.read_text()


def full_generalized_accelerations(state, u_inputs, torque, mp):
    pdot = ref.pseudo_acceleration(state[0:7], state[7:14], u_inputs, torque, mp)
    rot = ref.rotation_body_to_ned(*state[0:3])
    acc = rot @ (pdot[3:6] + np.cross(state[7:10], state[10:13]))
    return np.concatenate([pdot[0:3], acc, [pdot[6]]])


# Iy != Iz so that the printed "I_x I_y" of A5 would be caught
MP_ASYM = ref.ModelParams(**{**MP.__dict__, "Iy": 0.021, "Iz": 0.031})


@pytest.mark.parametrize("seed", range(4))
def test_simplified_eq6_agrees_with_full_model_near_hover(seed):
    from flatuav.hil.model_simplified import simplified_accelerations_ned

    rng = np.random.default_rng(seed)
    hover = MP_ASYM.total_mass * MP_ASYM.g
    for _ in range(20):
        state = ref.hover_state(MP_ASYM, yaw_rad=float(rng.uniform(-3, 3)))
        state[0:2] = rng.uniform(-0.02, 0.02, 2)
        state[6] = rng.uniform(-1.0, 1.0)
        state[7:14] = rng.uniform(-0.02, 0.02, 7)
        u = np.array([hover * rng.uniform(0.95, 1.05), *rng.uniform(-0.3, 0.3, 2), rng.uniform(-0.05, 0.05)])
        torque = float(rng.uniform(-0.1, 0.1))
        full = full_generalized_accelerations(state, u, torque, MP_ASYM)
        simple = simplified_accelerations_ned(state, u, torque, MP_ASYM)
        assert np.allclose(simple, full, rtol=0.02, atol=0.03), (full, simple)


def test_simplified_plant_tracks_full_plant_for_a_short_hover_manoeuvre():
    full, simple = Plant(), Plant(model="simplified")
    for plant in (full, simple):
        plant.reset((0, 0, -5), arm_angle_rad=0.2)
    hover = MP.total_mass * MP.g / 4
    cmd = [hover + 0.02, hover, hover - 0.02, hover]
    a = full.step(cmd, 0.01, 0.3)
    b = simple.step(cmd, 0.01, 0.3)
    assert np.allclose(a.position_ned_m, b.position_ned_m, atol=2e-3)
    assert np.allclose(a.euler_rad, b.euler_rad, atol=2e-3)
    assert abs(a.euler_rad[1]) > 0.005  # something happened
