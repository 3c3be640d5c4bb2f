"""`flatuav demo`, end to end, as a user runs it: the installed wheel (conftest's ``install``) from an
empty folder, plan -> servo -> MAVSDK mission and offboard flights on the built-in vehicle -> MCAP
-> reports, figures, Rerun recording, summary; then again into the same folder with six CPU-bound
loops beside it (it must work without cleaning up, and give the same numbers and verdicts)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

#: building the wheel and two whole demos run in the first test's setup
pytestmark = [pytest.mark.timeout(2400), pytest.mark.realtime]  # realtime: see tests/conftest.py

OUTPUTS = (
    "plan.json", "servo.csv", "flight_mission.mcap", "flight_offboard.mcap", "report.html",
    "report_mission.html", "flight.rrd", "summary.json",
)  # fmt: skip
FIGURES = ("fig16_attitude", "fig17_displacement", "fig18_speed", "fig19_trajectory")


BUSY_LOOPS = 6  # ``python3 -c "while True: pass"`` beside the second run (2 cores: 4 per core)


def _cpu_s(pid: int) -> float:
    """CPU seconds (user + system) process ``pid`` has used (/proc/PID/stat fields 14 and 15)."""
    import os

    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@pytest.fixture(scope="module")
def demo_runs(install) -> tuple[Path, list[subprocess.CompletedProcess]]:
    """Two demos into the same folder: the first on an otherwise idle machine, the second with
    :data:`BUSY_LOOPS` CPU-bound loops beside it; the first run's summary.json is kept beside the
    folder as ``summary_idle.json``."""
    import shutil

    work = install["work"] / "demo_twice"
    work.mkdir()
    runs = []
    for run in range(2):
        loops = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
                 for _ in range(BUSY_LOOPS if run == 1 else 0)]
        try:
            runs.append(
                subprocess.run(
                    [str(install["venv"] / "bin" / "flatuav"), "demo", "--out", "demo-out"],
                    cwd=work, env=install["env"], capture_output=True, text=True, timeout=900,
                )  # fmt: skip
            )
        finally:
            loops_cpu_s = sum(_cpu_s(loop.pid) for loop in loops)
            for loop in loops:
                loop.kill()
                loop.wait()
        (work / f"busy_loops_cpu_s_{run}").write_text(f"{loops_cpu_s:.3f}")
        if run == 0 and (work / "demo-out" / "summary.json").exists():
            shutil.copyfile(work / "demo-out" / "summary.json", work / "summary_idle.json")
    return work / "demo-out", runs


def test_demo_succeeds_twice_in_the_same_folder(demo_runs) -> None:
    _, runs = demo_runs
    for run in runs:
        assert run.returncode == 0, run.stderr[-3000:]
        assert "Traceback" not in run.stderr


def test_six_busy_loops_change_neither_the_numbers_nor_the_verdicts(demo_runs) -> None:
    """Both flights run on the vehicle's lockstep clock, which the uploader drives: the CPU-bound
    loops slow the demo down several times over, and change nothing it reports. The tracking RMS is
    allowed 1 cm; it differs by well under a micrometre, and only because the arm MCU's pins (simavr,
    fed over a pseudo-terminal on the wall clock) measure the pulses a few µs apart from run to run:
    the same arm input gives the same flight to the bit (tests/firmware/test_upload_lockstep.py)."""
    out, runs = demo_runs
    idle = json.loads((out.parent / "summary_idle.json").read_text())
    busy = json.loads((out / "summary.json").read_text())
    # the loops really competed with it: together they took at least half a core for the run's
    # length (1.7 cores on 2 otherwise idle ones; 0.7 at a load average of 24), whatever else the
    # machine was doing (which can make the "idle" run the slower one)
    loops_cpu_s = float((out.parent / "busy_loops_cpu_s_1").read_text())
    assert loops_cpu_s > 0.5 * busy["wall_time_s"], (loops_cpu_s, busy["wall_time_s"])
    a, b = idle["headline"], busy["headline"]
    assert abs(a["tracking_rms_m"] - b["tracking_rms_m"]) < 0.01
    assert a["max_attitude_deviation_deg"] == pytest.approx(b["max_attitude_deviation_deg"], abs=0.05)
    assert [(r["what"], r["value"], r["verdict"]) for r in a["rows"]] == \
        [(r["what"], r["value"], r["verdict"]) for r in b["rows"]]  # what the user reads, verdicts too
    assert a["grasp"] == b["grasp"]
    for mode in ("offboard", "mission"):
        verdicts = [[(v["name"], v["passed"]) for v in doc["reports"][mode]["summary"]["verdicts"]]
                    for doc in (idle, busy)]
        assert verdicts[0] == verdicts[1] and verdicts[0], mode
        assert idle["flights"][mode]["sim_s"] == busy["flights"][mode]["sim_s"]  # same length, to the step
        assert busy["flights"][mode]["clock"] == "lockstep"


def test_demo_writes_every_output(demo_runs) -> None:
    out, _ = demo_runs
    for name in OUTPUTS:
        assert (out / name).stat().st_size > 0, name
    for fig in FIGURES:
        assert (out / f"flight_offboard_{fig}.png").stat().st_size > 10_000, fig
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") >= 4
    assert "http://" not in html.replace("http://www.w3.org", "")


def test_summary_has_the_three_numbers_and_they_are_measured(demo_runs) -> None:
    out, runs = demo_runs
    summary = json.loads((out / "summary.json").read_text())
    head = summary["headline"]
    # Both flights are on the vehicle's lockstep clock: the numbers repeat to ~1e-7 m (the only
    # noise is the arm MCU's pins in simavr, a few µs of pulse). Measured: tracking RMS 0.1655 m,
    # max attitude deviation 26.80°, the plan's smallest margin 0.0160 (jerk). The bounds leave
    # room for numerics (other numpy/numba builds), not for another flight: the position loop's kp
    # 1.6 -> 1.4 gives 0.1638 m and 26.59°; wall-clock pacing gave 0.146 m, and 5.4 m under load.
    assert head["tracking_rms_m"] == pytest.approx(0.1655, abs=0.001)
    assert head["max_attitude_deviation_deg"] == pytest.approx(26.80, abs=0.15)
    assert head["smallest_margin"]["constraint"] == "jerk"
    assert head["smallest_margin"]["margin"] == pytest.approx(0.016, abs=0.003)
    flights = summary["flights"]
    assert flights["mission"]["readback_matches"] and flights["mission"]["landed"]
    assert flights["offboard"]["landed"] and flights["offboard"]["jitter"]
    assert summary["servo"]["arm_driver"]
    for run in runs:  # every headline row the summary stores is what the user saw
        assert "the numbers that matter" in run.stdout
    for row in head["rows"]:
        assert row["value"] in runs[-1].stdout, row
    assert f"{head['tracking_rms_m']:.3f} m" in runs[-1].stdout


def test_mission_report_is_compared_by_geometry_and_the_headline_shows_the_grasp(demo_runs) -> None:
    out, runs = demo_runs
    mission = json.loads((out / "report_mission.json").read_text())
    assert mission["alignment"]["mode"] == "geometry"
    assert mission["tracking"]["time_aligned_rms_m"] is None
    # PX4-style waypoints, each taken within its acceptance radius: the mission cuts the grip turn
    # and the climb-out. Measured (lockstep, repeatable): cross-track RMS 0.490 m, max 1.167 m;
    # 9.26 s flown for the plan's 7.69 s (time stretch 1.205)
    assert mission["tracking"]["cross_track_rms_m"] == pytest.approx(0.490, abs=0.03)
    assert mission["tracking"]["cross_track_max_m"] == pytest.approx(1.167, abs=0.07)
    assert mission["tracking"]["time_stretch"] == pytest.approx(1.205, abs=0.03)
    offboard = json.loads((out / "report_offboard.json").read_text())
    assert offboard["alignment"]["mode"] == "time"
    head = json.loads((out / "summary.json").read_text())["headline"]
    rows = {r["what"]: r for r in head["rows"]}
    for mode, doc in (("offboard", offboard), ("mission", mission)):
        g = doc["grasp"]
        row = rows[f"grasp ({mode}): gripper tip's closest approach to the object (vehicle "
                   "centre's to the grip point)"]
        assert row["value"] == (f"{g['gripper_closest']['distance_m']:.3f} m (centre "
                                f"{g['centre_closest']['distance_m']:.3f} m)")
        # one verdict per flight: the report's page and JSON, the headline row and its JSON
        assert row["verdict"].startswith(f"{g['verdict']} on the ground truth")
        assert head["grasp"][mode] == g["verdict"] == g["decision"]["verdict"]
        assert head["grasp_decision"][mode] == g["decision"]
        assert g["source"] == "ground truth" and "built-in vehicle" in g["source_detail"]
        assert f"Grasp {g['verdict']} on the ground truth" in (out / (
            "report.html" if mode == "offboard" else "report_mission.html")).read_text()
    assert "grasp (offboard)" in runs[-1].stdout


def test_the_offboard_grasp_passes(demo_runs) -> None:
    """Issue 19: the plan passes the grip point at 0.45 cm, so the task's 5 cm is left for
    tracking, and the built-in SM-PID's gripper tip passes the object (the plan's tip at the grip)
    inside the tolerance on its plant's state. On the lockstep clock it passes at 0.96 cm every
    run (the centre 0.4 cm; on the wall clock it was 1.1-1.5 cm, and 4.1 cm under load); with the
    plan at 4.5 cm it was 5.0 cm (a FAIL). Bound 2 cm: 3 cm to spare, the issue asks 2. The
    mission cuts the grip turn: 10.4 cm, a FAIL."""
    out, runs = demo_runs
    plan = json.loads((out / "plan.json").read_text())["task"]
    assert plan["grip_miss_m"] <= plan["grip_planning_tolerance_m"] == 0.005
    for run in runs:
        assert "planning tolerance 0.5 cm" in run.stdout
    g = json.loads((out / "report_offboard.json").read_text())["grasp"]
    assert g["verdict"] == "PASS" and g["decision"]["margin_m"] >= 0.03
    assert g["gripper_closest"]["distance_m"] <= 0.02
    m = json.loads((out / "report_mission.json").read_text())["grasp"]
    assert m["verdict"] == "FAIL"
    assert m["gripper_closest"]["distance_m"] == pytest.approx(0.104, abs=0.01)


def test_demo_px4_without_a_build_stops_before_anything_runs(tmp_path) -> None:
    out = tmp_path / "demo-out"
    run = subprocess.run(
        [sys.executable, "-m", "flatuav", "demo", "--out", str(out), "--px4", str(tmp_path / "nope")],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert run.returncode == 2
    assert "nope" in run.stderr and "PX4" in run.stderr and "Traceback" not in run.stderr
    assert not out.exists()  # nothing planned, nothing flown


def test_demo_interrupted_in_flight_names_the_flight_log_it_kept(tmp_path) -> None:
    """Ctrl-C 2 s into the mission flight: exit 130, one line naming the flight's MCAP, and that
    log reads back marked interrupted at the same simulated time the line gives."""
    import re
    import signal
    import time

    out = tmp_path / "demo-out"
    proc = subprocess.Popen([sys.executable, "-m", "flatuav", "demo", "--out", str(out), "--speed", "4"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    log = out / "flight_mission.mcap"  # renamed into place once the vehicle runs
    deadline = time.monotonic() + 240
    while not log.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(2.0)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    lines = [line for line in stderr.splitlines() if line.strip() and "MAVSDK" not in line]
    assert proc.returncode == 130, stderr[-2000:]
    assert len(lines) == 1 and "Traceback" not in stderr, stderr[-2000:]
    kept = re.search(r"flight_mission\.mcap \(closed, readable; stopped by the interrupt at t=([0-9.]+) s simulated\)",
                     lines[0])  # fmt: skip
    assert kept, lines[0]  # (what the vehicle was told depends on the stage: Hold, disarm, cancel)
    info = subprocess.run([sys.executable, "-m", "flatuav", "info", str(log)], capture_output=True, text=True,
                          timeout=60)  # fmt: skip
    assert info.returncode == 0, info.stderr
    flat = " ".join(info.stdout.split())
    assert f"incomplete recording (interrupted by SIGINT at t={kept.group(1)} s simulated" in flat, flat
