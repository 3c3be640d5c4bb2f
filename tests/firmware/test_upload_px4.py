"""The same upload against a real PX4 (SITL or hardware), for users who have one.

PX4 cannot be built on the project's machines, so this runs only when ``FLATUAV_PX4_CONNECT``
names the MAVSDK URL of a running PX4, e.g. after ``make px4_sitl gz_x500`` in PX4-Autopilot::

    FLATUAV_PX4_CONNECT=udpin://0.0.0.0:14540 .venv/bin/python -m pytest tests/firmware/test_upload_px4.py

It uploads the test grasp plan as a mission (PX4's projection so waypoints land on the plan's
local points), reads it back item by item and, with ``FLATUAV_PX4_FLY=1``, flies it.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from export_plan_factory import grasp_plan  # noqa: E402
from flatuav.firmware_bridge.mission import MissionOptions  # noqa: E402
from flatuav.firmware_bridge.upload import fly_plan  # noqa: E402

URL = os.environ.get("FLATUAV_PX4_CONNECT")


@pytest.mark.skipif(not URL, reason="no PX4 here: set FLATUAV_PX4_CONNECT=udpin://0.0.0.0:14540 with PX4 SITL running")
@pytest.mark.timeout(600)
def test_upload_to_px4() -> None:
    fly = os.environ.get("FLATUAV_PX4_FLY") == "1"
    report = fly_plan(grasp_plan(), URL, mode="mission", fly=fly, timeout_s=120,
                      options=MissionOptions(projection="px4"))  # fmt: skip
    assert report.readback_matches, report.readback_differences
    if fly:
        assert report.landed
