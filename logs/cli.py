"""The ``flatuav`` subcommands of :mod:`flatuav.logs`, added by :func:`register`."""

from __future__ import annotations

import typer

from . import convert_cli, info_cli, replay_cli


def register(app: typer.Typer) -> None:
    """Add this package's subcommands to the ``flatuav`` app, in help order."""
    convert_cli.register(app)
    info_cli.register(app)
    replay_cli.register(app)
