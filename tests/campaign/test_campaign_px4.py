"""``flatuav campaign`` on the ``px4`` backend, on the real PX4 v1.14 SITL build: a 2-run campaign on
two workers whose grasp column is judged on the plant's ground truth, with one run's PX4 killed
mid-flight (flown again, counted once, both attempts on record) and PX4's own setpoints carrying the
pilot's drag feed-forward; a flight that outlasts its
simulated time is a result; a ``px4.NAME`` the build does not have is refused before anything starts;
the embedded cluster gives each worker one PX4 slot.

CI cost (2 cores): the campaign about 1.5 min of wall clock (three PX4 flights, two at a time, one cut
short), the short flight about 15 s, the rest a few seconds (the drag feed-forward check reads the
campaign's two ULogs: 2 s, no flight of its own).
"""

from __future__ import annotations

import json
import os
import re
import signal
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest
from campaign_helpers import attempt_events, processes_in, records, run, start, table, wait_for

from flatuav.analysis.report import make_report
from flatuav.campaign.backend import BACKENDS, RunOutcome, RunRequest
from flatuav.campaign.sampling import sample_run
from flatuav.campaign.spec import parse_spec
from flatuav.errors import InputError
from flatuav.hil.conditions import FlightConditions

RUNS = 2
SPEC = """[campaign]
task = "paper_grasp"
backend = "px4"
runs = {runs}
seed = 4
px4 = "{px4}"

[vary]
"wind.mean_m_s" = {{ uniform = [0.0, 1.5] }}
"wind.from_deg" = {{ uniform = [0.0, 360.0] }}
{px4_vary}"""


def write_spec(folder: Path, px4: Path, runs: int = RUNS,
               px4_vary: str = '"px4.COM_RC_IN_MODE" = 1\n') -> Path:
    path = folder / "spec.toml"
    path.write_text(SPEC.format(runs=runs, px4=px4, px4_vary=px4_vary))
    return path


def px4_server_of_run(tmp: Path, run_number: int) -> int | None:
    """The PX4 server (not its px4-* clients) of run ``run_number``'s attempt now flying, once its
    start-up script has finished (the backend flies each run in ``TMPDIR/flatuav-px4-run-N-*``)."""
    for folder in tmp.glob(f"flatuav-px4-run-{run_number}-*/flight/px4"):
        log = folder / "out.log"
        if not (log.is_file() and "Startup script returned successfully" in log.read_text(errors="replace")):
            continue
        for pid in processes_in(folder):
            try:
                if Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[0].endswith(b"/px4"):
                    return pid
            except OSError:
                continue
    return None


@pytest.fixture(scope="module")
def campaign(tmp_path_factory, px4_build):
    """Two runs on two workers; run 0's PX4 is SIGKILLed 5 s after its start-up script ended."""
    folder = tmp_path_factory.mktemp("px4-campaign")
    tmp = folder / "tmp"  # the runs' folders (TMPDIR): only this test's PX4s are looked at
    tmp.mkdir()
    spec = write_spec(folder, px4_build)
    out = folder / "out"
    started = time.monotonic()
    proc = start(spec, out, "--workers", "2", env={"TMPDIR": str(tmp)})
    try:
        killed: list[int] = []

        def kill_run_0() -> bool:
            pid = px4_server_of_run(tmp, 0)
            if pid is not None:
                time.sleep(5.0)  # lockstep running, EKF2 converging: mid-run
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
            return bool(killed) or proc.poll() is not None

        wait_for(kill_run_0, 300, "run 0's PX4 to start")
        stdout, stderr = proc.communicate(timeout=900)
    finally:
        if proc.poll() is None:
            proc.kill()
    return {"spec": spec, "out": out, "proc": proc, "stderr": stderr, "killed": killed,
            "tmp": tmp, "wall_s": time.monotonic() - started}


def _centre_closest_on_truth(folder: Path, grip: np.ndarray) -> float:
    """The vehicle centre's closest approach to the grip point over the plan, straight from the
    bridge's MCAP (its ground truth) and the plan window the run recorded: an oracle of its own."""
    from flatuav.logs import open_log

    info = json.loads((folder / "px4_run.json").read_text())
    truth = open_log(folder / "flight_px4.mcap").frame("vehicle_local_position_groundtruth")
    t = np.asarray(truth.index, dtype=float)
    inside = (t >= info["plan_start_s"]) & (t <= info["plan_end_s"])
    xyz = truth[["x", "y", "z"]].to_numpy(dtype=float)[inside]
    return float(np.linalg.norm(xyz - grip, axis=1).min())


