"""``flatuav report`` of a recording whose writer died says so: a note in the page and SUMMARY.json
and a line on the console, while the flushed data is still reported."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from flatuav.cli import main
from flatuav.hil.vehicle.recorder import Recorder


def died_mid_run(path: Path) -> Path:
    """2 s of a sim recording, flushed, whose process then died (never closed)."""
    rec = Recorder(path)
    for i in range(100):
        rec.add("vehicle_local_position", {"timestamp": i * 20_000, "x": 0.01 * i, "y": 0.0,
                                           "z": -1.0})
    rec.flush()
    return path


def test_report_notes_an_incomplete_recording(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    log_path = died_mid_run(tmp_path / "x.mcap")
    assert main(["report", str(log_path), "-o", str(tmp_path / "r.html"), "--json",
                 str(tmp_path / "s.json")]) == 0
    assert "reader: incomplete recording (flatuav sim" in capsys.readouterr().err
    notes = json.loads((tmp_path / "s.json").read_text())["notes"]
    assert notes[0].startswith("reader: incomplete recording (flatuav sim started ")
    assert "incomplete recording" in (tmp_path / "r.html").read_text()
