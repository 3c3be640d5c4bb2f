"""FlightConditions in the PX4 HIL bridge: sensor errors in HIL_SENSOR / HIL_GPS (noise scale,
delays, GPS noise), and the plant the bridge flies (true mass, the arm's delayed schedule, the
payload at the gripper's close). Frames: NED about the home, body FRD; units as PX4 reads them."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from flatuav.geodesy import Home
from flatuav.hil.bridge import BridgeConfig, HilBridge
from flatuav.hil.bridge.sensors import SensorConfig, SensorModel
from flatuav.hil.conditions import FlightConditions
from flatuav.hil.vehicle.arm_driver import ArmTrajectory

HOME = Home(47.397742, 8.545594, 488.0)
LEVEL = np.array([1.0, 0.0, 0.0, 0.0])
M_PER_DEG_LAT = 111_195.0  # spherical Earth, near enough for 1 m


def _imu(model: SensorModel, mav, t_s: float, accel: np.ndarray, gyro: np.ndarray):
    return model.hil_sensor(mav, t_s, np.zeros(3), LEVEL, gyro, accel)


def test_imu_noise_scale_multiplies_the_accelerometer_and_gyro_noise():
    mav = M.MAVLink(None)
    model = SensorModel(SensorConfig(), HOME, FlightConditions(imu_noise_scale=3.0, seed=4))
    truth = np.array([0.0, 0.0, -9.81])
    msgs = [_imu(model, mav, k * 0.004, truth, np.zeros(3)) for k in range(4000)]
    acc = np.array([[m.xacc, m.yacc, m.zacc] for m in msgs]) - truth
    gyro = np.array([[m.xgyro, m.ygyro, m.zgyro] for m in msgs])
    assert acc.std(axis=0) == pytest.approx(3 * 0.02, rel=0.05)  # the bridge's 0.02 m/s^2, x3
    assert gyro.std(axis=0) == pytest.approx(3 * 0.002, rel=0.05)


def test_imu_delay_reports_the_truth_of_that_long_ago_under_the_current_time():
    mav = M.MAVLink(None)
    quiet = SensorConfig(accel_noise_m_s2=0.0, gyro_noise_rad_s=0.0, mag_noise_gauss=0.0, baro_noise_hpa=0.0)
    model = SensorModel(quiet, HOME, FlightConditions(imu_delay_s=0.02))  # 5 steps at 250 Hz
    out = [_imu(model, mav, k * 0.004, np.array([0.1 * k, 0.0, -9.81]), np.array([0.0, 0.01 * k, 0.0]))
           for k in range(20)]
    assert [m.time_usec for m in out[:3]] == [0, 4000, 8000]
    assert [round(m.xacc, 6) for m in out[5:10]] == pytest.approx([0.1 * k for k in range(0, 5)])
    assert out[12].ygyro == pytest.approx(0.01 * 7)
    assert out[2].xacc == 0.0  # before the flight is that old: its first sample


def test_gps_delay_and_noise():
    mav = M.MAVLink(None)
    model = SensorModel(SensorConfig(), HOME, FlightConditions(gps_delay_s=0.2, gps_noise_m=0.0))
    fixes = {}
    for k in range(200):  # flying north at 5 m/s
        t = k * 0.004
        position, velocity = np.array([5.0 * t, 0.0, -10.0]), np.array([5.0, 0.0, 0.0])
        model.observe(position, velocity)
        if model.gps_due(t):
            fixes[t] = model.hil_gps(mav, t, position, velocity)
    late = fixes[max(fixes)]  # t = 0.7 s: the fix is where the vehicle was at 0.5 s
    north = (late.lat * 1e-7 - HOME.lat_deg) * M_PER_DEG_LAT
    assert north == pytest.approx(5.0 * (max(fixes) - 0.2), abs=0.02)
    assert late.time_usec == round(max(fixes) * 1e6)

    noisy = SensorModel(SensorConfig(), HOME, FlightConditions(gps_noise_m=1.5, seed=2))
    errors = []
    for k in range(600):
        fix = noisy.hil_gps(mav, k * 0.1, np.zeros(3), np.zeros(3))
        errors.append(((fix.lat * 1e-7 - HOME.lat_deg) * M_PER_DEG_LAT, (fix.alt * 1e-3 - HOME.alt_m)))
    assert np.std(errors, axis=0) == pytest.approx(1.5, rel=0.1)
    assert (fix.eph, fix.epv) == (round(100 * math.hypot(0.3, 1.5)), round(100 * math.hypot(0.4, 1.5)))


def test_nominal_sensors_are_unchanged():
    mav_a, mav_b = M.MAVLink(None), M.MAVLink(None)
    plain = SensorModel(SensorConfig(seed=3), HOME)
    nominal = SensorModel(SensorConfig(seed=3), HOME, FlightConditions())
    for k in range(50):
        a = _imu(plain, mav_a, k * 0.004, np.array([0.0, 0.0, -9.8]), np.zeros(3)).pack(mav_a)
        b = _imu(nominal, mav_b, k * 0.004, np.array([0.0, 0.0, -9.8]), np.zeros(3)).pack(mav_b)
        assert a == b


def test_the_bridge_flies_the_true_vehicle_with_the_arms_delayed_schedule():
    """No PX4 here: the bridge's plant is stepped as PX4's motor outputs would drive it."""
    cond = FlightConditions(mass_scale=1.1, payload_mass_kg=0.04, servo_latency_s=0.08,
                            imu_noise_scale=2.0)
    bridge = HilBridge(BridgeConfig(port=0, conditions=cond))
    try:
        assert bridge.plant.model.m1 == pytest.approx(1.1 * 1.5)
        assert bridge.sensors.accel_noise_m_s2 == pytest.approx(0.04)
        bridge.plant.reset((0.0, 0.0, -5.0))
        bridge.armed = True
        bridge.controls[:4] = 0.66  # motors on (PX4's normalised outputs)
        bridge.follow_arm(ArmTrajectory(np.array([0.0, 1.0, 1.2, 3.0]), np.array([0.0, 0.0, 0.4, 0.4]),
                                        np.array([0.0, 0.0, 1.0, 1.0])))
        t0 = bridge.t_s
        for _ in range(400):  # 1.6 s of 4 ms steps
            bridge._step_plant()
            bridge.t_s += bridge.dt_s
        # the gripper closes at 1.2 s on the schedule; the servos follow 0.08 s later
        assert bridge.plant.physics.gripped_at_s - t0 == pytest.approx(1.28, abs=0.0041)
        assert bridge.plant.model.total_mass == pytest.approx(1.1 * 1.5 + 0.2 + 0.04)
    finally:
        bridge.close()


def test_the_built_in_vehicle_flies_the_true_vehicle_of_its_config():
    from flatuav.hil.vehicle import BuiltinVehicle, VehicleConfig

    config = VehicleConfig(api_local_port=0, gcs_local_port=None, api_remote=("127.0.0.1", 9),
                           conditions=FlightConditions(mass_scale=1.2, payload_mass_kg=0.05))
    with BuiltinVehicle(config) as vehicle:
        assert vehicle.plant.plant_model.m1 == pytest.approx(1.2 * 1.5)
        assert vehicle.plant.model.m1 == pytest.approx(1.5)  # what its controller assumes
        vehicle.tick()  # on the ground: held, nothing taken
        assert not vehicle.plant.physics.holding


def test_the_wind_does_not_slide_a_vehicle_resting_on_the_ground():
    bridge = HilBridge(BridgeConfig(port=0, conditions=FlightConditions(wind_mean_m_s=8.0)))
    try:
        bridge._ground_contact()  # as the bridge's loop starts
        for _ in range(2500):  # 10 s disarmed on the ground in an 8 m/s wind
            bridge._step_plant()
            bridge.t_s += bridge.dt_s
        assert np.abs(bridge.plant.x[3:6]).max() == 0.0
    finally:
        bridge.close()
