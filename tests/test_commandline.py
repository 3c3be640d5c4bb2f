"""flatuav.commandline: how a command's declarations read a command line, what a bad one says, and
what --help and the reference page show."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Annotated

import pytest

from flatuav.commandline import (
    App,
    Argument,
    Command,
    HelpShown,
    Option,
    UsageError,
    reference_markdown,
)


def sample(
    log: Path = Argument(..., help="Input log."),
    output: Path = Option(..., "-o", "--output", help="Output file."),
    speed: float = Option(1.0, help="Seconds per second."),
    count: int | None = Option(None, "--count", help="How many."),
    lockstep: bool = Option(False, help="Own clock."),
    quiet: bool = Option(False, "--quiet", "-q", help="No bar."),
    param: list[str] = Option([], "--param", help="NAME=VALUE (repeatable)."),
    label: str | None = Option(None, help="A label."),
) -> dict:
    """Do the sample thing.

    More words about it."""
    return dict(locals())


COMMAND = Command("sample", sample)


@pytest.mark.parametrize(("argv", "expected"), [
    (["x.ulg", "-o", "y.mcap"], {"log": Path("x.ulg"), "output": Path("y.mcap"), "speed": 1.0,
                                  "count": None, "lockstep": False, "quiet": False, "param": [],
                                  "label": None}),
    (["-oy.mcap", "x.ulg"], {"output": Path("y.mcap"), "log": Path("x.ulg")}),
    (["x.ulg", "--output=y.mcap", "--speed", "-2.5"], {"speed": -2.5}),
    (["x.ulg", "-o", "y", "--lockstep", "-q", "--count", "3"], {"lockstep": True, "quiet": True,
                                                               "count": 3}),
    (["x.ulg", "-o", "y", "--lockstep", "--no-lockstep"], {"lockstep": False}),
    (["x.ulg", "-o", "y", "--param", "A=1", "--param", "B=2"], {"param": ["A=1", "B=2"]}),
    (["-o", "y", "--", "-odd-name.ulg"], {"log": Path("-odd-name.ulg")}),
    (["x.ulg", "-o", "y", "--speed", "nan"], {}),
    (["x.ulg", "-o", "y", "--label", "--quiet"], {"label": "--quiet", "quiet": False}),
])
def test_command_lines_read_as_typer_read_them(argv: list[str], expected: dict) -> None:
    values = COMMAND.parse(argv)
    for name, value in expected.items():
        assert values[name] == value, name
    assert sample(**values) == values  # every parameter is given, nothing else


@pytest.mark.parametrize(("argv", "message"), [
    ([], "Missing argument 'LOG'."),
    (["x.ulg"], "Missing option '-o' / '--output'."),
    (["x.ulg", "-o"], "Option '-o' requires an argument."),
    (["x.ulg", "-o", "y", "--speed", "fast"], "Invalid value for '--speed': 'fast' is not a valid float."),
    (["x.ulg", "-o", "y", "--count", "2.5"], "Invalid value for '--count': '2.5' is not a valid integer."),
    (["x.ulg", "-o", "y", "--sped", "2"], "No such option: --sped Did you mean --speed?"),
    (["x.ulg", "-o", "y", "--bogus"], "No such option: --bogus"),
    (["x.ulg", "z.ulg", "-o", "y"], "Got unexpected extra argument (z.ulg)"),
    (["x.ulg", "-o", "y", "--quiet=yes"], "Option '--quiet' does not take a value."),
])
def test_a_bad_command_line_is_one_usage_error(argv: list[str], message: str) -> None:
    with pytest.raises(UsageError) as raised:
        COMMAND.parse(argv)
    assert str(raised.value) == message
    assert raised.value.command == "flatuav sample" and raised.value.exit_code == 2


def test_help_shows_every_declaration_with_defaults_and_what_is_required() -> None:
    with pytest.raises(HelpShown) as shown:
        COMMAND.parse(["x.ulg", "--help"])
    text = shown.value.text
    assert text.startswith("Usage: flatuav sample [OPTIONS] LOG\n\n  Do the sample thing.")
    assert "More words about it." in text
    rows = {line.split()[0].rstrip(","): line for line in text.splitlines() if line.startswith("  -")}
    assert "[required]" in rows["-o"] and "--output PATH" in rows["-o"]
    assert "[default: 1.0]" in rows["--speed"] and "FLOAT" in rows["--speed"]
    assert "--lockstep / --no-lockstep" in rows["--lockstep"] and "[default: --no-lockstep]" in text
    assert "-q, --quiet" in rows["-q"] and "[default" not in rows["-q"]
    assert "[default" not in rows["--count"]  # None is no default worth showing
    assert "--help" in rows


def test_the_app_runs_a_command_and_names_unknown_ones() -> None:
    app = App("flatuav", "The tool.")
    app.command("sample")(sample)
    assert app.run(["sample", "x", "-o", "y", "-q"])["quiet"] is True
    with pytest.raises(UsageError, match=r"No such command 'sampel'\. Did you mean 'sample'\?"):
        app.run(["sampel"])
    with pytest.raises(HelpShown) as shown:
        app.run([])
    assert shown.value.exit_code == 2 and "  sample  Do the sample thing." in shown.value.text
    reference = reference_markdown(app)
    assert "## `flatuav sample`" in reference
    for name in ("`LOG`", "`-o, --output PATH`", "`--lockstep / --no-lockstep`", "`--param TEXT`"):
        assert name in reference, name


def test_an_undeclared_parameter_is_a_programming_error() -> None:
    def broken(log: Path) -> None:
        """Broken."""

    with pytest.raises(TypeError, match="parameter log is not declared"):
        _ = Command("broken", broken).params


def test_flatuav_convert_starts_without_typer_or_click() -> None:
    """The start-up cost that made convert 1.5-1.8x pyulog's parse (issue 20)."""
    code = ("import sys; from flatuav.cli import main; code = main(['convert', '--help']); "
            "print(code, sorted(m for m in sys.modules if m.split('.')[0] in ('typer', 'click')))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert proc.stdout.splitlines()[-1] == "0 []"
    assert "Usage: flatuav convert [OPTIONS] LOG" in proc.stdout


def annotated(
    log: Annotated[Path, Argument(help="Input log.")],
    system: Annotated[int | None, Option("--system", help="MAVLink system id.")] = None,
    fast: Annotated[bool, Option(help="Hurry.")] = False,
) -> dict:
    """Declared inside Annotated."""
    return dict(locals())


def test_annotated_declarations_keep_the_function_callable() -> None:
    command = Command("annotated", annotated)
    assert command.parse(["x.ulg"]) == {"log": Path("x.ulg"), "system": None, "fast": False}
    assert command.parse(["x.ulg", "--system", "7", "--fast"])["system"] == 7
    assert annotated(Path("x.ulg")) == {"log": Path("x.ulg"), "system": None, "fast": False}
    with pytest.raises(UsageError, match=r"Missing argument 'LOG'\."):
        command.parse([])
    assert "--fast / --no-fast" in command.help_text()
