"""The campaign spec and its sampling: every bad spec is one line, exit 2 and nothing started;
the parameter table agrees with the code it feeds; runs are reproducible from (seed, run) alone."""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from flatuav.campaign.params import PARAMETERS, lookup
from flatuav.campaign.sampling import run_inputs, run_seed, sample_run
from flatuav.campaign.spec import parse_spec
from flatuav.cli import main
from flatuav.errors import InputError

GOOD = """[campaign]
task = "paper_grasp"
backend = "closed-loop"
runs = 20
seed = 1
"""


def write(tmp_path, text: str):
    path = tmp_path / "spec.toml"
    path.write_text(text)
    return path


BAD = [
    ("", "missing table [campaign]"),
    ('[campaign]\ntask = "paper_grasp"\n', "[campaign].runs is missing"),
    (GOOD + "colour = 1\n", "[campaign].colour is not a campaign key"),
    (GOOD.replace("runs = 20", "runs = 0"), "[campaign].runs = 0 is outside 1..1000000"),
    (GOOD.replace("runs = 20", "runs = 2.5"), "[campaign].runs must be a whole number"),
    (GOOD.replace("seed = 1", "seed = -1"), "[campaign].seed = -1 is outside"),
    (GOOD.replace('"closed-loop"', '"gazebo"'), "[campaign].backend = 'gazebo' is not a backend"),
    (GOOD.replace('"closed-loop"', '"builtin"') + 'hold_s = 5.0\n',
     "[campaign].hold_s is for backend closed-loop (backend builtin has its own rule)"),
    (GOOD.replace('"closed-loop"', '"builtin"') + "[vary]\n\"sensors.imu_delay_s\" = 0.01\n",
     "the built-in vehicle's telemetry is the plant's true state"),
    (GOOD + "hover_s = -1.0\n", "[campaign].hover_s = -1 is outside 0..600 s"),
    (GOOD.replace('"closed-loop"', '"px4"') + 'hover_s = 5.0\n',
     "[campaign].hover_s is for backends closed-loop and builtin (backend px4 has its own rule)"),
    (GOOD.replace('"closed-loop"', '"px4"') + 'controller = "pid"\n',
     "[campaign].controller is for backends closed-loop and builtin (backend px4 flies its own controller)"),
    (GOOD.replace('"paper_grasp"', '"nowhere.toml"'), "[campaign].task 'nowhere.toml' not found"),
    (GOOD + 'px4 = "/opt/px4"\n', "[campaign].px4 is for backend px4"),
    (GOOD + 'controller = "lqr"\n', "[campaign].controller = 'lqr' is not one of smpid, pid"),
    (GOOD + "[vary]\n\"wind.speed\" = 1.0\n", "[vary].\"wind.speed\" is not a parameter (wind.* parameters: wind.mean_m_s, wind.from_deg, wind.turbulence_m_s)"),
    (GOOD + "[vary]\n\"gains.pos_kp\" = { uniform = [2.0, 1.0] }\n", "needs low < high"),
    (GOOD + "[vary]\n\"gains.pos_kp\" = { uniform = [1.0] }\n", "uniform takes two finite numbers"),
    (GOOD + "[vary]\n\"gains.pos_kp\" = { normal = [1.0, 0.0], min = 0.5 }\n",
     "needs a standard deviation > 0"),
    (GOOD + "[vary]\n\"gains.pos_kp\" = { normal = [1.6, 0.2] }\n",
     "can reach -inf: gains.pos_kp must be in [0, inf); bound it with min/max (values are never clipped)"),
    (GOOD + "[vary]\n\"gains.pos_kp\" = { uniform = [-1.0, 1.0] }\n",
     "can reach -1: gains.pos_kp must be in [0, inf)"),
    (GOOD + "[vary]\n\"plan.speed_m_s\" = { normal = [3.0, 0.5], min = 0.0, max = 4.0 }\n",
     "can reach 0: plan.speed_m_s must be in (0, inf) m/s"),
    (GOOD + "[vary]\n\"gains.pos_kp\" = { uniform = [1.0, 2.0], min = 1.0 }\n",
     "unknown key 'min' in a uniform distribution (min/max bound a normal only)"),
    (GOOD + "[vary]\n\"gains.pos_kp\" = { uniform = [1, 2], choice = [1] }\n",
     "give exactly one of uniform, normal, choice"),
    (GOOD + "[vary]\n\"gains.pos_kp\" = { choice = [1.0, -2.0] }\n", "choice value -2.0"),
    (GOOD + "[vary]\n\"gains.pos_kp\" = \"fast\"\n", "is neither a number nor a distribution"),
    (GOOD + "[vary]\n\"sensors.gps_noise_m\" = 1.0\n", "closed-loop flies without simulated sensors"),
    (GOOD + "[vary]\n\"px4.MPC_XY_P\" = 1.0\n", "backend closed-loop cannot vary px4 parameters"),
    (GOOD + "[vary]\n\"gains.pos_kp\" = { normal = [1.0, 0.1], min = 5.0, max = 6.0 }\n",
     "more than 6 standard deviations from the mean"),
]


