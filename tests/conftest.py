"""Shared test fixtures: where the real third-party flight logs and the PX4 SITL build are.

The logs live outside the repository (read-only, never copied in). Tests find them through
``FLATUAV_SAMPLE_DATA`` (default ``../shared/data`` relative to the repository root) and skip with a
reason only when that folder is absent.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]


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
