"""The fault matrix covers the whole CLI: a new subcommand, path option or numeric option fails here
until the matrix (``faultkit.PROFILES``, the signal profiles) knows it.
"""

from __future__ import annotations

import sys
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import faultkit  # noqa: E402
import test_faults_signals  # noqa: E402

from flatuav.cli import app  # noqa: E402

COMMANDS = app.commands
#: the whole matrix (CI runs its refusals and a seeded sample of the rest; the sweep runs it all)
MATRIX = faultkit.all_cases(COMMANDS, sweep=True)


def test_every_subcommand_has_a_profile_and_a_signal_case() -> None:
    assert sorted(COMMANDS) == sorted(faultkit.PROFILES), "add the new subcommand to faultkit.PROFILES"
    assert sorted(COMMANDS) == sorted(p.command for p in test_faults_signals.SIGNAL_PROFILES)


def test_every_path_parameter_is_an_input_or_an_output() -> None:
    """Each path option/argument of each command is classified (read, written, or said why neither)."""
    missing = []
    for name, command in COMMANDS.items():
        known = faultkit.path_params(faultkit.PROFILES[name])
        for param in command.params:
            if param.kind != "path":
                continue
            flags = [o for o in param.opts if o.startswith("-")] or ["<arg>"]
            if not any(f in known for f in flags):
                missing.append(f"{name} {flags[0]}")
    assert not missing, f"path parameters the fault matrix does not know: {missing}"


def test_every_numeric_option_meets_every_absurd_value() -> None:
    ids = {c.id for c in MATRIX}
    missing = [f"{name}:value:{opt}={v}" for name, command in COMMANDS.items()
               for opt, _ in faultkit.numeric_options(command) for v in faultkit.VALUES
               if f"{name}:value:{opt}={v}" not in ids]
    assert not missing, missing
    numeric = {(name, p.name) for name, c in COMMANDS.items() for p in c.params
               if p.kind in ("int", "float")}
    assert len(numeric) == sum(len(faultkit.numeric_options(c)) for c in COMMANDS.values()) >= 25, numeric
    assert ("hil", "port") in numeric and ("export", "servo_number") in numeric  # ints are found too


def test_every_subcommand_meets_every_input_and_output_fault() -> None:
    per = Counter((c.command, c.family) for c in MATRIX)
    for name, profile in faultkit.PROFILES.items():
        has_inputs = any(isinstance(t, faultkit.In) for t in faultkit.path_params(profile).values())
        has_outputs = any(isinstance(t, faultkit.Out) for t in faultkit.path_params(profile).values())
        assert per[(name, "input")] >= (6 if has_inputs else 1), name
        assert per[(name, "output")] >= (4 if has_outputs else 0), name
    faults = {c.id.rsplit(":", 1)[-1] if not c.id.split(":")[-1].startswith("s") else c.id.split(":")[-2]
              for c in MATRIX if c.family == "input"}
    assert set(faultkit.INPUT_FAULTS) <= faults
