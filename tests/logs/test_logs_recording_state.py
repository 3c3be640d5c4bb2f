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


def test_a_recording_that_fills_its_disk_is_cut_at_its_last_whole_flush_and_closed(tmp_path: Path) -> None:
    """On a real 96 KiB tmpfs: flushes land until one does not fit; that one raises ENOSPC naming
    the file, and close() cuts the log back to a whole flush (the last one, or a few before it to
    make room for the summary) and closes it there. The ``mcap`` library's own reader then finds
    the summary, whose count is the messages it reads; our reader calls the log incomplete,
    closed, and finds no damage."""
    import errno
    import subprocess

    from mcap.reader import make_reader

    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=96k", "tmpfs", str(disk)],
                             capture_output=True, text=True, check=False)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({mounted.stderr.strip()}): needs root and mount(2)")
    try:
        path = disk / "sim.mcap"
        rec = Recorder(path)
        whole = 0
        with pytest.raises(OSError) as failed:
            for second in range(1000):
                for i in range(50):
                    t_us = (second * 50 + i) * 20_000
                    rec.add("vehicle_local_position", {"timestamp": t_us, "x": 0.01 * i, "y": float(second),
                                                       "z": -1.0})
                rec.flush()
                whole = (second + 1) * 50
        assert failed.value.errno == errno.ENOSPC and failed.value.filename == str(path)
        rec.stop_reason = "stopped by a write error (No space left on device) at t=9.9 s simulated"
        rec.close()  # the error was raised already: not again
        assert whole >= 500
        with path.open("rb") as f:
            reader = make_reader(f)
            kept = reader.get_summary().statistics.message_count
            assert kept == sum(1 for _ in reader.iter_messages())
        assert whole - 8 * 50 <= kept <= whole and kept % 50 == 0  # whole flushes, at most 8 given up
        log = open_log(path)
        assert log.recording == ("incomplete recording (stopped by a write error (No space left on device) at "
                                 f"t=9.9 s simulated; cut back to a whole flush and closed by the recorder, all {kept} "
                                 f"messages over {log.duration_s:.1f} s readable)")
        assert log.incomplete and log.problems == []
    finally:
        subprocess.run(["umount", "-l", str(disk)], check=False)
