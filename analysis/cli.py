"""The ``flatuav`` subcommands of :mod:`flatuav.analysis`, added by :func:`register`."""

from __future__ import annotations

import typer

from . import report_cli


def register(app: typer.Typer) -> None:
    """Add this package's subcommands to the ``flatuav`` app, in help order."""
    report_cli.register(app)
