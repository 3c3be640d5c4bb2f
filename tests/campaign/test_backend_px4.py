"""The ``px4`` backend's single run on the real PX4 v1.14 SITL build (none_iris through ``flatuav
hil`` in lockstep): the build's parameter list, PX4 killed mid-run, two runs at once on instances
above 9 with their own ports, and a strong wind that spoils the grasp (a result, not an error)
and is the same flight when flown again alone.
Runs wherever the PX4 build is (``FLATUAV_PX4_BUILD``); loopback only, temporary folders.
CI cost: about 2-3 min of wall clock on 2 cores (two paper-grasp flights at once, one alone, three
cut short).
"""

from __future__ import annotations

import json
import lzma
import os
import re
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from campaign_helpers import processes_in

from flatuav.campaign.backend_px4 import check_px4_params, fly_px4_run, px4_parameters
from flatuav.errors import InputError
from flatuav.hil.conditions import FlightConditions

pytestmark = pytest.mark.realtime  # real PX4 on the wall clock: see tests/conftest.py


@pytest.fixture(scope="module")
def grasp_plan():
    from flatuav.examples import example_path
    from flatuav.planning.planner import plan_file

    return plan_file(example_path("paper_grasp")).plan


def test_the_builds_parameters_are_the_firmwares_with_the_metadatas_types(px4_build):
    started = time.monotonic()
    params = px4_parameters(px4_build)
    first_s = time.monotonic() - started
    assert len(params) > 1500
    assert params["MPC_XY_P"].type == "FLOAT" and params["COM_RC_IN_MODE"].type == "INT32"
    assert "IMU_GYRO_FFT_EN" not in params  # this build has CONFIG_MODULES_GYRO_FFT=n (its README)
    # an oracle of its own: the build's metadata (etc/extras/parameters.json.xz) types every one alike
    meta = json.loads(lzma.decompress((px4_build / "etc" / "extras" / "parameters.json.xz").read_bytes()))
    types = {p["name"]: {"Float": "FLOAT", "Int32": "INT32"}[p["type"]] for p in meta["parameters"]}
    assert all(types[name] == p.type for name, p in params.items())
    started = time.monotonic()
    assert px4_parameters(px4_build) == params  # cached per build
    assert time.monotonic() - started < 0.05 < first_s + 0.05
    assert not [p for p in Path("/tmp").glob("px4-sock-1[0-9][0-9]") if p.stat().st_mtime > time.time() - 60]

    assert check_px4_params(px4_build, {"MPC_XY_P": 1.2, "COM_RC_IN_MODE": 1.0}) == {
        "MPC_XY_P": 1.2, "COM_RC_IN_MODE": 1}
    for bad, says in (({"MPC_XY_Q": 1.0}, "no parameter MPC_XY_Q (did you mean MPC_XY_P"),
                      ({"COM_RC_IN_MODE": 1.5}, "INT32"), ({"MPC_XY_P": 9.0}, "outside the build's range [0, 2]"),
                      ({"MPC_XY_P": float("nan")}, "not a finite number")):
        with pytest.raises(InputError, match=re.escape(says)):
            check_px4_params(px4_build, bad)


@pytest.mark.timeout(300)
def test_px4_killed_mid_run_is_a_retryable_error_and_leaves_nothing_running(px4_build, grasp_plan, tmp_path):
    run = tmp_path / "run"
    box: dict[str, object] = {}
    thread = threading.Thread(target=lambda: box.update(out=fly_px4_run(grasp_plan, px4_build, run)))
    thread.start()
    deadline = time.monotonic() + 150
    killed = None
    while killed is None and time.monotonic() < deadline and thread.is_alive():
        log = run / "px4" / "out.log"
        if log.exists() and "Startup script returned successfully" in log.read_text(errors="replace"):
            time.sleep(5.0)  # in lockstep, EKF2 converging
            main = [pid for pid in processes_in(run / "px4")  # the server, not its px4-* clients
                    if Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[0].endswith(b"/px4")]
            killed = main[0]
            os.kill(killed, signal.SIGKILL)
        time.sleep(0.2)
    thread.join(120)
    assert killed is not None, "PX4 never started"
    out = box["out"]
    assert out.status == "error" and out.retryable, out
    assert "PX4 exited with code -9" in out.message, out.message
    assert out.mcap is not None and out.console is not None and out.console.exists()
    assert processes_in(run) == []  # PX4's clients and shells gone too
    assert not Path(f"/tmp/px4-sock-{out.instance}").exists()


@pytest.mark.timeout(180)
def test_a_take_off_time_already_past_is_said(px4_build, grasp_plan, tmp_path, monkeypatch):
    # the take-off is a fixed step of PX4's clock; when PX4's health checks and parameters end past
    # it (here: asked for 2 s after lockstep, where they take about 13 s), the run must say so
    from flatuav.campaign import px4_flight

    monkeypatch.setattr(px4_flight, "TAKE_OFF_AFTER_LOCKSTEP_S", 2.0)
    out = fly_px4_run(grasp_plan, px4_build, tmp_path / "late", sim_timeout_s=20.0)
    late = [n for n in out.notes if "past the take-off time (3 s): the take-off started late" in n]
    assert len(late) == 1, out.notes
    assert float(re.search(r"took until ([\d.]+) s simulated", late[0]).group(1)) > 3.0
    assert out.status == "failed" and "20 s of simulated time" in out.message, out  # cut short


