"""The ``builtin`` backend: the built-in MAVLink vehicle flown through MAVSDK offboard on its
lockstep clock, as a campaign runs it (``flatuav campaign`` on two real Dask worker processes) and
one run at a time: reproducible outcomes, the grasp verdict ``flatuav report`` gives each run's
log, the run's conditions in the flight, and what ends a run ``failed`` or ``error``."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
from campaign_helpers import REPO, records, run, table

from flatuav.campaign.backend import RunRequest
from flatuav.campaign.runner import build_request, prepare_inputs
from flatuav.campaign.sampling import sample_run
from flatuav.campaign.spec import load_spec
from flatuav.campaign.worker import run_task
from flatuav.hil.conditions import FlightConditions
from flatuav.logs import open_log

pytestmark = pytest.mark.realtime  # MAVSDK flights (their waits on the link are wall-clock)

#: The example's uncertainty (examples/campaign_closed_loop.toml) on the built-in vehicle, with a
#: 20 s hover before the plan; with seed 1 the two runs have a mean wind of 2.2 m/s from 344 deg
#: (a grasp) and 2.9 m/s from 125 deg (a miss).
SPEC = """[campaign]
task = "paper_grasp"
backend = "builtin"
runs = 2
seed = 1
hover_s = 20.0

[vary]
"vehicle.mass_scale" = { normal = [1.0, 0.05], min = 0.8, max = 1.2 }
"vehicle.payload_mass_kg" = { uniform = [0.0, 0.05] }
"wind.mean_m_s" = { uniform = [0.0, 3.0] }
"wind.from_deg" = { uniform = [0.0, 360.0] }
"wind.turbulence_m_s" = { uniform = [0.0, 0.5] }
"arm.servo_latency_s" = { uniform = [0.0, 0.04] }
"""
METRICS = ["tracking_rms_m", "closest_approach_m", "tip_closest_approach_m",
           "grip_time_distance_m", "lowest_height_m", "grasp"]
FIELDS = ["timestamp", "x", "y", "z", "vx", "vy", "vz"]


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """The spec flown as a campaign on two workers."""
    folder = tmp_path_factory.mktemp("builtin")
    spec = folder / "spec.toml"
    spec.write_text(SPEC)
    return spec, folder / "out", run(spec, folder / "out", "--workers", "2", timeout=600)


@pytest.mark.timeout(700)
def test_a_campaign_flies_each_run_on_its_own_vehicle_in_its_sampled_conditions(flown):
    spec, out, proc = flown
    assert proc.returncode == 0, proc.stderr
    assert "2 runs of paper_grasp.toml on builtin; embedded Dask LocalCluster: 2 workers" in proc.stderr
    frame = table(out)
    assert list(frame["status"]) == ["ok", "ok"] and list(frame["attempts"]) == [1, 1]
    assert set(frame["backend"]) == {"builtin"} and frame["worker"].nunique() == 2
    parsed = load_spec(spec)
    recs = records(out)
    for r in range(2):
        seed, values = sample_run(parsed, r)
        assert recs[r]["params"] == values and int(frame["seed"][r]) == seed
    # both flew at once, each on its own vehicle, ports and MAVSDK connection
    attempts = [json.loads(line) for line in (out / "attempts.jsonl").read_text().splitlines()]
    start = {a["run"]: a["time"] for a in attempts if a["event"] == "started"}
    end = {a["run"]: a["time"] for a in attempts if a["event"] == "ok"}
    assert max(start.values()) < min(end.values())
    # the wind is in the flight: hovering at the plan's first point the vehicle leans into it
    for r in range(2):
        log = open_log(out / "runs" / f"run-{r:06d}" / "flight.mcap")
        lean = _hover_lean_from_deg(log)
        wind_from = float(frame["wind.from_deg"][r])
        assert abs((lean - wind_from + 180.0) % 360.0 - 180.0) < 20.0, (r, lean, wind_from)


def _hover_lean_from_deg(log) -> float:
    """Where the thrust leans during the last 2 s of the hover before OFFBOARD, deg clockwise
    from north (the direction the mean wind must come from for the vehicle to hold its place)."""
    status = log.frame("vehicle_status", fields=["timestamp", "nav_state"])
    offboard_us = float(status["timestamp"][status["nav_state"] == 14].iloc[0])
    att = log.frame("vehicle_attitude", fields=["timestamp", "q[0]", "q[1]", "q[2]", "q[3]"])
    hover = att[(att["timestamp"] > offboard_us - 2.2e6) & (att["timestamp"] < offboard_us - 0.2e6)]
    w, x, y, z = (hover[f"q[{i}]"].to_numpy() for i in range(4))
    # -(body z) in NED, body FRD -> NED (w-first): the thrust's direction
    north = -(2.0 * (x * z + w * y))
    east = -(2.0 * (y * z - w * x))
    return math.degrees(math.atan2(east.mean(), north.mean())) % 360.0


@pytest.mark.timeout(700)
def test_the_same_spec_flies_the_same_run_again_to_the_bit(flown):
    """Run 1 (the miss) flown again from the spec alone, in this process without Dask: the same
    flight and the same numbers as on the campaign's worker."""
    spec, out, _ = flown
    parsed = load_spec(spec)
    again = run_task(build_request(parsed, prepare_inputs(parsed), "again", 1, 1))
    assert again.outcome.status == "ok", again.outcome.message
    row = table(out).iloc[1]
    assert again.outcome.sim_s == row["sim_s"]
    assert {k: again.metrics[k] for k in METRICS} == {k: row[k] for k in METRICS}
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "again.mcap"
        log.write_bytes(again.outcome.files["flight.mcap"])
        mine = open_log(log).frame("vehicle_local_position", fields=FIELDS)
        theirs = open_log(out / "runs" / "run-000001" / "flight.mcap").frame(
            "vehicle_local_position", fields=FIELDS)
        assert len(mine) > 1000 and mine.equals(theirs)


