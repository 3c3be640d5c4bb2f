"""Fuzz the ULog converter: random truncations and byte flips of real logs never hang or raise
anything but InputError, and a truncated log keeps exactly the messages that are complete.

Cases: ``FLATUAV_FUZZ_CASES`` (default 400, split between truncations and flips). Every case is
parsed and fully decoded (:class:`UlogFile`); every ``FULL_EVERY``-th case is also converted to
MCAP and read back (a conversion costs ~0.3 s here, the parse ~20 ms). A longer run:
``FLATUAV_FUZZ_CASES=5000 FLATUAV_FUZZ_FULL_EVERY=1 .venv/bin/python -m pytest
tests/logs/test_logs_fuzz.py``.
"""

from __future__ import annotations

import io
import os

import numpy as np
import pytest
from mcap.reader import make_reader

from flatuav.errors import InputError
from flatuav.logs import ulog_scan
from flatuav.logs.ulog_file import UlogFile
from flatuav.logs.ulog_to_mcap import convert_ulog

CASES = int(os.environ.get("FLATUAV_FUZZ_CASES", "400"))
FULL_EVERY = int(os.environ.get("FLATUAV_FUZZ_FULL_EVERY", "10"))
#: Real logs (~0.4 MB, ~80 ms a parse here) and small synthetic ones (~5 ms) for many cases.
REAL = ["roboto__test.ulg", "pyulog__sample_appended_multiple.ulg"]
SMALL = ["yulelog__trig_stats.ulg", "yulelog__short_list.ulg", "yulelog__powers.ulg"]


def _parse(path) -> tuple[dict[tuple[str, int], int], list] | None:
    """Index and decode every topic; returns message counts per topic, or None (InputError)."""
    try:
        log = UlogFile(path)
    except InputError:
        return None
    counts = {}
    for dataset in log.datasets:
        assert len(log.decode(dataset)) == dataset.count
        counts[(dataset.name, dataset.multi_id)] = dataset.count
    return counts, log.problems


def _check(path, case: int) -> tuple[dict[tuple[str, int], int], list] | None:
    parsed = _parse(path)
    if case % FULL_EVERY == 0:
        converted = _convert(path)
        assert (converted is None) == (parsed is None)
        if parsed is not None:
            assert converted[0] == {k: v for k, v in parsed[0].items()
                                    if k in converted[0] or not any(
                                        p.kind.startswith("topic with an unusable") and
                                        p.topic == k[0] for p in converted[1])}
    return parsed


def _convert(path) -> tuple[dict[tuple[str, int], int], list] | None:
    """Convert to memory; returns message counts per topic from the MCAP summary, or None."""
    out = io.BytesIO()
    try:
        report = convert_ulog(path, out)
    except InputError:
        return None
    summary = make_reader(io.BytesIO(out.getvalue())).get_summary()
    counts = {}
    for channel in summary.channels.values():
        if channel.topic.startswith("/fmu/out/"):
            key = (channel.metadata["px4.uorb_name"], int(channel.metadata["px4.instance"]))
            count = summary.statistics.channel_message_counts.get(channel.id, 0)
            if count:
                counts[key] = count
    return counts, report.problems


@pytest.mark.timeout(120)
def test_truncation_keeps_every_complete_message(sample_data, tmp_path) -> None:
    rng = np.random.default_rng(20261213)
    # no appended data in these: a message is complete exactly when it ends before the cut
    for name, share in (("roboto__test.ulg", 0.15), ("yulelog__trig_stats.ulg", 0.3),
                        ("yulelog__short_list.ulg", 0.05)):
        source = sample_data / "ulog" / name
        data = source.read_bytes()
        index = UlogFile(source)
        ends = {(d.name, d.multi_id): d.offsets + 3 + 2 + d.subscription.dtype.itemsize
                for d in index.datasets}
        starts = ulog_scan.walk_segment(index.buf, index.data_start, 1 << 50, True)[0]
        boundaries = set(starts.tolist()) | {len(data)}
        for case, cut in enumerate(rng.integers(index.data_start, len(data),
                                                max(int(CASES * share), 2))):
            path = tmp_path / "cut.ulg"
            path.write_bytes(data[:cut])
            result = _check(path, case)
            assert result is not None, cut
            counts, problems = result
            expected = {k: int(np.count_nonzero(v <= cut)) for k, v in ends.items()}
            expected = {k: v for k, v in expected.items() if v}
            assert counts == expected, (name, int(cut))
            assert not problems or problems[-1].offset < cut
            if int(cut) not in boundaries:  # cut inside a message: reported where
                assert problems and "truncated" in problems[-1].kind, int(cut)
        for case, cut in enumerate(rng.integers(0, index.data_start, 8)):  # inside definitions
            path = tmp_path / "cut.ulg"
            path.write_bytes(data[:cut])
            _check(path, case)  # InputError or a (smaller) log, never a traceback


