"""Shared fixture of the analysis tests: one report of the real PX4 SITL flight per session."""

from __future__ import annotations

import pytest

from flatuav.analysis.report import make_report

SITL = "ulog/px4sih__mission_offboard.ulg"


@pytest.fixture(scope="session")
def sitl_report(sample_data, tmp_path_factory):
    """(Analysis, ReportFiles, folder) of px4sih__mission_offboard.ulg: HTML, JSON, figures."""
    out = tmp_path_factory.mktemp("sitl")
    an, files = make_report(sample_data / SITL, out / "report.html", json_path=out / "s.json",
                            figures_dir=out / "figs")
    return an, files, out
