"""The console script assembles every package's commands and maps bad input to exit code 2."""

from __future__ import annotations

import subprocess
import sys

from flatuav.cli import main


def test_help_lists_subcommands(capsys):
    code = main(["--help"])
    out = capsys.readouterr().out
    assert code == 0
    assert "plan" in out


def test_unknown_command_is_usage_error():
    assert main(["no-such-command"]) == 2


def test_console_script_runs_as_module():
    proc = subprocess.run(
        [sys.executable, "-m", "flatuav", "--help"], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    assert "Usage" in proc.stdout


def test_input_error_is_one_line_with_brackets_kept(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[task]\nmode = 3\n")
    code = main(["plan", str(bad), "-o", str(tmp_path / "p.json")])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert "Traceback" not in err
    assert len(err.splitlines()) == 1
    assert "[" in err  # "[table].field" survives (not eaten as rich markup)
