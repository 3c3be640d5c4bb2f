"""``flatuav campaign`` as users run it, on an embedded Dask cluster of two real worker processes:
what it writes (runs.parquet, one folder per run, report.html) agrees with ``flatuav report`` on
each run's own log; a failed flight is a result, never retried; the same command resumes, a
larger ``runs`` adds runs, a changed spec is refused; ``--require-success`` exits 5."""

from __future__ import annotations

import json
import math
import re
import tomllib

import pytest
from campaign_helpers import attempt_events, records, run, table, write_spec

from flatuav.analysis.report import make_report
from flatuav.campaign.sampling import sample_run
from flatuav.campaign.spec import parse_spec
from flatuav.campaign.stats import wilson_interval
from flatuav.logs import open_log

COLUMNS = ["run", "seed", "status", "attempts", "worker", "backend", "gains.pos_kp",
           "plan.speed_m_s", "gains.sm_pitch_d", "sim_s", "wall_s", "tracking_rms_m",
           "closest_approach_m", "tip_closest_approach_m", "grip_time_distance_m",
           "lowest_height_m", "grasp", "message"]


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    """A 6-run campaign (two of them lose control), flown once for the module."""
    folder = tmp_path_factory.mktemp("campaign")
    spec = write_spec(folder, runs=6)
    out = folder / "out"
    proc = run(spec, out, "--workers", "2")
    return spec, out, proc


@pytest.mark.timeout(900)
def test_what_a_campaign_writes_agrees_with_each_runs_own_report(campaign, tmp_path):
    spec, out, proc = campaign
    assert proc.returncode == 0, proc.stderr
    frame = table(out)
    assert list(frame.columns) == COLUMNS
    assert list(frame["run"]) == list(range(6)) and set(frame["backend"]) == {"closed-loop"}
    parsed = parse_spec(tomllib.loads(spec.read_text()), spec)
    recs = records(out)
    for _, row in frame.iterrows():
        seed, values = sample_run(parsed, int(row["run"]))  # reproducible from (seed, run)
        assert int(row["seed"]) == seed and recs[row["run"]]["params"] == values
        assert row["gains.pos_kp"] == values["gains.pos_kp"]
        assert row["worker"].startswith("tcp://127.0.0.1:")
        folder = out / "runs" / f"run-{int(row['run']):06d}"
        summary = json.loads((folder / "SUMMARY.json").read_text())
        if values["gains.sm_pitch_d"] == 0.5:  # the vehicle lost control: a result, not retried
            assert row["status"] == "failed" and row["attempts"] == 1 and not row["grasp"]
            assert row["message"].startswith("lost control: tilt ")
            continue
        assert row["status"] == "ok" and row["attempts"] == 1
        assert row["sim_s"] > 20.0  # take-off, settling, the 7.7 s plan, the hold
        # the same log through flatuav report's own code gives the same verdict and distances
        an, _ = make_report(folder / "flight.mcap", tmp_path / f"{row['run']}.html",
                            folder / "plan.json")
        assert an.grasp.passed is bool(row["grasp"])
        assert an.grasp.tip.distance_m == pytest.approx(row["tip_closest_approach_m"], abs=1e-9)
        assert an.grasp.centre.distance_m == pytest.approx(row["closest_approach_m"], abs=1e-9)
        assert summary["grasp"]["verdict"] == ("PASS" if row["grasp"] else "FAIL")
        assert 0.2 < row["lowest_height_m"] < 1.0  # above the ground, near the 0.5 m grip
        assert row["tracking_rms_m"] < 0.3
        log = open_log(folder / "flight.mcap")  # the log is a flight log like any other
        assert {"vehicle_status", "vehicle_local_position", "arm_state"} <= {t.name for t in log.topics}
    assert sum(frame["status"] == "failed") >= 1 and sum(frame["status"] == "ok") >= 1


