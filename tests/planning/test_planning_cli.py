"""``flatuav plan``: PLAN.json/CSV/PNG outputs of the paper example, and bad inputs -> exit 2."""

from __future__ import annotations

import contextlib
import csv
import io
import json
from pathlib import Path

import numpy as np
import pytest

from flatuav.cli import main
from flatuav.planning.plan_io import FLATNESS_COLUMNS, PLANNER_COLUMNS, REQUIRED_COLUMNS, load_plan

REPO = Path(__file__).resolve().parents[2]
PAPER = REPO / "examples" / "paper_grasp.toml"


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    out = tmp_path_factory.mktemp("plan")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(
            [
                "plan",
                str(PAPER),
                "-o",
                str(out / "plan.json"),
                "--csv",
                str(out / "plan.csv"),
                "--plot",
                str(out / "fig"),
            ]
        )
    return code, out, buf.getvalue()


def test_plan_json_has_every_column_at_50_hz(planned) -> None:
    code, out, _ = planned
    assert code == 0
    plan = load_plan(out / "plan.json")
    assert list(plan.samples) == list(PLANNER_COLUMNS) and plan.derived_columns == ()
    assert set(REQUIRED_COLUMNS) | set(FLATNESS_COLUMNS) <= set(PLANNER_COLUMNS)
    assert plan.frame == "NED" and plan.rate_hz == 50.0
    dt = np.diff(plan.samples["t"])
    np.testing.assert_allclose(dt[:-1], 0.02, atol=1e-9)
    assert 0 < dt[-1] <= 0.02 + 1e-9
    start, end = plan.position_ned_m[[0, -1]]
    np.testing.assert_allclose(start, plan.task.start_ned_m, atol=1e-6)
    np.testing.assert_allclose(end, plan.task.end_ned_m, atol=1e-6)
    np.testing.assert_allclose(plan.velocity_ned_m_s[[0, -1]], 0.0, atol=1e-6)  # rest to rest


def test_gripper_closes_at_the_grip_point(planned) -> None:
    _, out, _ = planned
    plan = load_plan(out / "plan.json")
    t, grip = plan.samples["t"], plan.samples["gripper"]
    t_grip = plan.task.grip_time_s
    assert set(np.unique(grip)) == {0.0, 1.0}
    assert np.all(grip[t < t_grip - 1e-9] == 0) and np.all(grip[t >= t_grip] == 1)
    first_closed = int(np.argmax(grip == 1))
    pos = plan.position_ned_m[first_closed]
    # at 50 Hz and the slow approach speed the first closed sample is within tolerance + one step
    step = np.linalg.norm(plan.velocity_ned_m_s[first_closed]) * 0.02
    assert np.linalg.norm(pos - plan.task.grip_point_ned_m) <= plan.task.grip_planning_tolerance_m + step


def test_the_plan_passes_through_the_grip_point_and_leaves_the_tolerance_for_tracking(planned) -> None:
    """The example's plan aims within its planning tolerance (default 5 mm: a tenth of the task's
    5 cm), recorded in PLAN.json and certified as the grip_distance bound; the line says what is
    left of the task's tolerance for tracking."""
    _, out, stdout = planned
    doc = json.loads((out / "plan.json").read_text())["task"]
    assert doc["grip_tolerance_m"] == 0.05 and doc["grip_planning_tolerance_m"] == 0.005
    plan = load_plan(out / "plan.json")
    assert plan.task.grip_planning_tolerance_m == 0.005
    entry = plan.constraints["grip_distance"]
    assert entry.limit == 0.005 and entry.holds
    # the NLP aims at 90 % of the planning tolerance (4.5 mm); and independently of the planner's
    # own number, the 50 Hz samples (3.9 cm apart at the grip's 1.95 m/s) joined by straight lines
    assert plan.task.grip_miss_m == pytest.approx(0.0045, abs=2e-4)
    assert entry.worst == pytest.approx(plan.task.grip_miss_m, abs=1e-9)
    from flatuav.analysis.metrics_grasp import closest_approach

    near = closest_approach(plan.samples["t"], plan.position_ned_m, plan.task.grip_point_ned_m)
    assert near.distance_m <= 0.005 and near.t_s == pytest.approx(plan.task.grip_time_s, abs=0.02)
    left = (0.05 - plan.task.grip_miss_m) * 100
    assert "planning tolerance 0.5 cm" in stdout and f"{left:.2f} cm of the task's 5 cm" in stdout


