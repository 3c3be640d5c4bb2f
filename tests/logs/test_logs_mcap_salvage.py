"""A footer-less MCAP (its writer died) with damaged bytes keeps every message it still holds.

The salvage scan skips a damaged record and resyncs on the next valid one; its report is one short
line of offsets and counts, never raw bytes.
"""

from __future__ import annotations

import io
import random
from pathlib import Path

import pytest
from mcap.opcode import Opcode
from mcap.reader import make_reader

from flatuav.logs import open_log
from flatuav.logs.mcap_salvage import SalvageReport, salvage_records
from flatuav.logs.ulog_to_mcap import convert_ulog


@pytest.fixture(scope="module")
def footerless(sample_data: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int]:
    """A real converted ULog cut at its DataEnd record (summary and footer gone), and the number of
    messages the intact file shows."""
    folder = tmp_path_factory.mktemp("salvage")
    whole = folder / "whole.mcap"
    convert_ulog(sample_data / "ulog" / "pyulog__sample.ulg", whole)
    total, _problems = _counts(whole)  # what the intact file shows a user
    data = whole.read_bytes()
    data_end = data.rfind(bytes([Opcode.DATA_END]) + (4).to_bytes(8, "little"))
    assert data_end > 0
    cut = folder / "footerless.mcap"
    cut.write_bytes(data[:data_end])
    return cut, total


def _counts(path: Path) -> tuple[int, list[str]]:
    log = open_log(path)
    return sum(t.count for t in log.topics), list(log.problems)


def _schema_offset(data: bytes, index: int = 0) -> int:
    """Offset of the ``index``-th Schema record (the second follows the first Channel record)."""
    pos = 8
    while True:
        if data[pos] == Opcode.SCHEMA:
            if index == 0:
                return pos
            index -= 1
        pos += 9 + int.from_bytes(data[pos + 1:pos + 9], "little")


def test_footerless_file_keeps_every_message(footerless: tuple[Path, int]) -> None:
    path, total = footerless
    count, problems = _counts(path)
    assert count == total
    assert "no usable summary" in problems[-1] and "skipped" not in problems[-1]


# the schema record's opcode, its length field (low to high byte), a byte of its id; the second
# schema follows a Channel record, which must survive the damaged record after it (it used to be
# dropped, losing that topic), and a damaged length that still parses must not swallow a record
@pytest.mark.parametrize(("schema", "byte"), [(0, 1), (0, 3), (0, 8), (1, 0), (1, 1), (1, 10)])
def test_one_bad_byte_in_a_schema_record_loses_only_that_record(footerless: tuple[Path, int],
                                                               tmp_path: Path, schema: int,
                                                               byte: int) -> None:
    path, total = footerless
    data = bytearray(path.read_bytes())
    at = _schema_offset(bytes(data), schema)
    data[at + byte] ^= 0x5A
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    count, problems = _counts(damaged)
    assert count == total  # messages of the topic whose schema was lost are still there
    line = problems[-1]
    if byte == 10:  # a byte of the id: the record still parses, it just names another schema
        assert "damaged range" not in line
    else:  # the opcode or the length: the record itself is skipped, at its offset
        assert "skipped 1 damaged range(s)" in line and f" {at}+" in line
    # the channels that used this schema, read from the intact file by mcap's own reader, are the
    # ones the report names as undecodable (and no others)
    summary = make_reader(io.BytesIO(path.with_name("whole.mcap").read_bytes())).get_summary()
    schema_id = int.from_bytes(bytes(path.read_bytes()[at + 9:at + 11]), "little")
    topics = sorted(c.topic for c in summary.channels.values() if c.schema_id == schema_id)
    assert topics, schema_id
    lost = line.split("Schema record was lost (messages counted, not decodable): ", 1)[1]
    assert sorted(lost.split(", ")) == topics, (lost, topics)
    assert "Channel record was lost" not in line
    assert len(line) < 600 and "\\x" not in line


def _chunks(data: bytes) -> list[tuple[int, int]]:
    """(start, end) byte range of every chunk record of an intact file."""
    out = []
    pos = 8
    while pos + 9 <= len(data):
        length = int.from_bytes(data[pos + 1:pos + 9], "little")
        if data[pos] == Opcode.CHUNK:
            out.append((pos, pos + 9 + length))
        pos += 9 + length
    return out


def test_damage_inside_chunks_loses_only_the_chunks_hit(footerless: tuple[Path, int],
                                                        tmp_path: Path) -> None:
    path, total = footerless
    clean = path.read_bytes()
    chunks = _chunks(clean)
    per_chunk = {}
    for offset, item in salvage_records(path, SalvageReport()):
        per_chunk[offset] = per_chunk.get(offset, 0) + (type(item).__name__ == "Message")
    assert len(chunks) >= 3
    rng = random.Random(14)
    for case in range(6):
        data = bytearray(clean)
        hit = set()
        for _ in range(2):
            start, end = chunks[rng.randrange(len(chunks))]
            data[rng.randrange(start + 9, end)] ^= 1 + rng.randrange(255)
            hit.add(start)
        damaged = tmp_path / f"d{case}.mcap"
        damaged.write_bytes(bytes(data))
        report = SalvageReport()
        list(salvage_records(damaged, report))
        count, problems = _counts(damaged)
        lost = sum(per_chunk.get(start, 0) for start in hit)
        assert count >= total - lost  # everything outside the damaged chunks is still there
        assert report.bad_chunks <= len(hit) and report.skipped_ranges <= 2 * len(hit)
        assert len(problems[-1]) < 1000 and "\\x" not in problems[-1]


def _first_top_level(data: bytes, opcode: int) -> int:
    pos = 8
    while data[pos] != opcode:
        pos += 9 + int.from_bytes(data[pos + 1:pos + 9], "little")
    return pos


@pytest.mark.parametrize("byte", [0, 1, 8])  # the opcode, the length (low and high byte)
def test_a_damaged_channel_record_is_rebuilt_from_the_summarys_copy(sample_data: Path, tmp_path: Path,
                                                                    byte: int) -> None:
    """A damaged footer (no usable summary: the linear scan runs) and a damaged Channel
    record in the data section: the summary section's copy of that Channel, met at the end of the
    scan, gives its messages back."""
    whole = tmp_path / "whole.mcap"
    convert_ulog(sample_data / "ulog" / "pyulog__sample.ulg", whole)
    total, _ = _counts(whole)
    data = bytearray(whole.read_bytes())
    at = _first_top_level(bytes(data), Opcode.CHANNEL)
    data[at + byte] ^= 0x5A
    footer = len(data) - 8 - 29
    assert data[footer] == Opcode.FOOTER
    data[footer + 9 + 7] ^= 0x5A  # the footer's summary_start (high byte): the summary can't be found
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    count, problems = _counts(damaged)
    assert count == total
    assert "no usable summary" in problems[-1] and "rebuilt from a later copy" in problems[-1]
    assert "not readable" not in problems[-1]


def test_without_a_summary_a_lost_channels_messages_are_counted(footerless: tuple[Path, int],
                                                                tmp_path: Path) -> None:
    path, total = footerless
    data = bytearray(path.read_bytes())
    at = _first_top_level(bytes(data), Opcode.CHANNEL)
    data[at] ^= 0x5A
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    count, problems = _counts(damaged)
    assert 0 < count < total
    assert f"{total - count} messages of 1 channel(s) whose Channel record was lost" in problems[-1]
