"""``flatuav plan SPEC.toml -o PLAN.json [--csv PLAN.csv] [--plot DIR]``.
Frame: PX4 local NED (see :mod:`flatuav.planning.spec`).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

from flatuav.commandline import App, Argument, Option
from flatuav.errors import InputError

if TYPE_CHECKING:  # pragma: no cover
    from rich.table import Table

    from .constraints import ConstraintCheck
    from .plan_io import Plan

STAGES = ("geometry", "timing", "sampling", "certification", "flatness")


def write_csv(plan: Plan, path: Path) -> Path:
    """The sample columns as CSV (header row of column names, one row per sample)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    names = list(plan.samples)
    rows = zip(*(plan.samples[n].tolist() for n in names), strict=True)
    with path.open("w", newline="") as fh:
        import csv

        writer = csv.writer(fh)
        writer.writerow(names)
        for row in rows:
            writer.writerow([f"{v:.9g}" for v in row])
    return path


def constraints_table(constraints: Mapping[str, ConstraintCheck]) -> Table:
    """Rich table: constraint, worst value, limit, margin, convex-hull bound, unit, verdict."""
    from rich.table import Table

    table = Table(title="constraints (certified)", title_justify="left")
    for col, justify in (("constraint", "left"), ("worst", "right"), ("limit", "right"),
                         ("margin", "right"), ("hull bound", "right"), ("unit", "left"),
                         ("", "left")):  # fmt: skip
        table.add_column(col, justify=justify)
    for name, entry in constraints.items():
        lower = entry.kind == "lower"
        table.add_row(
            name,
            f"{'min ' if lower else ''}{entry.worst:.4g}",
            f"{'>= ' if lower else '<= '}{entry.limit:.4g}",
            f"{entry.margin:.4g}",
            "" if entry.hull_bound is None else f"{entry.hull_bound:.4g}",
            entry.units,
            "[green]ok[/]" if entry.holds else "[red]VIOLATED[/]",
        )
    return table


def plan_command(
    spec: Path | None = Argument(
        None, help="Task TOML (frame: PX4 local NED), e.g. examples/paper_grasp.toml"
    ),
    output: Path = Option(..., "-o", "--output", help="PLAN.json to write"),
    csv_path: Path | None = Option(None, "--csv", help="Also write the 50 Hz samples as CSV"),
    plot: Path | None = Option(
        None, "--plot", help="Folder for plan_path.png and plan_speed.png"
    ),
    example: str | None = Option(
        None, "--example", help="Plan a shipped example instead of SPEC: paper_grasp, obstacle_grasp"
    ),
) -> None:
    """Plan a grasp manoeuvre: B-spline path, time-optimal timing, certified bounds, PLAN.json."""
    from flatuav.examples import example_path

    if (spec is None) == (example is None):
        raise InputError("give a task TOML or --example NAME (exactly one)")
    _plan(spec if spec is not None else example_path(example), output, csv_path, plot)


def _plan(spec: Path, output: Path, csv_path: Path | None, plot: Path | None) -> None:
    import shutil

    from rich.console import Console

    from flatuav.outputs import output_set

    console = Console(highlight=False, width=max(shutil.get_terminal_size((120, 40)).columns, 110))
    with output_set(inputs=[spec]) as outs:  # checked before planning; renamed in place at the end
        targets = (outs.file(output, "-o"), outs.file(csv_path, "--csv") if csv_path else None,
                   outs.folder(plot, "--plot") if plot is not None else None)
        result = _plan_and_write(spec, console, targets)
    written = [str(output)] + ([str(csv_path)] if csv_path is not None else [])
    if plot is not None:
        written += [str(plot / name) for name in ("plan_path.png", "plan_speed.png")]
    _print_summary(result, console, written)


def _plan_and_write(spec: Path, console, targets: tuple[Path, Path | None, Path | None]):
    """Plan ``spec`` and write PLAN.json, the CSV and the figures to ``targets`` (temporaries)."""
    from rich.progress import BarColumn, TextColumn

    from flatuav.console import progress_bar

    from .certify import violations
    from .plan_io import save_plan
    from .planner import plan_file

    output, csv_path, plot = targets
    with progress_bar(
        TextColumn("[bold]planning[/] {task.description}"),
        BarColumn(),
        console=console,
        transient=True,
    ) as progress:
        bar = progress.add_task("spec", total=len(STAGES) + 1)

        def on_stage(name: str) -> None:
            progress.update(bar, advance=1, description=name)

        result = plan_file(spec, on_stage=on_stage)
        progress.update(bar, completed=len(STAGES) + 1)
    broken = violations(result.plan.constraints)
    if broken:
        console.print(constraints_table(result.plan.constraints))
        raise InputError(
            f"{spec}: the bounds cannot all hold, the plan breaks {broken[0]}"
            + (f" (and {len(broken) - 1} more)" if len(broken) > 1 else "")
            + "; nothing written"
        )
    save_plan(result.plan, output)
    if csv_path is not None:
        write_csv(result.plan, csv_path)
    if plot is not None:
        from .plots import write_figures

        write_figures(result, plot)
    return result


