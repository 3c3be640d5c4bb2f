"""A PLAN.json with exactly the documented v1 columns, as another tool would write it, goes through
`flatuav export`, `flatuav replay --save` and `flatuav report` like the planner's own full plan."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flatuav.cli import main
from flatuav.firmware_bridge.mission_io import read_mission_json
from flatuav.planning.plan_io import DERIVED_COLUMNS, REQUIRED_COLUMNS, load_plan, save_plan
from flatuav.planning.planner import plan_file

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "obstacle_grasp.toml"
SITL = "ulog/px4sih__mission_offboard.ulg"
V1_COLUMNS = ("t", "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az", "yaw", "arm_angle", "gripper")


@pytest.fixture(scope="module")
def plans(tmp_path_factory) -> tuple[Path, Path]:
    """(the planner's full PLAN.json, the same plan written with only the v1 columns)."""
    out = tmp_path_factory.mktemp("v1")
    full = save_plan(plan_file(EXAMPLE).plan, out / "full.json")
    doc = json.loads(full.read_text())
    task = doc["task"]
    minimal = {  # another tool: its own key order and layout, no constraints/spline/vehicle
        "version": 1,
        "format": "flatuav-plan",
        "frame": "NED",
        "rate_hz": 50,
        "samples": {c: doc["samples"][c] for c in V1_COLUMNS},
        "task": {k: task[k] for k in ("home", "grip_point", "grip_time_s", "obstacles",
                                      "grip_tolerance_m")},
    }
    path = out / "v1.json"
    path.write_text(json.dumps(minimal, indent=2))
    return full, path


def test_required_columns_are_the_documented_v1_set(plans) -> None:
    full, minimal = plans
    assert REQUIRED_COLUMNS == V1_COLUMNS
    plan, ref = load_plan(minimal), load_plan(full)
    assert set(plan.derived_columns) == set(DERIVED_COLUMNS) and ref.derived_columns == ()
    # np.gradient at 50 Hz against the planner's exact chain-rule columns. Measured on this plan:
    # arm_rate max error 2.4e-4 rad/s of 0.67; jerk max error 0.67 / 0.14 / 0.74 m/s^3 of peaks
    # 13.0 / 6.6 / 14.6 (5 %, 2 %, 5 %), RMS error 2.2 / 1.1 / 1.7 % of the column's RMS. The
    # bounds leave ~1.5x of that; a first-order difference (half a sample late) breaks them.
    assert np.abs(plan.samples["yaw_rate"] - ref.samples["yaw_rate"]).max() <= 1e-9
    for name, max_tol, rms_tol in (("arm_rate", 1e-3, 1e-3), ("jx", 0.08, 0.035),
                                   ("jy", 0.08, 0.035), ("jz", 0.08, 0.035)):
        err = plan.samples[name] - ref.samples[name]
        peak = np.abs(ref.samples[name]).max()
        rms = np.sqrt(np.mean(ref.samples[name] ** 2))
        assert peak > 0.1, (name, peak)  # the column moves: a relative bound means something
        assert np.abs(err).max() <= max_tol * peak, (name, np.abs(err).max(), peak)
        assert np.sqrt(np.mean(err**2)) <= rms_tol * rms, (name, np.sqrt(np.mean(err**2)), rms)
    # derived columns are not written back: load + save keeps the file's own columns
    again = save_plan(plan, minimal.with_name("again.json"))
    assert list(json.loads(again.read_text())["samples"]) == list(V1_COLUMNS)
    assert save_plan(ref, full.with_name("full2.json")).read_bytes() == full.read_bytes()


def test_export_of_the_v1_plan_gives_the_full_plans_mission(plans, tmp_path, capsys) -> None:
    full, minimal = plans
    for name, plan in (("full", full), ("v1", minimal)):
        assert main(["export", str(plan), "--mission-json", str(tmp_path / f"{name}.json"),
                     "--offboard", str(tmp_path / f"{name}.csv")]) == 0, capsys.readouterr().err
    a, b = read_mission_json(tmp_path / "full.json"), read_mission_json(tmp_path / "v1.json")
    assert len(a) == len(b) > 5
    assert [i.command for i in a] == [i.command for i in b]
    lat_lon_alt = lambda items: np.array([[i.x, i.y, i.z] for i in items], dtype=float)  # noqa: E731
    np.testing.assert_allclose(lat_lon_alt(b), lat_lon_alt(a), atol=1.0)  # degE7 (~1 cm), m
    off_a = np.loadtxt(tmp_path / "full.csv", delimiter=",", comments="#", skiprows=2)
    off_b = np.loadtxt(tmp_path / "v1.csv", delimiter=",", comments="#", skiprows=2)
    np.testing.assert_allclose(off_b, off_a, atol=1e-6)


def test_replay_saves_the_v1_plan_like_the_full_one(plans, sample_data, tmp_path) -> None:
    full, minimal = plans
    rerun = str(Path(sys.executable).with_name("rerun"))
    counts = []
    for name, plan in (("full", full), ("v1", minimal)):
        rrd = tmp_path / f"{name}.rrd"
        assert main(["replay", str(sample_data / SITL), "--plan", str(plan), "--save", str(rrd)]) == 0
        text = subprocess.run([rerun, "rrd", "print", str(rrd)], capture_output=True, text=True,
                              check=True, timeout=120).stdout
        rows = re.findall(r"with (\d+) rows .* - /world/plan/position - data columns", text)
        counts.append(sum(int(r) for r in rows))
    assert counts[0] == counts[1] == len(load_plan(minimal).samples["t"])


def test_report_of_the_v1_plan_tracks_like_the_full_one(plans, sample_data, tmp_path) -> None:
    full, minimal = plans
    docs = []
    for name, plan in (("full", full), ("v1", minimal)):
        out = tmp_path / f"{name}.html"
        assert main(["report", str(sample_data / SITL), "--plan", str(plan), "-o", str(out),
                     "--json", str(tmp_path / f"{name}.json")]) == 0
        assert "grip point" in out.read_text()
        docs.append(json.loads((tmp_path / f"{name}.json").read_text()))
    assert docs[0]["tracking"] is not None
    assert docs[1]["tracking"] == docs[0]["tracking"]
    assert docs[1]["plan"] == docs[0]["plan"]


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("grip_point", "north", "task.grip_point must be [x, y, z] NED m"),
        ("grip_time_s", [3.0], "task.grip_time_s must be a finite number"),
        ("limits", {"speed_m_s": -1.0}, "task.limits.speed_m_s must be positive"),
        # optional since the plan aims at the grip point within its own tolerance (issue 19)
        ("grip_planning_tolerance_m", -0.005, "task.grip_planning_tolerance_m must be positive"),
        ("grip_planning_tolerance_m", 0.5,
         "task.grip_planning_tolerance_m = 0.5 m exceeds task.grip_tolerance_m = 0.05 m"),
        ("obstacles", [{"kind": "cone", "center": [0, 0, 0], "radius_m": 1}],
         "task.obstacles[0].kind must be 'sphere' or 'cylinder'"),
    ],
)
def test_a_wrong_task_field_is_one_line_naming_it(plans, tmp_path, capsys, field, value, message) -> None:
    _, minimal = plans
    doc = json.loads(minimal.read_text())
    doc["task"][field] = value
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    assert main(["export", str(bad), "--mission-json", str(tmp_path / "m.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "m.json").exists()


def test_a_plan_records_every_bound_the_planner_knows(plans) -> None:
    """PLAN.json's task.limits and the planner's Limits name the same bounds (one list, no drift)."""
    from dataclasses import fields

    from flatuav.planning.limits import Limits
    from flatuav.planning.plan_io import PlanLimits

    assert [f.name for f in fields(PlanLimits)] == [f.name for f in fields(Limits)]
    limits = Limits(speed_m_s=3.0, jerk_m_s3=20.0, yaw_rate_rad_s=1.0)
    assert PlanLimits.from_limits(limits).to_dict() == {
        k: v for k, v in vars(limits).items() if v is not None}


def test_the_home_is_a_checked_geodetic_point(plans, tmp_path, capsys) -> None:
    from flatuav.geodesy import Home

    full = load_plan(plans[0])
    assert isinstance(full.task.home, Home)
    doc = json.loads(plans[0].read_text())
    doc["task"]["home"]["lat_deg"] = 91.0
    bad = tmp_path / "far_north.json"
    bad.write_text(json.dumps(doc))
    assert main(["export", str(bad), "--mission", str(tmp_path / "m.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith("task.home.lat_deg must be in [-90, 90], got 91.0") and "\n" not in err
    assert not (tmp_path / "m.json").exists()