def test_plan_reports_both_durations_and_both_grip_misses(planned) -> None:
    _, out, stdout = planned
    plan = load_plan(out / "plan.json")
    timing = plan.task.timing
    assert (
        timing.uniform_scaling_duration_s
        > timing.duration_s
        == pytest.approx(plan.duration_s)
    )
    assert plan.task.grip_miss_m <= 0.005 < 0.05 < plan.task.paper_grip_miss_m
    # the paper's own curve under the same bounds
    paper_uniform = timing.paper_curve_uniform_scaling_duration_s
    assert paper_uniform > timing.paper_curve_duration_s > 0
    assert f"uniform scaling {paper_uniform:.2f} s" in stdout
    assert f"{plan.duration_s:.2f} s" in stdout
    assert f"{timing.uniform_scaling_duration_s:.2f} s" in stdout
    assert f"misses it by {plan.task.paper_grip_miss_m * 100:.1f} cm" in stdout
    for name in (
        "speed",
        "climb_rate",
        "descent_rate",
        "accel",
        "grip_distance",
        "thrust_max",
        "tilt",
        "arm_angle_max",
    ):
        entry = plan.constraints[name]
        assert entry.worst <= entry.limit if entry.kind == "upper" else entry.worst >= entry.limit
        assert entry.holds and entry.margin >= 0
        assert name in stdout
    dyn = plan.task.dynamics_1khz  # flatness feasibility on the 1 kHz grid, reported apart
    assert {"thrust_min", "thrust_max", "rotor_force_max", "rotor_force_min", "tilt"} <= set(dyn)
    assert all("1000 Hz" in e.method for e in dyn.values())
    if not all(e.holds for e in dyn.values()):
        assert "jerk_m_s3" in stdout
    # the plan's rotor-force rows are the flatness map at the plan's own samples
    forces = np.column_stack([plan.samples[f"rotor_force_{i}_n"] for i in range(1, 5)])
    assert plan.constraints["rotor_force_max"].worst == pytest.approx(forces.max())
    assert plan.constraints["rotor_force_min"].worst == pytest.approx(forces.min())
    assert plan.spline["degree"] == 3 and plan.spline["paper"]["degree"] == 3
    assert np.array(plan.spline["control_points"]).shape[1] == 5
    assert plan.vehicle.arm_length_m > 0


def test_csv_matches_the_plan(planned) -> None:
    _, out, _ = planned
    plan = load_plan(out / "plan.json")
    with (out / "plan.csv").open() as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == list(plan.samples)
    assert len(rows) - 1 == len(plan.samples["t"])
    col = rows[0].index("z")
    np.testing.assert_allclose(
        [float(r[col]) for r in rows[1:]], plan.samples["z"], rtol=1e-8, atol=1e-8
    )


@pytest.mark.parametrize("name", ["plan_path.png", "plan_speed.png"])
def test_plots_are_png_files(planned, name: str) -> None:
    _, out, _ = planned
    data = (out / "fig" / name).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


