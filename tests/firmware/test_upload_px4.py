"""`flatuav upload` against real PX4 v1.14 SITL (SIH airframe 10040: PX4 simulates its own quadrotor).

Runs wherever the PX4 build is (``FLATUAV_PX4_BUILD``, default ``../shared/px4/px4_sitl_default``;
skipped only when it is absent). Each test starts its own PX4 instance (``-i N``, a temporary
working folder, loopback only) through :class:`flatuav.hil.bridge.px4_process.Px4Process`, which
always stops it. The example plan's ``[home]`` is PX4's Gazebo site, not SIH's, so it is flown
with ``--anchor vehicle``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from flatuav.cli import main
from flatuav.demo_px4 import PX4_TUNING
from flatuav.errors import UploadFailed, VehicleError
from flatuav.firmware_bridge.upload import fly_plan
from flatuav.hil.bridge.px4_process import Px4Process, free_instance, sensor_fault_after_arming
from flatuav.planning.plan_io import load_plan

pytestmark = pytest.mark.realtime  # on the wall clock: see tests/conftest.py

SIH = 10040
# The plan's own speed limits given to PX4 (as the demo does): PX4 caps a faster plan at its
# defaults (MPC_Z_VEL_MAX_DN 1.5 m/s against the plan's 3.2 m/s descent) and the flight then lags.
PLAN_LIMITS = ["--param", "MPC_XY_VEL_MAX=4", "--param", "MPC_Z_VEL_MAX_UP=8", "--param", "MPC_Z_VEL_MAX_DN=4"]
# Offboard flights also get PX4's position-loop gains of the demo's PX4 tuning (the MPC_* part; the
# rest is for our plant): with PX4's defaults SIH lags its setpoints by ~1 m (1.0-1.2 m RMS, 1.81 m
# once in CI), with them 0.36-0.49 m. MPC_XY_VEL_MAX 8 because PX4 caps feed-forward + correction.
OFFBOARD_TUNING = [f"{name}={value:g}" for name, value in PX4_TUNING.items() if name.startswith("MPC_")]
# Offboard tracking on SIH, time-aligned RMS from `flatuav report`: measured 0.36-0.49 m, and 0.51 m
# with PX4 starved to 0.88x real time (3 busy processes at nice -19), where pacing the stream on the
# wall clock instead of the vehicle's gave 0.91 m.
TRACKING_RMS_BOUND_M = 0.8


@pytest.fixture(scope="module")
def example_plan(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("plan") / "plan.json"
    assert main(["plan", "--example", "paper_grasp", "-o", str(path)]) == 0
    return path


@pytest.fixture
def sih(px4_build: Path, tmp_path: Path):
    with Px4Process(px4_build, free_instance(), autostart=SIH, workdir=tmp_path / "px4") as px4:
        px4.wait_ready(90)
        yield px4


def _upload(plan: Path, px4: Px4Process, *args: str) -> int:
    return main(["upload", str(plan), "--connect", px4.mavsdk_url, "--timeout", "90", *args])


@pytest.fixture
def fly_on_sih(px4_build: Path, tmp_path: Path, capsys):
    """``fly(plan, *upload_args) -> (exit code, stdout, stderr, px4)`` on a fresh SIH instance.

    When PX4 stopped its own sensors (:func:`sensor_fault_after_arming`) the upload must have
    failed as it should (exit 3, one line ending with what PX4 said; it fails as soon as PX4 has
    landed and disarmed), and the flight is flown once more on a new PX4; any other failure is
    returned as it is.
    """
    started: list[Px4Process] = []

    def fly(plan: Path, *args: str) -> tuple[int, str, str, Px4Process]:
        for attempt in (1, 2):
            px4 = Px4Process(px4_build, free_instance(), autostart=SIH, workdir=tmp_path / f"px4-{attempt}")
            started.append(px4)  # running from here: stopped at teardown
            px4.wait_ready(90)
            code = _upload(plan, px4, *args)
            out, err = capsys.readouterr()
            if code == 0 or attempt == 2 or not sensor_fault_after_arming(px4.output()):
                return code, out, err, px4
            assert code == 3 and "\n" not in err.strip(), err
            assert "the vehicle said: '" in err, err  # PX4's own warnings, e.g. 'Failsafe activated'
            started.remove(px4)
            px4.stop()
            print(f"PX4 stopped its own sensors after arming (attempt 1): {err.strip()}", file=sys.stderr)
        raise AssertionError("unreachable")

    yield fly
    for px4 in started:
        px4.stop()


@pytest.mark.timeout(300)
def test_mission_is_uploaded_read_back_flown_and_landed_on_sih(example_plan, fly_on_sih) -> None:
    code, out, err, sih = fly_on_sih(example_plan, "--mode", "mission", "--fly", "--anchor", "vehicle",
                                     *PLAN_LIMITS)  # fmt: skip
    assert code == 0, out + err
    assert "read back identical item by item" in out
    assert "anchor vehicle: plan shifted" in out and "to the vehicle's home 45.46" in out
    assert "landed: yes" in out
    assert "Armed by external command" in sih.output() and "Disarmed by landing" in sih.output()


@pytest.mark.timeout(400)
def test_offboard_flight_takes_off_reaches_the_first_point_flies_lands_and_tracks(example_plan, fly_on_sih,
                                                                                   tmp_path) -> None:  # fmt: skip
    anchored = tmp_path / "anchored.json"
    code, out, err, sih = fly_on_sih(example_plan, "--mode", "offboard", "--fly", "--anchor", "vehicle",
                                     "--anchored-plan", str(anchored), *PLAN_LIMITS,
                                     *(arg for p in OFFBOARD_TUNING for arg in ("--param", p)))  # fmt: skip
    assert code == 0, out + err
    flat = " ".join(out.split())
    assert "offboard stream paced on the vehicle's clock" in flat, flat
    # PX4 ends its takeoff within NAV_MC_ALT_RAD (0.8 m) below the target and holds there (on a
    # starved machine its navigator may still use the old MIS_TAKEOFF_ALT: then it says so)
    takeoff = float(flat.split("takeoff: the vehicle ended it at ")[1].split(" m")[0])
    assert takeoff < 10.3 and (takeoff > 9.0 or "took off lower than asked" in flat), flat
    assert "first point" in flat and "settled in" in flat
    assert "landed: yes" in flat
    assert json.loads(anchored.read_text())["task"]["home"]["lat_deg"] == pytest.approx(45.467, abs=1e-3)
    sih.stop()  # the logger closes the ULog
    ulogs = sih.ulogs()
    assert ulogs, f"no ULog under {sih.workdir / 'log'}"
    summary = tmp_path / "summary.json"
    assert main(["report", str(ulogs[-1]), "--plan", str(anchored), "-o", str(tmp_path / "r.html"),
                 "--json", str(summary)]) == 0  # fmt: skip
    doc = json.loads(summary.read_text())
    # plan t = 0: where PX4's logged setpoints leave the first point, or (without them) the Offboard
    # start, which the uploader makes the plan's t = 0 too
    reason = doc["plan"]["t0_reason"]
    assert doc["alignment"]["mode"] == "time", doc["alignment"]
    assert reason.startswith(("start of Offboard", "the position setpoints leave the plan's first point")), reason
    rms = doc["tracking"]["time_aligned_rms_m"]
    assert np.isfinite(rms) and rms < TRACKING_RMS_BOUND_M, doc["tracking"]
    assert doc["summary"]["max_height_m"] < 11.5  # it climbed to the plan's 10 m, no higher


@pytest.mark.timeout(200)
def test_px4_killed_mid_upload_is_a_one_line_error_and_nothing_starts(example_plan, sih) -> None:
    killed: list[float] = []

    def kill_mid_upload(stage: str, done: float, total: float) -> None:
        if stage == "upload" and 0 < done < total and not killed:
            killed.append(done)
            sih.kill()

    with pytest.raises(UploadFailed) as err:
        fly_plan(load_plan(example_plan), sih.mavsdk_url, mode="mission", fly=True, anchor="vehicle",
                 progress=kill_mid_upload, timeout_s=30)  # fmt: skip
    assert killed, "the upload finished before PX4 could be killed"
    message = str(err.value)
    assert "\n" not in message and "nothing started" in message
    assert "link to the vehicle lost" in message
    assert isinstance(err.value, VehicleError) and err.value.exit_code == 3
    assert "Armed" not in sih.output()  # PX4 was never armed
