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
    assert re.search(r"^tracking RMS: [0-9]+\.[0-9]{3} m$", out, re.M), out
    assert re.search(r"^  (pass|FAIL)  roll deviation$", out, re.M), out
