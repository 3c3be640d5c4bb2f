"""``flatuav demo``: the whole chain on the embedded default (see README)."""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    """Add the ``demo`` command."""
    app.command("demo")(demo)


def demo(out: str = typer.Option("demo-out", "--out", help="Output folder.")) -> None:
    """Plan the paper's grasp, fly it on the built-in vehicle through MAVSDK, log and report."""
    from flatuav.errors import InputError

    raise InputError("demo: not assembled yet (planner, vehicle and report land first)")
