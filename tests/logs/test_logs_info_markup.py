"""``flatuav info`` prints log-derived text verbatim (a ``[topic]`` is not Rich markup)."""

from __future__ import annotations

from flatuav.cli import main


def test_info_keeps_bracketed_topic_names_in_damage_report(sample_data, tmp_path, capsys) -> None:
    source = sample_data / "ulog" / "pxrs__corrupt_actuator_armed_wrong_size.ulg"
    assert main(["info", str(source)]) == 0
    printed = capsys.readouterr().out
    assert "what (@offset [topic])" in printed
    flat = " ".join(printed.split())
    # the resyncing walk skips the zeroed run (pyulog's reading skipped actuator_armed messages of
    # the wrong size after it); the salvage=False reading still names the topic in brackets
    # the log's writer left its tail as zero bytes, inside the message whose 3-byte header (size,
    # type) precedes them: from that header to the end of the file nothing is a message
    data = source.read_bytes()
    damaged_from = len(data.rstrip(b"\0")) - 3
    assert f"damaged bytes skipped up to the next valid message header: {len(data) - damaged_from}" \
        in flat and f"@{damaged_from}" in flat
    from flatuav.logs.info_cli import summary_text
    from flatuav.logs.ulog_file import UlogFile
    from flatuav.logs.ulog_log import UlogFlightLog

    log = UlogFlightLog.open(source)
    log.problems = [str(p) for p in UlogFile(source, salvage=False).problems]
    assert "[actuator_armed] data messages of the wrong size" in summary_text(log)
