"""The ``flatuav`` subcommands of :mod:`flatuav.firmware_bridge`, added by :func:`register`."""

from __future__ import annotations

import typer

from . import export_cli, servo_cli, upload_cli


def register(app: typer.Typer) -> None:
    """Add this package's subcommands to the ``flatuav`` app, in help order."""
    export_cli.register(app)
    upload_cli.register(app)
    servo_cli.register(app)
