"""The console script assembles every package's commands and maps bad input to exit code 2."""

from __future__ import annotations

import signal
import subprocess
import sys

import pytest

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


@pytest.mark.parametrize("wrapper", [NameError, SystemError])
def test_an_error_raised_while_an_interrupt_unwinds_is_the_interrupt(monkeypatch, capsys, wrapper) -> None:
    # SIGTERM inside a third-party import (mavsdk's `except PackageNotFoundError` then raised a
    # NameError) or inside numba-compiled code (a SystemError): still exit 143 and one line
    import flatuav.cli as cli
    from flatuav.errors import Interrupted

    def run(argv):
        try:
            raise Interrupted(signal.SIGTERM)
        except Interrupted:
            raise wrapper("raised while the interrupt unwound")  # noqa: B904 (its context is the point)

    monkeypatch.setattr(cli, "_run", run)
    assert cli.main(["info", "x"]) == 143
    err = capsys.readouterr().err
    assert err.startswith("error: interrupted by SIGTERM") and len(err.strip().splitlines()) == 1
