"""``flatuav demo``: the whole chain on the embedded default, in one command.
Frames: every file written is local NED about the plan's home; body FRD.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import TYPE_CHECKING

from flatuav.commandline import App, Option

if TYPE_CHECKING:
    from rich.console import Console


#: The subcommands of this module.
COMMANDS = ("demo",)


def register(app: App, only: str | None = None) -> None:
    """Add the ``demo`` command (``only``: only if it is ``demo``).

    Notes
    -----
    The command, step by step:

    1. plan the paper's grasp (``examples/paper_grasp.toml``) and print the constraint table;
    2. start the built-in vehicle in lockstep, upload the plan through MAVSDK and fly it — once as
       a mission, once offboard — with the arm servo schedule driving the arm in the plant; the
       uploader drives the vehicle's clock (:func:`flatuav.campaign.builtin_flight.fly_builtin`), so every
       number below is the same on a busy machine;
    3. record each flight as MCAP (px4_msgs-shaped, local NED);
    4. write ``report.html`` (offboard flight against the plan), ``report_mission.html``,
       ``flight.rrd`` (Rerun), Figures 16–19 as PNG/SVG and ``summary.json``;
    5. print where everything is and the numbers that matter (tracking, attitude, margin, the grasp).

    With ``--px4 BUILD`` the same plan is also flown offboard on real PX4 SITL (airframe none_iris)
    through ``flatuav hil`` on the same plant, arm included (:mod:`flatuav.demo_px4`); PX4's own ULog
    is reported against the plan (``report_px4.html``, ``figures_px4/``, ``flight_px4.rrd``) and the
    headline sets PX4's cascaded controllers beside the built-in vehicle's SM-PID.

    Every step is a function in :mod:`flatuav.demo_steps`; this module only sequences them and
    reports progress. Any failing step stops the demo with a one-line error: exit code 2 for bad input,
    3 when the vehicle or the arm MCU failed (docs/reference/exit-codes.md).
    """
    if only in (None, "demo"):
        app.command("demo")(demo)


def demo(
    out: Path = Option(Path("demo-out"), "--out", help="Output folder (reused between runs)."),
    spec: Path | None = Option(
        None, "--spec", help="Task TOML to plan (NED); default: the shipped paper_grasp example."
    ),
    speed: float | None = Option(
        None, "--speed", help="At most this many simulated seconds per wall second, to watch the built-in "
        "vehicle fly (default: as fast as the CPU allows; the flights are the same either way: they run on "
        "the vehicle's lockstep clock)."
    ),
    px4: Path | None = Option(
        None, "--px4", help="Also fly the plan on real PX4 SITL through 'flatuav hil': a "
        "px4_sitl_default build folder or a PX4-Autopilot tree."
    ),
) -> None:
    """Plan the paper's grasp, fly it on the built-in vehicle through MAVSDK, log and report."""
    from rich.console import Console

    from . import validate

    if speed is not None:
        validate.in_range(speed, "--speed", 0.0, 100.0, "x real time", low_open=True)
    console = Console()
    started = time.perf_counter()

    from . import demo_steps as steps
    from .outputs import atomic_output, check_output_dir

    results = steps.DemoResults(out_dir=str(out.resolve()))
    if px4 is not None:
        from .demo_px4 import check_build

        check_build(px4)  # a wrong --px4 stops here, before anything runs
    check_output_dir(out, inputs=[spec], what="--out")  # a file there is one line, exit 2

    if spec is None:
        from .examples import example_path

        spec = example_path("paper_grasp")
    console.rule("[bold]1/5 plan the grasp")
    results.plan = steps.plan(spec, out, console)

    console.rule("[bold]2/5 arm servo schedule on the arm MCU")
    results.servo = steps.servo(out / "plan.json", out, console)

    console.rule("[bold]3/5 fly it on the built-in vehicle through MAVSDK")
    for mode in ("mission", "offboard"):
        results.flights[mode] = steps.fly(out / "plan.json", out, mode, speed, console,
                                          results.servo.arm_motion)

    if px4 is not None:
        console.rule("[bold]3b fly it on real PX4 SITL (none_iris) through flatuav hil")
        px4_flight = steps.fly_px4(out / "plan.json", out, px4, console, results.servo.arm_motion)
        results.flights["px4"] = px4_flight

    console.rule("[bold]4/5 report, figures and Rerun recording")
    results.reports, results.rerun = steps.reports(out, console)
    if px4 is not None:
        results.reports["px4"] = steps.report_px4(out, px4_flight, console)

    console.rule("[bold]5/5 summary")
    results.wall_time_s = round(time.perf_counter() - started, 2)
    results.headline = steps.headline(results)
    with atomic_output(out / "summary.json", what="--out") as tmp:
        tmp.write_text(json.dumps(results.to_json(), indent=2, default=str))
    _print_summary(console, out, results.wall_time_s, results.headline)


def _print_comparison(console: Console, comparison: dict) -> None:
    from rich.table import Table

    table = Table(title=comparison["title"], title_justify="left")
    table.add_column("same plant, same plan")
    for name in comparison["columns"]:
        table.add_column(name, justify="right")
    for row in comparison["rows"]:
        table.add_row(row["what"], *row["values"])
    console.print(table)
    for line in comparison["notes"]:
        console.print(f"  {line}")


def _print_summary(console: Console, out: Path, wall_time_s: float, headline: dict) -> None:
    from rich.table import Table

    if headline.get("comparison"):
        _print_comparison(console, headline["comparison"])
    table = Table(title="the numbers that matter", title_justify="left")
    table.add_column("what")
    table.add_column("value", justify="right")
    table.add_column("verdict")
    for row in headline["rows"]:
        table.add_row(row["what"], row["value"], row["verdict"])
    console.print(table)
    files = Table(title=f"outputs in {out}", title_justify="left", show_header=False)
    for name in sorted(p.name for p in out.iterdir() if p.is_file()):
        files.add_row(name)
    console.print(files)
    console.print(f"demo finished in {wall_time_s:.1f} s")
