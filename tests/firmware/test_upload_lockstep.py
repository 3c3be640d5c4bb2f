"""Flights on the built-in vehicle's lockstep clock, driven by the uploader through MAVSDK: the same
flight to the last bit with six CPU-bound loops beside it, and ``flatuav upload`` driving ``flatuav sim
--lockstep`` as a user runs them (two processes)."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from export_plan_factory import grasp_plan  # noqa: E402

from flatuav.campaign.builtin_flight import fly_builtin  # noqa: E402
from flatuav.hil.vehicle.arm_driver import ArmTrajectory  # noqa: E402
from flatuav.logs import open_log  # noqa: E402
from flatuav.planning.plan_io import save_plan  # noqa: E402

pytestmark = [pytest.mark.realtime, pytest.mark.timeout(300)]  # the load test: see tests/conftest.py

TOPICS = ("vehicle_local_position", "vehicle_attitude", "vehicle_attitude_setpoint",
          "vehicle_angular_velocity", "trajectory_setpoint", "actuator_motors", "arm_state",
          "vehicle_status")


@contextmanager
def busy_loops(count: int = 6):
    """``count`` processes spinning ``while True: pass`` (normal priority) while the block runs."""
    loops = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(count)]
    try:
        time.sleep(0.5)
        yield
    finally:
        for loop in loops:
            loop.kill()
            loop.wait()


def _topics(path: Path) -> dict[str, np.ndarray]:
    log = open_log(path)
    out = {}
    for name in TOPICS:
        frame = log.frame(name)
        out[name] = np.column_stack([frame.index.to_numpy(float),
                                     frame.select_dtypes("number").to_numpy(float)])
    return out


def test_a_lockstep_flight_is_the_same_to_the_bit_on_a_busy_machine(tmp_path: Path) -> None:
    """Take-off, the offboard stream (sent ahead of the vehicle), the gripper command, the arm
    played from OFFBOARD entry, hold, landing: every logged value equal, idle and with six busy
    loops on the 2 cores, although the wall time differs several times over."""
    plan = grasp_plan()
    t = np.linspace(0.0, 8.0, 81)
    arm = ArmTrajectory(t, 0.6 * np.sin(t), (t > 4.0).astype(float))
    idle = fly_builtin(plan, tmp_path / "idle.mcap", arm_trajectory=arm)
    with busy_loops():
        busy = fly_builtin(plan, tmp_path / "busy.mcap", arm_trajectory=arm)
    for flight in (idle, busy):
        assert flight.ok, flight.outcome
        assert flight.report.clock == "lockstep"
        assert flight.report.jitter.time_base == "vehicle clock, lockstep"
        assert flight.report.jitter.max_late_ms == 0.0  # each setpoint handled at its own step
    a, b = _topics(idle.log), _topics(busy.log)
    for name in TOPICS:
        assert a[name].shape == b[name].shape and a[name].shape[0] > 500, name
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    assert idle.sim_s == busy.sim_s
    assert open_log(idle.log).frame("arm_state")["gripper"].max() == 1.0  # the arm trajectory played


def test_upload_drives_flatuav_sim_lockstep(tmp_path: Path) -> None:
    """``flatuav sim --lockstep --wait-for-client`` in one process, ``flatuav upload --fly`` in
    another: the upload drives the vehicle's clock (it says so), flies and lands; the sim's clock
    did not move before the upload took it."""
    from flatuav.hil.vehicle.testing import free_udp_port

    plan_path = save_plan(grasp_plan(), tmp_path / "PLAN.json")
    client_port = free_udp_port()
    log = tmp_path / "sim.mcap"
    sim = subprocess.Popen([sys.executable, "-m", "flatuav", "sim", "--lockstep", "--wait-for-client",
                            "--no-gcs", "--api-port", "0", "--api-remote", f"127.0.0.1:{client_port}",
                            "-o", str(log)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        line = sim.stderr.readline()
        assert re.search(r"API link on UDP \d+ .* speed lockstep", line), line
        upload = subprocess.run([sys.executable, "-m", "flatuav", "upload", str(plan_path), "--connect",
                                 f"udpin://127.0.0.1:{client_port}", "--mode", "offboard", "--fly"],
                                capture_output=True, text=True, timeout=240)  # fmt: skip
        assert upload.returncode == 0, upload.stderr[-2000:]
        out = " ".join(upload.stdout.split())
        assert "on the vehicle's clock (lockstep)" in out and "landed: yes" in out, out
        assert "(vehicle clock, lockstep)" in out and "max 0.000 ms" in out, out
    finally:
        sim.send_signal(signal.SIGINT)
        sim.communicate(timeout=60)
    status = open_log(log).frame("vehicle_status")
    armed = status.index[status["arming_state"].to_numpy() == 2]
    assert len(armed) > 100 and armed[0] < 1.0  # armed within its first simulated second
