"""The built wheel, installed into a fresh venv, runs from an empty folder as a user runs it.

Offline: the wheel is built with the dev venv's setuptools (no build isolation, no index) and the
fresh venv reaches the third-party packages through a .pth file to the dev venv's site-packages;
flatuav itself comes only from the wheel.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import site
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
NOT_SOURCE = shutil.ignore_patterns(".git", ".venv", "build", "dist", "*.egg-info", "__pycache__",
                                    "demo-out", ".pytest_cache", ".ruff_cache", ".hypothesis", "*.rrd")


def _run(argv: list, cwd: Path, env: dict | None = None, timeout: float = 600) -> subprocess.CompletedProcess:
    proc = subprocess.run([str(a) for a in argv], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)
    assert proc.returncode == 0, f"{argv}: exit {proc.returncode}\n{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}"
    return proc


@pytest.fixture(scope="module")
def install(tmp_path_factory) -> dict:
    """Build the wheel, install it into a fresh venv; the venv's paths and what the wheel added."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    shutil.copytree(REPO, src, ignore=NOT_SOURCE, symlinks=True)
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index",
          "-q", "-w", tmp / "dist", src], cwd=tmp)
    wheel = next((tmp / "dist").glob("flatuav-*.whl"))
    venv = tmp / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", venv], cwd=tmp)
    python = venv / "bin" / "python"
    purelib = Path(_run([python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                        cwd=tmp).stdout.strip())
    before = set(os.listdir(purelib))
    _run([sys.executable, "-m", "pip", "--python", python, "install", "--no-deps", "--no-index",
          "-q", wheel], cwd=tmp)
    added = set(os.listdir(purelib)) - before
    deps = [p for p in dict.fromkeys([*site.getsitepackages(), *sys.path]) if p.endswith("site-packages")]
    (purelib / "zz_dev_dependencies.pth").write_text("\n".join(deps) + "\n")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    work = tmp / "empty"
    work.mkdir()
    return {"wheel": wheel, "venv": venv, "purelib": purelib, "added": added, "env": env,
            "work": work}


def test_only_flatuav_is_installed(install) -> None:
    tops = {name.split("/", 1)[0] for name in zipfile.ZipFile(install["wheel"]).namelist()}
    assert tops == {"flatuav", "flatuav-0.1.0.dist-info"}, tops
    assert install["added"] == {"flatuav", "flatuav-0.1.0.dist-info"}, install["added"]
    for package in ("planning", "hil", "firmware_bridge", "logs", "analysis", "examples"):
        assert (install["purelib"] / "flatuav" / package / "__init__.py").is_file(), package
    where = _run([install["venv"] / "bin" / "python", "-c",
                  "import flatuav.planning, flatuav.examples; print(flatuav.planning.__file__); "
                  "print(flatuav.examples.example_path('paper_grasp'))"],
                 cwd=install["work"], env=install["env"]).stdout.split()
    assert all(Path(p).is_relative_to(install["purelib"]) for p in where), where


def test_help_and_plan_from_an_empty_folder(install) -> None:
    flatuav, work, env = install["venv"] / "bin" / "flatuav", install["work"], install["env"]
    helped = _run([flatuav, "--help"], cwd=work, env=env).stdout
    for command in ("plan", "sim", "upload", "info", "report", "demo"):
        assert re.search(rf"^  {command} ", helped, re.M), command
    planned = _run([flatuav, "plan", "--example", "paper_grasp", "-o", "plan.json"], cwd=work, env=env)
    doc = json.loads((work / "plan.json").read_text())
    assert doc["format"] == "flatuav-plan" and doc["frame"] == "NED"
    assert f"time-optimal {doc['duration_s']:.2f} s" in planned.stdout
    assert doc["samples"]["t"][-1] == pytest.approx(doc["duration_s"], abs=0.02)


@pytest.mark.timeout(1500)
def test_demo_from_an_empty_folder(install) -> None:
    flatuav, env = install["venv"] / "bin" / "flatuav", install["env"]
    work = install["work"] / "demo_run"
    work.mkdir()
    shown = _run([flatuav, "demo", "--out", "d"], cwd=work, env=env, timeout=1400).stdout
    summary = json.loads((work / "d" / "summary.json").read_text())
    rows = summary["headline"]["rows"]
    assert len(rows) >= 3
    for row in rows:
        assert row["value"] in shown, row
    assert summary["plan"]["duration_s"] > 0 and summary["flights"]["offboard"]["landed"]
    assert (work / "d" / "report.html").stat().st_size > 10_000
