"""The bridge's per-step fast path gives what the reference maths give: the compiled truth kernel
against the plant's own state, the sensor values against single numpy draws, the packed HIL frames
against pymavlink's (random inputs; no stored results)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from flatuav.frames import GRAVITY_M_S2, quaternion_to_rotation
from flatuav.geodesy import PX4_SITL_HOME
from flatuav.hil.bridge.sensors import SensorConfig, SensorModel
from flatuav.hil.bridge.step_kernel import TRUTH, TRUTH_SIZE, ground_and_truth
from flatuav.hil.conditions import FlightConditions
from flatuav.hil.plant import Plant, pseudo_acceleration, specific_force_frd, state_to_vehicle_state
from flatuav.hil.vehicle.fast_pack import packer

SEEDS = range(6)


def _random_plant(rng: np.random.Generator, airborne: bool) -> Plant:
    cond = FlightConditions(com_offset_frd_m=(0.004, -0.002, 0.01), mass_scale=1.1) \
        if rng.random() < 0.5 else None
    plant = Plant(conditions=cond)
    x = plant.x
    x[0:3] = rng.uniform(-0.6, 0.6, 3) * (1.0 if airborne else 0.2)
    x[2] = rng.uniform(-math.pi, math.pi)
    x[3:6] = rng.uniform(-20.0, 20.0, 3)
    x[5] = -abs(x[5]) - 0.1 if airborne else abs(x[5])  # below the ground: contact
    x[6] = rng.uniform(-0.5, 1.2)
    x[7:14] = rng.normal(0.0, 1.0, 7)
    x[14:18] = rng.uniform(300.0, 800.0, 4)
    plant.force_cmd = rng.uniform(0.5, 8.0, 4)
    plant.arm_torque = float(rng.uniform(-0.2, 0.2))
    plant.aero = rng.normal(0.0, 0.3, 7)
    return plant


def _reference_ground(x: np.ndarray, resting_xy: np.ndarray | None) -> bool:
    """The bridge's flat ground as it was written in Python (HilBridge._ground_contact)."""
    if x[5] >= 0.0:
        if resting_xy is not None:
            x[3:5] = resting_xy
        x[5] = 0.0
        x[0] = x[1] = 0.0
        x[7:13] = 0.0
        x[13] = 0.0 if abs(x[13]) < 1e-3 else x[13]
        return True
    return False


@pytest.mark.parametrize("airborne", [True, False])
@pytest.mark.parametrize("seed", SEEDS)
def test_the_kernels_truth_is_the_plants_state(seed: int, airborne: bool) -> None:
    rng = np.random.default_rng(seed)
    plant = _random_plant(rng, airborne)
    mag_ned = rng.normal(0.0, 0.5, 3)
    resting = rng.uniform(-5.0, 5.0, 2)
    hold = bool(rng.random() < 0.5)
    x_ref = plant.x.copy()
    on_ground_ref = _reference_ground(x_ref, resting if hold else None)
    out = np.empty(TRUTH_SIZE)
    on_ground = ground_and_truth(plant.x, plant.force_cmd, plant.arm_torque, plant.external_force,
                                 plant.prm, resting, hold, mag_ned, out)
    assert on_ground == on_ground_ref == (not airborne)
    assert np.array_equal(plant.x, x_ref)
    ext = plant.external_force
    pdot = pseudo_acceleration(x_ref, plant.force_cmd, plant.arm_torque, plant.prm, ext)
    state = state_to_vehicle_state(0.0, x_ref, pdot, plant.prm)
    rot = quaternion_to_rotation(state.quaternion_wxyz)
    force = rot.T @ np.array([0.0, 0.0, -GRAVITY_M_S2]) if on_ground else \
        specific_force_frd(x_ref, plant.force_cmd, plant.arm_torque, plant.prm, ext)
    exact = {"position_ned_m": state.position_ned_m, "quaternion_wxyz": state.quaternion_wxyz,
             "angular_velocity_frd_rad_s": state.angular_velocity_frd_rad_s,
             "specific_force_frd_m_s2": force, "magnetic_field_frd_gauss": rot.T @ mag_ned,
             "on_ground": np.array([float(on_ground)]), "heading_rad": state.euler_rad[2:3]}
    for name, expected in exact.items():  # bit for bit (signed zeros included)
        assert out[TRUTH[name]].tobytes() == np.asarray(expected, float).tobytes(), name
    # R @ v: numpy's BLAS sums the 3 products in its own order; the kernel left to right
    for name, expected in (("velocity_ned_m_s", state.velocity_ned_m_s),
                           ("acceleration_ned_m_s2", state.acceleration_ned_m_s2)):
        np.testing.assert_allclose(out[TRUTH[name]], expected, rtol=4e-16,
                                   atol=4e-16 * float(np.abs(expected).max()), err_msg=name)


