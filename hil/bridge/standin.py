"""A PX4 stand-in built from our own autopilot: the PX4 side of the simulator_mavlink protocol.
Run ``python -m flatuav.hil.bridge.standin --port 4560 --duration 10``. Frames: local NED, body FRD.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import socket
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from flatuav.frames import quaternion_to_euler
from flatuav.geodesy import Home
from flatuav.planning.vehicle import load_vehicle

from ..controllers.core import (
    INFO_SIZE,
    KIND_SMPID,
    SETPOINT_SIZE,
    SP_POS,
    SP_YAW,
    control_update,
    initial_controller_state,
)
from ..controllers.gains import load_gains
from ..model import ModelParams, rotation_body_to_ned
from . import geometry, motors
from .sensors import ACCEL_BITS, BARO_BITS, GYRO_BITS, MAG_BITS

M = mavlink2


@dataclass
class StandInReport:
    sensors: int = 0
    gps: int = 0
    states: int = 0
    actuator_sent: int = 0
    time_errors: int = 0
    incomplete_groups: int = 0
    groups_seen: list[str] = field(default_factory=list)
    first_time_us: int = 0
    last_time_us: int = 0
    max_dt_us: int = 0
    min_dt_us: int = 0
    rest_accel_z: float = float("nan")
    final_position_ned_m: list[float] = field(default_factory=list)
    cwd: str = ""
    env_autostart: str = ""
    argv: list[str] = field(default_factory=list)


class Px4StandIn:
    """Connects to a bridge and flies a position setpoint with our SM-PID.

    Parameters
    ----------
    target_ned_m:
        Position setpoint, local NED around the first ground-truth fix (m).
    arm_at_s:
        Simulated time at which it "arms" (mode flag 128).

    Notes
    -----
    PX4 SITL cannot be built on every machine, so the bridge is tested against this: a TCP client
    that behaves as PX4's ``SimulatorMavlink`` does (connect to 4560 + instance, HEARTBEAT,
    ``SET_MESSAGE_INTERVAL(HIL_STATE_QUATERNION, 5000 us)``, then one HIL_ACTUATOR_CONTROLS per
    HIL_SENSOR, starting about 0.1 s into simulated time, ``mode`` 1 | 128 when armed, ``flags`` 1).
    Its "estimator" is the ground truth of HIL_STATE_QUATERNION (projected around its first fix, as
    PX4 does for ``*_groundtruth``); its controller is the paper's SM-PID
    (:func:`flatuav.hil.controllers.core.control_update`, 50 Hz) whose "+"-layout rotor forces are turned
    into the none_iris motor commands PX4 would send (:mod:`flatuav.hil.bridge.geometry`).

    Run ``python -m flatuav.hil.bridge.standin --port 4560 --duration 10``. It also checks the simulator:
    every HIL_SENSOR must advance ``time_usec``, carry complete ``fields_updated`` groups, and the
    counts of each message are reported (JSON with ``--report FILE``).
    """

    def __init__(self, host: str, port: int, target_ned_m=(0.0, 0.0, -2.0), arm_at_s: float = 0.5,
                 vehicle=None) -> None:
        self.addr = (host, port)
        self.target = np.asarray(target_ned_m, dtype=float)
        self.arm_at_s = arm_at_s
        self.vehicle = load_vehicle(vehicle)
        self.mp = ModelParams.from_vehicle(self.vehicle)
        self.prm = self.mp.as_array()
        self.gains = load_gains(None).as_array()
        self.cs = initial_controller_state(self.prm)
        self.info = np.zeros(INFO_SIZE)
        self.mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
        self.mav.robust_parsing = True
        self.report = StandInReport()
        self.state = np.zeros(18)
        self.ref: Home | None = None
        self.controls = np.zeros(16)
        self._next_ctrl_us = 0
        self.sock: socket.socket | None = None

    def connect(self, timeout_s: float = 10.0) -> None:
        """Connect as PX4 does: retry until the simulator accepts (SimulatorMavlink::run)."""
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                self.sock = socket.create_connection(self.addr, timeout=1.0)
                self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self.sock.settimeout(5.0)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)
        self._send(self.mav.heartbeat_encode(M.MAV_TYPE_GENERIC, M.MAV_AUTOPILOT_PX4, 0, 0, 0, 3))
        self._send(self.mav.command_long_encode(0, 0, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 5e3,
                                                0, 0, 0, 0, 0))

    def _send(self, msg) -> None:
        assert self.sock is not None
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.sock.sendall(buf)

    def run(self, duration_s: float, exit_after_s: float | None = None) -> StandInReport:
        """Serve until the simulator's clock passes ``duration_s`` (or ``exit_after_s``: quit
        abruptly then, as a crashing PX4 would)."""
        assert self.sock is not None
        rep = self.report
        last_us = None
        while True:
            try:
                data = self.sock.recv(65536)
            except (TimeoutError, OSError):
                break
            if not data:
                break
            for msg in self.mav.parse_buffer(data) or []:
                kind = msg.get_type()
                if kind == "HIL_STATE_QUATERNION":
                    rep.states += 1
                    self._estimate(msg)
                elif kind == "HIL_GPS":
                    rep.gps += 1
                elif kind == "HIL_SENSOR" and msg.id == 0:
                    t_us = int(msg.time_usec)
                    rep.sensors += 1
                    if last_us is not None:
                        dt = t_us - last_us
                        if dt <= 0:
                            rep.time_errors += 1
                        rep.max_dt_us = max(rep.max_dt_us, dt)
                        rep.min_dt_us = dt if rep.min_dt_us == 0 else min(rep.min_dt_us, dt)
                    else:
                        rep.first_time_us = t_us
                    last_us = rep.last_time_us = t_us
                    self._check_groups(msg)
                    if not self._armed(t_us) and not math.isfinite(rep.rest_accel_z) and \
                            t_us > 50_000:
                        rep.rest_accel_z = float(msg.zacc)
                    if exit_after_s is not None and t_us * 1e-6 >= exit_after_s:
                        self.sock.close()
                        return rep
                    if t_us >= 100_000:  # PX4's outputs start ~0.1 s after boot
                        self._control(t_us)
                        self._send(self.mav.hil_actuator_controls_encode(
                            t_us, [float(c) for c in self.controls],
                            1 | (M.MAV_MODE_FLAG_SAFETY_ARMED if self._armed(t_us) else 0), 1))
                        rep.actuator_sent += 1
                    if t_us * 1e-6 >= duration_s:
                        self.sock.close()
                        rep.final_position_ned_m = [float(v) for v in self.state[3:6]]
                        return rep
        rep.final_position_ned_m = [float(v) for v in self.state[3:6]]
        return rep

    def _armed(self, t_us: int) -> bool:
        return self.ref is not None and t_us * 1e-6 >= self.arm_at_s

    def _check_groups(self, msg) -> None:
        bits = int(msg.fields_updated)
        for name, group in (("accel", ACCEL_BITS), ("gyro", GYRO_BITS), ("mag", MAG_BITS),
                            ("baro", BARO_BITS)):
            part = bits & group
            if part and part != group:
                self.report.incomplete_groups += 1
            if part == group and name not in self.report.groups_seen:
                self.report.groups_seen.append(name)

    def _estimate(self, msg) -> None:
        lat, lon, alt = msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3
        if self.ref is None:
            self.ref = Home(lat, lon, alt)
        north, east = self.ref.to_ned(lat, lon)
        roll, pitch, yaw = quaternion_to_euler(np.asarray(msg.attitude_quaternion)).tolist()
        s = self.state
        s[0:3] = (roll, pitch, yaw)
        s[3:6] = (north, east, self.ref.alt_m - alt)
        s[7:10] = (msg.rollspeed, msg.pitchspeed, msg.yawspeed)
        rot = rotation_body_to_ned(roll, pitch, yaw)
        s[10:13] = rot.T @ (np.array([msg.vx, msg.vy, msg.vz], dtype=float) / 100.0)

    def _control(self, t_us: int) -> None:
        if not self._armed(t_us):
            self.controls[:] = 0.0
            return
        if t_us < self._next_ctrl_us:
            return
        self._next_ctrl_us = t_us + 20_000  # 50 Hz, the paper's control period
        sp = np.zeros(SETPOINT_SIZE)
        sp[SP_POS:SP_POS + 3] = self.target
        sp[SP_YAW] = 0.0
        forces = np.empty(4)
        control_update(KIND_SMPID, sp, self.state, self.gains, self.prm, 0.02, self.cs,
                       forces, self.info)
        wrench = geometry.plant_wrench(forces, self.mp)
        thrusts = geometry.iris_thrusts_for_wrench(wrench)
        self.controls[:4] = motors.thrust_to_command(thrusts, self.vehicle.max_rotor_force_n)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int,
                        default=int(os.environ.get("FLATUAV_HIL_PORT", "4560")))
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--exit-after", type=float, default=None)
    parser.add_argument("--altitude", type=float, default=2.0)
    parser.add_argument("--report", type=Path, default=None)
    args, _unknown = parser.parse_known_args(argv)  # PX4's own -i/-d flags are accepted
    # The bridge stops PX4 with SIGINT right after closing the socket; the stand-in finishes on
    # the closed socket anyway, so it ignores SIGINT to get its report out.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    standin = Px4StandIn(args.host, args.port, (0.0, 0.0, -args.altitude))
    standin.connect()
    report = standin.run(args.duration, args.exit_after)
    report.cwd = os.getcwd()
    report.env_autostart = os.environ.get("PX4_SYS_AUTOSTART", "")
    report.argv = list(sys.argv[1:] if argv is None else argv)
    text = json.dumps(asdict(report), indent=1)
    if args.report is not None:
        args.report.write_text(text)
    print(text)
    return 0 if args.exit_after is None else 3


if __name__ == "__main__":
    sys.exit(main())