def grip_line(result) -> str:
    """"grip point (7, 0, -0.5) NED: passed at 0.45 cm (planning tolerance 0.5 cm) at t = ...;
    4.55 cm of the task's 5 cm tolerance left for tracking"."""
    spec, miss = result.spec, result.grip_miss.distance_m
    g = spec.grip_ned_m
    left = spec.grip_tolerance_m - miss
    return (f"grip point ({g[0]:g}, {g[1]:g}, {g[2]:g}) NED: passed at {miss * 100:.2f} cm "
            f"(planning tolerance {spec.planning_tolerance_m * 100:g} cm) at t = "
            f"{result.grip_time_s:.2f} s; {left * 100:.2f} cm of the task's "
            f"{spec.grip_tolerance_m * 100:g} cm tolerance left for tracking")


def _print_summary(result, console, written: list[str]) -> None:
    """The constraints table, durations, grip miss and planner facts of a written plan."""
    from rich.markup import escape

    task = result.plan.task
    console.print(constraints_table(result.plan.constraints))
    dyn = task.dynamics_1khz
    broken = [name for name, entry in dyn.items() if not entry.holds]
    if broken:
        worst = ", ".join(
            f"{n} {dyn[n].worst:.3g} {dyn[n].units} (limit {dyn[n].limit:.3g}) at t = {dyn[n].where_s:.2f} s"
            for n in broken
        )
        jerk_m_s3 = task.limits.jerk_m_s3
        if jerk_m_s3:  # already jerk-limited: the bound is too loose, not missing
            cause = (f"[limits].jerk_m_s3 = {jerk_m_s3:g} still allows attitude changes this fast; "
                     "lower it for a plan that holds at 1 kHz too")
        else:
            cause = ("the time-optimal timing switches its acceleration instantly; "
                     "set [limits].jerk_m_s3 for a plan that holds at 1 kHz too")
        console.print(escape(f"note: the flatness map at 1 kHz: {worst} — {cause}"))
    elif dyn:
        console.print("flatness map at 1 kHz: thrust, rotor forces and tilt hold")
    console.print(
        f"duration of the planned path: time-optimal [bold]{result.timing.duration_s:.2f} s[/] "
        f"({result.timing.method}); uniform scaling as in the paper {result.uniform.duration_s:.2f} s"
    )
    if task.timing is not None and task.timing.paper_curve_duration_s is not None:
        console.print(
            f"the paper's curve (its fixed control points), same bounds: time-optimal "
            f"{task.timing.paper_curve_duration_s:.2f} s, uniform scaling "
            f"{task.timing.paper_curve_uniform_scaling_duration_s:.2f} s"
        )
    console.print(grip_line(result))
    if result.paper_grip_miss is not None:
        m = result.paper_grip_miss
        where = "above" if m.height_above_m > 0 else "below"
        console.print(
            f"the paper's curve (fixed control points) misses it by {m.distance_m * 100:.1f} cm "
            f"({abs(m.height_above_m) * 100:.1f} cm {where})"
        )
    info = task.planner
    if info.get("mode") == "optimize":
        console.print(
            f"path NLP: {info['iterations']} SLSQP iterations, {info['rounds']} round(s), "
            f"{info['solve_time_s'] * 1e3:.0f} ms; length {info['length_m']:.2f} m"
        )
        if info.get("objective") == "time":
            tried = ", ".join(
                f"{d['smoothing']:g}: {d['duration_s']:.2f} s" for d in info["smoothing_tried"]
            )
            console.print(f"objective time: smoothing {info['smoothing']:g} chosen ({tried})")
    console.print(
        f"planned in {result.stage_times_s['total'] * 1e3:.0f} ms; wrote {', '.join(written)}"
    )


def register(app: App) -> None:
    """Add ``flatuav plan``.

    Notes
    -----
    Plans the task (frame: PX4 local NED, see :mod:`flatuav.planning.spec`), writes PLAN.json
    (:mod:`flatuav.planning.plan_io`), optionally the samples as CSV and the figures (paper Figs. 5(b), 7),
    and prints the certified constraints with maxima, limits and margins, both durations (time-optimal
    and the paper's uniform scaling) and how far the paths pass from the grip point. A plan that breaks
    one of its constraints (e.g. the tilt the acceleration bound asks for) is bad input: the table is
    printed, nothing is written and the one-line error names the bound and when it breaks (exit 2).
    """
    app.command("plan")(plan_command)