def _mavlink_remote_ports(console: str) -> set[int]:
    return {int(p) for p in re.findall(r"on udp port \d+ remote port (\d+)", console)}


def _closest_approach_m(out, grip: np.ndarray) -> float:
    from flatuav.logs import open_log

    truth = open_log(out.mcap).frame("vehicle_local_position_groundtruth")
    t = np.asarray(truth.index, dtype=float)
    xyz = truth[["x", "y", "z"]].to_numpy(dtype=float)[(t >= out.plan_start_s) & (t <= out.plan_end_s)]
    return float(np.linalg.norm(xyz - grip, axis=1).min())


@pytest.mark.timeout(600)
def test_two_runs_at_once_above_instance_9_do_not_cross_and_a_strong_wind_is_a_result(px4_build, grasp_plan,
                                                                                       tmp_path):
    calm = FlightConditions(payload_mass_kg=0.03, seed=1)
    gale = FlightConditions(wind_mean_m_s=9.0, wind_from_deg=90.0, turbulence_m_s=1.0, seed=2)
    outs: dict[str, object] = {}

    def fly(name: str, conditions: FlightConditions) -> None:
        outs[name] = fly_px4_run(grasp_plan, px4_build, tmp_path / name, conditions,
                                 {"COM_RC_IN_MODE": 1})

    threads = [threading.Thread(target=fly, args=item) for item in (("calm", calm), ("gale", gale))]
    for th in threads:
        th.start()
    for th in threads:
        th.join(540)
    a, b = outs["calm"], outs["gale"]
    assert a.instance >= 10 and b.instance >= 10 and a.instance != b.instance
    assert a.status == "ok" and a.landed, a
    assert a.params["COM_RC_IN_MODE"] == 1 and isinstance(a.params["COM_RC_IN_MODE"], int)
    # each PX4 sent its links to its own ports (PX4's own script sends both API links to 14549)
    ports_a = _mavlink_remote_ports(a.console.read_text())
    ports_b = _mavlink_remote_ports(b.console.read_text())
    assert ports_a and ports_b and not ports_a & ports_b and 14549 not in ports_a | ports_b
    grip = np.asarray(grasp_plan.task.grip_point_ned_m, dtype=float)
    calm_miss_m = _closest_approach_m(a, grip)
    assert calm_miss_m < 0.15  # flew its own plan on its own plant
    # the gale: a result, never an error, and one the wind shows in
    assert b.status == "ok", b
    gale_miss_m = _closest_approach_m(b, grip)
    assert gale_miss_m > calm_miss_m + 0.03
    # ... and the same flight flown alone, on a quieter machine: every step of the pilot is on
    # PX4's clock, none follows MAVSDK's telemetry (a rule "start once settled", checked on it,
    # started this gale 11 s apart and gave 0.035 m against 0.138 m). What is left differs by
    # PX4 SITL's own run-to-run spread (0.0815-0.0855 m in 6 flights of this gale)
    alone = fly_px4_run(grasp_plan, px4_build, tmp_path / "alone", gale, {"COM_RC_IN_MODE": 1})
    assert alone.status == "ok", alone
    assert alone.plan_start_s == b.plan_start_s and alone.plan_end_s == b.plan_end_s
    assert abs(_closest_approach_m(alone, grip) - gale_miss_m) < 0.01
    assert abs(alone.settle_error_m - b.settle_error_m) < 0.01
    for out in (b, alone):  # 13 cm off the first point when the plan started: the run says so
        assert any("the plan started before PX4 had settled on its first point" in n for n in out.notes)
    for out in (a, b, alone):
        assert out.ulog is not None and out.ulog.stat().st_size > 100_000
        assert out.sim_s > 20 and out.wall_s > 0
        assert processes_in(out.console.parent) == []


@pytest.mark.timeout(240)
def test_a_worker_that_dies_takes_its_px4_with_it(px4_build, grasp_plan, tmp_path):
    """The process flying the run is SIGKILLed (a lost Dask worker): PR_SET_PDEATHSIG kills its PX4."""
    import subprocess
    import sys

    from flatuav.planning.plan_io import save_plan

    plan_json = save_plan(grasp_plan, tmp_path / "plan.json")
    run = tmp_path / "run"
    worker = subprocess.Popen([sys.executable, "-c", (
        "import sys; from flatuav.planning.plan_io import load_plan; "
        "from flatuav.campaign.backend_px4 import fly_px4_run; "
        "fly_px4_run(load_plan(sys.argv[1]), sys.argv[2], sys.argv[3])"),
        str(plan_json), str(px4_build), str(run)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while not processes_in(run / "px4") and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(3.0)
        assert processes_in(run / "px4"), "PX4 never started"
        instance = _instance_of(run / "px4")
        worker.kill()
        worker.wait(10)
        deadline = time.monotonic() + 15
        while processes_in(run) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert processes_in(run) == []
    finally:
        if worker.poll() is None:
            worker.kill()
    for lock in (Path(f"/tmp/px4-sock-{instance}"), Path(f"/tmp/px4_lock-{instance}")):
        lock.unlink(missing_ok=True)  # what a killed PX4 cannot remove itself (this test's own)


def _instance_of(folder: Path) -> int:
    """The ``-i N`` of the PX4 server working in ``folder``."""
    for pid in processes_in(folder):
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        if argv[0].endswith(b"/px4") and b"-i" in argv:
            return int(argv[argv.index(b"-i") + 1])
    raise AssertionError(f"no PX4 server in {folder}")
