"""Whole-run closed-loop simulation compiled with numba (batch runs: paper-sim, tests, benchmark)."""

from __future__ import annotations

import numpy as np
from numba import njit

from . import fast_cache  # noqa: F401  (drops stale numba caches before compiling)
from .controllers.core import INFO_SIZE, control_update
from .fast_dynamics import rk4_step


@njit(cache=True)
def run_closed_loop(kind: int, setpoints: np.ndarray, disturbance: np.ndarray, state0: np.ndarray,
                    cs0: np.ndarray, gains: np.ndarray, prm: np.ndarray, physics_dt: float,
                    steps_per_control: int, prm_plant: np.ndarray):
    """Simulate ``setpoints.shape[0]`` control periods.

    Parameters
    ----------
    kind : int
        ``KIND_SMPID`` or ``KIND_PID``.
    setpoints : (n, SETPOINT_SIZE) array
        One setpoint per control period (layout ``hil.controllers.core.SP_*``).
    disturbance : (n, 7) array
        External generalized force per control period (see :func:`flatuav.hil.fast_dynamics.derivative`).
    state0, cs0 : arrays
        Initial plant state (18) and controller memory (copied, not modified).
    prm, prm_plant : arrays
        Model parameters the controller assumes and those the plant integrates (pass the same
        array twice for a matched model; different ones to test robustness to model errors).

    Returns
    -------
    states : (n + 1, 18) plant state at each control instant (first = ``state0``)
    force_cmd : (n, 4) rotor force commands N; torque : (n,) arm torque N m
    info : (n, INFO_SIZE) controller diagnostics; cs : final controller memory

    Notes
    -----
    The controller (:func:`flatuav.hil.controllers.core.control_update`) runs every ``steps_per_control``
    physics steps (50 Hz with the default 1 kHz RK4 plant); its outputs are held in between
    (zero-order hold), as on a real flight controller.
    """
    n = setpoints.shape[0]
    states = np.empty((n + 1, state0.shape[0]))
    force_log = np.empty((n, 4))
    torque_log = np.empty(n)
    info_log = np.empty((n, INFO_SIZE))
    x = state0.copy()
    cs = cs0.copy()
    states[0] = x
    force = np.empty(4)
    info = np.empty(INFO_SIZE)
    ctrl_dt = physics_dt * steps_per_control
    for k in range(n):
        torque = control_update(kind, setpoints[k], x, gains, prm, ctrl_dt, cs, force, info)
        ext = disturbance[k]
        for _ in range(steps_per_control):
            rk4_step(x, force, torque, ext, physics_dt, prm_plant, x)
        states[k + 1] = x
        force_log[k] = force
        torque_log[k] = torque
        info_log[k] = info
    return states, force_log, torque_log, info_log, cs


@njit(cache=True)
def advance(kind: int, setpoint: np.ndarray, ext: np.ndarray, x: np.ndarray, cs: np.ndarray,
            gains: np.ndarray, prm: np.ndarray, physics_dt: float, steps_per_control: int,
            step_counter: int, n_steps: int, hold: np.ndarray, info: np.ndarray,
            prm_plant: np.ndarray) -> int:
    """Advance ``n_steps`` physics steps from physics step number ``step_counter``.

    The controller runs whenever the counter is a multiple of ``steps_per_control``; ``hold``
    (5: F1..F4 N, T N m) keeps its outputs between runs. ``x``, ``cs``, ``hold`` and ``info`` are
    updated in place; returns the new step counter. ``prm`` is what the controller assumes,
    ``prm_plant`` what the plant integrates (the same array for a matched model).
    """
    ctrl_dt = physics_dt * steps_per_control
    force = np.empty(4)
    for _ in range(n_steps):
        if step_counter % steps_per_control == 0:
            hold[4] = control_update(kind, setpoint, x, gains, prm, ctrl_dt, cs, force, info)
            for i in range(4):
                hold[i] = force[i]
        rk4_step(x, hold[0:4], hold[4], ext, physics_dt, prm_plant, x)
        step_counter += 1
    return step_counter
