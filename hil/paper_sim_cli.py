"""``flatuav paper-sim --out DIR``: the paper's simulations (section 5.1, Figures 10-13)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING

from flatuav.commandline import App, Option

if TYPE_CHECKING:  # the simulation stack loads only when the command runs (fast `flatuav --help`)
    from rich.table import Table

    from . import paper_sim as ps


def _series(run: ps.SimRun) -> dict:
    names = ("roll", "pitch", "yaw", "x", "y", "z", "arm")
    out = {"t_s": run.t_s.tolist()}
    out.update({n: run.column(n).tolist() for n in names})
    return out


def _clean(obj):
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    return obj


def run_paper_sim(out_dir: Path, vehicle_path: Path | None = None, gains_path: Path | None = None,
                  plan_path: Path | None = None, write_logs: bool = True, progress=None) -> dict:
    """Run every experiment, write figures, logs and ``summary.json``; returns the summary.

    Everything is written into a staging folder beside ``out_dir`` and moved into it at the end
    (:func:`flatuav.outputs.output_set`): an error or an interrupt leaves no partial output.
    """
    from flatuav.outputs import output_set

    with output_set(inputs=[vehicle_path, gains_path, plan_path]) as outs:
        return _run_paper_sim(outs.folder(Path(out_dir), "--out"), vehicle_path, gains_path,
                              plan_path, write_logs, progress)


def _run_paper_sim(out_dir: Path, vehicle_path: Path | None, gains_path: Path | None,
                   plan_path: Path | None, write_logs: bool, progress) -> dict:
    from flatuav.planning.vehicle import load_vehicle

    from . import paper_sim as ps
    from . import paper_sim_plots as plots
    from .controllers.gains import load_gains
    from .paper_plan import paper_plan_samples
    from .sim_log import write_run_mcap

    sim = ps.PaperSim(load_vehicle(vehicle_path), load_gains(gains_path))
    if plan_path is not None:
        from flatuav.planning.plan_io import load_plan

        plan = load_plan(plan_path).samples
        plan_source = str(plan_path)
    else:
        plan = paper_plan_samples()
        plan_source = "paper control points (hil.paper_plan)"
    task = progress.add_task("paper-sim", total=6) if progress else None

    def tick():
        if progress:
            progress.advance(task)

    step_runs, step_table = ps.step_experiments(sim)
    targets = {c: (ps.STEP_SIZES[c] if c != "altitude" else -ps.HOVER_Z_NED_M + ps.STEP_SIZES[c]) for c in ps.STEP_SIZES}
    plots.figure10(step_runs, step_table, targets, out_dir / "fig10_steps.png")
    tick()
    sine_runs, sine_table = ps.sine_experiments(sim, disturbed=False)
    plots.figure_sine(sine_runs, "Figure 11: arm tilt reference 1 rad sin(1.2 pi t)", out_dir / "fig11_arm_sine.png")
    tick()
    dist_runs, dist_table = ps.sine_experiments(sim, disturbed=True)
    plots.figure_sine(dist_runs, "Figure 12: as Figure 11 plus disturbance torques and a gust", out_dir / "fig12_arm_sine_disturbed.png")
    tick()
    track_runs, track_table = ps.tracking_experiments(sim, plan)
    plots.figure13(track_runs, plan, out_dir / "fig13_tracking.png")
    tick()
    robustness = ps.robustness_experiments(sim)
    tick()
    logs = []
    if write_logs:
        groups = [(f"fig10_{ch}", r) for ch, rr in step_runs.items() for r in rr.values()]
        groups += [("fig11", r) for r in sine_runs.values()] + [("fig12", r) for r in dist_runs.values()]
        groups += [(f"fig13_offset{off:g}", r) for rr in track_runs.values() for off, r in rr.items()]
        for name, run in groups:
            path = out_dir / "logs" / f"{name}_{run.controller}.mcap"
            write_run_mcap(path, run, sim.prm, {"experiment": name})
            logs.append(str(path.relative_to(out_dir)))
    tick()
    summary = {
        "format": "flatuav-paper-sim", "version": 1,
        "settling_band": ps.SETTLING_BAND,
        "step_sizes": ps.STEP_SIZES,
        "figure10": {"table": step_table,
                     "series": {ch: {c: _series(r) for c, r in rr.items()} for ch, rr in step_runs.items()}},
        "figure11": {"table": sine_table, "amplitude_rad": ps.SINE_AMPLITUDE_RAD,
                     "frequency_rad_s": ps.SINE_FREQ_RAD_S,
                     "series": {c: _series(r) for c, r in sine_runs.items()}},
        "figure12": {"table": dist_table, "disturbance": ps.disturbance_fig12.__doc__,
                     "series": {c: _series(r) for c, r in dist_runs.items()}},
        "figure13": {"table": track_table, "plan_source": plan_source,
                     "height_offsets_m": list(ps.HEIGHT_OFFSETS_M),
                     "series": {c: {f"{o:g}": _series(r) for o, r in rr.items()} for c, rr in track_runs.items()}},
        "robustness": robustness,
        "logs": logs,
        "gains": sim.gains.to_dict(),
        "vehicle": sim.vehicle.to_dict(),
    }  # fmt: skip
    (out_dir / "summary.json").write_text(json.dumps(_clean(summary)))
    return summary


def settling_table(summary: dict) -> Table:
    """Rich table: measured settling time / overshoot beside the paper's settling time."""
    from rich.table import Table

    table = Table(title="Figure 10: settling time (2 % band) and overshoot")
    for col in ("channel", "SM-PID [s]", "paper SM-PID [s]", "PID [s]", "paper PID [s]",
                "PID, SM-PID's gains [s]", "SM-PID overshoot", "PID overshoot",
                "PID, SM-PID's gains overshoot"):  # fmt: skip
        table.add_column(col)
    for ch, row in summary["figure10"]["table"].items():
        sm, pid, matched = row["smpid"], row["pid"], row["pid_matched"]

        def fmt(v):
            return "never" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.2f}"

        table.add_row(ch, fmt(sm["settling_time_s"]), f"{sm['paper_settling_time_s']:g}",
                      fmt(pid["settling_time_s"]), f"{pid['paper_settling_time_s']:g}",
                      fmt(matched["settling_time_s"]), f"{sm['overshoot_pct']:.1f} %",
                      f"{pid['overshoot_pct']:.1f} %", f"{matched['overshoot_pct']:.1f} %")  # fmt: skip
    return table


