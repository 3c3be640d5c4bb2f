"""The bridge against real PX4 SITL (examples/px4_sitl_check.py). PX4 cannot be built on the
project's machines: this runs only where ``PX4_AUTOPILOT_DIR`` names a PX4 tree built with
``make px4_sitl_default``."""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import pytest

PX4_DIR = os.environ.get("PX4_AUTOPILOT_DIR")
CHECK = Path(__file__).resolve().parents[2] / "examples" / "px4_sitl_check.py"


@pytest.mark.skipif(not PX4_DIR, reason="real PX4 SITL needs PX4_AUTOPILOT_DIR (a PX4-Autopilot "
                    "tree built with make px4_sitl_default); not buildable on this machine")
@pytest.mark.timeout(300)
def test_px4_sitl_flies_the_plant(tmp_path):
    spec = importlib.util.spec_from_file_location("px4_sitl_check", CHECK)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.check(Path(PX4_DIR).expanduser(), tmp_path / "px4.mcap") == []
