"""The ``flatuav`` subcommands of :mod:`flatuav.hil`, added by :func:`register`."""

from __future__ import annotations

from flatuav.commandline import App
from flatuav.lazy import add_commands

#: Subcommand -> the module that adds it, in help order (imported only when its command is added).
COMMANDS = {"paper-sim": ".paper_sim_cli", "sim": ".vehicle_cli", "hil": ".bridge_cli"}


def register(app: App, only: str | None = None) -> None:
    """Add this package's subcommands (``only``: just that one) to the ``flatuav`` app, in help
    order."""
    add_commands(app, __package__, COMMANDS, only)