@pytest.mark.timeout(700)
def test_each_runs_verdict_is_what_flatuav_report_says_of_its_log(flown, tmp_path):
    _, out, _ = flown
    frame = table(out)
    verdicts = []
    for _, row in frame.iterrows():
        folder = out / "runs" / f"run-{int(row['run']):06d}"
        said_json = tmp_path / f"{int(row['run'])}.json"
        proc = subprocess.run([sys.executable, "-m", "flatuav", "report", str(folder / "flight.mcap"),
                               "--plan", str(out / "plan.json"), "-o", str(said_json.with_suffix(".html")),
                               "--json", str(said_json)],
                              capture_output=True, text=True, timeout=300, cwd=REPO)
        assert proc.returncode == 0, proc.stderr
        said = json.loads(said_json.read_text())
        kept = json.loads((folder / "SUMMARY.json").read_text())
        assert said["grasp"]["verdict"] == kept["grasp"]["verdict"] == ("PASS" if row["grasp"] else "FAIL")
        assert said["grasp"]["gripper_closest"]["distance_m"] == pytest.approx(
            row["tip_closest_approach_m"], abs=1e-9)
        assert said["grasp"]["centre_closest"]["distance_m"] == pytest.approx(
            row["closest_approach_m"], abs=1e-9)
        phases = [p["name"] for p in said["phases"]]  # on the ground in Hold, take-off, the hover
        assert phases.index("Takeoff") < phases.index("Hold", 1) < phases.index("Offboard")
        verdicts.append(said["grasp"]["verdict"])
    assert verdicts == ["PASS", "FAIL"]  # the 2.9 m/s crosswind run misses
    page = (out / "report.html").read_text()
    assert "builtin" in page and "50.0 %" in page


