"""The example campaigns of examples/ carry the issue's uncertainty and are valid for their backend
(refused, naming why, where this build cannot fly them yet), and the reference page documents
every parameter of the table."""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from pathlib import Path

import pytest

from flatuav.campaign.backend import BACKENDS
from flatuav.campaign.backend_closed_loop import why_not
from flatuav.campaign.params import PARAMETERS, lookup
from flatuav.campaign.spec import load_spec, parse_vary
from flatuav.errors import InputError

REPO = Path(__file__).resolve().parents[2]
EXAMPLES = REPO / "examples"

#: The issue's uncertainty (item 7): mass scale sd 5 %, payload 0-50 g, mean wind 0-3 m/s from any
#: direction, turbulence 0-0.5 m/s, servo latency 0-40 ms.
UNCERTAINTY = {
    "vehicle.mass_scale": {"normal": [1.0, 0.05], "min": 0.8, "max": 1.2},
    "vehicle.payload_mass_kg": {"uniform": [0.0, 0.05]},
    "wind.mean_m_s": {"uniform": [0.0, 3.0]},
    "wind.from_deg": {"uniform": [0.0, 360.0]},
    "wind.turbulence_m_s": {"uniform": [0.0, 0.5]},
    "arm.servo_latency_s": {"uniform": [0.0, 0.04]},
}


@pytest.mark.parametrize(("name", "backend", "runs"), [("campaign_closed_loop", "closed-loop", 200),
                                                       ("campaign_px4", "px4", 20)])
def test_the_example_campaigns_carry_the_issues_uncertainty(name, backend, runs):
    path = EXAMPLES / f"{name}.toml"
    doc = tomllib.loads(path.read_text())
    assert doc["campaign"]["backend"] == backend and doc["campaign"]["runs"] >= runs
    assert {k: v for k, v in doc["vary"].items() if k in UNCERTAINTY} == UNCERTAINTY
    # every name and law valid for the backend (what this build's simulator models aside)
    vary = parse_vary(doc["vary"], str(path), dataclasses.replace(BACKENDS[backend], can_vary=None))
    assert vary["vehicle.mass_scale"].support == (0.8, 1.2)
    if backend == "px4":
        assert vary["sensors.imu_noise_scale"].args == (1.0,)  # PX4's default sensor noise
        assert (path.parent / doc["campaign"]["px4"]).name == "px4_sitl_default"


def test_this_build_flies_the_closed_loop_example_or_says_why_not():
    path = EXAMPLES / "campaign_closed_loop.toml"
    missing = why_not(lookup("vehicle.mass_scale"))
    if missing is None:  # the plant models the conditions: the example is a valid campaign
        spec = load_spec(path)
        assert spec.runs == 200 and spec.varied == list(UNCERTAINTY)
    else:
        with pytest.raises(InputError) as refused:
            load_spec(path)
        assert str(refused.value) == (f'{path}: [vary]."vehicle.mass_scale": {missing}')
        assert "does not model mass_scale in this build" in missing


def test_the_tutorials_campaign_runs_on_this_build():
    spec = load_spec(EXAMPLES / "campaign_speed.toml")
    assert spec.backend == "closed-loop" and spec.plans_per_run and spec.runs == 16
    assert math.isclose(spec.vary["plan.speed_m_s"].args[1], 4.0)  # up to the paper's 4 m/s


def test_the_reference_documents_every_parameter():
    text = (REPO / "docs" / "reference" / "campaign.md").read_text()
    table = text[text.index("## Parameters"):text.index("## Backends")]
    documented = set(re.findall(r"`([a-z0-9_]+\.[a-zA-Z0-9_]+)`", table))
    for row in re.findall(r"^\| `[^|]*", table, flags=re.M):  # "`x_m`, `_y_m`" rows
        names = re.findall(r"`([^`]+)`", row)
        documented |= {names[0].rsplit("_", 2)[0] + n for n in names[1:] if n.startswith("_")}
        documented |= {n for n in names if "." in n}
    for name, param in PARAMETERS.items():
        if param.target == "gains":
            continue  # one row: gains.NAME, any name of GAIN_NAMES
        assert name in documented, name
    assert "`gains.NAME`" in table and "`px4.NAME`" in table
    rows = {re.match(r"\| `([^`]+)`", row).group(1): row
            for row in re.findall(r"^\| `.*$", table, flags=re.M)}
    for name, param in PARAMETERS.items():  # each row states the range the spec checks
        if param.target in ("conditions", "limits") and name in rows:
            valid = param.range_text.removesuffix(param.unit_text).replace("inf", "∞")
            assert f"| {valid} |" in rows[name], (name, valid)