@pytest.mark.timeout(120)
def test_random_byte_flips_never_crash(sample_data, tmp_path) -> None:
    rng = np.random.default_rng(7)
    names = REAL + SMALL * 4  # mostly small logs, so hundreds of cases stay cheap
    sources = {n: (sample_data / "ulog" / n).read_bytes() for n in set(names)}
    clean = {n: UlogFile(sample_data / "ulog" / n) for n in set(names)}
    damaged_reported = 0
    for case in range(CASES // 2):
        name = names[case % len(names)]
        data = bytearray(sources[name])
        flips = int(rng.integers(1, 9))
        # half the flips in the definitions section, where one byte changes the most
        region = clean[name].data_start if case % 2 else len(data)
        for position in rng.integers(0, region, flips):
            data[position] ^= int(rng.integers(1, 256))
        path = tmp_path / "flipped.ulg"
        path.write_bytes(bytes(data))
        result = _check(path, case)
        if result is None:
            continue
        counts, problems = result
        total = sum(d.count for d in clean[name].datasets)
        assert sum(counts.values()) <= total + flips  # a flip can't create many messages
        damaged_reported += bool(problems)
    assert damaged_reported > 0


def test_definitions_damage_is_a_problem_not_pyulogs_stdout_line(sample_data, tmp_path, capsys) -> None:
    """pyulog prints "File corruption detected while reading file definitions!" on stdout; our
    reader records it as a problem instead (``info`` stdout stays the table, and a damaged
    subscription costs only its own topic)."""
    source = sample_data / "ulog" / "foxmcap__test_ulog.ulg"
    clean = UlogFile(source)
    data = bytearray(source.read_bytes())
    data[17110:17114] = bytes(b ^ 0xFF for b in data[17110:17114])  # inside a format definition
    path = tmp_path / "definitions.ulg"
    path.write_bytes(bytes(data))
    damaged = UlogFile(path)
    assert capsys.readouterr().out == ""
    assert damaged.problems[0].kind == "corruption in the definitions section"
    assert len(damaged.datasets) == len(clean.datasets) - 1  # the topic of that format only
    assert sum(d.count for d in damaged.datasets) >= 0.99 * sum(d.count for d in clean.datasets)


@pytest.mark.parametrize("name", ["foxmcap__test_ulog.ulg", "frrs__battery_brownout.ulg"])
def test_definitions_damage_resyncs_at_the_next_valid_definition(sample_data, tmp_path, name) -> None:
    """40 seeded 4-byte overwrites inside the definitions section each keep at least 90 % of the
    data rows, or are refused in one line (a damaged FLAG_BITS that claims unknown incompatible
    features). pyulog's own walk kept 0-1.2 % for 3 of these 80 (a damaged header after an info
    message, or a damaged size that swallowed the subscriptions); this walk keeps >= 96.8 %."""
    source = sample_data / "ulog" / name
    raw = source.read_bytes()
    clean = UlogFile(source)
    total = sum(d.count for d in clean.datasets)
    rng = np.random.default_rng(11)
    kept = []
    for case in range(40):
        data = bytearray(raw)
        at = int(rng.integers(16, clean.data_start - 4))
        data[at:at + 4] = bytes(int(b) for b in rng.integers(0, 256, 4))
        path = tmp_path / f"defs{case}.ulg"
        path.write_bytes(bytes(data))
        try:
            damaged = UlogFile(path)
        except InputError as exc:
            assert "incompatible flag" in str(exc), (at, exc)
            continue
        rows = sum(d.count for d in damaged.datasets)
        kept.append(rows / total)
        assert rows / total >= 0.9, (at, rows, total, damaged.problems[:3])
        assert rows <= total
    assert len(kept) >= 38
