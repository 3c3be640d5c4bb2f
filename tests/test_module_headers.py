"""Every module of the installed ``flatuav`` package has a header of 1-3 lines (what it is for, its frame)."""

from __future__ import annotations

import ast
import functools
import importlib
import importlib.util
import pkgutil
import tomllib
from pathlib import Path

import flatuav

REPO = Path(__file__).resolve().parents[1]
MAX_LINES = 3


@functools.cache
def installed_modules() -> tuple[str, ...]:
    """Names of every module of ``flatuav``, subpackages installed from other folders included.

    ``pkgutil.walk_packages`` over ``flatuav.__path__`` alone misses ``flatuav.planning`` and the other
    packages that pyproject's package-dir maps from the repository's root folders (an editable
    install resolves them through a finder, not through ``flatuav/``), so each is walked too.
    """
    package_dir = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
    names = {"flatuav"}
    names.update(m.name for m in pkgutil.walk_packages(flatuav.__path__, "flatuav."))
    for pkg in sorted(package_dir):
        if pkg == "flatuav":
            continue
        module = importlib.import_module(pkg)
        names.add(pkg)
        names.update(m.name for m in pkgutil.walk_packages(module.__path__, pkg + "."))
    return tuple(sorted(names))


def header_lines(module: str) -> int:
    """Line count of the module's docstring (0: none), read from its source without importing it."""
    origin = importlib.util.find_spec(module).origin
    doc = ast.get_docstring(ast.parse(Path(origin).read_text(encoding="utf-8")), clean=False)
    return 0 if doc is None else len(doc.strip().splitlines())


def test_every_package_of_the_wheel_is_walked() -> None:
    modules = installed_modules()
    for pkg in ("flatuav.planning.timing.topp", "flatuav.hil.model_generated", "flatuav.logs.replay",
                "flatuav.firmware_bridge.upload", "flatuav.analysis.report", "flatuav.__main__"):
        assert pkg in modules
    assert len(modules) > 150


def test_module_headers_have_one_to_three_lines() -> None:
    counts = {m: header_lines(m) for m in installed_modules()}
    missing = sorted(m for m, n in counts.items() if n == 0)
    long = sorted(f"{m} ({n} lines)" for m, n in counts.items() if n > MAX_LINES)
    assert not missing and not long, (
        "modules without a docstring: " + (", ".join(missing) or "none")
        + f"; module docstrings longer than {MAX_LINES} lines: " + (", ".join(long) or "none"))
