"""The backend contract and the closed-loop backend, one run at a time without Dask: timeouts in
simulated time, the wall-clock watchdog behind them, the cancel flag, bad inputs, and what the
vehicle says when a flight does not finish."""

from __future__ import annotations

import pickle
import tempfile
from pathlib import Path

import pytest

from flatuav.campaign.backend import BACKENDS, CancelFlag, RunOutcome, RunRequest
from flatuav.campaign.backend_closed_loop import fly_run
from flatuav.campaign.worker import run_task
from flatuav.hil.conditions import FlightConditions


@pytest.fixture(scope="module")
def plan_json() -> bytes:
    from flatuav.examples import example_path
    from flatuav.planning.plan_io import save_plan
    from flatuav.planning.planner import plan_file

    with tempfile.TemporaryDirectory() as tmp:
        return save_plan(plan_file(example_path("paper_grasp")).plan, Path(tmp) / "p.json").read_bytes()


def request(plan_json: bytes, **changes) -> RunRequest:
    fields = {"campaign": "test", "run": 3, "attempt": 1, "seed": 17, "backend": "closed-loop",
              "inputs": {"plan.json": plan_json}, "params": {},
              "conditions": FlightConditions(seed=17), "options": {"hold_s": 1.0}}
    fields.update(changes)
    return RunRequest(**fields)


def test_a_flight_longer_than_its_simulated_timeout_did_not_finish(plan_json):
    out = fly_run(request(plan_json, sim_timeout_s=5.0))
    assert out.status == "failed" and not out.retryable
    assert out.message == "timeout: the flight did not finish within 5 s simulated"
    assert out.sim_s == pytest.approx(5.0) and out.log == "flight.mcap"


def test_a_flight_that_loses_control_says_so_in_its_log(plan_json, tmp_path):
    out = fly_run(request(plan_json, params={"gains.sm_pitch_d": 0.5, "gains.sm_roll_d": 0.5}))
    assert out.status == "failed" and out.message.startswith("lost control: tilt ")
    log = tmp_path / "flight.mcap"
    log.write_bytes(out.files["flight.mcap"])
    from flatuav.logs import open_log

    texts = list(open_log(log).messages["text"])
    assert texts[0] == "closed-loop: take-off" and texts[-1] == out.message  # the vehicle's words


def test_the_cancel_flag_and_the_watchdog_stop_a_run_as_a_retryable_error(plan_json):
    stopped = request(plan_json)
    stopped.cancel.set("the campaign was stopped")
    out = fly_run(stopped)
    assert (out.status, out.retryable, out.message) == ("error", True,
                                                        "stopped: the campaign was stopped")
    slow = request(plan_json, wall_timeout_s=1e-6, options={"hold_s": 600.0})
    result = run_task(slow)  # the watchdog fires before the flight ends
    assert result.outcome.status == "error" and result.outcome.retryable
    assert "wall-clock watchdog" in result.outcome.message and result.summary is None


def test_a_bad_input_is_an_error_not_retried(plan_json):
    out = fly_run(request(plan_json, inputs={"plan.json": plan_json,
                                             "gains.toml": b"[position]\nkp = 'high'\n"}))
    assert out.status == "error" and not out.retryable and "gains.toml" in out.message


def test_a_run_is_analysed_with_the_reports_code(plan_json):
    result = run_task(request(plan_json))
    assert result.outcome.status == "ok" and result.summary["format"] == "flatuav-report-summary"
    grasp = result.summary["grasp"]
    assert result.metrics["tip_closest_approach_m"] == grasp["gripper_closest"]["distance_m"]
    assert result.metrics["grasp"] is (grasp["verdict"] == "PASS")
    assert [p["name"] for p in result.summary["phases"]] == ["Takeoff", "Hold", "Offboard"]


def test_the_contract_travels_and_refuses_what_it_cannot_mean(plan_json):
    flag = CancelFlag()
    flag.set("x")
    assert not pickle.loads(pickle.dumps(flag)).is_set()  # a flag arrives clear on the worker
    req = pickle.loads(pickle.dumps(request(plan_json)))
    assert req.inputs["plan.json"] == plan_json and req.conditions.seed == 17
    with pytest.raises(ValueError, match="run status must be one of ok, failed, error"):
        RunOutcome("crashed")
    with pytest.raises(ValueError, match="names log 'x.ulg', which is not in its files"):
        RunOutcome("ok", log="x.ulg")
    assert not RunOutcome("failed", retryable=True).retryable  # only an error is retried
    assert BACKENDS["closed-loop"].available() is None and BACKENDS["builtin"].available() is None


def test_a_stopped_campaign_stops_its_runs_on_any_worker(plan_json, monkeypatch):
    """On a cluster the campaign does not own (its workers outlive it), the campaign's Dask event
    reaches each flying run through the watchdog and its cancel flag."""
    from distributed import Client, Event, LocalCluster

    import flatuav.campaign.worker as worker

    monkeypatch.setattr(worker, "STOP_POLL_S", 0.1)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) \
            as cluster, Client(cluster, set_as_default=False) as client:
        name = worker.stop_event_name("test", "session")
        Event(name, client=client).set()  # the campaign stopped while this run flies 600 s more
        slow = request(plan_json, options={"hold_s": 600.0, "stop_event": name})
        result = client.submit(run_task, slow, pure=False).result(timeout=120)
    assert (result.outcome.status, result.outcome.retryable) == ("error", True)
    assert result.outcome.message == "stopped: the campaign was stopped"
    assert result.outcome.sim_s < 600.0


def test_the_hover_before_the_plan_lets_the_controller_find_the_wind(plan_json):
    """[campaign].hover_s: the vehicle hovers that long at the plan's first point; in a 1 m/s
    crosswind the SM-PID's integrators need it (docs/reference/campaign.md, "Results of the
    example campaigns")."""
    wind = FlightConditions(wind_mean_m_s=1.0, wind_from_deg=90.0, seed=17)
    short, long = (run_task(request(plan_json, conditions=wind, options={"hold_s": 1.0, "hover_s": h}))
                   for h in (5.0, 20.0))
    assert long.outcome.metrics["plan_start_s"] - short.outcome.metrics["plan_start_s"] == \
        pytest.approx(15.0)
    assert long.outcome.sim_s - short.outcome.sim_s == pytest.approx(15.0)
    tip = [r.metrics["tip_closest_approach_m"] for r in (short, long)]
    assert tip[1] < 0.03 < tip[0] and tip[1] < tip[0] / 2, tip