GOOD = PAPER.read_text()
BAD = {
    "malformed": GOOD.replace("[limits]", "[limits"),
    "missing field": GOOD.replace("end = [14.0, 0.0, -10.0]\n", ""),
    "nan": GOOD.replace("grip = [7.0, 0.0, -0.5]", "grip = [7.0, nan, -0.5]"),
    "wrong type": GOOD.replace("accel_m_s2 = 5.0", 'accel_m_s2 = "fast"'),
    "knots": GOOD.replace(
        "n_control_points = 10", "n_control_points = 5\nknots = [0, 0, 0, 0, 0.7, 0.3, 1, 1, 1]"
    ),
    "coincident": GOOD.replace('mode = "optimize"', 'mode = "paper"')
    .replace("n_control_points = 10\n", "")
    .replace("[4.0, 0.0, -2.0]", "[2.0, 0.0, -5.3]"),
    "paper misses grip": GOOD.replace('mode = "optimize"', 'mode = "paper"').replace(
        "n_control_points = 10\n", ""
    ),
    "grip in clearance": GOOD
    + '\n[[obstacles]]\nkind = "sphere"\ncenter = [7.0, 0.0, -1.2]\nradius_m = 0.4\n',
    "arm out of range": GOOD.replace("arm_grip_deg = 0.0", "arm_grip_deg = 120.0"),
    "arm rate above vehicle": GOOD.replace(
        "accel_m_s2 = 5.0", "accel_m_s2 = 5.0\narm_rate_rad_s = 10.0"
    ),
    "rest stops the tangent": GOOD.replace("rest_derivatives = 0", "rest_derivatives = 1"),
    "tilt cannot hold": GOOD.replace("accel_m_s2 = 5.0", "accel_m_s2 = 8.0").replace(
        "jerk_m_s3 = 30.0", "# no jerk bound"
    ),
}
EXPECT = {
    "malformed": "malformed TOML",
    "missing field": "[task].end is missing",
    "nan": "[task].grip[1] must be finite",
    "wrong type": "[limits].accel_m_s2 must be a number",
    "knots": "[path].knots: knots must be non-decreasing",
    "coincident": "coincides with",
    "paper misses grip": "from the fixed path of mode 'paper'",
    "grip in clearance": "[task].grip is",
    "arm out of range": "[profile].arm_grip_deg = 120",
    "arm rate above vehicle": "[limits].arm_rate_rad_s = 10 exceeds",
    "rest stops the tangent": "[path].rest_derivatives = 1 stops the path's tangent",
    "tilt cannot hold": "the bounds cannot all hold, the plan breaks tilt",
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_is_one_line_and_exit_2(tmp_path: Path, capsys, case: str) -> None:
    spec = tmp_path / "task.toml"
    spec.write_text(BAD[case])
    code = main(["plan", str(spec), "-o", str(tmp_path / "plan.json")])
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert EXPECT[case] in err and str(spec) in err
    assert not (tmp_path / "plan.json").exists()


@pytest.mark.parametrize("target", ["missing.toml", "."])
def test_missing_or_directory_spec(tmp_path: Path, capsys, target: str) -> None:
    code = main(["plan", str(tmp_path / target), "-o", str(tmp_path / "p.json")])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_paper_mode_keeps_the_papers_control_points(tmp_path: Path, capsys) -> None:
    spec = tmp_path / "paper_mode.toml"
    text = GOOD.replace('mode = "optimize"', 'mode = "paper"').replace(
        "n_control_points = 10\n", ""
    )
    spec.write_text(text.replace("grip_tolerance_m = 0.05", "grip_tolerance_m = 0.2"))
    assert main(["plan", str(spec), "-o", str(tmp_path / "plan.json")]) == 0
    plan = load_plan(tmp_path / "plan.json")
    cps = np.array(plan.spline["control_points"])[:, :3]
    np.testing.assert_allclose(cps, plan.spline["paper"]["control_points"])
    assert plan.task.grip_miss_m == pytest.approx(plan.task.paper_grip_miss_m)
    assert plan.task.timing.duration_s == pytest.approx(plan.task.timing.paper_curve_duration_s)
    assert "mode 'paper'" not in capsys.readouterr().err


@pytest.mark.parametrize("example", ["paper_grasp.toml", "obstacle_grasp.toml"])
def test_shipped_examples_hold_the_flatness_map_at_1khz(example: str) -> None:
    """The examples are what `make demo` flies: thrust, rotor forces and tilt must hold on the
    1 kHz grid too, not only at the 50 Hz plan samples (hence their jerk bound / quartic path)."""
    from flatuav.planning.planner import plan_file

    result = plan_file(Path(__file__).resolve().parents[2] / "examples" / example)
    dyn = result.plan.task.dynamics_1khz
    assert {"rotor_force_max", "rotor_force_min", "thrust_max", "tilt"} <= set(dyn)
    broken = {name: entry.worst for name, entry in dyn.items() if not entry.holds}
    assert not broken
