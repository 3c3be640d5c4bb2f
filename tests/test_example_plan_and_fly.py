"""``examples/plan_and_fly.py`` runs as a user would run it: plan, fly through MAVSDK, report."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from flatuav.logs import open_log

pytestmark = pytest.mark.realtime  # on the wall clock: see tests/conftest.py

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "plan_and_fly.py"


def test_plan_and_fly_example(tmp_path) -> None:
    proc = subprocess.run([sys.executable, str(EXAMPLE), "out"], capture_output=True, text=True,
                          cwd=tmp_path, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = proc.stdout
    assert "landed: yes" in out
    log = open_log(tmp_path / "out" / "flight.mcap")
    assert f"{len(log.topics)} topics" in out
    plan_s = float(re.search(r"^plan: ([0-9.]+) s", out, re.M).group(1))
    assert log.duration_s > plan_s  # take-off, the whole plan, landing
    # the flight is on the vehicle's lockstep clock with the arm held: the same flight every run.
    # Measured: tracking RMS 0.159 m (the demo's, with the arm moving: 0.166 m), and these verdicts
    rms = float(re.search(r"^tracking RMS: ([0-9]+\.[0-9]{3}) m$", out, re.M).group(1))
    assert rms == pytest.approx(0.159, abs=0.002), out
    verdicts = {name: word for word, name in re.findall(r"^  (pass|FAIL)  (.+)$", out, re.M)}
    assert verdicts == {
        "roll deviation": "pass", "pitch deviation": "FAIL", "yaw deviation": "pass",
        "|vx|": "FAIL", "|vy|": "pass", "speed |v|": "FAIL", "climb rate (-vz)": "pass",
        "descent rate (vz)": "pass", "grasp: gripper tip to object (ground truth)": "pass",
        "lowest height (plan's floor)": "pass"}, out