@pytest.fixture(scope="module")
def plan_json() -> bytes:
    from flatuav.examples import example_path
    from flatuav.planning.plan_io import save_plan
    from flatuav.planning.planner import plan_file

    with tempfile.TemporaryDirectory() as tmp:
        return save_plan(plan_file(example_path("paper_grasp")).plan, Path(tmp) / "p.json").read_bytes()


def request(plan_json: bytes, **changes) -> RunRequest:
    fields = {"campaign": "test", "run": 0, "attempt": 1, "seed": 17, "backend": "builtin",
              "inputs": {"plan.json": plan_json}, "params": {},
              "conditions": FlightConditions(seed=17), "options": {"hover_s": 1.0}}
    fields.update(changes)
    return RunRequest(**fields)


@pytest.mark.timeout(600)
def test_what_ends_a_run_failed_and_what_is_an_error(plan_json, tmp_path):
    lost = run_task(request(plan_json, params={"gains.sm_pitch_d": 0.5, "gains.sm_roll_d": 0.5}))
    out = lost.outcome  # the sampled gains reach the vehicle's controller: it loses control
    assert (out.status, out.retryable) == ("failed", False)
    assert out.message.startswith("lost control: tilt ") and out.log == "flight.mcap"
    assert lost.metrics["grasp"] is False and lost.summary is not None
    # the vehicle's clock reaches the simulated timeout before it has landed
    late = run_task(request(plan_json, sim_timeout_s=20.0)).outcome
    assert late.status == "failed" and late.sim_s == pytest.approx(20.0)
    assert late.message.startswith("timeout: the flight did not finish within 20 s simulated")
    log = tmp_path / "late.mcap"
    log.write_bytes(late.files["flight.mcap"])
    assert open_log(log).duration_s <= 20.0 + 1e-6  # kept, readable, up to where it stopped
    # the wall-clock watchdog sets the cancel flag: the vehicle stops mid-flight, an error flown
    # again. This one hovers 300 s simulated first (about 6 s wall at the lockstep's 53x on an idle
    # machine, longer under load), so 1 s of wall clock always ends it in the hover (a 20 s hover
    # was flown through at load 7: 35.7 s simulated in that second)
    slow = run_task(request(plan_json, wall_timeout_s=1.0, options={"hover_s": 300.0})).outcome
    assert (slow.status, slow.retryable) == ("error", True)
    assert slow.message == "stopped: wall-clock watchdog: the run took longer than 1 s"
    assert 0.0 < slow.sim_s < 300.0
    bad = run_task(request(plan_json, inputs={"plan.json": plan_json,
                                              "gains.toml": b"[position]\nkp = 'high'\n"})).outcome
    assert (bad.status, bad.retryable) == ("error", False) and "gains.toml" in bad.message


@pytest.mark.timeout(600)
def test_the_built_in_vehicle_flies_the_position_loops_disturbance_observer(plan_json):
    # a steady 3 m/s crosswind across the plan (it flies north), the example's stiffer loop; the
    # vehicle's controller is hil.controllers.core's, so the observer's gains reach it and cancel
    # the wind's horizontal drag: the centre passes the grip point closer by a fifth or more (in
    # calm air both pass within 3 mm), the gripper tip closer too
    stiff = {"gains.pos_kp": 4.0, "gains.pos_kd": 4.0, "gains.pos_ki": 1.5}
    wind = FlightConditions(seed=17, wind_mean_m_s=3.0, wind_from_deg=90.0)
    flights = {bw: run_task(request(plan_json, conditions=wind, params={**stiff, "gains.pos_dob_bw": bw}))
               for bw in (0.0, 20.0)}
    assert all(f.outcome.status == "ok" for f in flights.values())
    with_dob, without = flights[20.0].metrics, flights[0.0].metrics
    assert with_dob["closest_approach_m"] < 0.8 * without["closest_approach_m"]
    assert with_dob["tip_closest_approach_m"] < without["tip_closest_approach_m"]
