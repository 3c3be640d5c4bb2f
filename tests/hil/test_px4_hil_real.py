"""Real PX4 v1.14 SITL (none_iris) flying our plant through ``flatuav hil``: the paper grasp
offboard (as fast as PX4 answers, and the same flight at 1x real time), and PX4 killed mid-run.
Runs wherever ``FLATUAV_px4_build`` (default ``../shared/px4/px4_sitl_default``) exists; loopback
only, a free instance in 1..9, temp dirs. CI cost (load 5-7 on 2 cores): the full-speed grasp
~25 s, the 1x one ~65 s (62 s simulated: take-off 20 s after lockstep), the kill test ~30 s."""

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
#: of the 5 cm tolerance: measured 0.9-1.8 cm in six flights with the clock held, full speed and 1x
#: (PX4's estimate 0.3-0.65 cm; main's pilot before the hold 1.9 cm twice, once 0.15 cm; with the
#: plan at 4.5 cm the truth was 5.4 cm), bound 3 cm.
TRACKING_RMS_BOUND_M = 0.25
TIP_TRUTH_BOUND_M = 0.03
CLOSEST_APPROACH_BOUND_M = 0.10
#: Issue 20: the grasp flown as fast as PX4 answers is the flight flown at 1x real time. PX4's
#: own estimate of the path (what it tracked), in the plan's frame (each flight's EKF-origin shift,
#: ``plan_offset_ned_m``, taken off: a few cm, different in every run), was 0.31 cm RMS,
#: 0.49 cm at most apart over the plan (aligned on each flight's plan start; 0.26 / 0.43 cm with
#: the arm held). The plant's true path differs more, by PX4's height estimate's offset, which
#: changes from run to run at any one speed too: 1.1-1.9 cm between two full-speed runs, 0.9-3.1 cm
#: between full speed and 1x (noise and PX4's boot on the wall clock).
SAME_FLIGHT_BOUND_M = 0.02
SAME_TRUTH_BOUND_M = 0.045
PLAN_S = 7.7  # the paper grasp's plan (examples/paper_grasp.toml), s


def _fly_grasp(out: Path, px4_build: Path, speed: float):
    """The paper grasp flown offboard through MAVSDK with PX4_TUNING (the clock held for each
    setpoint: ``hold_clock``'s default), the arm swinging as the plan says (the demo drives it
    from the arm MCU's pins: the same motion to within the servo's 1 us steps), which moves PX4's
    result (docs/concepts/px4-tuning.md)."""
    from flatuav.demo_px4 import PX4_TUNING, autopilot_limits, fly_on_px4
    from flatuav.examples import example_path
    from flatuav.hil.vehicle.arm_driver import ArmTrajectory
    from flatuav.planning.planner import plan_file

    plan = plan_file(example_path("paper_grasp")).plan
    arm = ArmTrajectory(plan.samples["t"], plan.samples["arm_angle"], plan.samples["gripper"])
    flight = fly_on_px4(plan, px4_build, out, arm, params={**autopilot_limits(plan), **PX4_TUNING},
                        speed=speed)
    return plan, flight


@pytest.fixture(scope="module")
def grasp_full_speed(tmp_path_factory, px4_build):
    """The paper grasp flown offboard as fast as PX4 answers (``speed=0``), once for the module
    (the grasp test and the full-speed-vs-1x test share it)."""
    return _fly_grasp(tmp_path_factory.mktemp("full"), px4_build, 0.0)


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
def test_px4_flies_the_paper_grasp_offboard(grasp_full_speed):
    from flatuav.analysis.analyse import analyse
    from flatuav.analysis.report import load_flight
    from flatuav.logs import open_log

    plan, flight = grasp_full_speed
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


def _truth_on_plan_clock(flight) -> np.ndarray:
    """The plant's true position (NED m) every 4 ms from the plan's start to 2 s after its end."""
    from flatuav.logs import open_log

    truth = open_log(flight.mcap).frame("vehicle_local_position_groundtruth")
    t = np.asarray(truth.index, dtype=float)
    xyz = truth[["x", "y", "z"]].to_numpy(dtype=float)
    when = flight.plan_start_s + np.arange(0.0, PLAN_S + 2.0, 0.004)
    return np.column_stack([np.interp(when, t, xyz[:, k]) for k in range(3)])


def _estimate_on_plan_clock(flight) -> np.ndarray:
    """PX4's estimate of its position (vehicle_local_position, NED m), as :func:`_truth_on_plan_clock`,
    in the plan's frame: PX4's local frame is about its EKF origin, into which the pilot shifted
    the plan by ``plan_offset_ned_m``."""
    from pyulog import ULog

    data = ULog(str(flight.ulog), ["vehicle_local_position"]).get_dataset("vehicle_local_position").data
    t = data["timestamp"] * 1e-6
    when = flight.plan_start_s + np.arange(0.0, PLAN_S + 2.0, 0.004)
    local = np.column_stack([np.interp(when, t, data[k]) for k in ("x", "y", "z")])
    return local - np.asarray(flight.plan_offset_ned_m, dtype=float)


def _px4_rates(ulog: Path) -> dict[str, float]:
    """PX4's own IMU rates (vehicle_imu_status, Hz) and its estimator's updates per simulated s."""
    from pyulog import ULog

    log = ULog(str(ulog), ["vehicle_imu_status", "estimator_status"])
    imu = log.get_dataset("vehicle_imu_status").data
    stamps = log.get_dataset("estimator_status").data["timestamp"].astype(float)
    return {"accel_hz": float(np.median(imu["accel_rate_hz"])),
            "gyro_hz": float(np.median(imu["gyro_rate_hz"])),
            "ekf_per_s": (len(stamps) - 1) / ((stamps[-1] - stamps[0]) * 1e-6)}


@pytest.mark.timeout(600)
def test_full_speed_grasp_is_the_1x_flight(tmp_path, px4_build, grasp_full_speed):
    """Issue 20: faster is not a different flight. The grasp flown as fast as PX4 answers and at
    1x real time: the path PX4 tracked within 2 cm over the plan (the plant's true one within
    4.5 cm: PX4's height estimate's offset differs between any two runs), PX4 sampling its IMU at
    250 Hz and its EKF2 updating as often per simulated second in both, every moving setpoint read
    by PX4 on the step it was meant for (the bridge holds the clock for it)."""
    _plan, fast = grasp_full_speed
    _plan, real_time = _fly_grasp(tmp_path, px4_build, 1.0)
    assert fast.landed and real_time.landed
    tracked = np.linalg.norm(_estimate_on_plan_clock(fast) - _estimate_on_plan_clock(real_time),
                             axis=1)
    assert tracked.max() <= SAME_FLIGHT_BOUND_M
    truth = np.linalg.norm(_truth_on_plan_clock(fast) - _truth_on_plan_clock(real_time), axis=1)
    assert truth.max() <= SAME_TRUTH_BOUND_M
    rates = [_px4_rates(f.ulog) for f in (fast, real_time)]
    for r in rates:
        assert r["accel_hz"] == pytest.approx(250.0, abs=0.5)
        assert r["gyro_hz"] == pytest.approx(250.0, abs=0.5)
    assert rates[0]["ekf_per_s"] == pytest.approx(rates[1]["ekf_per_s"], rel=1e-3)
    for flight in (fast, real_time):
        late = flight.setpoint_lateness_s
        assert len(late) > 700  # the take-off ramp and the plan at 50 Hz
        assert np.all(late == 0.0), late[late != 0.0][:5]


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
