"""50 random bytes overwritten in a real ULog: the converter keeps going, times stay plausible.

Before, such a log raised an OverflowError (a damaged parameter-change timestamp above 2^63) and
left an MCAP whose duration was 16,717,361,816 s.
"""

from __future__ import annotations

import io
import random
from pathlib import Path

import pytest
from mcap.reader import make_reader

from flatuav.logs.timestamps import PLAUSIBLE_SPAN_US
from flatuav.logs.ulog_to_mcap import convert_ulog


@pytest.mark.parametrize("seed", range(8))
def test_random_overwrites_convert_with_plausible_times(sample_data: Path, tmp_path: Path,
                                                       seed: int) -> None:
    source = (sample_data / "ulog" / "pyulog__sample.ulg").read_bytes()
    rng = random.Random(seed)
    damaged = bytearray(source)
    at = rng.randrange(2000, len(damaged) - 50)
    damaged[at:at + 50] = bytes(rng.randrange(256) for _ in range(50))
    path = tmp_path / "damaged.ulg"
    path.write_bytes(bytes(damaged))
    out = io.BytesIO()
    report = convert_ulog(path, out)
    reader = make_reader(io.BytesIO(out.getvalue()))
    stats = reader.get_summary().statistics
    start_ns = stats.message_start_time
    assert stats.message_count > 60_000  # of 64,556 in the intact log
    assert (stats.message_end_time - start_ns) / 1e9 < PLAUSIBLE_SPAN_US / 1e6
    for problem in report.problems:  # offsets and counts, never a dump of the damaged bytes
        assert len(str(problem)) < 300, str(problem)[:300]


def test_a_parameter_change_that_is_not_a_number_is_reported_not_raised(sample_data: Path,
                                                                         tmp_path: Path) -> None:
    # a 'P' message of type char[3] whose value is not UTF-8 (a fuzzed log had one): pyulog reads
    # its value as bytes, which the ParameterChange schema cannot hold
    key = b"char[3] BAD_PARAM"
    payload = bytes([len(key)]) + key + b"\xff\xfe\xfd"
    source = (sample_data / "ulog" / "roboto__test.ulg").read_bytes()
    path = tmp_path / "odd_parameter.ulg"
    path.write_bytes(source + len(payload).to_bytes(2, "little") + b"P" + payload)
    out = io.BytesIO()
    report = convert_ulog(path, out)
    clean = convert_ulog(sample_data / "ulog" / "roboto__test.ulg", io.BytesIO())
    assert report.messages == clean.messages and report.extra_messages == clean.extra_messages
    skipped = [p for p in report.problems if p.kind.startswith("parameter changes with a value")]
    assert len(skipped) == 1 and "BAD_PARAM" in str(skipped[0])
    summary = make_reader(io.BytesIO(out.getvalue())).get_summary()
    assert summary.statistics.message_count == clean.messages + clean.extra_messages