@pytest.mark.realtime
@pytest.mark.timeout(1200)
def test_a_px4_campaign_judges_each_grasp_on_the_plants_ground_truth(campaign, tmp_path):
    proc, out = campaign["proc"], campaign["out"]
    assert proc.returncode == 0, campaign["stderr"][-3000:]
    assert "Traceback" not in campaign["stderr"] and "Sending large graph" not in campaign["stderr"]
    frame = table(out)
    assert list(frame["run"]) == list(range(RUNS)) and set(frame["backend"]) == {"px4"}
    assert set(frame["status"]) == {"ok"}, frame[["run", "status", "message"]]
    parsed = parse_spec(tomllib.loads(campaign["spec"].read_text()), campaign["spec"])
    plan = json.loads((out / "plan.json").read_text())
    grip = np.asarray(plan["task"]["grip_point"], dtype=float)
    for _, row in frame.iterrows():
        folder = out / "runs" / f"run-{int(row['run']):06d}"
        assert row["wind.mean_m_s"] == sample_run(parsed, int(row["run"]))[1]["wind.mean_m_s"]
        info = json.loads((folder / "px4_run.json").read_text())
        assert info["px4_params"]["COM_RC_IN_MODE"] == 1 and info["instance"] >= 10 and info["landed"]
        options = records(out)[int(row["run"])]["report_options"]
        assert options == {"truth": "flight_px4.mcap", "offset_s": info["plan_start_s"], "align": "time"}
        # the grasp column is flatuav report's verdict on PX4's ULog with the MCAP's truth ...
        an, _ = make_report(folder / "px4_offboard.ulg", tmp_path / "r.html", folder / "plan.json"
                            if (folder / "plan.json").is_file() else out / "plan.json",
                            offset_s=options["offset_s"], align="time",
                            truth_path=folder / "flight_px4.mcap")
        assert an.grasp.verdict.source == "ground truth" and an.grasp.passed is bool(row["grasp"])
        assert an.grasp.tip.distance_m == pytest.approx(row["tip_closest_approach_m"], abs=1e-9)
        summary = json.loads((folder / "SUMMARY.json").read_text())
        assert "flight_px4.mcap" in summary["grasp"]["source_detail"]
        # ... and its distances are the plant's, not PX4's estimate of them
        assert row["closest_approach_m"] == pytest.approx(_centre_closest_on_truth(folder, grip), abs=0.005)
        assert 0.0 < row["tip_closest_approach_m"] < 0.15 and 0.3 < row["lowest_height_m"] < 0.8
        # the run's own report (the campaign's worst runs) is on the same truth
        page = (folder / "report.html").read_text()
        assert "flight_px4.mcap" in page and (folder / "flight.rrd").stat().st_size > 10_000
    # one PX4 per worker slot: no worker flew two attempts at once, and no two flights shared an
    # instance while both flew
    events = attempt_events(out)
    spans = {}
    for e in events:
        key = (e["run"], e["attempt"])
        if e["event"] == "started":
            spans[key] = [e["worker"], e["time"], None]
        else:
            spans[key][2] = e["time"]
    assert len({w for w, _, _ in spans.values()}) == 2
    for a, (worker_a, start_a, end_a) in spans.items():
        for b, (worker_b, start_b, end_b) in spans.items():
            if a < b and worker_a == worker_b:
                assert end_a <= start_b or end_b <= start_a, (a, b)


