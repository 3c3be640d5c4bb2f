"""``flatuav replay LOG [--plan PLAN.json] (--save OUT.rrd | --spawn)``: the flight in Rerun."""

from __future__ import annotations

from pathlib import Path

from flatuav.commandline import App, Argument, Option
from flatuav.errors import InputError


def replay(
    log: Path = Argument(..., help="Flight log: .ulg, .mcap, .tlog, DataFlash .bin or .log."),
    plan: Path | None = Option(None, "--plan", help="PLAN.json to overlay (NED)."),
    save: Path | None = Option(None, "--save", help="Write a Rerun .rrd file."),
    spawn: bool = Option(False, "--spawn", help="Open a Rerun viewer."),
    plan_start: float | None = Option(
        None, "--plan-start", help="Seconds since boot of the plan's t=0 (default: OFFBOARD "
        "start, else first trajectory_setpoint)."),
    blueprint: Path | None = Option(
        None, "--blueprint", help="Also save the layout as a Rerun blueprint (.rbl) to edit and "
        "reopen (rerun OUT.rrd LAYOUT.rbl)."),
    screenshot_to: Path | None = Option(
        None, "--screenshot-to", help="Also render the replay in a headless viewer and save the "
        "window as a PNG (needs --save; Xvfb + mesa-vulkan-drivers)."),
    at: float | None = Option(
        None, "--at", help="Time of the screenshot, s since boot (default: the plan's grip time, "
        "else mid-flight)."),
    follow: bool = Option(False, "--follow", help="Start with the 3D camera following "
                          "the vehicle."),
    system: int | None = Option(
        None, "--system", help="tlog: the MAVLink system id read as the vehicle (default: the "
        "lowest system id whose HEARTBEAT names an autopilot)."),
) -> None:
    """Replay a flight log (and plan) in Rerun: NED 3D pose, trail, plots, PX4 messages."""
    from rich.console import Console

    from flatuav import validate
    from flatuav.console import stderr_console

    for option, value in (("--plan-start", plan_start), ("--at", at)):
        if value is not None:
            validate.in_range(value, option, 0.0, validate.MAX_LOG_TIME_S, "s since boot")
    if system is not None:
        validate.integer(system, "--system", 1, 255, "MAVLink system id")
    if (save is None) == (not spawn):
        raise InputError("replay: give exactly one of --save OUT.rrd or --spawn")
    if save is not None and save.suffix != ".rrd":
        raise InputError(f"{save}: --save expects a .rrd file name")
    if blueprint is not None and blueprint.suffix != ".rbl":
        raise InputError(f"{blueprint}: --blueprint expects a .rbl file name")
    if screenshot_to is not None and (save is None or screenshot_to.suffix.lower() != ".png"):
        raise InputError("--screenshot-to expects a .png file name and --save OUT.rrd")
    from flatuav.lazy import import_in_background
    from flatuav.outputs import output_set, printable

    from .reader import open_log

    console = stderr_console()
    out = Console(highlight=False, soft_wrap=True)
    with output_set(inputs=[log, plan]) as outs:  # every output renamed into place at the end
        save_tmp = outs.file(save, "--save") if save is not None else None
        blueprint_tmp = outs.file(blueprint, "--blueprint") if blueprint is not None else None
        shot_tmp = outs.file(screenshot_to, "--screenshot-to") if screenshot_to else None
        loaded_plan = None
        if plan is not None:  # a bad plan is refused before the log is read
            from flatuav.planning.plan_io import load_plan

            loaded_plan = load_plan(plan)
        # Rerun and pandas (pyarrow imports it at Rerun's first log call) load while the log is read
        imports = import_in_background("flatuav.logs.replay", "pandas")
        try:
            flight = open_log(log, system)
        finally:
            imports.join()
        from .replay import replay as run_replay

        with console.status(f"replaying {printable(log.name)} ..."):
            summary = run_replay(flight, save=save_tmp, spawn=spawn, plan=loaded_plan,
                                 plan_start_s=plan_start, blueprint_out=blueprint_tmp,
                                 follow=follow)
        when = None
        if shot_tmp is not None:
            from .replay_viewer import screenshot

            when = at if at is not None else summary.grip_time_s
            if when is None and summary.time_range_s is not None:
                when = sum(summary.time_range_s) / 2
            with console.status("rendering in a headless viewer ..."):
                screenshot(save_tmp, shot_tmp, when)
    if flight.vehicle_choice:
        out.print(flight.vehicle_choice, markup=False)
    if flight.incomplete:
        out.print(f"recording: {flight.recording}", markup=False)
    if flight.problems:
        out.print(f"damaged log: {len(flight.problems)} part(s) skipped while reading, e.g. "
                  f"{flight.problems[0]} ('flatuav info' lists them); every intact message replayed",
                  markup=False)
    for path, count in summary.entities.items():
        out.print(f"{path}: {count} samples", markup=False)
    if summary.plan_start_s is not None:
        out.print(f"plan t=0 at {summary.plan_start_s:.3f} s since boot", markup=False)
    if summary.grip_time_s is not None and summary.grip_miss_m is not None:
        out.print(f"grip at {summary.grip_time_s:.3f} s since boot: gripper tip "
                  f"{summary.grip_miss_m * 100:.1f} cm from the grip point", markup=False)
    if save is not None:
        out.print(f"wrote {printable(save)} ({save.stat().st_size / 1e6:.2f} MB)", markup=False)
    if blueprint is not None:
        out.print(f"wrote {printable(blueprint)} (layout)", markup=False)
    if screenshot_to is not None:
        out.print(f"wrote {printable(screenshot_to)} (viewer at t = {when:.2f} s)"
                  if when is not None else f"wrote {printable(screenshot_to)}", markup=False)


def register(app: App) -> None:
    """Add ``replay`` to the ``flatuav`` app."""
    app.command("replay")(replay)
