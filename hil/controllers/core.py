"""The flight controllers of section 2.2 / 4, compiled with numba: SM-PID and the PID baseline.
Frames: NED, body FRD, ZYX Euler; rotor forces N, arm torque N m, run at 50 Hz.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .. import fast_cache  # noqa: F401  (drops stale numba caches before compiling)

KIND_SMPID = 0
KIND_PID = 1

# Setpoint vector layout (SETPOINT_SIZE floats).
SP_POS, SP_VEL, SP_ACC = 0, 3, 6
SP_YAW, SP_ARM, SP_ARM_RATE, SP_ROLL, SP_PITCH, SP_ATT_MODE = 9, 10, 11, 12, 13, 14
SETPOINT_SIZE = 15

# Controller memory (CTRL_STATE_SIZE): integrals x, y, z, roll, pitch, yaw, alpha; last U1;
# the position loop's disturbance observer (CS_DOB_*): primed flag, last measured NED velocity
# north/east, last thrust direction's north/east components, the estimate north/east (m/s^2).
CS_DOB_PRIMED, CS_DOB_VEL, CS_DOB_DIR, CS_DOB_EST = 8, 9, 11, 13
CTRL_STATE_SIZE = 15
# Diagnostics written by each update (INFO_SIZE): desired roll, pitch, yaw; U1..U4; T;
# surfaces (or PID error-derivative terms) altitude, roll, pitch, yaw.
INFO_NAMES: tuple[str, ...] = (
    "roll_d", "pitch_d", "yaw_d", "U1", "U2", "U3", "U4", "T",
    "s_alt", "s_roll", "s_pitch", "s_yaw",
)  # fmt: skip
INFO_SIZE = len(INFO_NAMES)


@njit(cache=True)
def _clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else (hi if x > hi else x)


@njit(cache=True)
def _switch(s: float, phi: float) -> float:
    """``sgn(s)`` (phi = 0, the paper) or the boundary-layer ``sat(s / phi)``."""
    if phi > 0.0:
        return _clamp(s / phi, -1.0, 1.0)
    if s > 0.0:
        return 1.0
    if s < 0.0:
        return -1.0
    return 0.0


@njit(cache=True)
def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def _integrate(cs: np.ndarray, idx: int, err: float, dt: float, limit: float) -> float:
    cs[idx] = _clamp(cs[idx] + err * dt, -limit, limit)
    return cs[idx]


@njit(cache=True)
def _observe_disturbance(cs: np.ndarray, vn: float, ve: float, dir_n: float, dir_e: float,
                         mass: float, dt: float, bandwidth: float, limit: float) -> None:
    """Update the position loop's disturbance observer (the estimate in ``cs[CS_DOB_EST:+2]``).

    The horizontal acceleration the controller's model predicts over the period that just ended
    is the last thrust ``U1`` (``cs[7]``) over the nominal mass along the thrust's direction,
    averaged over the period's two ends (trapezoid; ``dir_*`` are the NED north/east components
    of the unit thrust vector ``-z_body``); the acceleration measured is the change of the NED
    velocity over the period. Their difference is what the model does not know (drag, the wind's
    gusts, a mass error, the arm's reaction on the body), low-pass filtered (first order,
    ``bandwidth`` rad/s, exact discretisation ``1 - exp(-bandwidth dt)``) and bounded in norm by
    ``limit`` (m/s^2). The first call only records the measurements.
    """
    if cs[CS_DOB_PRIMED] > 0.5:
        thrust_acc = cs[7] / mass
        res_n = (vn - cs[CS_DOB_VEL]) / dt - thrust_acc * 0.5 * (cs[CS_DOB_DIR] + dir_n)
        res_e = (ve - cs[CS_DOB_VEL + 1]) / dt - thrust_acc * 0.5 * (cs[CS_DOB_DIR + 1] + dir_e)
        blend = 1.0 - math.exp(-bandwidth * dt)
        est_n = cs[CS_DOB_EST] + blend * (res_n - cs[CS_DOB_EST])
        est_e = cs[CS_DOB_EST + 1] + blend * (res_e - cs[CS_DOB_EST + 1])
        norm = math.sqrt(est_n * est_n + est_e * est_e)
        if norm > limit:
            scale = limit / norm
            est_n *= scale
            est_e *= scale
        cs[CS_DOB_EST], cs[CS_DOB_EST + 1] = est_n, est_e
    cs[CS_DOB_PRIMED] = 1.0
    cs[CS_DOB_VEL], cs[CS_DOB_VEL + 1] = vn, ve
    cs[CS_DOB_DIR], cs[CS_DOB_DIR + 1] = dir_n, dir_e


@njit(cache=True)
def _second_order_cmd(kind: int, e: float, edot: float, integ: float, kp_or_d: float,
                      ki_or_c: float, kd: float, eps: float, k: float, phi: float) -> tuple:
    """Commanded error acceleration e''_cmd as ``-(value)`` and the surface s (or the PID sum)."""
    if kind == KIND_SMPID:
        s = edot + kp_or_d * e + ki_or_c * integ
        # s' = e'' + d e' + c e = -eps sgn(s) - k s  ->  e'' = -d e' - c e - eps sgn(s) - k s
        edd = -kp_or_d * edot - ki_or_c * e - eps * _switch(s, phi) - k * s
        return edd, s
    u = kp_or_d * e + ki_or_c * integ + kd * edot
    return -u, u


@njit(cache=True)
def control_update(kind: int, sp: np.ndarray, state: np.ndarray, gains: np.ndarray,
                   prm: np.ndarray, dt: float, cs: np.ndarray, force_cmd: np.ndarray,
                   info: np.ndarray) -> float:
    """One controller period: writes ``force_cmd`` (4, N) and ``info``; returns the arm torque T.

    ``sp`` is the setpoint vector (layout ``SP_*``), ``state`` the plant's 18-state (hil.model),
    ``gains`` :meth:`flatuav.hil.controllers.gains.Gains.as_array`, ``prm`` the model parameter vector,
    ``cs`` the controller memory (updated in place).

    Notes
    -----
    One control update (run at 50 Hz, the paper's 0.02 s period) maps a setpoint and the plant state
    to rotor force commands F1..F4 (N) and the arm torque T (N m):

    1. Horizontal position, PID (eq. 20): ``a_d = a_ff + kp e + ki int(e) + kd e' - d_hat`` for x,
       y (NED), then the underactuated decomposition: thrust direction ``(a_x, a_y, a_z - g)``
       rotated by the yaw into desired roll/pitch (clamped to ``max_tilt``; integration stops while
       clamped). ``d_hat`` is the disturbance observer's estimate of the horizontal acceleration
       the model does not predict (:func:`_observe_disturbance`; gains ``pos_dob_bw`` rad/s and
       ``pos_dob_max`` m/s^2); ``pos_dob_bw = 0`` (the default) switches it off and leaves eq. 20
       exactly as the paper writes it.
    2. Altitude -> U1 and attitude -> U2..U4:

       * ``KIND_SMPID``: sliding surface ``s = e' + d e + c int(e)`` (eqs. 10 / 22) with the reaching
         law ``s' = -epsilon sgn(s) - k s`` (eqs. 11 / 23; ``sgn`` or ``sat(s / Phi)``). Solving the
         reaching law for the error's second derivative gives the commanded acceleration
         ``e''_cmd = -(d e' + c e) - epsilon sgn(s) - k s``; the model's equivalent control turns it
         into inputs: ``U1 = m (g - z''_cmd) / (cos phi cos theta)``, roll/yaw torques with the
         free-flying inertia ``I + m1 m2 R_a^2 / m (cos^2 alpha | sin^2 alpha)`` (eqs. 6-7), pitch
         ``L U3 = I_y theta''_cmd + T`` (the exact pitch row of the model: the arm torque reacts on
         the body, eq. 6 second line).
       * ``KIND_PID``: the same loops with ``e''_cmd = kp e + ki int(e) + kd e'``, hover-thrust
         feed-forward ``U1 = m (g - z''_cmd)`` and constant hover inertias, no model terms.
    3. Arm tilt, PID (eq. 20) in both controllers -> ``alpha''_cmd``;
       ``T = (J_y + m2 R_a^2) alpha''_cmd + m2 R_a sin(alpha) U1 / m`` (the hovering pendulum's
       apparent-gravity torque), clamped to the arm's torque limit with conditional integration.

    Errors are ``desired - actual`` as in eqs. 9 / 21. Euler rates are used for the attitude error
    rates (eq. 5 takes them equal to the body rates near hover). Frames: NED, body FRD, ZYX Euler.
    """
    m1, m2, arm_len, ra = prm[0], prm[1], prm[2], prm[3]
    ix, iy, iz, jy, kf, kyaw, g = prm[4], prm[5], prm[6], prm[7], prm[8], prm[9], prm[10]
    mass = m1 + m2
    phi, theta, psi, alpha = state[0], state[1], state[2], state[6]
    pr, qr, rr = state[7], state[8], state[9]
    u, v, w, b = state[10], state[11], state[12], state[13]
    sf, cf, st, ct = math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta)
    sps, cps = math.sin(psi), math.cos(psi)
    sa, ca = math.sin(alpha), math.cos(alpha)
    # NED velocity of B and Euler rates (the measured quantities of the loops).
    vn = ct * cps * u + (sf * st * cps - cf * sps) * v + (cf * st * cps + sf * sps) * w
    ve = ct * sps * u + (sf * st * sps + cf * cps) * v + (cf * st * sps - sf * cps) * w
    vd = -st * u + sf * ct * v + cf * ct * w
    phid = pr + (qr * sf + rr * cf) * st / ct
    thetad = qr * cf - rr * sf
    psid = (qr * sf + rr * cf) / ct

    # G indices (see hil.controllers.gains.GAIN_NAMES).
    eps, kreach, bl = gains[9], gains[10], gains[11]
    dob_bw, dob_max = gains[34], gains[35]
    if dob_bw > 0.0:  # runs in every mode, so the estimate is current when the position loop is on
        thrust_n = -(cf * st * cps + sf * sps)  # NED north/east of the unit thrust vector -z_body
        thrust_e = -(cf * st * sps - sf * cps)
        _observe_disturbance(cs, vn, ve, thrust_n, thrust_e, mass, dt, dob_bw, dob_max)
    i_max = gains[12] if kind == KIND_SMPID else gains[21]

    # --- altitude (eqs. 9-11 / 21-23): e_z = z_d - z, NED (down positive) ------------------
    ez = sp[SP_POS + 2] - state[5]
    ezd = sp[SP_VEL + 2] - vd
    iz_int = _integrate(cs, 2, ez, dt, i_max)
    if kind == KIND_SMPID:
        edd, s_alt = _second_order_cmd(kind, ez, ezd, iz_int, gains[13], gains[14], 0.0, eps, kreach, bl)
    else:
        edd, s_alt = _second_order_cmd(kind, ez, ezd, iz_int, gains[22], gains[23], gains[24], 0.0, 0.0, 0.0)
    # e'' = z_d'' - z''  ->  z''_cmd = z_d'' - e''_cmd
    zdd_cmd = sp[SP_ACC + 2] - edd

    # --- horizontal position, PID (eq. 20) -> desired roll / pitch -----------------------------
    max_tilt = gains[4]
    if sp[SP_ATT_MODE] > 0.5:
        roll_d = _clamp(sp[SP_ROLL], -max_tilt, max_tilt)
        pitch_d = _clamp(sp[SP_PITCH], -max_tilt, max_tilt)
    else:
        ex = sp[SP_POS] - state[3]
        ey = sp[SP_POS + 1] - state[4]
        old_ix, old_iy = cs[0], cs[1]
        ix_int = _integrate(cs, 0, ex, dt, gains[3])
        iy_int = _integrate(cs, 1, ey, dt, gains[3])
        ax = sp[SP_ACC] + gains[0] * ex + gains[1] * ix_int + gains[2] * (sp[SP_VEL] - vn)
        ay = sp[SP_ACC + 1] + gains[0] * ey + gains[1] * iy_int + gains[2] * (sp[SP_VEL + 1] - ve)
        if dob_bw > 0.0:  # cancel the estimated disturbance (zero while the observer is off)
            ax -= cs[CS_DOB_EST]
            ay -= cs[CS_DOB_EST + 1]
        a_up = g - zdd_cmd
        if a_up < 0.2 * g:
            a_up = 0.2 * g
        yaw_now = psi
        a_fwd = math.cos(yaw_now) * ax + math.sin(yaw_now) * ay
        a_right = -math.sin(yaw_now) * ax + math.cos(yaw_now) * ay
        norm = math.sqrt(a_fwd * a_fwd + a_right * a_right + a_up * a_up)
        pitch_raw = math.atan2(-a_fwd, a_up)
        roll_raw = math.asin(a_right / norm)
        pitch_d = _clamp(pitch_raw, -max_tilt, max_tilt)
        roll_d = _clamp(roll_raw, -max_tilt, max_tilt)
        if pitch_d != pitch_raw or roll_d != roll_raw:  # anti-windup: stop integrating
            cs[0], cs[1] = old_ix, old_iy
    yaw_d = sp[SP_YAW]

    # --- U1 ---------------------------------------------------------------------------------
    if kind == KIND_SMPID:
        tilt = cf * ct
        if tilt < 0.3:
            tilt = 0.3
        u1 = mass * (g - zdd_cmd) / tilt
    else:
        u1 = mass * (g - zdd_cmd)
    fmin = kf * prm[11] * prm[11]
    fmax = kf * prm[12] * prm[12]
    u1 = _clamp(u1, 4.0 * fmin, 4.0 * fmax)

    # --- arm tilt, PID (eq. 20) -> T ------------------------------------------------------------
    ea = sp[SP_ARM] - alpha
    old_ia = cs[6]
    ia = _integrate(cs, 6, ea, dt, gains[8])
    add_cmd = gains[5] * ea + gains[6] * ia + gains[7] * (sp[SP_ARM_RATE] - b)
    j_arm = jy + m2 * ra * ra
    torque_raw = j_arm * add_cmd + m2 * ra * sa * cs[7] / mass
    tmax = prm[14]
    torque = _clamp(torque_raw, -tmax, tmax)
    if torque != torque_raw:
        cs[6] = old_ia

    # --- attitude (eqs. 9-13 applied to phi, theta, psi) -> U2..U4 ------------------------------
    er = roll_d - phi
    ep = pitch_d - theta
    ey_ = _wrap(yaw_d - psi)
    ir = _integrate(cs, 3, er, dt, i_max)
    ip = _integrate(cs, 4, ep, dt, i_max)
    iyaw = _integrate(cs, 5, ey_, dt, i_max)
    if kind == KIND_SMPID:
        err_r, s_r = _second_order_cmd(kind, er, -phid, ir, gains[15], gains[16], 0.0, eps, kreach, bl)
        err_p, s_p = _second_order_cmd(kind, ep, -thetad, ip, gains[17], gains[18], 0.0, eps, kreach, bl)
        err_y, s_y = _second_order_cmd(kind, ey_, -psid, iyaw, gains[19], gains[20], 0.0, eps, kreach, bl)
    else:
        err_r, s_r = _second_order_cmd(kind, er, -phid, ir, gains[25], gains[26], gains[27], 0.0, 0.0, 0.0)
        err_p, s_p = _second_order_cmd(kind, ep, -thetad, ip, gains[28], gains[29], gains[30], 0.0, 0.0, 0.0)
        err_y, s_y = _second_order_cmd(kind, ey_, -psid, iyaw, gains[31], gains[32], gains[33], 0.0, 0.0, 0.0)
    # desired angle constant over the period: angle''_cmd = -e''_cmd
    phidd, thetadd, psidd = -err_r, -err_p, -err_y
    if kind == KIND_SMPID:
        # roll/yaw: the free-flying inertia about the system's centre of mass at the current
        # alpha (the m1 m2 R^2 / (m1 + m2) terms of eqs. 6-7); pitch: the exact pitch row.
        red = m1 * m2 * ra * ra / mass
        tau_x = (ix + red * ca * ca) * phidd
        tau_z = (iz + red * sa * sa) * psidd
        tau_y = iy * thetadd + torque
    else:
        tau_x = (ix + m2 * ra * ra) * phidd
        tau_z = iz * psidd
        tau_y = iy * thetadd
    u2 = tau_x / arm_len
    u3 = tau_y / arm_len
    u4 = tau_z

    # --- mixing (inverse of eq. 4) with attitude priority ----------------------------------------
    # F_i = U1/4 + delta_i. When the rotors would saturate, U1 gives way first (kept inside the
    # band where every delta_i fits), then the deltas are scaled down: attitude before thrust.
    yaw_part = u4 / kyaw
    delta = np.empty(4)
    delta[0] = 0.25 * yaw_part + 0.5 * u3
    delta[1] = -0.25 * yaw_part + 0.5 * u2
    delta[2] = 0.25 * yaw_part - 0.5 * u3
    delta[3] = -0.25 * yaw_part - 0.5 * u2
    dmax, dmin = delta.max(), delta.min()
    span = fmax - fmin
    if dmax - dmin > span:
        scale = span / (dmax - dmin)
        for i in range(4):
            delta[i] *= scale
        dmax *= scale
        dmin *= scale
    base = _clamp(0.25 * u1, fmin - dmin, fmax - dmax)
    u1 = 4.0 * base
    for i in range(4):
        force_cmd[i] = _clamp(base + delta[i], fmin, fmax)
    cs[7] = u1
    info[0], info[1], info[2] = roll_d, pitch_d, yaw_d
    info[3], info[4], info[5], info[6], info[7] = u1, u2, u3, u4, torque
    info[8], info[9], info[10], info[11] = s_alt, s_r, s_p, s_y
    return torque


def initial_controller_state(prm: np.ndarray) -> np.ndarray:
    """Fresh controller memory: zero integrals, last U1 = hover thrust (m1 + m2) g."""
    cs = np.zeros(CTRL_STATE_SIZE)
    cs[7] = (prm[0] + prm[1]) * prm[10]
    return cs
