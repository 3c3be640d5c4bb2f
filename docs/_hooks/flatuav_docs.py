"""MkDocs hooks of the flatuav site: the CLI reference generated from the app's own declarations, the API
reference's source tree, and the check that every public module has an API page.

Loaded by ``mkdocs.yml`` (``hooks:``); ``make docs`` builds with ``mkdocs build --strict``, so a
:class:`~mkdocs.exceptions.PluginError` raised here fails the build. The functions that decide what
is public are plain functions, also used by ``tests/docs/``.
"""

from __future__ import annotations

import os
import re
import tomllib
from pathlib import Path

from mkdocs.exceptions import PluginError
from mkdocs.plugins import event_priority

REPO = Path(__file__).resolve().parents[2]
#: Where the API reference's source tree is laid out (``mkdocstrings`` ``paths:``).
API_SOURCE_TREE = REPO / "build" / "docs-api-src"
#: The API reference pages: every public module must be named in one ``::: module`` line there.
API_PAGES = "reference/api/"
#: The placeholder of ``reference/cli.md`` that the commands' generated reference replaces.
CLI_PLACEHOLDER = "<!-- flatuav-cli-reference -->"
_DIRECTIVE = re.compile(r"^:::\s+([\w.]+)\s*$", re.MULTILINE)
#: Sphinx roles in the numpydoc docstrings (``:class:`Task```), which mkdocstrings leaves as text.
_SPHINX_ROLE = re.compile(r":(?:py:)?(?:class|func|data|mod|meth|attr|obj|exc|const):(?=<code>)")
_SHORT_NAME = re.compile(r"<code>~(\.?(?:\w+\.)+)(\w+)</code>")


def package_dirs() -> dict[str, Path]:
    """The ``flatuav`` namespace's packages and the folders they install from (pyproject's
    ``[tool.setuptools.package-dir]``: ``flatuav.planning`` is ``planning/``, ...)."""
    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    mapping = pyproject["tool"]["setuptools"]["package-dir"]
    return {name: REPO / folder for name, folder in mapping.items()}


def is_cli_module(name: str) -> bool:
    """Command-line modules (``cli``, ``*_cli``, ``__main__``): the CLI reference documents them."""
    last = name.rsplit(".", 1)[-1]
    return last in ("cli", "__main__") or last.endswith("_cli")


def public_modules() -> list[str]:
    """Every module of the installed ``flatuav`` namespace that the API reference must document:
    all but the private ones (a name part starting with ``_``) and the command-line modules.

    Read from the source folders (nothing is imported), so a new module is found as soon as it
    is written.
    """
    names: set[str] = set()
    for package, folder in package_dirs().items():
        for path in folder.rglob("*.py"):
            rel = path.relative_to(folder).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            if not all((folder / Path(*rel.parts[:i]) / "__init__.py").exists()
                       for i in range(len(rel.parts))):
                continue  # a folder that is not a package (firmware sources, data)
            name = ".".join([package, *parts])
            if any(p.startswith("_") for p in parts) or is_cli_module(name):
                continue
            names.add(name)
    return sorted(names)


def documented_modules(docs_dir: Path) -> dict[str, str]:
    """``{module: page}`` for every ``::: module`` directive of the API reference pages."""
    found: dict[str, str] = {}
    for page in sorted((docs_dir / API_PAGES).glob("*.md")):
        for name in _DIRECTIVE.findall(page.read_text(encoding="utf-8")):
            found.setdefault(name, page.relative_to(docs_dir).as_posix())
    return found


def undocumented_modules(docs_dir: Path) -> list[str]:
    """Public modules that no API page names (the build fails on any)."""
    documented = documented_modules(docs_dir)
    return [m for m in public_modules() if m not in documented]


def lay_out_api_sources(target: Path = API_SOURCE_TREE) -> Path:
    """A folder where ``flatuav`` is one package tree (symlinks), as the installed wheel has it.

    The repository keeps ``flatuav.planning`` in ``planning/`` and so on (pyproject's
    package-dir), which a static reader (griffe, behind mkdocstrings) cannot follow; this tree
    puts each subpackage where its import name says.
    """
    root = target / "flatuav"
    if root.exists():
        for entry in root.iterdir():
            entry.unlink()
    root.mkdir(parents=True, exist_ok=True)
    dirs = package_dirs()
    for entry in dirs["flatuav"].iterdir():
        if entry.name != "__pycache__":
            (root / entry.name).symlink_to(entry)
    for package, folder in dirs.items():
        if package != "flatuav":
            (root / package.split(".", 1)[1]).symlink_to(folder)
    return target


def cli_reference_markdown() -> str:
    """Markdown for every ``flatuav`` subcommand (:func:`flatuav.commandline.reference_markdown`),
    made from the app's own declarations, so it cannot drift from the code or from ``--help``."""
    from flatuav.cli import app
    from flatuav.commandline import reference_markdown

    return reference_markdown(app)


# --- MkDocs events ------------------------------------------------------------------------


@event_priority(100)  # before mkdocstrings reads its `paths:` (it globs them once)
def on_config(config):
    os.environ.setdefault("COLUMNS", "100")
    lay_out_api_sources()
    return config


def on_files(files, config):
    missing = undocumented_modules(Path(config["docs_dir"]))
    if missing:
        raise PluginError(
            f"{len(missing)} public module(s) have no API page: {', '.join(missing)}; add a "
            f"'::: <module>' line for each to a page of docs/{API_PAGES} (see "
            "docs/development.md, 'Writing documentation')")
    return files


def sphinx_roles_to_code(html: str) -> str:
    """``:class:`~a.b.Task``` rendered as ``Task`` in code, as Sphinx shows it, not as role text."""
    return _SHORT_NAME.sub(r"<code>\2</code>", _SPHINX_ROLE.sub("", html))


def on_page_content(html, page, config, files):
    if page.file.src_uri.startswith(API_PAGES):
        html = sphinx_roles_to_code(html)
    return html


def on_page_markdown(markdown, page, config, files):
    if CLI_PLACEHOLDER in markdown:
        markdown = markdown.replace(CLI_PLACEHOLDER, cli_reference_markdown())
    return markdown
