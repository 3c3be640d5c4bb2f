"""Salvage that resyncs: 50 random bytes overwritten in the data section of real ULogs.

pyulog's walk jumps from a corrupt header to the next sync sequence (tens of kB later) and trusts
a damaged size, so a few bytes lost thousands of intact messages (a seed below lost 34 % of a
log). The resyncing walk must keep >= 99 % of the messages of the topics whose subscription
survived, report what it skipped as offsets and counts in bounded lines, and keep durations
plausible. Damaged copies are made in tmp_path from the read-only sample logs.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from flatuav.cli import main
from flatuav.logs import ulog_salvage
from flatuav.logs.ulog_file import UlogFile

CASES = [("pyulog__sample_log_small", seed) for seed in (0, 2, 5, 7)] + [
    ("roboto__test", seed) for seed in (1, 2, 5)]


def _damage(source: Path, target: Path, seed: int, first: int) -> None:
    data = bytearray(source.read_bytes())
    rng = np.random.default_rng(seed)
    for offset in rng.integers(first, len(data), 50):
        data[int(offset)] = int(rng.integers(0, 256))
    target.write_bytes(bytes(data))


def _duration_s(text: str) -> float:
    return float(re.search(r"duration\s*│\s*([0-9.]+) s", text).group(1))


@pytest.mark.parametrize(("name", "seed"), CASES)
def test_fifty_damaged_bytes_lose_only_the_damaged_records(sample_data, tmp_path, name,
                                                           seed) -> None:
    source = sample_data / "ulog" / f"{name}.ulg"
    intact = UlogFile(source)
    damaged_path = tmp_path / "damaged.ulg"
    _damage(source, damaged_path, seed, intact.data_start)
    damaged = UlogFile(damaged_path)
    pyulog_walk = UlogFile(damaged_path, salvage=False)

    before = {(d.name, d.multi_id): d.count for d in intact.datasets}
    after = {(d.name, d.multi_id): d.count for d in damaged.datasets}
    kept = sum(after.values())
    whole = sum(before[k] for k in after)  # topics whose subscription survived
    assert kept >= 0.99 * whole, (kept, whole)
    assert kept >= sum(d.count for d in pyulog_walk.datasets) - 50  # never much worse than pyulog
    summary = damaged.problems[0]
    assert summary.kind == "damaged data section resynced" and "bytes skipped" in summary.detail


@pytest.mark.parametrize(("name", "seed"), [("pyulog__sample_log_small", 7), ("roboto__test", 1)])
def test_convert_and_info_of_a_damaged_log_stay_plausible(sample_data, tmp_path, capsys, name,
                                                          seed) -> None:
    source = sample_data / "ulog" / f"{name}.ulg"
    damaged_path = tmp_path / "damaged.ulg"
    _damage(source, damaged_path, seed, UlogFile(source).data_start)
    out = tmp_path / "damaged.mcap"
    assert main(["convert", str(damaged_path), "-o", str(out), "--quiet"]) == 0
    converted = capsys.readouterr()
    assert main(["info", str(out)]) == 0
    info_mcap = capsys.readouterr()
    assert main(["info", str(damaged_path)]) == 0
    info_ulog = capsys.readouterr()
    assert main(["info", str(source)]) == 0
    duration = _duration_s(capsys.readouterr().out)
    for text in (converted.out, converted.err, info_mcap.out, info_ulog.out):
        assert "Traceback" not in text
        assert max(map(len, text.splitlines()), default=0) <= 400  # offsets and counts, no dumps
    assert _duration_s(info_mcap.out) <= duration + 1.0
    assert _duration_s(info_ulog.out) <= duration + 1.0
    assert re.search(r"@\d+ damaged bytes skipped up to the next valid message header: \d+ bytes",
                     converted.out)


def test_the_report_of_many_damaged_runs_is_bounded(sample_data, tmp_path, capsys) -> None:
    """500 damaged bytes: at most 50 problem lines, then a count of the rest."""
    source = sample_data / "ulog" / "pyulog__sample_log_small.ulg"
    data = bytearray(source.read_bytes())
    rng = np.random.default_rng(11)
    start = UlogFile(source).data_start
    for offset in rng.integers(start, len(data), 500):
        data[int(offset)] = int(rng.integers(0, 256))
    damaged = tmp_path / "many.ulg"
    damaged.write_bytes(bytes(data))
    assert main(["convert", str(damaged), "-o", str(tmp_path / "many.mcap"), "--quiet"]) == 0
    lines = capsys.readouterr().out.splitlines()
    listed = [line for line in lines if line.startswith("  @")]
    assert len(listed) == 50
    assert re.fullmatch(r"  \.\.\. \d+ more \(all of them in the MCAP's flatuav.conversion metadata\)",
                        next(line for line in lines if "more" in line))


@pytest.mark.parametrize(("name", "seed"), [("pxrs__corrupt_format_not_utf8", None),
                                            ("pxrs__corrupt_actuator_armed_wrong_size", None),
                                            *CASES[:2], *CASES[-2:]])
def test_reusing_pyulogs_headers_salvages_the_same(sample_data, tmp_path, monkeypatch, name,
                                                   seed) -> None:
    """The salvage walk reads the framing of the headers pyulog's walk found in numpy; without
    them (files over MARKS_MAX_BYTES) it frames every header itself: the same messages either way."""
    path = sample_data / "ulog" / f"{name}.ulg"
    if seed is not None:
        path, source = tmp_path / "damaged.ulg", path
        _damage(source, path, seed, UlogFile(source).data_start)

    def salvaged() -> tuple:
        log = UlogFile(path)
        return ([(d.name, d.multi_id, d.offsets.tolist()) for d in log.datasets],
                [str(p) for p in log.problems])

    reused = salvaged()
    assert any("resynced" in p for p in reused[1])
    monkeypatch.setattr(ulog_salvage, "MARKS_MAX_BYTES", 0)
    assert salvaged() == reused
