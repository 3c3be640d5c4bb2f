"""A streamed recording (``flatuav sim`` / ``hil``) says in its MCAP metadata whether its writer
closed it and why it stopped: ``info`` shows "incomplete recording" for a log whose recorder died
(every flushed message still readable) or was stopped by an interrupt (closed, all readable), and
"complete (<why it stopped>)" for a run that ended."""

from __future__ import annotations

from pathlib import Path

import pytest

from flatuav.cli import main
from flatuav.hil.bridge.recorder import BridgeRecorder
from flatuav.hil.vehicle.recorder import Recorder
from flatuav.logs import open_log


def died_mid_run(path: Path, seconds: float = 2.0) -> Path:
    """A sim recording whose process died after ``seconds`` of flushed data (no close)."""
    rec = Recorder(path)
    for i in range(int(seconds * 50)):
        t_us = i * 20_000
        rec.add("vehicle_local_position", {"timestamp": t_us, "x": 0.01 * i, "y": 0.0, "z": -1.0})
        rec.add("vehicle_status", {"timestamp": t_us, "arming_state": 2, "nav_state": 14})
    rec.flush()  # what the recorder does every second; then the process is killed: no close,
    return path  # so no summary section and no footer


def test_info_says_a_killed_recording_is_incomplete_and_shows_its_messages(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log_path = died_mid_run(tmp_path / "x.mcap")
    log = open_log(log_path)
    assert log.incomplete
    assert log.recording.startswith("incomplete recording (flatuav sim started ")
    assert {(t.name, t.count) for t in log.topics} == {("vehicle_local_position", 100),
                                                        ("vehicle_status", 100)}
    assert main(["info", str(log_path)]) == 0
    out = capsys.readouterr().out
    assert out.count("incomplete recording") == 1 and "100" in out


@pytest.mark.parametrize(("reason", "state", "incomplete"), [
    ("end of run", "complete (end of run)", False),
    ("interrupted by SIGTERM at t=3.00 s", "incomplete recording (interrupted by SIGTERM at t=3.00 s; "
     "closed by the recorder, all 1 messages over 0.0 s readable)", True),
])
def test_a_closed_recording_says_why_it_stopped(tmp_path: Path, reason: str, state: str,
                                                 incomplete: bool) -> None:
    rec = BridgeRecorder(tmp_path / "hil.mcap", {"source": "test"})
    rec.writer.write_raw("/mavlink/hil/rx", b"\xfd\x00", 1_000)
    rec.stop_reason = reason
    rec.close()
    log = open_log(tmp_path / "hil.mcap")
    assert log.recording == state and log.incomplete is incomplete
    assert log.problems == []


def test_logs_that_no_recorder_wrote_have_no_recording_state(sample_data: Path) -> None:
    log = open_log(sample_data / "ulog" / "foxmcap__test_ulog.ulg")
    assert log.recording == "" and not log.incomplete
