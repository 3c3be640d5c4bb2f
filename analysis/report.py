"""One flight → one report: read the log (through :func:`flatuav.logs.open_log`, the one reader), run the
metrics, draw Figures 16–19, write the HTML page, and optionally SUMMARY.json, a PDF and the
figures as PNG + SVG files.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from flatuav.errors import InputError

from . import figures as figs
from .analyse import Analysis, analyse, summary_json
from .flight_data import FlightData, extract_flight_data
from .metrics_grasp import takeoff_down_m
from .report_html import render_html

if TYPE_CHECKING:
    from flatuav.logs import FlightLog

#: File suffixes ``flatuav report DIR/`` picks up.
LOG_SUFFIXES = (".ulg", ".mcap", ".tlog", ".bin", ".log")


def load_flight(path: str | Path | FlightLog, truth: str | Path | None = None,
                system: int | None = None) -> FlightData:
    """The analysis frames of a :class:`flatuav.logs.FlightLog`, or of the log file at ``path``
    (opened with :func:`flatuav.logs.open_log`).

    Parameters
    ----------
    truth:
        Another log of the same flight, on the same clock, that carries the plant's ground truth
        (``flatuav hil``'s MCAP beside PX4's ULog): its truth replaces the log's own (PX4 SITL's
        ULog has ``*_groundtruth`` topics too, but not the arm's angle).
    system:
        The MAVLink system read as the vehicle of a tlog (``--system``; default: the lowest system
        id whose HEARTBEAT names an autopilot).

    Raises
    ------
    flatuav.errors.InputError
        A file does not exist or is not a log the reader understands; ``truth`` has no ground
        truth, or none during ``path``'s span.
    """
    from flatuav.logs import FlightLog
    from flatuav.outputs import printable

    if isinstance(path, FlightLog):
        fd = extract_flight_data(path, printable(path.path.name))
    else:
        fd = extract_flight_data(_open(Path(path), system), printable(Path(path).name))
    if truth is not None:
        truth = Path(truth)
        other = extract_flight_data(_open(truth), printable(truth.name))
        if other.truth is None:
            raise InputError(f"--truth {truth}: no ground truth in it (neither "
                             "vehicle_local_position_groundtruth nor a built-in vehicle's log)")
        t = other.truth.position.index.to_numpy(float)
        if not (t[0] <= fd.end_s and t[-1] >= fd.start_s):
            raise InputError(f"--truth {truth}: its ground truth ({t[0]:.1f}-{t[-1]:.1f} s) does "
                             f"not overlap {fd.source} ({fd.start_s:.1f}-{fd.end_s:.1f} s): not "
                             "the same flight, or not the same clock")
        fd.notes.append(f"ground truth from {other.truth.source} (--truth; same clock as "
                        f"{fd.source})" + ("" if fd.truth is None else
                                           f", instead of the log's own ({fd.truth.source})"))
        fd.truth = other.truth
    return fd


def _open(path: Path, system: int | None = None) -> FlightLog:
    from flatuav.logs import open_log

    if not path.is_file():
        raise InputError(f"{path}: no such log file")
    try:
        return open_log(path, system)
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - the reader's own failure on a non-log file
        raise InputError(f"{path}: not a flight log the reader understands ({exc})") from None


def load_plan_file(path: str | Path | None):
    """:func:`flatuav.planning.plan_io.load_plan`, or None for no plan."""
    if path is None:
        return None
    from flatuav.planning.plan_io import load_plan

    return load_plan(path)


def figure_set(an: Analysis) -> list[tuple[str, str, Any]]:
    """(name, caption, matplotlib Figure) for Figures 16–19."""
    fd, plan = an.flight, an.plan
    return [
        ("fig16_attitude", "Fig. 16 — roll, pitch, yaw with setpoints (dashed) and plan (dotted); "
         "shading: flight phase; green dotted lines: plan window; red dashed: planned grip.", figs.figure_attitude(fd, plan)),
        ("fig17_displacement", "Fig. 17 — displacement from the take-off point, NED.",
         figs.figure_displacement(fd, plan)),
        ("fig18_speed", "Fig. 18 — velocity, NED, with the plan's bounds (dash-dot).",
         figs.figure_speed(fd, plan, an.limits)),
        ("fig19_trajectory", "Fig. 19 — planned vs flown trajectory: top view and the vertical "
         "plane of the manoeuvre, with grip point and obstacles.", figs.figure_trajectory(fd, plan)),
    ]


@dataclass
class ReportFiles:
    """What :func:`make_report` wrote."""

    html: Path
    json: Path | None = None
    pdf: Path | None = None
    figures: list[Path] | None = None


def make_report(log_path: str | Path, out_html: str | Path, plan_path: str | Path | None = None,
                offset_s: float | None = None, json_path: str | Path | None = None,
                pdf_path: str | Path | None = None, figures_dir: str | Path | None = None,
                align: str | None = None, truth_path: str | Path | None = None,
                system: int | None = None) -> tuple[Analysis, ReportFiles]:
    """Write the report of ``log_path`` to ``out_html`` (and the optional outputs).

    Parameters
    ----------
    truth_path:
        Another log of the same flight with the plant's ground truth (:func:`load_flight`); the
        grasp verdict is taken on it.
    offset_s:
        Log time (s since boot) of plan t = 0; default: detected from vehicle_status.
    figures_dir:
        If given, Figures 16–19 are also written there as PNG and SVG.
    align:
        "time", "geometry" or None: decided from the log's flight modes
        (:func:`flatuav.analysis.manoeuvre.choose_alignment`).
    system:
        ``--system``: the MAVLink system read as the vehicle of a tlog (default: the lowest
        system id that is a vehicle).
    """
    from flatuav.outputs import output_set

    source = getattr(log_path, "path", log_path)  # a FlightLog or a file name
    inputs = [Path(source), Path(plan_path) if plan_path else None,
              Path(truth_path) if truth_path else None]
    with output_set(inputs=inputs) as outs:
        # every output is checked before the log is read, written under a temporary name and
        # renamed into place only when all of them are complete
        temps = (outs.file(Path(out_html), "-o"),
                 outs.file(Path(json_path), "--json") if json_path is not None else None,
                 outs.file(Path(pdf_path), "--pdf") if pdf_path is not None else None,
                 outs.folder(Path(figures_dir), "--figures") if figures_dir is not None else None)
        plan = load_plan_file(plan_path)  # a bad plan is refused before the log is read
        fd = load_flight(log_path, truth_path, system)
        an = analyse(fd, plan, offset_s, Path(plan_path).name if plan_path else "plan", align)
        written = write_outputs(an, *temps)
    figures = [Path(figures_dir) / p.name for p in written.figures or []]
    return an, ReportFiles(Path(out_html), Path(json_path) if json_path is not None else None,
                           Path(pdf_path) if pdf_path is not None else None, figures or None)


def write_outputs(an: Analysis, out_html: str | Path, json_path: str | Path | None = None,
                  pdf_path: str | Path | None = None, figures_dir: str | Path | None = None
                  ) -> ReportFiles:
    """Render figures and page for an :class:`Analysis` and write the requested files."""
    rendered = []
    written: list[Path] = []
    stem = Path(an.flight.source).stem or "flight"
    fig_dir = Path(figures_dir) if figures_dir is not None else None
    if fig_dir is not None:
        fig_dir.mkdir(parents=True, exist_ok=True)
    for name, caption, fig in figure_set(an):
        if fig_dir is not None:
            svg = fig_dir / f"{stem}_{name}.svg"
            fig.savefig(svg, format="svg")
            written.append(svg)
        png = figs.render(fig, "png")
        if fig_dir is not None:
            (fig_dir / f"{stem}_{name}.png").write_bytes(png)
            written.append(fig_dir / f"{stem}_{name}.png")
        rendered.append((name, caption, png))
    grasp_png = None
    if an.grasp is not None and an.plan is not None:
        floor = an.lowest.floor_m if an.lowest is not None else None
        ground = takeoff_down_m(an.flight)
        grasp_fig = figs.figure_grasp(an.grasp, an.plan, floor, ground or 0.0)
        if fig_dir is not None:
            grasp_fig.savefig(fig_dir / f"{stem}_grasp.svg", format="svg")
            written.append(fig_dir / f"{stem}_grasp.svg")
        grasp_png = figs.render(grasp_fig, "png")
        if fig_dir is not None:
            (fig_dir / f"{stem}_grasp.png").write_bytes(grasp_png)
            written.append(fig_dir / f"{stem}_grasp.png")
    out_html = Path(out_html)
    out_html.parent.mkdir(parents=True, exist_ok=True)
    out_html.write_text(render_html(an, rendered, grasp_png), encoding="utf-8")
    files = ReportFiles(out_html, figures=written or None)
    if json_path is not None:
        files.json = Path(json_path)
        files.json.parent.mkdir(parents=True, exist_ok=True)
        files.json.write_text(json.dumps(summary_json(an), indent=1))
    if pdf_path is not None:
        from .browser import print_pdf

        files.pdf = print_pdf(out_html, pdf_path)
    return files
