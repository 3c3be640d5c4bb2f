"""Firmware in the loop as a runtime capability (firmware_bridge.mcu_sim): a real plan's servo
schedule played on the firmware ELF in simavr, measured on the pins; the Python fallback; the
calibration inverted back to the arm; ``flatuav servo --simulate``; cached builds outside the tree."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from flatuav.cli import main
from flatuav.firmware_bridge import mcu_sim
from flatuav.firmware_bridge.mcu_playback import (
    McuPlayback,
    play_schedule_on_simulated_mcu,
    pulses_to_arm,
    python_servo_model,
)
from flatuav.firmware_bridge.mcu_sim import tools_available
from flatuav.firmware_bridge.servo import ServoSchedule, load_calibration, servo_schedule
from flatuav.planning.plan_io import save_plan
from flatuav.planning.planner import plan_file

pytestmark = pytest.mark.realtime  # on the wall clock: see tests/conftest.py

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def grasp():
    """The paper grasp's plan and a 3 s window of its schedule around the grip (gripper closes)."""
    result = plan_file(REPO / "examples" / "paper_grasp.toml")
    sched = servo_schedule(result.plan)
    k = int(round(result.grip_time_s * 50))
    a, b = k - 75, k + 75
    window = ServoSchedule(t_s=sched.t_s[a:b], pulses_us=sched.pulses_us[a:b], limited=sched.limited)
    return result, window