def paper_sim(
    out: Path = Option(..., "--out", help="Output folder (figures, summary.json, logs/)."),
    vehicle: Path = Option(None, "--vehicle", help="Vehicle TOML (default: 1.5 kg + 0.2 kg arm)."),
    gains: Path = Option(None, "--gains", help="Gains TOML (default: hil/data/default_gains.toml)."),
    plan: Path = Option(None, "--plan", help="PLAN.json for Figure 13 (default: the paper's control points)."),
    no_logs: bool = Option(False, "--no-logs", help="Do not write the MCAP logs."),
) -> None:
    """Reproduce the paper's simulations (Figures 10-13) with SM-PID and PID on our plant."""
    from rich.console import Console
    from rich.progress import BarColumn, TextColumn, TimeRemainingColumn

    from flatuav.console import progress_bar, stderr_console

    with progress_bar(TextColumn("{task.description}"), BarColumn(), TimeRemainingColumn(),
                      console=stderr_console(), transient=True) as progress:
        summary = run_paper_sim(out, vehicle, gains, plan, not no_logs, progress)
    console = Console()
    console.print(settling_table(summary))
    fig12 = summary["figure12"]["table"]
    console.print(
        f"Figure 12 pitch peak-to-peak after 5 s: SM-PID {fig12['smpid']['pitch']['peak_to_peak']:.3f} rad, "
        f"PID {fig12['pid']['pitch']['peak_to_peak']:.3f} rad, "
        f"PID with SM-PID's gains {fig12['pid_matched']['pitch']['peak_to_peak']:.3f} rad"
    )
    rob = summary["robustness"]
    console.print(
        f"Model mismatch {rob['factors']}: pitch step overshoot SM-PID "
        f"{rob['steps']['pitch']['smpid']['overshoot_pct']:.1f} %, PID {rob['steps']['pitch']['pid']['overshoot_pct']:.1f} %; "
        f"Figure 12 pitch RMS SM-PID {rob['figure12']['smpid']['pitch']['rms']:.3f} rad, "
        f"PID {rob['figure12']['pid']['pitch']['rms']:.3f} rad"
    )
    console.print(f"wrote {out}/summary.json, 4 figures and {len(summary['logs'])} MCAP logs")


def register(app: App) -> None:
    """Add ``paper-sim`` to the ``flatuav`` app.

    Notes
    -----
    Writes ``fig10_steps.png``, ``fig11_arm_sine.png``, ``fig12_arm_sine_disturbed.png``,
    ``fig13_tracking.png``, ``summary.json`` (every plotted number: time series at 50 Hz, the
    settling-time table beside the paper's, fluctuation and tracking figures, the model-mismatch
    robustness runs) and one MCAP log of
    PX4 uORB topics per run under ``logs/``.
    """
    app.command("paper-sim")(paper_sim)


__all__ = ["register", "run_paper_sim"]
