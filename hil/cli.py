"""The ``flatuav`` subcommands of :mod:`flatuav.hil`, added by :func:`register`."""

from __future__ import annotations

import typer

from . import bridge_cli, paper_sim_cli, vehicle_cli


def register(app: typer.Typer) -> None:
    """Add this package's subcommands to the ``flatuav`` app, in help order."""
    paper_sim_cli.register(app)
    vehicle_cli.register(app)
    bridge_cli.register(app)
