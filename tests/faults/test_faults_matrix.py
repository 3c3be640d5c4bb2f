"""The CLI-wide fault matrix, in-process: every subcommand x damaged inputs, absurd values, bad outputs.

Each case is one ``flatuav`` command line with one fault (see ``faultkit``); it runs through
``flatuav.cli.main`` with stdout/stderr captured at the file descriptor (not a TTY, so no progress
bar may appear on stderr), a SIGALRM watchdog (a run still going at the watchdog is interrupted as
Ctrl-C would and must then end with 130 and one line) and the address space capped a few GiB above
the test process. Every case asserts what docs/reference/exit-codes.md promises:

- no traceback; exit 2 when an input, value or output path is refused; non-zero whenever something
  failed, 0 only with every output written;
- exactly one ``error:`` line on stderr when the exit code is not 0, the last one; besides it only
  lines that say what they are (``warning:``, the command's own ``flatuav CMD:`` status line), no
  progress bar (stderr is not a TTY) and no wrapped or stray text;
- every input byte-identical afterwards (sha256 before/after), an earlier output of the same name
  unchanged by a failed run, no ``.partial`` temporary file and no new output left by a failed run
  unless stderr names it (a kept log);
- salvaged logs (exit 0 after truncation) say what was damaged; a converted damaged log reads back
  with a plausible duration.

Value rules: NaN and +-inf are refused everywhere; -1 unless the option is signed (angles, time
offsets); 0 where the profile says it is meaningless (ports, rates, speeds, timeouts); 1e300 where it
is absurd rather than merely long (``Profile.bounded``); integers given 1e300 are not integers.

Unwritable output: the tests run as root, who can write into a chmod 0o500 folder, so "unwritable"
is a path under /proc (no file can be created there, even by root) and a path through a regular file
(``a-file/out``).

CI runs every case that must be refused (cheap once a command checks before it works) and
``Profile.work_ci`` seeded picks per subcommand among the cases that may do the whole work (an
accepted value, a salvaged log). ``FLATUAV_FAULT_SWEEP=1`` runs the whole matrix: every case, four
seeds per truncation/flip, every numeric field of the task TOML with every absurd value (~800 cases,
tens of minutes). ``FLATUAV_FAULT_SEED=N`` changes the base seed; ``FLATUAV_FAULT_REPORT=FILE``
appends one JSON line per case (argv, exit code, stderr line, what broke).
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

import faultkit  # noqa: E402

from flatuav.cli import app  # noqa: E402

SUBCOMMANDS = app.commands
CASES = faultkit.all_cases(SUBCOMMANDS)


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_fault_case(case: faultkit.Case, goods, tmp_path, capfd, monkeypatch) -> None:
    profile = faultkit.PROFILES[case.command]
    monkeypatch.chdir(tmp_path)   # default output names (flatuav-sim-<time>.mcap) land in the case folder
    prep = faultkit.prepare(case, goods, tmp_path)
    try:
        outcome = faultkit.run_in_process(prep.argv, capfd, profile.watchdog_s)
    finally:
        for held in prep.keep_open:
            held.close() if hasattr(held, "close") else __import__("os").close(held)
    found = faultkit.problems(case, prep, outcome)
    if not found and outcome.code == 0:
        found += success_problems(case, prep, goods, capfd)
    first = faultkit.error_line(outcome.err)
    faultkit.record(case.id, case.family, prep.argv, outcome.code, outcome.seconds, first, found)
    assert not found, (f"flatuav {' '.join(prep.argv)}\n  exit {outcome.code} in {outcome.seconds:.1f} s; "
                       f"stderr: {first[:200]}\n  " + "\n  ".join(found))


def success_problems(case: faultkit.Case, prep: faultkit.Prepared, goods, capfd) -> list[str]:
    """A damaged log converted with exit 0 must read back, no longer than the original log."""
    if case.command != "convert" or not case.damaged or "log.ulg" not in case.faults:
        return []
    out = prep.outputs[0]
    seen = faultkit.run_in_process(["info", str(out)], capfd, 20.0)
    if seen.code != 0:
        return [f"convert exited 0 but 'info' of its MCAP exits {seen.code}: "
                f"{(faultkit.error_lines(seen.err) or [''])[0][:160]}"]
    original = faultkit.run_in_process(["info", str(goods["mcap"])], capfd, 20.0)
    got, limit = faultkit.finite_duration_s(seen.out), faultkit.finite_duration_s(original.out)
    if got is not None and limit is not None and got > limit * 1.01 + 1.0:
        return [f"the salvaged MCAP claims a duration of {got:.6g} s, the undamaged log lasts {limit:.6g} s"]
    return []
