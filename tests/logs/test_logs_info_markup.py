"""``flatuav info`` prints log-derived text verbatim (a ``[topic]`` is not Rich markup)."""

from __future__ import annotations

from flatuav.cli import main


def test_info_keeps_bracketed_topic_names_in_damage_report(sample_data, tmp_path, capsys) -> None:
    source = sample_data / "ulog" / "pxrs__corrupt_actuator_armed_wrong_size.ulg"
    assert main(["info", str(source)]) == 0
    printed = capsys.readouterr().out
    assert "what (@offset [topic])" in printed
    assert "[actuator_armed] data messages of the wrong size" in " ".join(printed.split())
