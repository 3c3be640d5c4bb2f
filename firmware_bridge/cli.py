"""Subcommands of the ``firmware_bridge`` package, assembled by :mod:`flatuav.cli`.

Each module named here exposes ``register(app: typer.Typer)`` adding its commands.
"""

from __future__ import annotations

import typer

from flatuav.registry import register_modules

COMMAND_MODULES: tuple[str, ...] = ("export_cli", "upload_cli", "servo_cli")


def register(app: typer.Typer) -> None:
    """Add this package's subcommands to the ``flatuav`` app."""
    register_modules(app, __package__, COMMAND_MODULES)
