"""Real PX4 v1.14 SITL (none_iris) flying our plant through ``flatuav hil``: the paper grasp
offboard, and PX4 killed mid-run. Runs wherever ``FLATUAV_px4_build`` (default
``../shared/px4/px4_sitl_default``) exists; loopback only, a free instance in 1..9, temp dirs."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.realtime  # on the wall clock: see tests/conftest.py

#: Bounds, with their margins over what was measured (docs/concepts/px4-tuning.md). Tracking RMS of
#: PX4's own estimate against the plan: issue 11 asks <= 0.5 m; measured 0.09-0.10 m with
#: PX4_TUNING (0.29 m untuned), bound 0.25 m. The grasp (issue 19): the plan passes the grip point
#: at 0.45 cm (its planning tolerance 5 mm); the gripper tip's closest approach to the object on
#: the plant's ground truth (flatuav hil's MCAP, the arm's logged angle) must leave at least 2 cm
#: of the 5 cm tolerance: measured 0.15 cm (centre 0.11 cm; PX4's estimate 0.88 / 0.93 cm; with
#: the plan at 4.5 cm the truth was 5.4 cm), bound 3 cm.
TRACKING_RMS_BOUND_M = 0.25
TIP_TRUTH_BOUND_M = 0.03
CLOSEST_APPROACH_BOUND_M = 0.10


def _children(pid: int) -> list[int]:
    """Child processes of ``pid``, of every one of its threads (PX4 is started from the bridge's
    thread, with PR_SET_PDEATHSIG tied to it, so it is that thread's child, not the main one's)."""
    out = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out += [int(c) for c in (task / "children").read_text().split()]
        except OSError:
            pass
    return out


@pytest.mark.timeout(420)
def test_px4_flies_the_paper_grasp_offboard(tmp_path, px4_build):
    from flatuav.analysis.analyse import analyse
    from flatuav.analysis.report import load_flight
    from flatuav.demo_px4 import PX4_TUNING, autopilot_limits, fly_on_px4
    from flatuav.examples import example_path
    from flatuav.hil.vehicle.arm_driver import ArmTrajectory
    from flatuav.logs import open_log
    from flatuav.planning.planner import plan_file

    plan = plan_file(example_path("paper_grasp")).plan
    # the arm swings as the plan says (the demo drives it from the arm MCU's pins: the same
    # motion to within the servo's 1 us steps), which moves PX4's result (docs/concepts/px4-tuning.md)
    arm = ArmTrajectory(plan.samples["t"], plan.samples["arm_angle"], plan.samples["gripper"])
    flight = fly_on_px4(plan, px4_build, tmp_path, arm,
                        params={**autopilot_limits(plan), **PX4_TUNING})
    assert flight.landed and flight.ulog is not None and flight.ulog.stat().st_size > 0
    assert flight.settle_error_m < 0.1  # on the plan's first point before its clock started

    # PX4's own ULog against the plan, the grasp on the plant's truth: as `flatuav report
    # px4_offboard.ulg --truth flight_px4.mcap` (and the demo) does it.
    an = analyse(load_flight(flight.ulog, truth=flight.mcap), plan, flight.plan_start_s)
    assert an.tracking is not None and an.tracking.time_aligned.samples > 300
    assert an.tracking.time_aligned.rms_m <= TRACKING_RMS_BOUND_M
    g = an.grasp
    assert g.verdict.source == "ground truth" and "flight_px4.mcap" in g.verdict.source_detail
    assert "arm angle logged" in g.arm_source  # the plant's arm, as it swung
    assert g.verdict.passed and g.verdict.tip_closest_approach_m <= TIP_TRUTH_BOUND_M
    assert g.verdict.margin_m >= 0.02  # issue 19: at least 2 cm to spare
    estimate = g.measure("estimate")
    assert estimate.tip.distance_m <= CLOSEST_APPROACH_BOUND_M  # PX4's own view agrees roughly

    # The plant's ground truth: it flew the manoeuvre (down towards the grip point, and the arm
    # swung as the arm MCU schedule says) and passed the grip point within the bound.
    log = open_log(flight.mcap)
    truth = log.frame("vehicle_local_position_groundtruth")
    t = np.asarray(truth.index, dtype=float)
    xyz = truth[["x", "y", "z"]].to_numpy(dtype=float)
    during = (t >= flight.plan_start_s) & (t <= flight.plan_end_s)
    grip = np.asarray(plan.task.grip_point_ned_m, dtype=float)
    assert np.linalg.norm(xyz[during] - grip, axis=1).min() <= CLOSEST_APPROACH_BOUND_M
    assert xyz[during, 0].max() > 12.0  # flew past the grip point (x = 7 m) towards the end
    assert truth["z"].iloc[-1] > -0.05  # landed


@pytest.mark.timeout(240)
def test_px4_killed_mid_hil_one_line_error_and_readable_mcap(tmp_path, px4_build):
    from flatuav.demo_px4 import free_px4_instance
    from flatuav.logs import open_log

    instance = free_px4_instance()
    mcap = tmp_path / "killed.mcap"
    cli = subprocess.Popen(
        [sys.executable, "-m", "flatuav", "hil", "--px4", str(px4_build), "--instance",
         str(instance), "--speed", "0", "-o", str(mcap)],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "COLUMNS": "200"})
    px4_pid = None
    try:
        deadline = time.monotonic() + 120
        while px4_pid is None and time.monotonic() < deadline:
            px4_pid = next(iter(_children(cli.pid)), None)
            time.sleep(0.2)
        assert px4_pid is not None, "flatuav hil did not start PX4"
        time.sleep(25.0)  # PX4 connects, lockstep runs (EKF2 initialising on our sensors)
        assert cli.poll() is None, cli.stderr.read()
        os.kill(px4_pid, signal.SIGKILL)
        _, err = cli.communicate(timeout=60)
    finally:
        if cli.poll() is None:
            cli.kill()
            cli.wait()
    assert cli.returncode == 3  # VehicleError: the simulator link failed
    errors = [line for line in err.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, err
    assert errors[0].startswith("error: PX4 exited with code -9 at t=")  # SIGKILL, and when
    shutil.rmtree(Path(errors[0].split("its output: ")[1].rstrip(")")).parent, ignore_errors=True)
    truth = open_log(mcap).frame("vehicle_local_position_groundtruth")
    t_end = float(errors[0].split("t=")[1].split()[0])
    assert len(truth) > 1000  # the flight so far: > 4 s of 250 Hz lockstep steps
    assert float(truth.index[-1]) == pytest.approx(t_end, abs=0.5)
