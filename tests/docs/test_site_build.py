"""`make docs` builds the site strictly (broken links and anchors, pages missing from the nav,
docstrings naming parameters the code lacks, public modules without an API page all fail it), and
the built pages hold what the code says: every subcommand and its options, the API of each package,
BENCHMARKS.md as it is. One build, ~40 s of CPU (it runs on idle CPU beside the realtime tests)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
import doc_blocks as db  # noqa: E402

pytestmark = pytest.mark.timeout(900)


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("site")
    proc = subprocess.run(["make", "-s", "docs", f"DOCS_SITE={out}"], cwd=db.REPO,
                          capture_output=True, text=True, timeout=800,
                          env=dict(os.environ, PYTHONDONTWRITEBYTECODE="1"))
    assert proc.returncode == 0, f"make docs failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-6000:]}"
    return out


def _text(html: Path) -> str:
    return re.sub(r"<[^>]+>", " ", html.read_text(encoding="utf-8"))


def test_every_page_of_the_nav_is_built(site: Path) -> None:
    import yaml

    nav = yaml.safe_load((db.REPO / "mkdocs.yml").read_text().replace("!ENV", ""))["nav"]

    def pages(node):
        if isinstance(node, str):
            yield node
        elif isinstance(node, list):
            for item in node:
                yield from pages(item)
        elif isinstance(node, dict):
            for value in node.values():
                yield from pages(value)

    names = list(pages(nav))
    assert len(names) > 30
    for name in names:
        assert (site / name.replace(".md", ".html")).is_file(), name
    assert not (site / "notes").exists() and not (site / "_hooks").exists()


def test_the_cli_page_is_the_app(site: Path) -> None:
    from flatuav.cli import app

    text = _text(site / "reference" / "cli.html")
    for name, command in app.commands.items():
        assert f"flatuav {name}" in text, name
        for param in command.params:
            for opt in param.opts + param.off:
                if opt.startswith("--"):
                    assert opt in text, f"flatuav {name} {opt}"


def test_api_pages_render_the_docstrings(site: Path) -> None:
    planning = _text(site / "reference" / "api" / "planning.html")
    assert "plan_file" in planning and "load_plan" in planning
    from flatuav.planning.plan_io import load_plan

    first_line = load_plan.__doc__.strip().splitlines()[0]
    assert " ".join(first_line.split()[:5]) in " ".join(planning.split())
    logs = _text(site / "reference" / "api" / "logs.html")
    assert "open_log" in logs and "LogWriter" in logs
    for page in (site / "reference" / "api").glob("*.html"):  # Sphinx roles shown as code, not text
        assert not re.search(r":(class|func|data|mod|meth|attr):<code>", page.read_text()), page.name


def test_included_files_are_included_as_they_are(site: Path) -> None:
    bench = _text(site / "reference" / "benchmarks.html")
    headings = re.findall(r"^## (\S+)", (db.REPO / "BENCHMARKS.md").read_text(), re.MULTILINE)
    assert headings and all(h in bench for h in headings)
    home = (site / "index.html").read_text()
    assert "flatuav plan ──► PLAN.json" in home  # the README's chain diagram
    protocol = _text(site / "reference" / "servo-protocol.html")
    assert "COBS" in protocol and "NAK" in protocol
