"""Units, frames and encodings of the bridge's HIL messages, and the none_iris geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from flatuav.frames import euler_to_quaternion
from flatuav.geodesy import Home
from flatuav.hil.bridge import geometry, motors
from flatuav.hil.bridge.sensors import (
    ACCEL_BITS,
    BARO_BITS,
    GYRO_BITS,
    MAG_BITS,
    SensorConfig,
    SensorModel,
    isa_pressure_hpa,
)
from flatuav.hil.model import ModelParams
from flatuav.planning.vehicle import load_vehicle

HOME = Home(47.397742, 8.545594, 488.0)


def quiet(**kw) -> SensorModel:
    cfg = SensorConfig(accel_noise_m_s2=0.0, gyro_noise_rad_s=0.0, mag_noise_gauss=0.0,
                       baro_noise_hpa=0.0, **kw)
    return SensorModel(cfg, HOME)


def test_hil_sensor_units_and_fields():
    mav = M.MAVLink(None)
    model = quiet(accel_bias_m_s2=(0.1, 0.0, 0.0), gyro_bias_rad_s=(0.0, 0.01, 0.0))
    q = euler_to_quaternion(0.0, 0.0, math.pi / 2)  # facing east
    msg = model.hil_sensor(mav, 1.5, np.array([0.0, 0.0, -100.0]), q, np.array([0.1, 0, 0]),
                           np.array([0.0, 0.0, -9.81]))
    assert msg.time_usec == 1_500_000
    assert (msg.xacc, msg.zacc) == pytest.approx((0.1, -9.81))  # m/s^2 FRD incl. bias
    assert (msg.xgyro, msg.ygyro) == pytest.approx((0.1, 0.01))
    assert msg.fields_updated == ACCEL_BITS | GYRO_BITS | MAG_BITS | BARO_BITS == 0x1BFF
    assert msg.abs_pressure == pytest.approx(isa_pressure_hpa(588.0), rel=1e-6)
    assert 940 < msg.abs_pressure < 950  # hPa at 588 m AMSL
    assert msg.pressure_alt == pytest.approx(588.0)
    mag_ned = np.array(model.cfg.mag_ned_gauss)
    # facing east: body x = east, body y = south
    assert (msg.xmag, msg.ymag, msg.zmag) == pytest.approx((mag_ned[1], -mag_ned[0], mag_ned[2]),
                                                           abs=1e-6)
    nxt = model.hil_sensor(mav, 1.504, np.zeros(3), q, np.zeros(3), np.zeros(3))
    assert nxt.fields_updated == ACCEL_BITS | GYRO_BITS  # mag/baro at 50 Hz only


def test_hil_gps_and_state_encodings():
    mav = M.MAVLink(None)
    model = quiet()
    pos, vel = np.array([111.195, 0.0, -10.0]), np.array([3.0, 4.0, -0.5])
    assert model.gps_due(0.0) and not model.gps_due(0.05) and model.gps_due(0.1)  # 10 Hz
    gps = model.hil_gps(mav, 2.0, pos, vel)
    assert gps.lat == pytest.approx(round((HOME.lat_deg + 0.001) * 1e7), abs=2)
    assert gps.alt == 498_000 and gps.fix_type == 3  # mm AMSL
    assert (gps.vn, gps.ve, gps.vd, gps.vel) == (300, 400, -50, 500)  # cm/s
    assert gps.cog == round(math.degrees(math.atan2(4, 3)) * 100)  # cdeg
    assert gps.eph == 30 and gps.epv == 40  # cm
    state = model.hil_state_quaternion(mav, 2.0, pos, vel, np.array([1.0, 0, 0, 0]),
                                       np.zeros(3), np.array([0.0, 0.0, -9.80665]))
    assert (state.vx, state.vy, state.vz) == (300, 400, -50)
    assert state.zacc == -1000  # mG


def test_iris_geometry_and_round_trips():
    mp = ModelParams.from_vehicle(load_vehicle())
    equal = geometry.iris_wrench(np.full(4, 3.0))
    assert equal == pytest.approx([12.0, 0.0, 0.0, 0.0])
    front_right = geometry.iris_wrench(np.array([1.0, 0, 0, 0]))  # rotor 0: (0.1515, 0.245), CCW
    assert front_right == pytest.approx([1.0, -0.245, 0.1515, 0.05])
    wrench = np.array([16.0, 0.2, -0.1, 0.05])
    forces = geometry.plant_forces_for_wrench(wrench, mp, 0.0, 20.0)
    assert geometry.plant_wrench(forces, mp) == pytest.approx(wrench)
    thrusts = geometry.iris_thrusts_for_wrench(wrench)
    assert geometry.iris_wrench(thrusts) == pytest.approx(wrench)
    cmd = motors.thrust_to_command(thrusts, 9.5)
    assert motors.command_to_thrust(cmd, 9.5) == pytest.approx(thrusts)
    assert motors.command_to_thrust(np.array([np.nan, -1, 0.5, 2]), 8.0) == pytest.approx(
        [0.0, 0.0, 2.0, 8.0])
