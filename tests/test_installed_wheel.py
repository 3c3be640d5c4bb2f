"""The built wheel, installed into a fresh venv (the ``install`` fixture of conftest.py), runs from
an empty folder as a user runs it; ``flatuav demo`` from the wheel is tests/test_demo.py."""

from __future__ import annotations

import json
import re
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.realtime  # on the wall clock: see tests/conftest.py


def test_only_flatuav_is_installed(install) -> None:
    tops = {name.split("/", 1)[0] for name in zipfile.ZipFile(install["wheel"]).namelist()}
    assert tops == {"flatuav", "flatuav-0.1.0.dist-info"}, tops
    assert install["added"] == {"flatuav", "flatuav-0.1.0.dist-info"}, install["added"]
    for package in ("planning", "hil", "firmware_bridge", "logs", "analysis", "examples"):
        assert (install["purelib"] / "flatuav" / package / "__init__.py").is_file(), package
    where = install["run"]([install["venv"] / "bin" / "python", "-c",
                  "import flatuav.planning, flatuav.examples; print(flatuav.planning.__file__); "
                  "print(flatuav.examples.example_path('paper_grasp'))"],
                 cwd=install["work"], env=install["env"]).stdout.split()
    assert all(Path(p).is_relative_to(install["purelib"]) for p in where), where


def test_help_and_plan_from_an_empty_folder(install) -> None:
    flatuav, work, env = install["venv"] / "bin" / "flatuav", install["work"], install["env"]
    helped = install["run"]([flatuav, "--help"], cwd=work, env=env).stdout
    for command in ("plan", "sim", "upload", "info", "report", "demo"):
        assert re.search(rf"^  {command} ", helped, re.M), command
    planned = install["run"]([flatuav, "plan", "--example", "paper_grasp", "-o", "plan.json"], cwd=work, env=env)
    doc = json.loads((work / "plan.json").read_text())
    assert doc["format"] == "flatuav-plan" and doc["frame"] == "NED"
    assert f"time-optimal {doc['duration_s']:.2f} s" in planned.stdout
    assert doc["samples"]["t"][-1] == pytest.approx(doc["duration_s"], abs=0.02)
