"""Task spec TOML: parsing of the examples, every bad input named, obstacle distances."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from flatuav.errors import InputError
from flatuav.planning.spec import Obstacle, load_task

REPO = Path(__file__).resolve().parents[2]

BASE = """
[task]
mode = "paper"
start = [0.0, 0.0, -10.0]
grip = [7.0, 0.0, -0.5]
grip_tolerance_m = 0.2
end = [14.0, 0.0, -10.0]

[path]
degree = 3
control_points = [[2.0, 0.0, -5.3], [4.0, 0.0, -2.0], [6.0, 0.0, -0.6],
                  [8.0, 0.0, -0.6], [10.0, 0.0, -2.0], [12.0, 0.0, -5.3]]

[limits]
speed_m_s = 4.0
"""


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "task.toml"
    path.write_text(text)
    return path


def test_paper_example_is_in_ned_with_height_negated() -> None:
    spec = load_task(REPO / "examples" / "paper_grasp.toml")
    assert spec.mode == "optimize"
    assert spec.start_ned_m == (0.0, 0.0, -10.0)
    assert spec.grip_ned_m == (7.0, 0.0, -0.5)
    assert spec.end_ned_m == (14.0, 0.0, -10.0)
    assert spec.path.control_points_ned_m[0] == (2.0, 0.0, -5.3)
    assert spec.grip_tolerance_m == pytest.approx(0.05)
    assert spec.limits.descent_rate_m_s == 4.0 and spec.limits.climb_rate_m_s == 10.0
    assert spec.limits.accel_m_s2 == 5.0 and spec.output_rate_hz == 50.0
    assert spec.profile.arm_stowed_rad == pytest.approx(math.radians(75.0))


@pytest.mark.parametrize(
    ("mode", "task_tolerance", "given", "expected"),
    [
        ("optimize", 0.05, None, 0.005),  # a tenth of the task's, at most 5 mm
        ("optimize", 0.2, None, 0.005),
        ("optimize", 0.02, None, 0.002),
        ("optimize", 0.05, 0.01, 0.01),
        ("optimize", 0.05, 0.05, 0.05),  # all of it: allowed (nothing left for tracking)
        ("paper", 0.2, None, 0.2),  # a fixed path cannot aim: only the task's is checked
        ("paper", 0.2, 0.1, 0.1),
    ],
)
def test_the_grip_has_a_planning_tolerance_of_its_own(tmp_path: Path, mode: str,
                                                       task_tolerance: float,
                                                       given: float | None,
                                                       expected: float) -> None:
    text = BASE.replace('mode = "paper"', f'mode = "{mode}"').replace(
        "grip_tolerance_m = 0.2", f"grip_tolerance_m = {task_tolerance}"
        + ("" if given is None else f"\ngrip_planning_tolerance_m = {given}"))
    spec = load_task(_write(tmp_path, text))
    assert spec.grip_tolerance_m == task_tolerance
    assert spec.grip_planning_tolerance_m == given
    assert spec.planning_tolerance_m == pytest.approx(expected, abs=1e-15)


def test_obstacle_example_parses_both_kinds() -> None:
    spec = load_task(REPO / "examples" / "obstacle_grasp.toml")
    kinds = [o.kind for o in spec.obstacles]
    assert kinds == ["cylinder", "sphere"]
    assert spec.obstacles[0].z_min_m < spec.obstacles[0].z_max_m
    assert spec.waypoints[0].tolerance_m == pytest.approx(0.3)


def test_minimal_spec_gets_documented_defaults(tmp_path: Path) -> None:
    spec = load_task(_write(tmp_path, BASE))
    assert spec.limits.descent_rate_m_s == 4.0 and spec.limits.accel_m_s2 == 5.0
    assert spec.vehicle_path is None and spec.output_rate_hz == 50.0
    assert spec.clearance_margin_m == pytest.approx(0.1) and spec.arm_length_m is None
    assert set(spec.home) == {"lat_deg", "lon_deg", "alt_m"}


def test_vehicle_path_is_relative_to_the_spec(tmp_path: Path) -> None:
    (tmp_path / "veh.toml").write_text((REPO / "planning/data/default_vehicle.toml").read_text())
    spec = load_task(_write(tmp_path, BASE.replace("[task]\n", '[task]\nvehicle = "veh.toml"\n')))
    assert spec.vehicle_path == tmp_path / "veh.toml"


BAD = [
    ("malformed", BASE.replace("[path]", "[path"), "malformed TOML"),
    ("no task", BASE.replace("[task]", "[tusk]"), "unknown field 'tusk'"),
    (
        "missing start",
        BASE.replace("start = [0.0, 0.0, -10.0]\n", ""),
        r"\[task\].start is missing",
    ),
    (
        "grip wrong type",
        BASE.replace("grip = [7.0, 0.0, -0.5]", 'grip = "there"'),
        r"\[task\].grip must be a list",
    ),
    (
        "grip two numbers",
        BASE.replace("grip = [7.0, 0.0, -0.5]", "grip = [7.0, 0.5]"),
        r"\[task\].grip must have 3",
    ),
    (
        "nan",
        BASE.replace("start = [0.0, 0.0, -10.0]", "start = [nan, 0.0, -10.0]"),
        r"\[task\].start\[0\] must be finite",
    ),
    (
        "inf limit",
        BASE.replace("speed_m_s = 4.0", "speed_m_s = inf"),
        r"\[limits\].speed_m_s must be finite",
    ),
    (
        "negative limit",
        BASE.replace("speed_m_s = 4.0", "speed_m_s = -4.0"),
        r"\[limits\].speed_m_s must be > 0",
    ),
    (
        "unknown limit",
        BASE.replace("speed_m_s = 4.0", "sped_m_s = 4.0"),
        r"\[limits\].sped_m_s is not a known bound",
    ),
    ("bad mode", BASE.replace('mode = "paper"', 'mode = "fly"'), r"\[task\].mode must be one of"),
    ("degree", BASE.replace("degree = 3", "degree = 3.5"), r"\[path\].degree must be an integer"),
    (
        "coincident",
        BASE.replace("[4.0, 0.0, -2.0]", "[2.0, 0.0, -5.3]"),
        r"control_points\[1\] coincides with \[path\].control_points\[0\]",
    ),
    (
        "knots decrease",
        BASE.replace("degree = 3", "degree = 3\nknots = [0, 0, 0, 0, 0.6, 0.4, 0.7, 0.8, 1, 1, 1, 1]"),
        r"\[path\].knots: knots must be non-decreasing, knot 5",
    ),
    (
        "knots length",
        BASE.replace("degree = 3", "degree = 3\nknots = [0, 0, 0, 0, 0.5, 1, 1, 1, 1]"),
        r"\[path\].knots: 8 control points of degree 3 need 12 knots",
    ),
    (
        "grip in obstacle",
        BASE + '[[obstacles]]\nkind = "sphere"\ncenter = [7.0, 0.0, -1.0]\nradius_m = 0.45\n',
        r"\[task\].grip is .* from \[obstacles\[0\]\] .* unreachable",
    ),
    (
        "grip below floor",
        BASE.replace("[task]\n", "[task]\nmin_height_m = 1.0\n"),
        r"\[task\].grip is at height 0.5 m, below \[task\].min_height_m",
    ),
    (
        "cylinder z",
        BASE
        + '[[obstacles]]\nkind = "cylinder"\ncenter = [3.0, 3.0]\nradius_m = 0.3\nz_min_m = 0.0\nz_max_m = -4.0\n',
        r"\[obstacles\[0\]\].z_min_m .* must be below z_max_m",
    ),
    (
        "obstacle kind",
        BASE + '[[obstacles]]\nkind = "cube"\ncenter = [3.0, 3.0, -1.0]\nradius_m = 0.3\n',
        r"\[obstacles\[0\]\].kind must be one of",
    ),
    (
        "zero radius",
        BASE + '[[obstacles]]\nkind = "sphere"\ncenter = [3.0, 3.0, -1.0]\nradius_m = 0.0\n',
        r"\[obstacles\[0\]\].radius_m must be > 0",
    ),
    (
        "vehicle missing",
        BASE.replace("[task]\n", '[task]\nvehicle = "nope.toml"\n'),
        r"\[task\].vehicle file 'nope.toml' not found",
    ),
    (
        "obstacles not tables",
        BASE.replace("[limits]", "obstacles = 3\n[limits]"),
        "unknown field|must be an array of tables",
    ),
    (
        "paper without points",
        BASE.replace("control_points = [[2.0", "cps = [[2.0"),
        r"\[path\] has unknown field 'cps'",
    ),
    (
        "optimize too few",
        BASE.replace('mode = "paper"', 'mode = "optimize"').replace(
            "degree = 3", "degree = 3\nn_control_points = 5\nrest_derivatives = 2"
        ),
        r"\[path\].n_control_points = 5 is too few",
    ),
    (
        "coincident in optimize",
        BASE.replace('mode = "paper"', 'mode = "optimize"').replace(
            "[8.0, 0.0, -0.6]", "[6.0, 0.0, -0.6]"
        ),
        r"control_points\[3\] coincides with \[path\].control_points\[2\]",
    ),
    (
        "grip tolerance",
        BASE.replace("grip_tolerance_m = 0.2", "grip_tolerance_m = 0"),
        r"\[task\].grip_tolerance_m must be > 0",
    ),
    (
        "planning tolerance zero",
        BASE.replace("grip_tolerance_m = 0.2", "grip_tolerance_m = 0.2\ngrip_planning_tolerance_m = 0"),
        r"\[task\].grip_planning_tolerance_m must be > 0",
    ),
    (
        "planning tolerance above the task's",
        BASE.replace("grip_tolerance_m = 0.2", "grip_tolerance_m = 0.2\ngrip_planning_tolerance_m = 0.25"),
        r"\[task\].grip_planning_tolerance_m = 0.25 m exceeds grip_tolerance_m = 0.2 m",
    ),
    (
        "planning tolerance not a number",
        BASE.replace("grip_tolerance_m = 0.2", 'grip_tolerance_m = 0.2\ngrip_planning_tolerance_m = "5 mm"'),
        r"\[task\].grip_planning_tolerance_m must be a number",
    ),
    (
        "grip on start",
        BASE.replace("grip = [7.0, 0.0, -0.5]", "grip = [0.0, 0.0, -10.0]"),
        r"\[task\].grip coincides with the start",
    ),
]


@pytest.mark.parametrize(("case", "text", "pattern"), BAD, ids=[b[0] for b in BAD])
def test_bad_input_names_the_field(tmp_path: Path, case: str, text: str, pattern: str) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(InputError, match=pattern) as err:
        load_task(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize(
    ("point", "expected"),
    [
        ((3.0, 0.0, -1.0), 0.0),
        ((2.0, 0.0, -4.0), 2.0),
        ((2.0, 0.0, -1.5), -0.5),
        ((2.0, 2.0, 1.0), 1.8284271),
    ],
)
def test_sphere_distance_to_surface(point, expected) -> None:
    sphere = Obstacle("sphere", (2.0, 0.0, -1.0), 1.0)
    assert sphere.distance_m(np.array(point))[0] == pytest.approx(expected)


@pytest.mark.parametrize(
    ("point", "expected"),
    [
        ((1.0, 0.0, -2.0), 0.5),  # beside the pole
        ((0.0, 0.0, -7.0), 2.0),  # straight above its top (z_min = -5)
        ((1.5, 0.0, -9.0), math.hypot(1.0, 4.0)),  # above and beside: distance to the rim
        ((0.2, 0.0, -3.0), -0.3),  # inside, nearest the side
        ((0.0, 0.0, -4.9), -0.1),  # inside, nearest the top
    ],
)
def test_vertical_cylinder_distance(point, expected) -> None:
    pole = Obstacle("cylinder", (0.0, 0.0), 0.5, z_min_m=-5.0, z_max_m=0.0)
    assert pole.distance_m(np.array(point))[0] == pytest.approx(expected)


def _paths(node, prefix=()):
    items = node.items() if isinstance(node, dict) else enumerate(node)
    for key, value in items:
        yield prefix + (key,)
        if isinstance(value, dict | list):
            yield from _paths(value, prefix + (key,))


@pytest.mark.parametrize("example", ["paper_grasp.toml", "obstacle_grasp.toml"])
def test_any_field_set_to_a_wrong_value_is_an_input_error_or_accepted(example: str) -> None:
    import copy
    import tomllib

    from flatuav.planning.spec import parse_task

    base = tomllib.loads((REPO / "examples" / example).read_text())
    wrong = ["x", -1, 0, float("nan"), float("inf"), [], [1, 2], True, {"a": 1}, 1e9, [[1, 2, 3]]]
    for path in _paths(base):
        for value in wrong:
            doc = copy.deepcopy(base)
            node = doc
            for key in path[:-1]:
                node = node[key]
            node[path[-1]] = value
            try:
                parse_task(doc, "fuzz.toml")
            except InputError as exc:
                assert str(exc).startswith("fuzz.toml") and "\n" not in str(exc)
