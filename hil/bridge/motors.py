"""Motor model of the bridge: normalised command -> rotor thrust.
Command u in [0, 1] (HIL_ACTUATOR_CONTROLS); thrust N.
"""

from __future__ import annotations

import numpy as np


def command_to_thrust(controls: np.ndarray, max_thrust_n: float) -> np.ndarray:
    """Thrusts (N) of motors from commands in [0, 1] (NaN or negative -> 0, > 1 -> 1).

    Notes
    -----
    A PX4 motor command u in [0, 1] (HIL_ACTUATOR_CONTROLS) gives the thrust ``T = T_max u^2``
    (thrust proportional to rotor speed squared, rotor speed proportional to the command, as
    Gazebo's ``gazebo_motor_model`` for the iris), with ``T_max`` the vehicle's maximum rotor force
    (``VehicleParams.max_rotor_force_n``). The first-order lag is the plant's own rotor-speed lag
    (``motor_time_constant_s``), applied after the thrusts are mapped onto its rotors.
    """
    u = np.asarray(controls, dtype=float)
    if u.ndim == 1 and u.size <= 16:  # one step's commands (the bridge's 4 ms step): floats
        clipped = [min(c, 1.0) if c > 0.0 else 0.0 for c in u.tolist()]  # NaN > 0 is False: 0
        return np.array([max_thrust_n * c * c for c in clipped], dtype=float)
    u = np.minimum(np.where(u > 0.0, u, 0.0), 1.0)  # NaN > 0 is False: NaN -> 0 (as nan_to_num)
    return max_thrust_n * u * u


def thrust_to_command(thrusts_n: np.ndarray, max_thrust_n: float) -> np.ndarray:
    """Inverse of :func:`command_to_thrust` (used by the PX4 stand-in)."""
    t = np.clip(np.asarray(thrusts_n, dtype=float), 0.0, max_thrust_n)
    return np.sqrt(t / max_thrust_n)
