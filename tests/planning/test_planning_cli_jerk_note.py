"""The 1 kHz flatness note of ``flatuav plan`` names the right remedy (add vs lower the jerk bound)."""

from __future__ import annotations

from pathlib import Path

import pytest

from flatuav.cli import main

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "paper_grasp.toml"


@pytest.mark.parametrize("jerk_line, remedy", [
    ("jerk_m_s3 = 30.0", "[limits].jerk_m_s3 = 30 still allows"),  # set but too loose at 8 m/s^2
    ("", "set [limits].jerk_m_s3 for a plan"),  # no jerk bound: bang-bang (accel 5: tilt holds)
])
def test_1khz_note_names_the_remedy(tmp_path, capsys, jerk_line: str, remedy: str) -> None:
    text = EXAMPLE.read_text()
    assert "jerk_m_s3 = 30.0" in text and "accel_m_s2 = 5.0" in text
    if jerk_line:
        text = text.replace("accel_m_s2 = 5.0", "accel_m_s2 = 8.0")
    text = text.replace("jerk_m_s3 = 30.0", jerk_line)
    spec = tmp_path / "task.toml"
    spec.write_text(text)
    assert main(["plan", str(spec), "-o", str(tmp_path / "plan.json")]) == 0
    printed = " ".join(capsys.readouterr().out.split())
    assert "note: the flatness map at 1 kHz:" in printed
    assert remedy in printed
