"""How a package's command modules are collected into the ``flatuav`` app."""

from __future__ import annotations

import importlib
from collections.abc import Iterable

import typer


def register_modules(app: typer.Typer, package: str, module_names: Iterable[str]) -> None:
    """Import ``package.<name>`` for each name and call its ``register(app)``.

    A module that does not exist (yet) is skipped; an import error inside an existing module is not.
    """
    for name in module_names:
        qualified = f"{package}.{name}"
        try:
            module = importlib.import_module(qualified)
        except ModuleNotFoundError as exc:
            if exc.name == qualified:
                continue
            raise
        module.register(app)
