"""The position loop's disturbance observer (hil.controllers.core, gains ``pos_dob_bw`` /
``pos_dob_max``): what it estimates, what it cancels, its bound, and that it is off by default."""

from __future__ import annotations

import numpy as np
import pytest

from flatuav.hil.closed_loop import ClosedLoop, Setpoint
from flatuav.hil.conditions import FlightConditions
from flatuav.hil.controllers.core import CS_DOB_EST, CTRL_STATE_SIZE
from flatuav.hil.controllers.gains import load_gains
from flatuav.hil.model import rotation_body_to_ned

HOVER_NED_M = (0.0, 0.0, -5.0)
PERIOD_S = 0.02  # the controller's period: one sample of the response per control update
SETTLE_S = 5.0   # "converged within": the observer's error must be small from here on
TOLERANCE_M = 0.02


def hover_in_wind(wind_m_s: float, from_deg: float, duration_s: float, **gains):
    """Hover at HOVER_NED_M while a steady wind starts at t = 0 (a crosswind step).

    Returns the horizontal position error (m) after each control period, the loop, and the drag
    acceleration the plant applied in the last period (NED north/east, m/s^2)."""
    loop = ClosedLoop(gains=load_gains().with_changes(**gains),
                      conditions=FlightConditions(wind_mean_m_s=wind_m_s, wind_from_deg=from_deg))
    loop.reset(HOVER_NED_M)
    setpoint = Setpoint(position_ned_m=HOVER_NED_M)
    error = np.empty(int(round(duration_s / PERIOD_S)))
    for k in range(error.size):
        state = loop.step(setpoint, PERIOD_S)
        error[k] = np.hypot(state.position_ned_m[0] - HOVER_NED_M[0],
                            state.position_ned_m[1] - HOVER_NED_M[1])
    # the drag's body force (loop._aero[3:6]) in NED, over the plant's true mass
    rot = rotation_body_to_ned(*loop.x[0:3])
    drag_ned = rot @ loop._aero[3:6] / loop.plant_model.total_mass
    return error, loop, drag_ned[0:2]


@pytest.mark.parametrize("bandwidth_rad_s", [5.0, 10.0])
@pytest.mark.parametrize(("wind_m_s", "from_deg"), [(2.0, 0.0), (3.0, 90.0), (3.0, 225.0)])
def test_the_observer_cancels_a_steady_crosswind_step(wind_m_s, from_deg, bandwidth_rad_s):
    with_dob, loop, drag = hover_in_wind(wind_m_s, from_deg, 15.0, pos_dob_bw=bandwidth_rad_s)
    without, plain, _ = hover_in_wind(wind_m_s, from_deg, 15.0)
    settled = int(SETTLE_S / PERIOD_S)
    # with the observer: the wind's drag is estimated and cancelled, the error small from 5 s on
    assert with_dob[settled:].max() < TOLERANCE_M
    estimate = loop.cs[CS_DOB_EST:CS_DOB_EST + 2]
    assert np.linalg.norm(estimate - drag) < 0.05 * np.linalg.norm(drag)
    # the estimate points downwind: the wind blows from `from_deg`, its drag toward from_deg + 180
    downwind = np.radians(from_deg + 180.0)
    assert np.dot(estimate, [np.cos(downwind), np.sin(downwind)]) > 0.95 * np.linalg.norm(estimate)
    # without it the default position loop does not get there within the same time: its
    # integrator's authority (ki * integral_limit, per axis) is under the drag, so the rest
    # stays an error, kp e = drag - authority on each axis
    authority = plain.gains.pos_ki * plain.gains.pos_i_max
    assert np.abs(drag).max() > authority
    assert without[settled:].min() > TOLERANCE_M
    steady = np.linalg.norm(np.maximum(np.abs(drag) - authority, 0.0)) / plain.gains.pos_kp
    assert without[-1] == pytest.approx(steady, rel=0.15)


@pytest.mark.parametrize("limit_m_s2", [0.1, 0.3])
def test_the_estimate_is_bounded(limit_m_s2):
    bounded, loop, drag = hover_in_wind(3.0, 90.0, 8.0, pos_dob_bw=10.0, pos_dob_max=limit_m_s2)
    free, _, _ = hover_in_wind(3.0, 90.0, 8.0, pos_dob_bw=10.0)
    assert np.linalg.norm(drag) > limit_m_s2
    assert np.linalg.norm(loop.cs[CS_DOB_EST:CS_DOB_EST + 2]) == pytest.approx(limit_m_s2, rel=1e-9)
    assert bounded[-1] > free[-1] + 0.01  # the part of the drag it may not cancel stays an error


def test_off_by_default_and_off_means_the_papers_eq_20():
    gains = load_gains()
    assert gains.pos_dob_bw == 0.0
    sp = Setpoint(position_ned_m=(2.0, 1.0, -5.0), arm_angle_rad=0.8)
    off = ClosedLoop(gains=gains.with_changes(pos_dob_max=0.5))  # a bound alone changes nothing
    ref = ClosedLoop(gains=gains)
    for loop in (off, ref):
        loop.reset(HOVER_NED_M)
        loop.step(sp, 4.0)
    assert np.array_equal(off.x, ref.x)
    assert ref.cs.shape == (CTRL_STATE_SIZE,) and not ref.cs[8:].any()  # observer memory untouched


def test_in_calm_air_the_observer_barely_moves_a_hover_and_a_step():
    sp = Setpoint(position_ned_m=(2.0, 1.0, -5.0), arm_angle_rad=0.8)
    runs = []
    for bandwidth in (0.0, 10.0):
        loop = ClosedLoop(gains=load_gains().with_changes(pos_dob_bw=bandwidth))
        loop.reset(HOVER_NED_M)
        hover = loop.step(Setpoint(position_ned_m=HOVER_NED_M), 2.0)
        assert np.linalg.norm(loop.cs[CS_DOB_EST:CS_DOB_EST + 2]) < 1e-6  # nothing to estimate
        assert np.allclose(hover.position_ned_m, HOVER_NED_M, atol=1e-6)
        track = [loop.step(sp, PERIOD_S).position_ned_m[0:2] for _ in range(300)]
        runs.append(np.array(track))
    # the arm's reaction and the attitude transients are what it sees in calm air: the 2.2 m step
    # with a 0.8 rad arm move flies within 2 cm of the paper's controller
    assert np.abs(runs[0] - runs[1]).max() < 0.02
    assert np.linalg.norm(runs[1][-1] - runs[1][0]) > 2.0  # it did fly the step


def test_a_gains_file_switches_it_on_for_the_built_in_vehicle(tmp_path):
    from importlib import resources

    from flatuav.hil.vehicle.config import VehicleConfig
    from flatuav.hil.vehicle.core import BuiltinVehicle

    shipped = resources.files("flatuav.hil.data").joinpath("default_gains.toml").read_text()
    on = tmp_path / "gains.toml"
    on.write_text(shipped.replace("observer_bandwidth_rad_s = 0.0", "observer_bandwidth_rad_s = 8.0")
                  .replace("observer_limit_m_s2 = 4.0", "observer_limit_m_s2 = 2.5"))
    vehicle = BuiltinVehicle(VehicleConfig(api_local_port=0, gcs_local_port=None,
                                           api_remote=("127.0.0.1", 9), gains=on))
    try:
        assert (vehicle.plant.gains.pos_dob_bw, vehicle.plant.gains.pos_dob_max) == (8.0, 2.5)
        assert vehicle.plant.gain_vec[34:36].tolist() == [8.0, 2.5]
    finally:
        vehicle.stop()
