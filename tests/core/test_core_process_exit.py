"""How the ``flatuav`` process ends once a command has its exit code (:func:`flatuav.cli.run`).

Each case runs :func:`~flatuav.cli.run` in a fresh interpreter with :func:`~flatuav.cli.main`
replaced by a stand-in that returns a known code, so what is checked is only the exit path: the
atexit handlers still run (Rerun flushes there), and a signal that arrives after the command ended
leaves the command's own exit code instead of killing a finished run.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

SCRIPT = textwrap.dedent(
    """
    import atexit, os, signal, sys, time
    from flatuav import cli

    def fake_main():
        print("command output", flush=False)  # still buffered when main returns
        return {code}

    def at_exit():
        with open(sys.argv[1], "w") as marker:
            marker.write("atexit ran")
        if {signal_at_exit!r}:
            os.kill(os.getpid(), getattr(signal, {signal_at_exit!r}))
            time.sleep(10)  # the handler ends the process before this returns

    atexit.register(at_exit)
    cli.main = fake_main
    cli.run()
    """
)


@pytest.mark.parametrize("signal_at_exit", [None, "SIGINT", "SIGTERM"])
@pytest.mark.parametrize("code", [0, 1, 143])
def test_run_keeps_the_commands_exit_code_and_runs_atexit(tmp_path, code, signal_at_exit) -> None:
    marker = tmp_path / "marker.txt"
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT.format(code=code, signal_at_exit=signal_at_exit), str(marker)],
        capture_output=True, text=True, timeout=8,
    )  # fmt: skip
    assert proc.returncode == code, proc.stderr
    assert proc.stdout == "command output\n"  # buffered output is flushed before the exit
    assert marker.read_text() == "atexit ran"
    assert "Traceback" not in proc.stderr and "Fatal" not in proc.stderr
    late = [line for line in proc.stderr.splitlines() if "arrived after the command had finished" in line]
    if signal_at_exit is None:
        assert not late, proc.stderr
    else:  # one status line, so a late Ctrl-C is not mistaken for a lost one
        assert late == [f"flatuav {marker}: {signal_at_exit} arrived after the command had finished; "
                        f"exit {code} as it ended"], proc.stderr


WINDOW_SCRIPT = textwrap.dedent(
    """
    import os, signal, time
    from flatuav import cli

    def fake_main():  # as main() ends: its handlers are put back, a signal comes, then it returns
        os.kill(os.getpid(), getattr(signal, {signal_name!r}))
        time.sleep(0.05)
        return {code}

    cli.main = fake_main
    cli.run()
    """
)


@pytest.mark.parametrize("signal_name", ["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("code", [0, 2])
def test_a_signal_as_main_returns_is_held_and_answered_with_the_commands_code(code, signal_name) -> None:
    """The gap between main() putting back the handlers it replaced and its return: once in 30
    SIGINTs sent right after a ``replay`` wrote its file, Python's KeyboardInterrupt ended it (-2)."""
    proc = subprocess.run([sys.executable, "-c", WINDOW_SCRIPT.format(code=code, signal_name=signal_name)],
                          capture_output=True, text=True, timeout=8)  # fmt: skip
    assert proc.returncode == code, proc.stderr
    assert "Traceback" not in proc.stderr and "KeyboardInterrupt" not in proc.stderr, proc.stderr
    assert proc.stderr.strip().endswith(f"{signal_name} arrived after the command had finished; exit {code} as it ended")