def _reference_sensor_stream(config: SensorConfig, conditions: FlightConditions, truths: list,
                             gps_every: int) -> list[tuple]:
    """HIL_SENSOR / HIL_GPS fields with one numpy draw per group, as the bridge drew them before
    the noise came in blocks (``rng.normal(0, sigma, 3)`` per vector, one for the baro)."""
    rng = np.random.default_rng(config.seed if conditions.seed == 0 else [config.seed, conditions.seed])
    sa = config.accel_noise_m_s2 * conditions.imu_noise_scale
    sg = config.gyro_noise_rad_s * conditions.imu_noise_scale
    gps_sigma = math.hypot(config.gps_noise_m, conditions.gps_noise_m)
    out = []
    for k, (force, rates, mag, down, position) in enumerate(truths):
        acc = np.asarray(force) + config.accel_bias_m_s2 + rng.normal(0.0, sa, 3)
        gyro = np.asarray(rates) + config.gyro_bias_rad_s + rng.normal(0.0, sg, 3)
        mag_b = np.asarray(mag) + rng.normal(0.0, config.mag_noise_gauss, 3)
        alt = PX4_SITL_HOME.alt_m - down
        pressure = 1013.25 * (1.0 - 2.25577e-5 * alt) ** 5.25588 + rng.normal(0.0, config.baro_noise_hpa)
        out.append((*acc.tolist(), *gyro.tolist(), *mag_b.tolist(), float(pressure)))
        if k % gps_every == 0:
            noisy = (np.asarray(position) + rng.normal(0.0, gps_sigma, 3)).tolist()
            lat, lon = PX4_SITL_HOME.to_lat_lon(noisy[0], noisy[1])
            out.append((round(lat * 1e7), round(lon * 1e7), round((PX4_SITL_HOME.alt_m - noisy[2]) * 1000)))
    return out


@pytest.mark.parametrize("seed", SEEDS)
def test_block_drawn_noise_is_the_stream_of_single_draws(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    config = SensorConfig(seed=seed, accel_bias_m_s2=tuple(rng.normal(0, 0.1, 3).tolist()),
                          gyro_bias_rad_s=tuple(rng.normal(0, 0.01, 3).tolist()), gps_rate_hz=50.0)
    conditions = FlightConditions(imu_noise_scale=float(rng.uniform(0.5, 3.0)), gps_noise_m=0.7,
                                  seed=seed % 3)
    model = SensorModel(config, PX4_SITL_HOME, conditions)
    steps = 2600  # past two blocks of noise
    truths = [(tuple(rng.normal(0, 5, 3).tolist()), tuple(rng.normal(0, 1, 3).tolist()),
               tuple(rng.normal(0, 0.4, 3).tolist()), float(rng.uniform(-50, 0)),
               tuple(rng.normal(0, 30, 3).tolist())) for _ in range(steps)]
    expected = _reference_sensor_stream(config, conditions, truths, gps_every=5)
    got = []
    for k, (force, rates, mag, down, position) in enumerate(truths):
        t = k * 0.004
        values = model.hil_sensor_values(t, down, rates, force, mag)
        got.append(values[1:11])
        if model.gps_due(t):  # 50 Hz: every 5th step
            got.append(model.hil_gps_values(t, position, (1.0, 2.0, 0.5))[2:5])
    assert len(got) == len(expected)
    assert got == expected  # the same numbers, bit for bit


def _random_fields(rng: np.random.Generator, msg_id: int) -> tuple:
    f = lambda n=1: rng.normal(0.0, 10.0 ** rng.uniform(-4, 4), n).tolist()  # noqa: E731
    if msg_id == M.MAVLINK_MSG_ID_HIL_SENSOR:
        return (int(rng.integers(0, 2**63)), *f(13), int(rng.integers(0, 2**32)), int(rng.integers(0, 2)))
    if msg_id == M.MAVLINK_MSG_ID_HIL_GPS:
        return (int(rng.integers(0, 2**63)), 3, *rng.integers(-2**31, 2**31, 3).tolist(),
                *rng.integers(0, 2**16, 3).tolist(), *rng.integers(-2**15, 2**15, 3).tolist(),
                int(rng.integers(0, 2**16)), 12, 0, int(rng.integers(0, 2**16)))
    return (int(rng.integers(0, 2**63)), f(4), *f(3), *rng.integers(-2**31, 2**31, 3).tolist(),
            *rng.integers(-2**15, 2**15, 3).tolist(), *rng.integers(0, 2**16, 2).tolist(),
            *rng.integers(-2**15, 2**15, 3).tolist())


@pytest.mark.parametrize("msg_id", [M.MAVLINK_MSG_ID_HIL_SENSOR, M.MAVLINK_MSG_ID_HIL_GPS,
                                    M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION])
@pytest.mark.parametrize("seed", SEEDS)
def test_hil_frames_are_pymavlinks_for_random_fields(msg_id: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    encode = {M.MAVLINK_MSG_ID_HIL_SENSOR: "hil_sensor_encode", M.MAVLINK_MSG_ID_HIL_GPS: "hil_gps_encode",
              M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: "hil_state_quaternion_encode"}[msg_id]
    mav = M.MAVLink(None, srcSystem=1, srcComponent=51)
    for _ in range(50):
        mav.seq = int(rng.integers(0, 256))
        fields = _random_fields(rng, msg_id)
        if rng.random() < 0.2:  # trailing zeros: the payload truncates
            fields = (*fields[:-3], *(0 if isinstance(v, int) else 0.0 for v in fields[-3:]))
        assert packer(msg_id).pack(mav, fields) == getattr(mav, encode)(*fields).pack(mav)
