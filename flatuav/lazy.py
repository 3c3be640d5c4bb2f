"""Lazy re-exports for package ``__init__`` modules (PEP 562, as scientific-python's SPEC 1 /
``lazy_loader.attach_stub``): a public name is imported from its submodule on first use."""

from __future__ import annotations

import sys
from collections.abc import Callable
from functools import cache
from importlib import import_module
from pathlib import Path
from typing import Any

__all__ = ["attach", "import_in_background"]


def attach(package: str, init_file: str) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """Module-level ``__getattr__`` and ``__dir__`` for ``package``.

    The names to re-export, and where from, are the relative imports in the package's
    ``if TYPE_CHECKING:`` block, which type checkers and the import graph read as well; nothing
    is imported until a name is used, so ``import flatuav.<pkg>`` stays cheap.

    Parameters
    ----------
    package:
        The package's ``__name__``.
    init_file:
        The package's ``__file__`` (its ``__init__.py``).

    Returns
    -------
    (__getattr__, __dir__)
        Assign them at the package's top level: ``__getattr__, __dir__ = attach(__name__, __file__)``.
    """
    where = cache(lambda: _type_checking_imports(Path(init_file)))  # parsed on first use

    def __getattr__(name: str) -> Any:
        module = where().get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(import_module(module, package), name)
        setattr(sys.modules[package], name, value)  # later look-ups skip __getattr__
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(where()))

    return __getattr__, __dir__


def _type_checking_imports(init_file: Path) -> dict[str, str]:
    """Public name -> relative module (``".plan_io"``) from ``init_file``'s TYPE_CHECKING block."""
    import ast

    where: dict[str, str] = {}
    for node in ast.parse(init_file.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.If) and ast.unparse(node.test) == "TYPE_CHECKING":
            for stmt in node.body:
                if isinstance(stmt, ast.ImportFrom) and stmt.level == 1 and stmt.module:
                    where.update({alias.asname or alias.name: f".{stmt.module}"
                                  for alias in stmt.names})
    return where


def add_commands(app: Any, package: str, commands: dict[str, str], only: str | None = None) -> None:
    """Add a package's ``flatuav`` subcommands to ``app``, importing each command's module only
    when it is added.

    Parameters
    ----------
    app:
        The ``flatuav`` app (:class:`flatuav.commandline.App`).
    package:
        The package's ``__name__`` (``flatuav.logs``).
    commands:
        Subcommand name -> the package's module whose ``register(app)`` adds it (relative:
        ``".convert_cli"``), in help order.
    only:
        Add just this subcommand (``flatuav convert ...`` imports ``convert_cli`` alone); None:
        all of them.
    """
    for name, module in commands.items():
        if only is None or name == only:
            import_module(module, package).register(app)


def import_in_background(*modules: str) -> Any:
    """Start importing ``modules`` (absolute names) on a daemon thread; returns the thread.

    A command that must read a large file before it needs a heavy library (``flatuav replay``:
    Rerun, and the pandas pyarrow loads for Rerun, ~0.7 s) overlaps the two on a second core:
    the reading is mostly numpy, which releases the GIL. ``join()`` the thread before using the
    modules, and before exiting on an error too (no import is cut short at shutdown); an import
    that fails here is left to the caller's own import to raise.
    """
    import threading

    def run() -> None:
        for module in modules:
            try:
                import_module(module)
            except Exception:  # noqa: BLE001, S112 - the caller's import raises it again
                continue

    thread = threading.Thread(target=run, name="flatuav-imports", daemon=True)
    thread.start()
    return thread
