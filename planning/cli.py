"""The ``flatuav`` subcommands of :mod:`flatuav.planning`, added by :func:`register`."""

from __future__ import annotations

import typer

from . import plan_cli


def register(app: typer.Typer) -> None:
    """Add this package's subcommands to the ``flatuav`` app, in help order."""
    plan_cli.register(app)
