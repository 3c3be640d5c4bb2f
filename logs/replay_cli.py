"""``flatuav replay LOG [--plan PLAN.json] (--save OUT.rrd | --spawn)``: the flight in Rerun."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console

from flatuav.errors import InputError


def replay(
    log: Path = typer.Argument(..., help="Flight log: .ulg, .mcap or .tlog."),
    plan: Path | None = typer.Option(None, "--plan", help="PLAN.json to overlay (NED)."),
    save: Path | None = typer.Option(None, "--save", help="Write a Rerun .rrd file."),
    spawn: bool = typer.Option(False, "--spawn", help="Open a Rerun viewer."),
    plan_start: float | None = typer.Option(
        None, "--plan-start", help="Seconds since boot of the plan's t=0 (default: OFFBOARD "
        "start, else first trajectory_setpoint)."),
) -> None:
    """Replay a flight log (and plan) in Rerun: NED 3D pose, trail, plots, PX4 messages."""
    if (save is None) == (not spawn):
        raise InputError("replay: give exactly one of --save OUT.rrd or --spawn")
    if save is not None and save.suffix != ".rrd":
        raise InputError(f"{save}: --save expects a .rrd file name")
    from .reader import open_log
    from .replay import replay as run_replay

    flight = open_log(log)
    loaded_plan = None
    if plan is not None:
        from flatuav.planning.plan_io import load_plan

        loaded_plan = load_plan(plan)
    console = Console(stderr=True, highlight=False)
    with console.status(f"replaying {log.name} ..."):
        summary = run_replay(flight, save=save, spawn=spawn, plan=loaded_plan,
                             plan_start_s=plan_start)
    out = Console(highlight=False, soft_wrap=True)
    for path, count in summary.entities.items():
        out.print(f"{path}: {count} samples", markup=False)
    if summary.plan_start_s is not None:
        out.print(f"plan t=0 at {summary.plan_start_s:.3f} s since boot", markup=False)
    if save is not None:
        out.print(f"wrote {save} ({save.stat().st_size / 1e6:.2f} MB)", markup=False)


def register(app: typer.Typer) -> None:
    """Add ``replay`` to the ``flatuav`` app."""
    app.command("replay")(replay)