def test_the_report_states_the_rate_and_links_the_worst_runs(campaign):
    _, out, proc = campaign
    frame = table(out)
    hits = int(frame["grasp"].sum())
    rate = wilson_interval(hits, len(frame))
    html = (out / "report.html").read_text()
    assert f"Grasp success {rate.text()}" in html
    assert f"({hits}/6; 95 % interval {100 * rate.low:.1f}-{100 * rate.high:.1f} %)" in proc.stderr
    assert "Content-Security-Policy" in html and "<script" not in html
    assert not re.findall(r'(?:src|href)="(?:https?:)?//', html)  # self-contained
    linked = set(re.findall(r'href="runs/run-(\d{6})/report.html"', html))
    failed = {f"{r:06d}" for r in frame.loc[frame["status"] == "failed", "run"]}
    misses = {f"{r:06d}" for r in frame.loc[~frame["grasp"].astype(bool), "run"]}
    worst = {f"{r:06d}" for r in frame.sort_values("tip_closest_approach_m", ascending=False)
             .head(5)["run"]}
    assert failed | misses | worst == linked
    for run_id in linked:
        folder = out / "runs" / f"run-{run_id}"
        page = (folder / "report.html").read_text()
        assert "Grasp outcome" in page and (folder / "flight.rrd").stat().st_size > 10_000
        assert f'href="runs/run-{run_id}/flight.rrd"' in html
    for word in frame.loc[frame["status"] == "failed", "message"]:  # the vehicle's own words
        assert word in html
    assert "Spearman" in html and "What drives failure" in html
    lines = [line for line in proc.stderr.splitlines() if line.startswith("flatuav campaign: run ")]
    assert len(lines) == len(failed | misses)  # one line per failure


@pytest.mark.timeout(900)
def test_the_same_command_resumes_and_a_larger_runs_adds_runs(campaign):
    spec, out, _ = campaign
    before = table(out)
    events = len(attempt_events(out))
    again = run(spec, out, "--workers", "1", "--require-success", "1.0")
    # nothing flown again, the verdict kept; a lower bound under 1.0 (always, at n = 6) is exit 5
    assert again.returncode == 5, again.stderr
    assert "resuming" in again.stderr and "6 of 6 runs already committed (kept), 0 to fly" in again.stderr
    assert again.stderr.strip().splitlines()[-1].startswith("error: --require-success 1: the "
                                                             "success rate's lower 95 % bound is ")
    assert len(attempt_events(out)) == events
    assert table(out).equals(before)
    spec.write_text(spec.read_text().replace("runs = 6", "runs = 8"))
    more = run(spec, out, "--workers", "2")
    assert more.returncode == 0, more.stderr
    after = table(out)
    assert list(after["run"]) == list(range(8))
    assert after.head(6).drop(columns=["attempts"]).equals(before.drop(columns=["attempts"]))
    new = [e for e in attempt_events(out)[events:] if e["event"] == "started"]
    assert sorted(e["run"] for e in new) == [6, 7]  # only the new runs flew


def test_a_changed_spec_is_refused_naming_what_changed(campaign):
    spec, out, _ = campaign
    changed = spec.with_name("changed.toml")
    changed.write_text(spec.read_text().replace("[1.3, 1.9]", "[1.3, 2.0]"))
    proc = run(changed, out)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"error: -o {out} holds another campaign: [vary].gains.pos_kp changed: "
        '{"uniform": [1.3, 1.9]} -> {"uniform": [1.3, 2.0]}; only a larger [campaign].runs '
        "continues it (use another folder)"]
    fewer = spec.with_name("fewer.toml")
    fewer.write_text(re.sub(r"runs = \d+", "runs = 3", spec.read_text()))
    proc = run(fewer, out)
    assert proc.returncode == 2 and "[campaign].runs = 3 is fewer" in proc.stderr
    assert not math.isnan(table(out)["tip_closest_approach_m"].iloc[0])
