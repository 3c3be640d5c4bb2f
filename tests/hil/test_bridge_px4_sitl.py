"""The bridge against real PX4 v1.14 SITL (none_iris, 10016) through examples/px4_sitl_check.py:
PX4 flies our plant (health, takeoff to 2.5 m, hold, land). Runs wherever the PX4 build is
(``FLATUAV_PX4_BUILD``, default ``../shared/px4/px4_sitl_default``), on its own instance ``-i N``."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from flatuav.hil.bridge.px4_process import free_instance

pytestmark = pytest.mark.realtime  # on the wall clock: see tests/conftest.py

CHECK = Path(__file__).resolve().parents[2] / "examples" / "px4_sitl_check.py"


@pytest.mark.timeout(300)
def test_px4_sitl_flies_the_plant(px4_build, tmp_path):
    spec = importlib.util.spec_from_file_location("px4_sitl_check", CHECK)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.check(px4_build, tmp_path / "px4.mcap", instance=free_instance()) == []