def _plan_angle_and_gripper(result, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    s = result.plan.samples
    angle = np.interp(t_s, s["t"], s["arm_angle"])
    hold = np.clip(np.searchsorted(s["t"], t_s + 1e-9, side="right") - 1, 0, len(s["t"]) - 1)
    return angle, (np.asarray(s["gripper"])[hold] >= 0.5).astype(float)


def test_tools_are_here_and_a_missing_tool_is_named(monkeypatch) -> None:
    assert tools_available() == (True, "")
    monkeypatch.setenv("PATH", "/nonexistent")
    ok, why = tools_available.__wrapped__()
    assert not ok and "avr-gcc not found" in why and "gcc-avr" in why


def test_real_plan_plays_on_the_simulated_mcu_to_2_us(grasp) -> None:
    result, sched = grasp
    assert len(np.unique(sched.pulses_us[:, 2])) > 1, "the window holds the gripper closing"
    seen = []
    pb = play_schedule_on_simulated_mcu(sched, progress=lambda done, total: seen.append((done, total)))
    print(f"{pb.driver}: max error {pb.max_error_us} us, period {pb.max_period_error_us:.3f} us, "
          f"{pb.sim_time_s:.2f} s simulated in {pb.wall_time_s:.1f} s")  # fmt: skip
    assert pb.driver == "firmware in simavr (ATmega328P ELF, firmware 1.0, protocol v1)"
    assert pb.simulated_firmware and pb.error is None
    assert pb.report is not None and pb.report.clean and pb.report.mcu.schedule_done
    assert pb.frames_measured == len(sched) and pb.pulses_us.shape == (len(sched), 3)
    assert np.all(np.abs(pb.pulses_us - sched.pulses_us) <= 2.0)
    assert pb.matches_schedule(2.0) and max(pb.max_error_us.values()) <= 2.0
    assert pb.max_period_error_us <= 2.0
    # frame times measured in simulated cycles: the 50 Hz grid of the plan
    assert np.all(np.abs(pb.t_s - sched.t_s) <= 2e-6)
    assert pb.sim_time_s >= len(sched) / 50 and seen and seen[-1] == (len(sched), len(sched))

    # the arm follows what the pins carried: the plan's alpha within the pulse quantisation
    cal = load_calibration(None)
    t, angle, closed = pulses_to_arm(pb, cal)
    plan_angle, plan_closed = _plan_angle_and_gripper(result, t)
    assert sched.limited["arm_tilt"] == 0
    quantum = (0.5 + pb.max_error_us["arm_tilt"]) / abs(cal.arm_tilt.us_per_rad)
    assert np.max(np.abs(angle - plan_angle)) <= quantum + 1e-9
    # gripper: as planned except for the frames its slew limit spreads the stroke over
    assert set(np.unique(closed)) == {0.0, 1.0}
    assert np.count_nonzero(closed != plan_closed) <= max(1, sched.limited["gripper"])


def test_python_servo_model_is_the_schedule(grasp) -> None:
    result, sched = grasp
    pb = python_servo_model(sched)
    assert isinstance(pb, McuPlayback) and pb.driver == "python servo model" and not pb.simulated_firmware
    assert np.array_equal(pb.pulses_us, sched.pulses_us.astype(float)) and np.array_equal(pb.t_s, sched.t_s)
    assert pb.matches_schedule(0.0) and pb.report is None and pb.firmware_version is None
    t, angle, closed = pulses_to_arm(pb)
    plan_angle, plan_closed = _plan_angle_and_gripper(result, t)
    cal = load_calibration(None)
    assert np.max(np.abs(angle - plan_angle)) <= 0.5 / abs(cal.arm_tilt.us_per_rad) + 1e-9
    assert np.count_nonzero(closed != plan_closed) <= max(1, sched.limited["gripper"])


def test_pulses_to_arm_follows_direction_and_holds_unmeasured_frames() -> None:
    from flatuav.config import load_toml
    from flatuav.firmware_bridge.servo import calibration_from_dict

    doc = load_toml(mcu_sim.PACKAGE_DIR / "data" / "servo_calibration.toml")
    doc["servos"]["arm_tilt"]["direction"] = -1
    cal = calibration_from_dict(doc)
    angles = np.array([0.3, -0.6, 0.9, 0.9])
    pulses = np.column_stack([cal.arm_tilt.pulse_us(angles), np.full(4, 1500.0), [1000, 2000, 1000, 2000]])
    pulses[3] = np.nan  # a frame not seen on the pins
    pb = McuPlayback(driver="test", t_s=np.arange(4) * 0.02, pulses_us=pulses, scheduled_us=pulses)
    _, got, closed = pulses_to_arm(pb, cal)
    assert np.allclose(got, [0.3, -0.6, 0.9, 0.9]) and list(closed) == [0.0, 1.0, 0.0, 0.0]


def test_timeout_kills_the_simulator_and_keeps_the_measured_frames(grasp) -> None:
    _, sched = grasp
    pb = play_schedule_on_simulated_mcu(sched, timeout_s=2.0)
    assert pb.error is not None and "killed after the 2 s timeout" in pb.error
    assert pb.wall_time_s < 10.0
    assert 0 < pb.frames_measured < len(sched)
    measured = np.all(np.isfinite(pb.pulses_us), axis=1)
    assert np.all(np.abs(pb.pulses_us[measured] - sched.pulses_us[measured]) <= 2.0)


def test_builds_are_cached_outside_the_tree_and_rebuilt_when_sources_change(tmp_path, monkeypatch) -> None:
    b = mcu_sim.build()
    assert not b.elf.resolve().is_relative_to(REPO) and not b.harness.resolve().is_relative_to(REPO)
    monkeypatch.setenv("FLATUAV_CACHE_DIR", str(tmp_path / "cache"))
    src = tmp_path / "harness-src"
    shutil.copytree(mcu_sim.HARNESS_DIR, src, ignore=shutil.ignore_patterns("build"))
    names = ("Makefile", "harness.c")
    out1, log1 = mcu_sim._cached_make(src, names, "harness", [])
    stamp = (out1 / "build.log").stat().st_mtime_ns
    out2, log2 = mcu_sim._cached_make(src, names, "harness", [])
    assert out2 == out1 and log2 == log1 and (out1 / "build.log").stat().st_mtime_ns == stamp
    assert (out1 / "fuav_harness").is_file() and out1.is_relative_to(tmp_path / "cache")
    with (src / "harness.c").open("a") as fh:
        fh.write("/* changed */\n")
    out3, _ = mcu_sim._cached_make(src, names, "harness", [])
    assert out3 != out1 and (out3 / "fuav_harness").is_file()
    tracked = subprocess.run(["git", "status", "--porcelain", "--ignored", "firmware_bridge/simavr_harness"],
                             cwd=REPO, capture_output=True, text=True).stdout  # fmt: skip
    assert "build" not in tracked


def test_servo_simulate_cli_prints_the_accuracy_table(tmp_path, capsys, grasp) -> None:
    result, _ = grasp
    s = result.plan.samples
    keep = (s["t"] >= result.grip_time_s - 0.5) & (s["t"] <= result.grip_time_s + 0.5)
    short = type(result.plan)(samples={k: np.asarray(v)[keep] for k, v in s.items()})
    short.samples["t"] = short.samples["t"] - short.samples["t"][0]
    plan_path = save_plan(short, tmp_path / "PLAN.json")
    code = main(["servo", str(plan_path), "--simulate"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "firmware in simavr (ATmega328P ELF" in out and "max |measured - scheduled|" in out
    for name in ("arm_tilt", "arm_yaw", "gripper"):
        row = next(line for line in out.splitlines() if line.strip("│ ").startswith(name))
        err_us = float(row.split("│")[3].split()[0])
        assert err_us <= 2.0, row
    assert "late (skipped)" in out and "MCU underruns (held)" in out


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["servo", "x.json", "--simulate", "--port", "/dev/ttyUSB0"], "leave out --port"),
        (["servo", "--simulate"], "needs a PLAN.json"),
        (["servo", "--simulate", "--set", "1500,1500,1000"], "need --port"),
        (["servo", "nothere.json", "--simulate"], "no such plan file"),
        (["servo", "--set", "1500,1500,1000"], "--port is required"),
    ],
)
def test_simulate_bad_input_is_one_line_exit_2(args, fragment, capsys) -> None:
    assert main(args) == 2
    err = capsys.readouterr().err
    assert fragment in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
