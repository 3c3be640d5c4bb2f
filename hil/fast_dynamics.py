"""Compiled (numba) plant dynamics: the closed-form terms of :mod:`flatuav.hil.model_generated` + RK4.
Same state layout, frames (NED world, body FRD) and conventions as the numpy reference
:mod:`flatuav.hil.model` (its test oracle).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import fast_cache  # noqa: F401  (drops stale numba caches before compiling)
from .model_generated import com_offset_terms, mass_upper, rhs_terms


@njit(cache=True)
def solve_spd7(upper: np.ndarray, rhs: np.ndarray, out: np.ndarray) -> None:
    """Solve ``M x = rhs`` for a 7x7 SPD matrix given by its row-major upper triangle (Cholesky)."""
    n = 7
    a = np.empty((n, n))
    k = 0
    for i in range(n):
        for j in range(i, n):
            a[i, j] = upper[k]
            a[j, i] = upper[k]
            k += 1
    lower = np.zeros((n, n))
    for j in range(n):
        s = a[j, j]
        for m in range(j):
            s -= lower[j, m] * lower[j, m]
        diag = math.sqrt(s)
        lower[j, j] = diag
        for i in range(j + 1, n):
            s = a[i, j]
            for m in range(j):
                s -= lower[i, m] * lower[j, m]
            lower[i, j] = s / diag
    y = np.empty(n)
    for i in range(n):
        s = rhs[i]
        for m in range(i):
            s -= lower[i, m] * y[m]
        y[i] = s / lower[i, i]
    for i in range(n - 1, -1, -1):
        s = y[i]
        for m in range(i + 1, n):
            s -= lower[m, i] * out[m]
        out[i] = s / lower[i, i]


@njit(cache=True)
def rotor_speed_command(force_cmd: np.ndarray, prm: np.ndarray, out: np.ndarray) -> None:
    """Saturated rotor speeds (rad/s) for commanded rotor forces (N): ``sqrt(F / kF)``."""
    for i in range(4):
        f = force_cmd[i] if force_cmd[i] > 0.0 else 0.0
        om = math.sqrt(f / prm[8])
        if om < prm[11]:
            om = prm[11]
        if om > prm[12]:
            om = prm[12]
        out[i] = om


@njit(cache=True)
def derivative(state: np.ndarray, omega_cmd: np.ndarray, arm_torque: float, ext: np.ndarray,
               prm: np.ndarray, out: np.ndarray, pdot: np.ndarray) -> None:
    """d(state)/dt into ``out`` (18) and the pseudo-acceleration p' into ``pdot`` (7).

    ``ext`` (7) is an external generalized force added to Q (disturbances: body torques N m,
    body FRD forces N, arm torque N m), zeros for none. A body centre of mass off B
    (``prm[15:18]``, body FRD m; the paper has it at B) adds the terms of
    :func:`flatuav.hil.model_generated.com_offset_terms`.
    """
    phi, theta, psi, alpha = state[0], state[1], state[2], state[6]
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    sp, cp = math.sin(psi), math.cos(psi)
    sa, ca = math.sin(alpha), math.cos(alpha)
    kf, k_yaw = prm[8], prm[9]
    f1 = kf * state[14] * state[14]
    f2 = kf * state[15] * state[15]
    f3 = kf * state[16] * state[16]
    f4 = kf * state[17] * state[17]
    uin = np.empty(4)
    uin[0] = f1 + f2 + f3 + f4
    uin[1] = f2 - f4
    uin[2] = f1 - f3
    uin[3] = k_yaw * (f1 - f2 + f3 - f4)
    tmax = prm[14]
    torque = arm_torque
    if torque > tmax:
        torque = tmax
    if torque < -tmax:
        torque = -tmax
    upper = np.empty(28)
    rhs = np.empty(7)
    mass_upper(sa, ca, prm, upper)
    rhs_terms(sf, cf, st, ct, sa, ca, state[7:14], uin, torque, prm, rhs)
    if prm[15] != 0.0 or prm[16] != 0.0 or prm[17] != 0.0:  # body centre of mass off B
        com_offset_terms(sf, cf, st, ct, state[7:14], prm, upper, rhs)
    if prm[18] != 0.0:  # a held payload: a point mass on the arm's axis (eq. 1 is linear in it)
        point = np.zeros(prm.shape[0])
        point[1], point[3], point[10] = prm[18], prm[19], prm[10]  # as an "arm" of its own
        upper_p = np.empty(28)
        rhs_p = np.empty(7)
        mass_upper(sa, ca, point, upper_p)
        rhs_terms(sf, cf, st, ct, sa, ca, state[7:14], np.zeros(4), 0.0, point, rhs_p)
        for i in range(28):
            upper[i] += upper_p[i]
        for i in range(7):
            rhs[i] += rhs_p[i]
    for i in range(7):
        rhs[i] += ext[i]
    solve_spd7(upper, rhs, pdot)
    pr, qr, rr = state[7], state[8], state[9]
    u, v, w = state[10], state[11], state[12]
    tt = st / ct
    out[0] = pr + (qr * sf + rr * cf) * tt
    out[1] = qr * cf - rr * sf
    out[2] = (qr * sf + rr * cf) / ct
    out[3] = ct * cp * u + (sf * st * cp - cf * sp) * v + (cf * st * cp + sf * sp) * w
    out[4] = ct * sp * u + (sf * st * sp + cf * cp) * v + (cf * st * sp - sf * cp) * w
    out[5] = -st * u + sf * ct * v + cf * ct * w
    out[6] = state[13]
    for i in range(7):
        out[7 + i] = pdot[i]
    tau = prm[13]
    for i in range(4):
        out[14 + i] = (omega_cmd[i] - state[14 + i]) / tau if tau > 0.0 else 0.0


@njit(cache=True)
def rk4_step(state: np.ndarray, force_cmd: np.ndarray, arm_torque: float, ext: np.ndarray,
             dt: float, prm: np.ndarray, out: np.ndarray) -> None:
    """One RK4 step of :func:`derivative` with the inputs held; ``out`` may alias ``state``.

    Notes
    -----
    ``prm`` is :meth:`flatuav.hil.model.ModelParams.as_array`.
    """
    n = state.shape[0]
    omega_cmd = np.empty(4)
    rotor_speed_command(force_cmd, prm, omega_cmd)
    x0 = state.copy()
    if prm[13] <= 0.0:
        for i in range(4):
            x0[14 + i] = omega_cmd[i]
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    pdot = np.empty(7)
    tmp = np.empty(n)
    derivative(x0, omega_cmd, arm_torque, ext, prm, k1, pdot)
    for i in range(n):
        tmp[i] = x0[i] + 0.5 * dt * k1[i]
    derivative(tmp, omega_cmd, arm_torque, ext, prm, k2, pdot)
    for i in range(n):
        tmp[i] = x0[i] + 0.5 * dt * k2[i]
    derivative(tmp, omega_cmd, arm_torque, ext, prm, k3, pdot)
    for i in range(n):
        tmp[i] = x0[i] + dt * k3[i]
    derivative(tmp, omega_cmd, arm_torque, ext, prm, k4, pdot)
    for i in range(n):
        out[i] = x0[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@njit(cache=True)
def rk4_steps(state: np.ndarray, force_cmd: np.ndarray, arm_torque: float, ext: np.ndarray,
              dt: float, steps: int, prm: np.ndarray) -> None:
    """``steps`` :func:`rk4_step` in place under held inputs: one call per simulator step (the
    HIL bridge's 4 ms are 4 physics steps) instead of one Python call per physics step."""
    for _ in range(steps):
        rk4_step(state, force_cmd, arm_torque, ext, dt, prm, state)


@njit(cache=True)
def pseudo_acceleration(state: np.ndarray, force_cmd: np.ndarray, arm_torque: float,
                        ext: np.ndarray, prm: np.ndarray, pdot: np.ndarray) -> None:
    """p' (7) into ``pdot`` at ``state`` under the held rotor force commands (N) and arm torque."""
    omega_cmd = np.empty(4)
    out = np.empty(state.shape[0])
    rotor_speed_command(force_cmd, prm, omega_cmd)
    derivative(state, omega_cmd, arm_torque, ext, prm, out, pdot)


@njit(cache=True)
def simulate_open_loop(state0: np.ndarray, force_cmd: np.ndarray, arm_torque: np.ndarray,
                       dt: float, prm: np.ndarray) -> np.ndarray:
    """Integrate under per-step inputs: ``force_cmd`` (n, 4) N, ``arm_torque`` (n,) N m.

    Returns the (n + 1, 18) states, the first being ``state0``.
    """
    n = force_cmd.shape[0]
    states = np.empty((n + 1, state0.shape[0]))
    states[0] = state0
    x = state0.copy()
    ext = np.zeros(7)
    for k in range(n):
        rk4_step(x, force_cmd[k], arm_torque[k], ext, dt, prm, x)
        states[k + 1] = x
    return states