@pytest.mark.parametrize(("text", "expected"), BAD, ids=[e[:40] for _, e in BAD])
def test_a_bad_spec_is_one_line_exit_2_and_nothing_started(tmp_path, capsys, text, expected):
    spec = write(tmp_path, text)
    out = tmp_path / "out"
    assert main(["campaign", str(spec), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: "), err
    assert expected in err, err
    assert str(spec) in err or "campaign" in err
    assert not out.exists()  # nothing started, no folder made


def test_a_plan_limit_needs_a_task_toml(tmp_path, capsys):
    plan = tmp_path / "PLAN.json"
    plan.write_text("{}")
    spec = write(tmp_path, GOOD.replace('"paper_grasp"', '"PLAN.json"')
                 + "[vary]\n\"plan.speed_m_s\" = { uniform = [3.0, 4.0] }\n")
    assert main(["campaign", str(spec), "-o", str(tmp_path / "out")]) == 2
    assert "varies a plan limit: each run is planned anew, so [campaign].task must be a task " \
           "TOML, not the plan PLAN.json" in capsys.readouterr().err


def test_the_parameter_table_matches_the_code_it_feeds():
    from flatuav.hil.conditions import FlightConditions
    from flatuav.hil.controllers.gains import GAIN_NAMES
    from flatuav.planning.limits import Limits
    from flatuav.planning.vehicle import VehicleParams

    conditions = {f.name for f in dataclasses.fields(FlightConditions)}
    targets = {"gains": set(GAIN_NAMES), "limits": {f.name for f in dataclasses.fields(Limits)},
               "model": {f.name for f in dataclasses.fields(VehicleParams)}}
    for p in PARAMETERS.values():
        if p.target == "conditions":
            assert p.field.split("[")[0] in conditions, p.name
        else:
            assert p.field in targets[p.target], p.name
    assert {f"gains.{g}" for g in GAIN_NAMES} <= set(PARAMETERS)
    # every uncertainty is a parameter; the seed is the run's and aero_drag a model switch (on
    # whenever the air moves), neither sampled
    assert {f for f in conditions if f not in ("seed", "aero_drag")} == {
        p.field.split("[")[0] for p in PARAMETERS.values() if p.target == "conditions"}
    assert lookup("px4.MPC_XY_VEL_MAX").target == "px4"
    assert lookup("px4.not_upper") is None and lookup("px4.") is None


def spec_with(tmp_path, vary: str, runs: int = 50, seed: int = 7):
    text = GOOD.replace("runs = 20", f"runs = {runs}").replace("seed = 1", f"seed = {seed}")
    return parse_spec(tomllib.loads(text + "[vary]\n" + vary), tmp_path / "s.toml")


VARY = """"gains.pos_kp" = { normal = [1.6, 0.3], min = 1.0, max = 2.0 }
"gains.pos_kd" = { uniform = [2.0, 3.0] }
"gains.sm_k" = { choice = [2.0, 3.0, 4.0] }
"""


def test_sampling_depends_on_seed_and_run_alone(tmp_path):
    vary = VARY
    a = spec_with(tmp_path, vary, runs=50)
    b = spec_with(tmp_path, vary, runs=500)  # raising runs keeps every earlier run
    first = [sample_run(a, i) for i in range(50)]
    assert first == [sample_run(b, i) for i in range(50)]
    assert first == [sample_run(a, i) for i in range(50)]  # the same spec samples the same
    assert len({seed for seed, _ in first}) == 50
    assert first != [sample_run(spec_with(tmp_path, vary, seed=8), i) for i in range(50)]
    # adding a parameter leaves the others' values as they were
    more = spec_with(tmp_path, vary + '"gains.arm_kp" = { uniform = [40.0, 60.0] }\n')
    for (_, old), (_, new) in zip(first, [sample_run(more, i) for i in range(50)], strict=True):
        assert {k: new[k] for k in old} == old
    assert run_seed(7, 3) == first[3][0] and 0 <= run_seed(2**32 - 1, 10**6) < 2**31


def test_distributions_draw_what_they_say(tmp_path):
    spec = spec_with(tmp_path, VARY + '"gains.arm_kp" = 55.0\n', runs=4000)
    draws = [sample_run(spec, i)[1] for i in range(4000)]
    kp = np.array([d["gains.pos_kp"] for d in draws])
    assert kp.min() >= 1.0 and kp.max() <= 2.0  # truncated, never clipped: no pile-up at the ends
    from scipy.stats import truncnorm

    law = truncnorm((1.0 - 1.6) / 0.3, (2.0 - 1.6) / 0.3, loc=1.6, scale=0.3)
    assert np.mean(kp > 1.95) == pytest.approx(law.sf(1.95), abs=0.01)  # a clip would pile up
    assert np.mean(kp < 1.05) == pytest.approx(law.cdf(1.05), abs=0.01)  # 9 % / 2 % at the ends
    assert kp.mean() == pytest.approx(law.mean(), abs=0.015)
    kd = np.array([d["gains.pos_kd"] for d in draws])
    assert kd.min() >= 2.0 and kd.max() < 3.0 and kd.mean() == pytest.approx(2.5, abs=0.02)
    choices = [d["gains.sm_k"] for d in draws]
    assert all(abs(choices.count(c) / 4000 - 1 / 3) < 0.03 for c in (2.0, 3.0, 4.0))
    assert {d["gains.arm_kp"] for d in draws} == {55.0}
    assert spec.varied == ["gains.pos_kp", "gains.pos_kd", "gains.sm_k"]


def test_values_reach_the_flight_conditions_by_their_field():
    inputs = run_inputs({"vehicle.mass_scale": 1.05, "wind.mean_m_s": 2.0, "wind.from_deg": 90.0,
                         "vehicle.com_offset_y_m": 0.01, "gains.pos_kp": 1.7,
                         "plan.speed_m_s": 3.0, "px4.MPC_XY_P": 0.9}, seed=11)
    c = inputs.conditions
    assert (c.mass_scale, c.wind_mean_m_s, c.wind_from_deg, c.seed) == (1.05, 2.0, 90.0, 11)
    assert c.com_offset_frd_m == (0.0, 0.01, 0.0)
    assert inputs.gains == {"pos_kp": 1.7} and inputs.limits == {"speed_m_s": 3.0}
    assert inputs.px4 == {"MPC_XY_P": 0.9}
    assert run_inputs({}, 3).conditions.is_nominal


def test_a_parameter_names_its_valid_range():
    p = lookup("vehicle.mass_scale")
    assert p.check(0.05) == "0.05 is below 0.1" and p.check(1.0) is None
    assert lookup("plan.speed_m_s").check(0.0) == "0 is at or below 0 m/s"
    assert lookup("plan.speed_m_s").range_text == "(0, inf) m/s"
    source = Path("s.toml")
    with pytest.raises(InputError, match="can reach -inf"):  # bounded above only: refused
        parse_spec({"campaign": {"task": "paper_grasp", "runs": 1},
                    "vary": {"gains": {"pos_kp": {"normal": [1.6, 0.1], "max": 5.0}}}}, source)
    spec = parse_spec({"campaign": {"task": "paper_grasp", "runs": 1},  # [vary.gains] tables too
                       "vary": {"gains": {"pos_kp": {"normal": [1.6, 0.1], "min": 0.0}}}}, source)
    assert (spec.vary["gains.pos_kp"].low, spec.vary["gains.pos_kp"].high) == (0.0, math.inf)


@pytest.mark.realtime  # reads the build's parameter list (a second), no flight
def test_drag_feedforward_is_a_px4_switch_that_defines_its_runs(tmp_path, px4_build):
    """``[campaign].drag_feedforward`` (backend px4, default true) is part of the fingerprinted
    settings of a px4 campaign only: a px4 folder flown before it existed is refused, not resumed
    with a different pilot; the other backends' settings are unchanged."""
    px4 = GOOD.replace('"closed-loop"', '"px4"') + f'px4 = "{px4_build}"\n'
    spec = parse_spec(tomllib.loads(px4), write(tmp_path, px4))
    assert spec.drag_feedforward is True and spec.settings()["drag_feedforward"] is True
    off = parse_spec(tomllib.loads(px4 + "drag_feedforward = false\n"), write(tmp_path, px4))
    assert off.drag_feedforward is False and off.settings()["drag_feedforward"] is False
    assert "drag_feedforward" not in parse_spec(tomllib.loads(GOOD), write(tmp_path, GOOD)).settings()
    for text, says in ((px4 + "drag_feedforward = 1\n", "[campaign].drag_feedforward must be true or false, got 1"),
                       (GOOD + "drag_feedforward = true\n", "[campaign].drag_feedforward is for backend px4")):
        with pytest.raises(InputError, match=re.escape(says)):
            parse_spec(tomllib.loads(text), write(tmp_path, text))
