"""Every command shown in README.md and docs/ runs in a test or is checked against the code, every
figure in docs/img comes from the code, and the hand-written tables that restate the code (exit
codes) agree with it. Fast: nothing here runs a command (tests/docs/test_tutorials.py does)."""

from __future__ import annotations

import importlib.util
import re
import shlex
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
import doc_blocks as db  # noqa: E402

PAGES = db.doc_pages()
BLOCKS = [b for p in PAGES for b in db.command_blocks(p)]
RUN_OPTIONS = {"exit", "timeout"}
ACTIONS = {"image", "screenshot", "output"}
#: Figures in docs/img made by a test outside the tutorials (with FLATUAV_WRITE_DOC_IMAGES=1).
IMAGE_SOURCES = {"replay_grip.png": "tests/logs/test_logs_replay_viewer.py"}


def _hook():
    path = db.DOCS / "_hooks" / "flatuav_docs.py"
    spec = importlib.util.spec_from_file_location("flatuav_docs_hook", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_pages_have_command_blocks() -> None:
    assert len(BLOCKS) > 20
    assert {b.kind for b in BLOCKS} == set(db.KINDS)


@pytest.mark.parametrize("block", BLOCKS, ids=[b.where for b in BLOCKS])
def test_every_command_block_says_how_it_is_tested(block: db.Block) -> None:
    assert block.marker is not None, (
        f"{block.where}: a {block.language} block without a '<!-- docs-test: ... -->' marker "
        "(docs/development.md, 'Writing documentation')")
    assert block.kind in db.KINDS, f"{block.where}: unknown docs-test kind {block.kind!r}"
    if block.kind == "run":
        unknown = set(block.options()) - RUN_OPTIONS
        assert not unknown, f"{block.where}: unknown run options {sorted(unknown)}"
        for action, arg in block.actions():
            assert action in ACTIONS, f"{block.where}: unknown action {action!r}"
            if action in ("image", "screenshot"):
                source, _, name = arg.partition("=")
                assert source and name.endswith(".png"), f"{block.where}: {action} FILE=NAME.png"
            else:
                assert db.expected_output(block.page, block) is not None, (
                    f"{block.where}: 'output' needs a text block right after the commands")
    elif block.kind in ("same-as", "covered-by"):
        assert block.args, f"{block.where}: {block.kind} needs a page or file"
    else:
        assert block.args, f"{block.where}: parse-only needs a reason"


def _run_lines(page: Path) -> set[str]:
    return {line for b in db.command_blocks(page) if b.kind == "run" for line in b.command_lines()}


@pytest.mark.parametrize("block", [b for b in BLOCKS if b.kind == "same-as"],
                         ids=lambda b: b.where)
def test_same_as_commands_run_on_that_page(block: db.Block) -> None:
    page = db.DOCS / block.args
    assert page.is_file(), f"{block.where}: no page {block.args}"
    ran = _run_lines(page)
    for line in block.command_lines():
        assert line in ran, f"{block.where}: {line!r} runs in no 'run' block of {block.args}"


def _make_recipe(target: str) -> list[str]:
    text = (db.REPO / "Makefile").read_text()
    m = re.search(rf"^{re.escape(target)}:.*\n((?:\t.*\n)+)", text, re.MULTILINE)
    assert m, f"the Makefile has no target {target!r}"
    return [line.strip() for line in m.group(1).splitlines()]


@pytest.mark.parametrize("block", [b for b in BLOCKS if b.kind == "covered-by"],
                         ids=lambda b: b.where)
def test_covered_by_files_run_those_commands(block: db.Block) -> None:
    path = db.REPO / block.args
    assert path.is_file(), f"{block.where}: no file {block.args}"
    text = path.read_text()
    for line in block.command_lines() or ([] if block.language == "python" else ["?"]):
        words = shlex.split(line)
        if words[0] == "make" and line not in text:
            flatuav = [r for r in _make_recipe(words[1]) if "bin/flatuav " in r]
            assert flatuav, f"{block.where}: make {words[1]} runs no flatuav command"
            sub = flatuav[0].split("bin/flatuav ", 1)[1].split()[0]
            assert f"flatuav {sub}" in text or f'"{sub}"' in text, (
                f"{block.where}: {block.args} does not run 'flatuav {sub}' (make {words[1]})")
        else:
            assert " ".join(words[:2]) in text, f"{block.where}: {block.args} does not run {line!r}"
    if block.language == "python":
        included = re.findall(r'--8<-- "([^"]+)"', block.code)
        assert included and all(Path(i).name in text for i in included), block.where


def _parse_with_the_cli(argv: list[str]) -> None:
    from flatuav.cli import app

    command = app.commands.get(argv[0])
    assert command is not None, f"no command flatuav {argv[0]}"
    command.parse(list(argv[1:]))


@pytest.mark.parametrize("block", [b for b in BLOCKS if b.kind == "parse-only"],
                         ids=lambda b: b.where)
def test_parse_only_commands_parse(block: db.Block) -> None:
    for line in block.command_lines():
        argv = db.flatuav_argv(line)
        if argv is not None:
            try:
                _parse_with_the_cli(argv)
            except Exception as exc:  # a UsageError, or HelpShown for --help
                pytest.fail(f"{block.where}: {line!r} does not parse: {exc}")
        elif line.startswith("make "):
            _make_recipe(shlex.split(line)[1])


def test_a_renamed_option_fails_the_parse() -> None:
    _parse_with_the_cli(["servo", "plan.json", "--port", "/dev/ttyUSB0", "--baud", "115200"])
    with pytest.raises(Exception, match="--no-such-option"):
        _parse_with_the_cli(["servo", "plan.json", "--no-such-option"])


def test_output_check_masks_numbers_and_catches_a_changed_line() -> None:
    printed = "planned in 512 ms; wrote plan.json\n│ speed  │  3.781 │ ok │\nlast line\n"
    assert db.output_matches("...\n│ speed │ 9.9 │ ok │\n...", printed) is None
    assert db.output_matches("planned in 3485 ms; wrote plan.json\nlast line", printed) is None
    assert db.output_matches("│ speed │ 3.781 │ FAIL │", printed) == "│ speed │ 3.781 │ FAIL │"
    assert db.output_matches("last line\nplanned in 1 ms; wrote plan.json", printed) is not None
    assert db.output_matches(".../plan.json", "/tmp/x/plan.json") is None


def test_every_figure_comes_from_the_code_and_is_shown() -> None:
    made = {arg.split("=", 1)[1] for b in BLOCKS if b.kind == "run"
            for action, arg in b.actions() if action in ("image", "screenshot")}
    made |= set(IMAGE_SOURCES)
    for name, test in IMAGE_SOURCES.items():
        assert "FLATUAV_WRITE_DOC_IMAGES" in (db.REPO / test).read_text() and name in (db.REPO / test).read_text()
    on_disk = {p.name for p in (db.DOCS / "img").glob("*.png")}
    assert on_disk - made == set(), f"figures no test makes: {sorted(on_disk - made)}"
    assert made - on_disk == set(), f"make docs-images and commit: {sorted(made - on_disk)}"
    shown = "".join(p.read_text() for p in PAGES)
    unshown = {n for n in on_disk if f"img/{n}" not in shown}
    assert not unshown, f"figures no page shows: {sorted(unshown)}"


def test_exit_code_table_is_the_code() -> None:
    import flatuav.errors as errors

    page = (db.DOCS / "reference" / "exit-codes.md").read_text()
    rows = re.findall(r"^\|\s*(\d+)\s*\|.*\|(.*)\|\s*$", page, re.MULTILINE)
    table = {int(code): re.findall(r"`(\w+)`", names) for code, names in rows}
    for code, classes in table.items():
        for name in classes:
            cls = getattr(errors, name)
            assert code in (getattr(cls, "exit_code", None), 130, 143), f"{name}: exit {code}?"
    codes = {c.exit_code for c in vars(errors).values()
             if isinstance(c, type) and issubclass(c, errors.FlatuavError) and hasattr(c, "exit_code")}
    assert codes <= set(table), f"exit codes of flatuav.errors without a row: {sorted(codes - set(table))}"
    assert {0, 1, 2, 3, 130, 143} <= set(table)


def test_every_public_module_has_an_api_page() -> None:
    hook = _hook()
    modules = hook.public_modules()
    assert "flatuav.planning.planner" in modules and "flatuav.logs.reader" in modules
    assert not any(hook.is_cli_module(m) or "._" in m for m in modules)
    assert hook.undocumented_modules(db.DOCS) == []


def test_a_module_missing_from_the_api_pages_is_named(tmp_path: Path) -> None:
    hook = _hook()
    api = tmp_path / "reference" / "api"
    api.mkdir(parents=True)
    lines = [f"::: {m}" for m in hook.public_modules() if m != "flatuav.frames"]
    (api / "all.md").write_text("# API\n\n" + "\n\n".join(lines) + "\n")
    assert hook.undocumented_modules(tmp_path) == ["flatuav.frames"]


def test_the_cli_reference_comes_from_the_app() -> None:
    from flatuav.cli import app

    text = _hook().cli_reference_markdown()
    for name in app.commands:
        assert f"## `flatuav {name}`" in text, name
    assert "`--plot" in text and "`--connect" in text


def test_resource_ceilings_table_is_the_code() -> None:
    from flatuav.validate import CEILINGS

    page = (db.DOCS / "reference" / "resource-ceilings.md").read_text()
    rows = dict(re.findall(r"^\| ([^|]+?) \| ([^|]+?) \|", page, re.MULTILINE))
    shown = {  # table row -> what it must say, from flatuav.validate.CEILINGS
        "plan duration": f"{CEILINGS.plan_duration_s:g} s",
        "kinematic bound": f"{CEILINGS.bound_value:.0e}".replace("e+0", "e"),
        "points of one dense time grid": f"{CEILINGS.timing_grid_points:,}",
        "samples in a PLAN.json": f"{CEILINGS.plan_samples:,}",
        "PLAN.json size": f"{CEILINGS.plan_file_bytes >> 20} MiB",
        "distance of a plan point from the NED origin": f"{CEILINGS.leg_length_m / 1000:g} km",
        "offboard setpoints": f"{CEILINGS.setpoints:,}",
        "points of the path polyline": f"{CEILINGS.polyline_points:,}",
    }
    for row, value in shown.items():
        assert row in rows, f"resource-ceilings.md lost its row {row!r}"
        assert rows[row].startswith(value), f"{row}: the page says {rows[row]!r}, the code {value!r}"


def _slug(heading: str) -> str:
    """Python-Markdown's toc slug (what the site's anchors are)."""
    text = re.sub(r"[^\w\s-]", "", heading.replace("`", "")).strip().lower()
    return re.sub(r"[-\s]+", "-", text)


def test_readme_links_reach_pages_and_headings() -> None:
    """The site's strict build checks its own links; the README is not built, so here."""
    readme = (db.REPO / "README.md").read_text()
    links = re.findall(r"\]\(([^)#\s]+)(?:#([^)\s]+))?\)", readme)
    assert len(links) > 15
    for target, anchor in links:
        path = db.REPO / target
        assert path.exists(), f"README links to a missing {target}"
        if anchor:
            headings = re.findall(r"^#+ (.+)$", path.read_text(), re.MULTILINE)
            assert anchor in {_slug(h) for h in headings}, f"README: no heading #{anchor} in {target}"


def test_sphinx_roles_render_as_code() -> None:
    to_code = _hook().sphinx_roles_to_code
    assert to_code("into :class:<code>Task</code> and :func:<code>load_plan</code>") == \
        "into <code>Task</code> and <code>load_plan</code>"
    assert to_code(":class:<code>~flatuav.planning.constraints.ConstraintCheck</code>") == \
        "<code>ConstraintCheck</code>"
    assert to_code(":class:<code>~.replay.ReplaySummary</code>") == "<code>ReplaySummary</code>"
    assert to_code("ratio: 3 <code>x</code>") == "ratio: 3 <code>x</code>"
