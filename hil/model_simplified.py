"""The paper's simplified model, eqs. 5-7 (small roll/pitch and rates), as we read it.
Frame: the paper's own (z up, alpha about the paper's y = our -y), wrapped to NED / body FRD by
:func:`simplified_accelerations_ned`.
"""

from __future__ import annotations

import math

import numpy as np

from .model import ModelParams


def paper_frame_accelerations(phi: float, theta: float, alpha: float, alpha_rate: float,
                              u1: float, tau_roll: float, tau_pitch: float, tau_yaw: float,
                              arm_torque: float, mp: ModelParams) -> np.ndarray:
    """Eq. 6 in the paper's frame: (phi'', theta'', psi'', x'', y'', z'', alpha'').

    Notes
    -----
    Written in the paper's own frame (z up, alpha about the paper's y = our -y; see hil/MODEL.md)
    and wrapped to our conventions by :func:`simplified_accelerations_ned`. Our reading of the
    printed typos (each checked against the full model near hover, tests/hil/test_hil_model.py):

    - phi'': ``[L {2 I_z m + m1 m2 R^2} U2 + m1 m2 R^2 (-L U2 C_2a + L U4 S_2a)] / A5`` (the printed
      first term lacks U2 and the m1 m2 R^2 part, compare psi'');
    - psi'': ``[L {2 I_x m + m1 m2 R^2} U4 + m1 m2 R^2 (L U4 C_2a + L U2 S_2a)] / A5`` ("L R_4" read
      as "L U_4", and L U2 for U2 so that every term is a torque);
    - A5 = ``2 I_x I_z m + 2 m1 m2 R^2 (I_z C_a^2 + I_x S_a^2)`` (printed I_x I_y; I_x I_z is the
      determinant of the roll-yaw inertia about the centre of mass and matches the y'' numerator).

    "L U4" is the paper's yaw torque; with our U4 already a torque (K in metres) we substitute
    ``tau_yaw`` for every ``L U4``. The x'' and y'' rows use g where the full model has U1 / m (near
    hover they are equal) and are in the yaw-aligned frame; we rotate them by psi.
    """
    m1, m2, r, g = mp.m1, mp.m2, mp.Ra, mp.g
    ix, iy, iz, jy = mp.Ix, mp.Iy, mp.Iz, mp.Jy
    m = m1 + m2
    ca, sa = math.cos(alpha), math.sin(alpha)
    c2a, s2a = math.cos(2 * alpha), math.sin(2 * alpha)
    ct, st, cf, sf = math.cos(theta), math.sin(theta), math.cos(phi), math.sin(phi)
    mmr2 = m1 * m2 * r * r
    b = alpha_rate
    a1 = (-4 * g * m * (jy * m + mmr2) * ct * cf
          - m2 * r * (4 * b * b * jy * m + 4 * b * b * mmr2) * ca)  # fmt: skip
    a2 = 2 * (2 * jy * m + m2 * r * r * (2 * m1 + m2)) - 2 * m2 * m2 * r * r * c2a
    a3 = 4 * m2 * m * r * sa
    a4 = 4 * m * (jy * m + mmr2)
    a5 = 2 * ix * iz * m + 2 * mmr2 * (iz * ca * ca + ix * sa * sa)
    phidd = ((2 * iz * m + mmr2) * tau_roll + mmr2 * (-tau_roll * c2a + tau_yaw * s2a)) / a5
    thetadd = (-arm_torque + tau_pitch) / iy
    psidd = ((2 * ix * m + mmr2) * tau_yaw + mmr2 * (tau_yaw * c2a + tau_roll * s2a)) / a5
    xdd = (4 * m2 * m * r * arm_torque * ca
           - 2 * m2 * r * (2 * b * b * jy * m + 2 * b * b * mmr2 + 2 * m2 * r * u1 * ca) * sa
           + a4 * g * st) / a4  # fmt: skip
    ydd = (-2 * iz * m2 * r * tau_roll * ca + 2 * ix * m2 * r * tau_yaw * sa
           - g * (2 * ix * iz * m + (ix + iz) * mmr2) * ct * sf
           + g * (ix - iz) * mmr2 * c2a * ct * sf) / a5  # fmt: skip
    zdd = (a1 + a2 * u1 - a3 * arm_torque) / a4
    alphadd = (((iy + jy) * m + mmr2) * arm_torque - (jy * m + mmr2) * tau_pitch
               - iy * m2 * r * u1 * sa) / (iy * jy * m + iy * mmr2)  # fmt: skip
    return np.array([phidd, thetadd, psidd, xdd, ydd, zdd, alphadd])


def simplified_accelerations_ned(state: np.ndarray, u_inputs: np.ndarray, arm_torque: float,
                                 mp: ModelParams) -> np.ndarray:
    """Eq. 6 in our conventions: (phi'', theta'', psi'', x'', y'', z'' NED, alpha'').

    ``state`` is the 18-state of :mod:`flatuav.hil.model`; ``u_inputs`` (U1..U4) of eq. 4.
    """
    phi, theta, psi, alpha, b = state[0], state[1], state[2], state[6], state[13]
    u1, u2, u3, u4 = u_inputs
    acc = paper_frame_accelerations(phi, -theta, -alpha, -b, u1, mp.L * u2, -mp.L * u3, -u4, -arm_torque, mp)
    xdd_h, ydd_h = acc[3], -acc[4]  # yaw-aligned frame, our y = -paper y
    cp, sp = math.cos(psi), math.sin(psi)
    return np.array([
        acc[0], -acc[1], -acc[2],
        cp * xdd_h - sp * ydd_h, sp * xdd_h + cp * ydd_h, -acc[5],
        -acc[6],
    ])  # fmt: skip


def simplified_state_derivative(state: np.ndarray, rotor_force_cmd_n: np.ndarray, arm_torque: float,
                                mp: ModelParams) -> np.ndarray:
    """d(state)/dt of the 18-state under eqs. 5-7 instead of the full eq. 1.

    Eq. 5 takes body rates equal to Euler rates, so ``(p, q, r)' = (phi'', theta'', psi'')``;
    the body velocity follows ``v' = R^T x''_NED - w x v``. Rotors as in the full model.
    """
    from .model import mixer, rotation_body_to_ned, rotor_speed_command

    torque = float(np.clip(arm_torque, -mp.arm_max_torque, mp.arm_max_torque))
    omega = state[14:18]
    acc = simplified_accelerations_ned(state, mixer(mp.kF * omega**2, mp), torque, mp)
    rot = rotation_body_to_ned(state[0], state[1], state[2])
    w, v = state[7:10], state[10:13]
    out = np.zeros_like(state)
    out[0:3] = w  # eq. 5
    out[3:6] = rot @ v
    out[6] = state[13]
    out[7:10] = acc[0:3]
    out[10:13] = rot.T @ acc[3:6] - np.cross(w, v)
    out[13] = acc[6]
    if mp.tau_motor > 0.0:
        out[14:18] = (rotor_speed_command(rotor_force_cmd_n, mp) - omega) / mp.tau_motor
    return out