def drag_feedforward_px4_read(ulog: Path, plan_json: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each plan setpoint PX4 logged (its ``trajectory_setpoint``, what mc_pos_control was
    given): the acceleration PX4 logged, the plan's acceleration and the drag the vehicle model
    predicts there (NED m/s^2), the setpoint found by its velocity (not shifted by the EKF origin)
    in the pilot's stream."""
    from flatuav.firmware_bridge.offboard import offboard_stream
    from flatuav.hil.aero import expected_drag_acceleration_ned
    from flatuav.logs import open_log
    from flatuav.planning.plan_io import load_plan

    plan = load_plan(plan_json)
    stream = offboard_stream(plan)
    drag = expected_drag_acceleration_ned(stream.velocity_ned_m_s, stream.acceleration_ned_m_s2, plan.vehicle,
                                          stream.yaw_rad)
    sp = open_log(ulog).frame("trajectory_setpoint")
    vel = sp[[f"velocity[{i}]" for i in range(3)]].to_numpy(dtype=float)
    acc = sp[[f"acceleration[{i}]" for i in range(3)]].to_numpy(dtype=float)
    logged, planned, predicted = [], [], []
    for v, a in zip(vel, acc, strict=True):
        gap = np.linalg.norm(stream.velocity_ned_m_s - v, axis=1)
        k = int(np.argmin(gap))
        if gap[k] < 1e-5 and np.linalg.norm(v) > 0.5:  # a plan setpoint, in motion (float32 on the wire)
            logged.append(a)
            planned.append(stream.acceleration_ned_m_s2[k])
            predicted.append(drag[k])
    return np.array(logged), np.array(planned), np.array(predicted)


@pytest.mark.realtime
def test_px4_is_asked_for_the_plans_acceleration_plus_the_drag_the_vehicle_model_predicts(campaign):
    """The runs fly in wind, so the plant has drag and the pilot's drag feed-forward is on by
    default: PX4's own log shows the plan's setpoints reaching mc_pos_control with the acceleration
    minus the predicted drag (the drag is 0.1-0.7 m/s^2 on this plan: well above float32)."""
    out = campaign["out"]
    for run_number in range(RUNS):
        folder = out / "runs" / f"run-{run_number:06d}"
        assert json.loads((folder / "px4_run.json").read_text())["drag_feedforward"] is True
        logged, planned, drag = drag_feedforward_px4_read(folder / "px4_offboard.ulg", out / "plan.json")
        assert len(logged) >= 20  # the ULog has trajectory_setpoint at 5 Hz over the 7.7 s plan
        assert np.abs(logged - (planned - drag)).max() < 1e-3  # float32, the plan.json rounding
        assert np.linalg.norm(drag, axis=1).max() > 0.1


@pytest.mark.realtime
def test_a_run_whose_px4_was_killed_is_flown_again_and_counted_once(campaign):
    out = campaign["out"]
    assert campaign["killed"], "run 0's PX4 was never seen flying"
    rec = records(out)[0]
    first, second = rec["attempts"]
    assert first["status"] == "error" and first["retryable"], first
    assert "PX4 exited with code -9" in first["message"], first["message"]
    assert second["status"] == "ok" and rec["status"] == "ok"
    assert "run 0: attempt 1 ended in an infrastructure error" in campaign["stderr"]
    frame = table(out)
    assert list(frame["run"]).count(0) == 1 and int(frame.set_index("run").loc[0, "attempts"]) == 2
    assert [int(r["attempts"]) for _, r in frame.iterrows() if r["run"] != 0] == [1] * (RUNS - 1)
    starts = [e for e in attempt_events(out) if e["run"] == 0 and e["event"] == "started"]
    assert [e["attempt"] for e in starts] == [1, 2]
    # nothing of the campaign is left running: no PX4, no client of its
    assert processes_in(campaign["tmp"]) == []
    assert not list(campaign["tmp"].glob("flatuav-px4-run-*"))  # each run's folder removed


@pytest.mark.realtime
@pytest.mark.timeout(300)
def test_a_flight_that_outlasts_its_simulated_time_is_a_result(px4_build, tmp_path):
    """A 26 s budget on PX4's clock runs out during the take-off (it starts 20 s after lockstep):
    ``failed``, never retried, with both logs back and PX4's ULog to report on."""
    from flatuav.campaign.backend_px4 import fly_run
    from flatuav.examples import example_path
    from flatuav.planning.plan_io import save_plan
    from flatuav.planning.planner import plan_file

    plan = save_plan(plan_file(example_path("paper_grasp")).plan, tmp_path / "plan.json").read_bytes()
    request = RunRequest(campaign="test", run=0, attempt=1, seed=5, backend="px4",
                         inputs={"plan.json": plan}, params={}, conditions=FlightConditions(seed=5),
                         px4_build=str(px4_build), sim_timeout_s=26.0, wall_timeout_s=240.0)
    out = fly_run(request)
    assert (out.status, out.retryable) == ("failed", False), out.message
    assert "used up its 26 s of simulated time while" in out.message
    assert 26.0 < out.sim_s < 27.0
    assert out.log == "px4_offboard.ulg" and {"flight_px4.mcap", "px4_console.log"} <= set(out.files)
    assert out.report_options == {"truth": "flight_px4.mcap"}  # no plan flown: no plan start
    info = json.loads(out.files["px4_run.json"])
    assert info["stage"] == "take-off" and info["plan_start_s"] is None


@pytest.mark.realtime
def test_a_px4_parameter_the_build_lacks_is_refused_before_anything_starts(px4_build, tmp_path):
    spec = write_spec(tmp_path, px4_build, px4_vary='"px4.MPC_XY_Q" = { uniform = [0.5, 1.5] }\n')
    out = tmp_path / "out"
    proc = run(spec, out, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"error: {spec}: [vary].px4.MPC_XY_Q: this PX4 build has no parameter MPC_XY_Q (did you "
        "mean MPC_XY_P, MPC_Z_P, MPC_XY_TRAJ_P?)"]
    assert not out.exists()
    for vary, says in (
            ('"px4.COM_RC_IN_MODE" = { uniform = [0, 2] }', "COM_RC_IN_MODE is an INT32 parameter"),
            ('"px4.MPC_XY_P" = { uniform = [0.5, 3.0] }', "px4.MPC_XY_P = 3: outside the build's range [0, 2]"),
            ('"px4.MPC_XY_P" = { normal = [1.0, 0.1] }', "can draw any value; bound it with min and max"),
            ('"px4.MPC_XY_P" = { choice = [1.0, 2.5] }', "px4.MPC_XY_P = 2.5: outside")):
        spec = write_spec(tmp_path, px4_build, px4_vary=vary + "\n")
        with pytest.raises(InputError, match=re.escape(says)):
            parse_spec(tomllib.loads(spec.read_text()), spec)
    good = write_spec(tmp_path, px4_build, px4_vary='"px4.MPC_XY_P" = { normal = [1.0, 0.1], min = 0.8, max = 1.2 }\n')
    assert parse_spec(tomllib.loads(good.read_text()), good).vary["px4.MPC_XY_P"].kind == "normal"


def test_the_embedded_cluster_gives_each_worker_one_px4_slot():
    from flatuav.cluster import dask_client, worker_resources

    with dask_client(None, 2, BACKENDS["px4"].resources) as (client, info):
        offers = worker_resources(client)
        assert info.workers == 2 and info.threads == 2
        assert list(offers.values()) == [{"px4": 1}, {"px4": 1}]


def test_an_outcome_names_only_files_it_has_and_report_options_flatuav_report_knows():
    assert RunOutcome("ok", files={"a.ulg": b"", "t.mcap": b""}, log="a.ulg",
                      report_options={"truth": "t.mcap", "offset_s": 3.0}).report_options["truth"] == "t.mcap"
    with pytest.raises(ValueError, match="names truth log 't.mcap', which is not in its files"):
        RunOutcome("ok", files={"a.ulg": b""}, log="a.ulg", report_options={"truth": "t.mcap"})
    with pytest.raises(ValueError, match="report option 'system' is not one of truth, offset_s, align"):
        RunOutcome("ok", report_options={"system": 1})


@pytest.mark.realtime
def test_the_px4_example_campaign_is_a_valid_spec_for_this_build(px4_build):
    """examples/campaign_px4.toml passes every check before anything starts (the px4 backend's
    hook included, against the real build), with the build it names or ``--px4``."""
    from flatuav.campaign.spec import load_spec

    example = Path(__file__).resolve().parents[2] / "examples" / "campaign_px4.toml"
    named = (example.parent / tomllib.loads(example.read_text())["campaign"]["px4"]).resolve()
    for px4 in ([None] if (named / "bin" / "px4").is_file() else []) + [px4_build]:
        spec = load_spec(example, px4=px4)
        assert spec.backend == "px4" and spec.runs >= 20
        assert Path(spec.px4).resolve() == (named if px4 is None else px4_build.resolve())
        assert spec.vary["sensors.imu_noise_scale"].args == (1.0,)


def test_the_embedded_clusters_workers_run_without_dasks_gil_taking_monitors():
    """The profiler, the tick monitor and the system monitor each take the GIL on a thread of
    their own; a ``builtin`` run in a default worker ran 8.3 % longer than in a plain process.
    The embedded cluster's workers run with them off or slowed (flatuav.cluster), and this
    process's own settings are left as they were."""
    import dask
    import distributed  # noqa: F401 - its settings' defaults

    from flatuav.cluster import EMBEDDED_WORKER_CONFIG, dask_client

    keys = list(EMBEDDED_WORKER_CONFIG)
    before = {key: dask.config.get(key) for key in keys}
    with dask_client(None, 1) as (client, _info):
        (seen,) = client.run(lambda: {key: dask.config.get(key) for key in keys}).values()
    assert seen == EMBEDDED_WORKER_CONFIG
    assert before["distributed.worker.profile.enabled"] is True  # Dask's default, here too
    assert {key: dask.config.get(key) for key in keys} == before
