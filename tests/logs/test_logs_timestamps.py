"""The plausibility rules for ULog timestamps (flatuav.logs.timestamps): what is damage, what is
kept, and that a clean log's conversion needs none of the salvage walks."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flatuav.logs.timestamps import SPIKE_US, plausible_stamps_us, spikes


def _spikes_one_by_one(stamps: np.ndarray) -> list[int]:
    """The rule of :func:`spikes` written out per stamp, with no shortcut."""
    s = [float(x) for x in stamps]
    if len(s) < 3:
        return []
    out = []
    for i in range(1, len(s) - 1):
        ahead = s[i] - s[i - 1] > SPIKE_US and s[i] - s[i + 1] > SPIKE_US
        behind = s[i] - s[i - 1] < -SPIKE_US and s[i] - s[i + 1] < -SPIKE_US
        if ahead or behind:
            out.append(i)
    gaps = np.diff(np.array(s))
    if gaps[-1] > SPIKE_US and gaps[-1] > 1000 * float(np.median(gaps[:-1])):
        out.append(len(s) - 1)
    return out


def test_plausible_stamps_keep_messages_and_carry_the_previous_time() -> None:
    start = 1_000_000
    wild = np.array([1_500_000, 2**63 + 5, 2**64 - 1, 2_000_000], dtype=np.uint64)
    stamps, last, fixed = plausible_stamps_us(wild, start, previous_us=1_200_000)
    assert stamps.tolist() == [1_500_000, 1_500_000, 1_500_000, 2_000_000]
    assert (last, fixed) == (2_000_000, 2)
    first_bad = np.array([2**62, 3_000_000], dtype=np.uint64)
    assert plausible_stamps_us(first_bad, start, 1_200_000)[0].tolist() == [1_200_000, 3_000_000]
    empty = plausible_stamps_us(np.zeros(0, dtype=np.uint64), start, 1_200_000)
    assert (len(empty[0]), empty[1], empty[2]) == (0, 1_200_000, 0)


def test_spikes_are_damage_but_sparse_topics_are_not() -> None:
    second = 1_000_000
    steady = np.arange(0, 100 * second, second, dtype=np.uint64)
    hit = steady.copy()
    hit[40] += np.uint64(2**40)  # one damaged high byte: 12.7 days ahead
    hit[80] = 0  # one damaged to zero
    hit[-1] += np.uint64(2**36)  # the last one, 19 h ahead of a 1 s rate
    assert np.flatnonzero(spikes(hit)).tolist() == [40, 80, 99]
    sparse = np.array([5, 300, 900, 4000], dtype=np.uint64) * np.uint64(second)
    assert not spikes(sparse).any() and not spikes(steady).any()


@pytest.mark.parametrize("seed", range(40))
def test_spikes_is_the_rule_stamp_by_stamp(seed: int) -> None:
    """Random topics (steady, jittered, with jumps, drops, a far last stamp or time running back),
    including the ones the shortcut for stamps that never decrease answers."""
    rng = np.random.default_rng(seed)
    count = int(rng.integers(0, 300))
    step = float(rng.choice([1e3, 1e5, 1e6, 9e7]))  # up to 90 s between samples
    stamps = np.cumsum(rng.uniform(0.5, 1.5, count) * step) + 1e6
    for _ in range(int(rng.integers(0, 4))):
        if count:
            at = int(rng.integers(0, count))
            stamps[at] = float(rng.choice([0.0, stamps[at] + 2.0**40, stamps[at] - 7e7,
                                           stamps[at] + 6.1e7]))
    if count and rng.random() < 0.3:
        stamps[-1] += float(rng.choice([5e7, 7e7, 3.6e9]))
    stamps = np.clip(stamps, 0, None).astype(np.uint64)
    assert np.flatnonzero(spikes(stamps)).tolist() == _spikes_one_by_one(stamps)


def test_a_clean_log_converts_without_the_salvage_walks(sample_data: Path, tmp_path: Path) -> None:
    """The resyncing walks are imported only for damage (start-up of every small conversion)."""
    code = ("import sys; from flatuav.logs.ulog_to_mcap import convert_ulog; "
            "report = convert_ulog(sys.argv[1], sys.argv[2]); "
            "print(len(report.problems), 'flatuav.logs.ulog_salvage' in sys.modules)")
    clean = subprocess.run([sys.executable, "-c", code, str(sample_data / "ulog" / "roboto__test.ulg"),
                            str(tmp_path / "clean.mcap")], capture_output=True, text=True, check=True)
    assert clean.stdout.split() == ["0", "False"]
    damaged = subprocess.run([sys.executable, "-c", code,
                              str(sample_data / "ulog" / "pxrs__corrupt_format_not_utf8.ulg"),
                              str(tmp_path / "damaged.mcap")], capture_output=True, text=True,
                             check=True)
    problems, imported = damaged.stdout.split()
    assert int(problems) > 0 and imported == "True"
