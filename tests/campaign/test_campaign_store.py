"""The campaign folder: a run is committed once by run id (a second result is dropped), a run left
in error is kept apart and replaced when it flies again, a killed commit leaves nothing behind,
and the fingerprint names what changed."""

from __future__ import annotations

import json
import os

import pytest

from flatuav.campaign.stats import wilson_interval
from flatuav.campaign.store import CampaignStore
from flatuav.errors import InputError

PRINT = {"settings": {"backend": "closed-loop", "seed": 1, "vary": {"wind.mean_m_s": {"uniform": [0, 3]}}},
         "inputs": {"task": "ab12"}, "flatuav": "0.1.0", "px4_build": None}


def record(run: int, status: str = "ok") -> dict:
    return {"run": run, "seed": 10 + run, "status": status, "params": {}, "attempts": [{}]}


def test_a_run_is_committed_once_by_its_id(tmp_path):
    store = CampaignStore(tmp_path / "c")
    assert store.open(PRINT, 5) == "new"
    assert store.commit(2, record(2), {"flight.mcap": b"first"})
    assert not store.commit(2, record(2), {"flight.mcap": b"second"})  # Dask ran it twice
    assert (store.run_dir(2) / "flight.mcap").read_bytes() == b"first"
    assert store.committed() == {2} and [r["run"] for r in store.records()] == [2]
    assert not [p for p in store.runs_dir.iterdir() if p.name.startswith(".")]


def test_a_run_left_in_error_is_kept_apart_until_it_flies(tmp_path):
    store = CampaignStore(tmp_path / "c")
    store.open(PRINT, 5)
    assert store.commit(1, record(1, "error"), {})
    assert store.committed() == set() and store.committed(errors=True) == {1}
    assert [r["status"] for r in store.records()] == ["error"]
    assert store.commit(1, record(1, "error"), {"a.txt": b"again"})  # the newer error replaces it
    assert (store.run_dir(1, True) / "a.txt").read_bytes() == b"again"
    assert store.commit(1, record(1), {})  # flown again, ok: the error record goes
    assert store.committed() == {1} and not store.run_dir(1, True).exists()


def test_a_commit_killed_halfway_leaves_nothing_the_next_one_keeps(tmp_path):
    store = CampaignStore(tmp_path / "c")
    store.open(PRINT, 5)
    dead = 2**22 + 12345  # no such process
    while True:
        try:
            os.kill(dead, 0)
            dead += 1
        except ProcessLookupError:
            break
        except PermissionError:
            dead += 1
    half = store.runs_dir / f".run-000003.partial-{dead}"
    half.mkdir()
    (half / "flight.mcap").write_bytes(b"cut")
    assert 3 not in store.committed()  # a half-written folder is no run
    assert store.commit(3, record(3), {"flight.mcap": b"whole"})
    assert not half.exists() and (store.run_dir(3) / "flight.mcap").read_bytes() == b"whole"


def test_the_fingerprint_names_what_changed(tmp_path):
    store = CampaignStore(tmp_path / "c")
    store.open(PRINT, 5)
    assert CampaignStore(tmp_path / "c").open(PRINT, 9) == "resume"  # a larger runs continues
    assert json.loads((tmp_path / "c" / "CAMPAIGN.json").read_text())["runs"] == 9
    changed = json.loads(json.dumps(PRINT))
    changed["settings"]["vary"]["wind.mean_m_s"] = {"uniform": [0, 4]}
    with pytest.raises(InputError, match=r'\[vary\].wind.mean_m_s changed: \{"uniform": \[0, 3\]\} '
                       r'-> \{"uniform": \[0, 4\]\}'):
        store.check(changed, 9)
    changed = {**PRINT, "inputs": {"task": "cd34"}}
    with pytest.raises(InputError, match="input file task changed \\(its content differs\\)"):
        store.check(changed, 9)
    added = json.loads(json.dumps(PRINT))
    added["settings"]["vary"]["wind.from_deg"] = {"uniform": [0, 360]}
    with pytest.raises(InputError, match=r"\[vary\].wind.from_deg was added"):
        store.check(added, 9)
    with pytest.raises(InputError, match="holds a campaign of 9 runs; \\[campaign\\].runs = 4 is fewer"):
        store.check(PRINT, 4)
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(InputError, match="is not empty and holds no campaign"):
        CampaignStore(tmp_path / "other").check(PRINT, 5)


@pytest.mark.parametrize(("k", "n", "low", "high"), [
    (81, 263, 0.2553, 0.3662), (15, 148, 0.0624, 0.1605), (0, 20, 0.0, 0.1611), (1, 29, 0.0061, 0.1718)])
def test_the_wilson_interval_matches_published_values(k, n, low, high):
    # the worked examples of Newcombe (1998), Statistics in Medicine 17:857, method 3 (Wilson)
    rate = wilson_interval(k, n)
    assert (rate.low, rate.high) == (pytest.approx(low, abs=1e-4), pytest.approx(high, abs=1e-4))
