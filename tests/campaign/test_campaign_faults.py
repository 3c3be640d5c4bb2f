"""A campaign stopped or broken while it flies: Ctrl-C (SIGINT) and SIGKILL of the whole campaign
lose no finished run and the same command flies the rest, the runs in flight again, each counted
once; a Dask worker killed mid-run has its run flown again on another worker, counted once."""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest
from campaign_helpers import (
    attempt_events,
    committed,
    gone,
    records,
    run,
    session_processes,
    start,
    table,
    wait_for,
    worker_processes,
    write_spec,
)

pytestmark = pytest.mark.realtime  # signals sent at set moments, on the wall clock

def spec_file(folder: Path, runs: int, hold_s: float = 60.0) -> Path:
    """Runs of about a minute of simulated flight (the hold), so a signal lands while runs fly."""
    return write_spec(folder, runs, hold_s, vary='"gains.pos_kp" = { uniform = [1.4, 1.8] }\n',
                      seed=9)


def flying(out: Path) -> set[int]:
    """Runs that have started and are not committed yet."""
    started = {e["run"] for e in attempt_events(out) if e["event"] == "started"}
    return started - set(committed(out))


def check_each_run_once(out: Path, runs: int) -> None:
    frame = table(out)
    assert list(frame["run"]) == list(range(runs))  # every run, each once
    assert set(frame["status"]) == {"ok"}
    assert not list((out / "runs").glob(".*partial*"))  # no half-written run folder


@pytest.mark.timeout(900)
@pytest.mark.parametrize("signal_number", [signal.SIGINT, signal.SIGKILL], ids=["SIGINT", "SIGKILL"])
def test_a_stopped_campaign_resumes_losing_nothing_counting_nothing_twice(tmp_path, signal_number):
    spec = spec_file(tmp_path, runs=4)
    out = tmp_path / "out"
    proc = start(spec, out, "--workers", "2")
    try:
        wait_for(lambda: len(committed(out)) >= 1 and flying(out), 300, "a committed run and one in flight")
        kept_before = set(committed(out))
        proc.send_signal(signal_number)
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    if signal_number == signal.SIGINT:
        assert proc.returncode == 130
        last = stderr.strip().splitlines()[-1]
        assert last.startswith("error: interrupted by SIGINT: kept ") and "runs committed; the same " \
            "command resumes" in last, stderr
        assert "Traceback" not in stderr
    else:
        assert proc.returncode == -signal.SIGKILL
    # the workers die with the campaign: nothing of its session is left running
    wait_for(lambda: not session_processes(proc.pid), 30, "the campaign's processes to end")
    kept = set(committed(out))
    assert kept >= kept_before  # no finished run lost
    first = attempt_events(out)[0]["session"]
    stopped = {e["run"] for e in attempt_events(out) if e["event"] == "started"} - kept
    assert stopped  # runs were in flight when it stopped
    again = run(spec, out, "--workers", "2")
    assert again.returncode == 0, again.stderr
    check_each_run_once(out, 4)
    recs = records(out)
    for r in stopped:  # flown again; the stopped attempt is on record
        assert recs[r]["session"] != first
        assert [a["status"] for a in recs[r]["attempts"]] == ["interrupted", "ok"]
    for r in kept:
        assert recs[r]["session"] == first and len(recs[r]["attempts"]) == 1


@pytest.mark.timeout(900)
def test_a_worker_killed_mid_run_has_its_run_flown_elsewhere_once(tmp_path):
    spec = spec_file(tmp_path, runs=4, hold_s=120.0)
    out = tmp_path / "out"
    proc = start(spec, out, "--workers", "2")
    try:
        wait_for(lambda: len(flying(out)) >= 2, 300, "both workers flying a run")
        workers = worker_processes(proc.pid)
        assert len(workers) == 2, workers
        os.kill(workers[0], signal.SIGKILL)
        t_kill = time.time()
        stdout, stderr = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, stderr
    assert gone(workers[0])
    check_each_run_once(out, 4)
    recs = records(out)
    # the run the worker flew is flown again; one waiting on it (never started) is only sent again
    retried = [r for r in recs.values() if any(a["status"] == "error" for a in r["attempts"])]
    assert len(retried) == 1, json.dumps([r["attempts"] for r in recs.values()], indent=0)
    for r in recs.values():
        if r is not retried[0] and len(r["attempts"]) > 1:
            assert [a["status"] for a in r["attempts"]] == ["not started", "ok"]
            assert r["attempts"][0]["message"].startswith("not started: the worker it waited on")
    first, second = retried[0]["attempts"]
    assert first["status"] == "error" and "worker running it was lost (KilledWorker)" in first["message"]
    assert second["status"] == "ok" and second["worker"] != first.get("worker")
    assert f"run {retried[0]['run']}: attempt 1 ended in an infrastructure error" in stderr
    assert table(out).set_index("run").loc[retried[0]["run"], "attempts"] == 2
    starts = [e for e in attempt_events(out) if e["event"] == "started" and e["run"] == retried[0]["run"]]
    assert len(starts) == 2 and starts[0]["time"] < t_kill < starts[1]["time"]
