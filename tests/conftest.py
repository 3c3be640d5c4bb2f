"""Shared test fixtures: where the real third-party flight logs and the PX4 SITL build are, and the
built wheel installed into a fresh venv.

The logs live outside the repository (read-only, never copied in). Tests find them through
``FLATUAV_SAMPLE_DATA`` (default ``../shared/data`` relative to the repository root) and skip with a
reason only when that folder is absent.
"""

from __future__ import annotations

import os
import shutil
import site
import subprocess
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]

#: Tests on the wall clock (real PX4 SITL, MAVSDK flights on the built-in vehicle, simavr at real
#: speed, signals sent at set moments, the demo) carry ``pytest.mark.realtime``. ``make test`` runs
#: them at normal priority while the others run at the same time on the CPU they leave idle
#: (SCHED_IDLE, nice 19), so that load cannot skew what the realtime tests measure. A test that
#: starts PX4 or uses the installed wheel must carry the mark; collection stops if one does not.
REALTIME_FIXTURES = frozenset({"px4_build", "install"})


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    unmarked = [item.nodeid for item in items
                if REALTIME_FIXTURES & set(getattr(item, "fixturenames", ())) and item.get_closest_marker("realtime") is None]  # fmt: skip
    if unmarked:
        raise pytest.UsageError(f"{unmarked[0]} uses {' or '.join(sorted(REALTIME_FIXTURES))} but is not marked "
                                "pytest.mark.realtime (see tests/conftest.py)")  # fmt: skip


def sample_data_dir() -> Path:
    """The folder of real sample logs (``FLATUAV_SAMPLE_DATA`` or ``../shared/data``)."""
    env = os.environ.get("FLATUAV_SAMPLE_DATA")
    return Path(env) if env else (REPO_ROOT.parent / "shared" / "data")


@pytest.fixture(scope="session")
def sample_data() -> Path:
    """Path to the sample-data folder; skips the test if it is absent."""
    path = sample_data_dir()
    if not path.is_dir():
        pytest.skip(f"sample data folder {path} absent (set FLATUAV_SAMPLE_DATA)")
    return path


def px4_build_dir() -> Path:
    """PX4 SITL build for the real-PX4 tier (``FLATUAV_PX4_BUILD`` or ``../shared/px4/px4_sitl_default``)."""
    env = os.environ.get("FLATUAV_PX4_BUILD")
    return Path(env) if env else (REPO_ROOT.parent / "shared" / "px4" / "px4_sitl_default")


@pytest.fixture(scope="session")
def px4_build() -> Path:
    """Path to a PX4 v1.14 ``px4_sitl_default`` build; skips the test only if it is absent."""
    path = px4_build_dir()
    if not (path / "bin" / "px4").is_file():
        pytest.skip(f"PX4 SITL build {path} absent (set FLATUAV_PX4_BUILD)")
    return path


NOT_SOURCE = shutil.ignore_patterns(".git", ".venv", "build", "dist", "*.egg-info", "__pycache__",
                                    "demo-out", ".pytest_cache", ".ruff_cache", ".hypothesis", "*.rrd")


def run_ok(argv: list, cwd: Path, env: dict | None = None, timeout: float = 600) -> subprocess.CompletedProcess:
    """Run ``argv`` (paths allowed) and assert it exits 0, showing its output when it does not."""
    proc = subprocess.run([str(a) for a in argv], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)
    assert proc.returncode == 0, f"{argv}: exit {proc.returncode}\n{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}"
    return proc


@pytest.fixture(scope="session")
def install(tmp_path_factory) -> dict:
    """Build the wheel, install it into a fresh venv; the venv's paths and what the wheel added.

    Offline: the wheel is built with the dev venv's setuptools (no build isolation, no index) and
    the fresh venv reaches the third-party packages through a .pth file to the dev venv's
    site-packages; flatuav itself comes only from the wheel.
    """
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    shutil.copytree(REPO_ROOT, src, ignore=NOT_SOURCE, symlinks=True)
    run_ok([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index",
          "-q", "-w", tmp / "dist", src], cwd=tmp)
    wheel = next((tmp / "dist").glob("flatuav-*.whl"))
    venv = tmp / "venv"
    run_ok([sys.executable, "-m", "venv", "--without-pip", venv], cwd=tmp)
    python = venv / "bin" / "python"
    purelib = Path(run_ok([python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                        cwd=tmp).stdout.strip())
    before = set(os.listdir(purelib))
    run_ok([sys.executable, "-m", "pip", "--python", python, "install", "--no-deps", "--no-index",
          "-q", wheel], cwd=tmp)
    added = set(os.listdir(purelib)) - before
    deps = [p for p in dict.fromkeys([*site.getsitepackages(), *sys.path]) if p.endswith("site-packages")]
    (purelib / "zz_dev_dependencies.pth").write_text("\n".join(deps) + "\n")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    work = tmp / "empty"
    work.mkdir()
    return {"wheel": wheel, "venv": venv, "purelib": purelib, "added": added, "env": env,
            "work": work, "run": run_ok}
