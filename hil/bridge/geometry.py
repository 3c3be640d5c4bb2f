"""PX4's rotor geometry for the none_iris airframe, and how its thrusts reach our "+" plant.
Frame: body FRD.
"""

from __future__ import annotations

import numpy as np

from .. import model as ref

#: (px, py, km) of PX4 rotors 0..3 (Motor1..4) for none_iris.
IRIS_ROTORS = np.array([
    [0.1515, 0.245, 0.05],
    [-0.1515, -0.1875, 0.05],
    [0.1515, -0.245, -0.05],
    [-0.1515, 0.1875, -0.05],
])

#: Rows: total thrust U1 (N, along -z), roll, pitch, yaw torque (N m) per unit rotor thrust.
IRIS_EFFECTIVENESS = np.vstack([
    np.ones(4), -IRIS_ROTORS[:, 1], IRIS_ROTORS[:, 0], IRIS_ROTORS[:, 2],
])


def iris_wrench(thrusts_n: np.ndarray) -> np.ndarray:
    """(U1 N, tau_x, tau_y, tau_z N m) in body FRD from iris rotor thrusts T1..T4 (N).

    Notes
    -----
    PX4 airframe ``ROMFS/px4fmu_common/init.d-posix/airframes/10016_none_iris``: rotors at
    ``CA_ROTORn_PX/PY`` = (0.1515, 0.245), (-0.1515, -0.1875), (0.1515, -0.245), (-0.1515, 0.1875) m
    (body FRD), moment ratios ``CA_ROTORn_KM`` = 0.05, 0.05, -0.05, -0.05 (KM > 0: CCW). PX4's control
    allocation (``src/modules/control_allocator/ActuatorEffectiveness/ActuatorEffectivenessRotors.cpp``)
    models rotor i as thrust ``T_i * axis`` with ``axis = (0, 0, -1)`` and moment
    ``T_i * (position x axis) - T_i * KM * axis`` = ``T_i * (-py, px, KM)``. HIL_ACTUATOR_CONTROLS
    controls[0..3] are ``PWM_MAIN_FUNC1..4`` = Motor1..4 in [0, 1] (``pwm_out_sim/PWMSim.cpp`` maps
    1000..2000 us to 0..1 for non-reversible motors).
    """
    return IRIS_EFFECTIVENESS @ np.asarray(thrusts_n, dtype=float)


def iris_thrusts_for_wrench(wrench: np.ndarray) -> np.ndarray:
    """Inverse of :func:`iris_wrench` (the 4x4 matrix is invertible for none_iris)."""
    return np.linalg.solve(IRIS_EFFECTIVENESS, np.asarray(wrench, dtype=float))


def plant_forces_for_wrench(wrench: np.ndarray, mp: ref.ModelParams, f_min: float,
                            f_max: float) -> np.ndarray:
    """F1..F4 of the plant's "+" rotors (eq. 4) giving ``wrench``, clipped to [f_min, f_max].

    Notes
    -----
    Our plant has the paper's "+" rotor set (eq. 4). The bridge computes the body wrench (total thrust,
    roll/pitch/yaw torque) the iris rotors would produce and realises it exactly with the plant's rotor
    forces through the inverse of eq. 4 (clipped at the plant's rotor limits). Frame: body FRD.
    """
    u1, tx, ty, tz = np.asarray(wrench, dtype=float).tolist()
    forces = ref.inverse_mixer(u1, tx / mp.L, ty / mp.L, tz, mp)
    return np.minimum(np.maximum(forces, f_min), f_max)  # np.clip's values, a third of its time


def plant_wrench(forces_n: np.ndarray, mp: ref.ModelParams) -> np.ndarray:
    """(U1, tau_x, tau_y, tau_z) of the plant's rotor forces (eq. 4: torques L U2, L U3, U4)."""
    u1, u2, u3, u4 = ref.mixer(np.asarray(forces_n, dtype=float), mp)
    return np.array([u1, mp.L * u2, mp.L * u3, u4])
