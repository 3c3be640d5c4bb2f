"""``flatuav report``: post-flight report of one log, or of every log in a folder (in parallel)."""

from __future__ import annotations

import html
import os
from pathlib import Path
from typing import TYPE_CHECKING

import typer

from flatuav.errors import InputError, OutputError

if TYPE_CHECKING:
    from rich.console import Console
    from rich.progress import Progress


MAX_JOBS = 256  # --jobs


def register(app: typer.Typer) -> None:
    """Add the ``report`` command.

    Notes
    -----
    ``flatuav report LOG [--plan PLAN.json] -o REPORT.html [--pdf REPORT.pdf] [--json SUMMARY.json]
    [--offset S] [--align time|geometry] [--figures DIR] [--truth LOG] [--system N]`` writes one
    self-contained HTML page (``--truth``: the plant's ground truth from another log of the flight;
    ``--system``: the MAVLink system read as the vehicle of a tlog); ``flatuav report DIR/ -o OUT/``
    writes ``OUT/<log>.html`` and ``.json`` for each log (``*.ulg``, ``*.mcap``, ``*.tlog``, ``*.bin``,
    ``*.log``) using a
    process pool, and ``OUT/index.html`` linking them.
    """
    app.command("report")(report)


def report(
    log: Path = typer.Argument(..., help="Flight log (.ulg, .mcap, .tlog, DataFlash .bin/.log) or "
                               "a folder of logs."),
    plan: Path | None = typer.Option(None, "--plan", help="PLAN.json to compare against."),
    out: Path | None = typer.Option(None, "-o", "--out",
                                    help="REPORT.html (folder mode: output folder)."),
    pdf: Path | None = typer.Option(None, "--pdf", help="Also print the page to this PDF."),
    json_out: Path | None = typer.Option(None, "--json", help="Also write SUMMARY.json here."),
    offset: float | None = typer.Option(None, "--offset",
                                        help="Log time (s since boot) of plan t = 0."),
    figures: Path | None = typer.Option(None, "--figures",
                                        help="Also write Figures 16-19 as PNG + SVG here."),
    jobs: int = typer.Option(0, "--jobs", "-j", help="Folder mode: worker processes (0: CPUs)."),
    align: str | None = typer.Option(
        None, "--align", help="Compare with the plan by 'time' (equal times, Offboard) or "
        "'geometry' (path only, from reaching its first point to its last: Mission); default: "
        "decided from the log's flight modes."),
    truth: Path | None = typer.Option(
        None, "--truth", help="Another log of the same flight with the plant's ground truth, on "
        "the same clock (flatuav hil's MCAP beside PX4's ULog): the grasp is judged on it."),
    system: int | None = typer.Option(
        None, "--system", help="tlog: the MAVLink system id read as the vehicle (default: the "
        "lowest system id whose HEARTBEAT names an autopilot)."),
) -> None:
    """Post-flight report: Figures 16-19, tracking and attitude verdicts, messages, parameters."""
    from flatuav import validate
    from flatuav.console import stderr_console

    console = stderr_console()
    if offset is not None:
        validate.in_range(offset, "--offset", -validate.MAX_LOG_TIME_S, validate.MAX_LOG_TIME_S, "s since boot")
    validate.integer(jobs, "--jobs", 0, MAX_JOBS, "worker processes; 0: one per CPU")
    if system is not None:
        validate.integer(system, "--system", 1, 255, "MAVLink system id")
    if align is not None and align not in ("time", "geometry"):
        raise InputError(f"--align must be 'time' or 'geometry', got {align!r}")
    if log.is_dir():
        if pdf is not None or json_out is not None or truth is not None:
            raise InputError(f"{log}: --pdf/--json/--truth take one file; folder mode writes "
                             "<log>.html and <log>.json into -o")
        out_dir = out or Path("reports")
        rows = report_folder(log, out_dir, plan, offset, jobs, console, align, system)
        print_summary_table(rows)
        raise_for_failures(rows, out_dir)
        return
    from flatuav.outputs import printable

    from .report import make_report
    from .report_html import alignment_sentence, grasp_lines, lowest_sentence

    out = out or Path(f"{log.stem}.html")  # make_report refuses an input as an output
    with console.status(f"reporting {printable(log.name)} ..."):
        an, files = make_report(log, out, plan, offset, json_out, pdf, figures, align, truth,
                                system)
    incomplete = [n for n in an.notes if n.startswith("reader: incomplete recording")]
    for line in [an.flight.vehicle_choice, *incomplete, alignment_sentence(an), *grasp_lines(an),
                 lowest_sentence(an)]:
        if line:
            console.print(line, markup=False)
    tr = an.tracking
    if tr is not None and tr.alignment == "geometry":
        console.print(f"Cross-track over the manoeuvre: RMS {tr.cross_track.rms_m:.3f} m, max "
                      f"{tr.cross_track.max_m:.3f} m; time stretch {tr.time_stretch:.2f} "
                      f"(flown {tr.flown_duration_s:.1f} s / planned {tr.planned_duration_s:.1f} s)",
                      markup=False)
    elif tr is not None:
        console.print(f"Time-aligned error: RMS {tr.time_aligned.rms_m:.3f} m; cross-track RMS "
                      f"{tr.cross_track.rms_m:.3f} m", markup=False)
    failed = [v for v in an.verdicts if v.passed is False]
    damage = [n for n in an.notes if n.startswith("reader: ") and not n.startswith("reader: incomplete")]
    if damage:
        console.print(f"warning: damaged log: {len(damage)} part(s) skipped while reading, e.g. "
                      f"{damage[0].removeprefix('reader: ')[:160]} (listed in the report's notes)",
                      markup=False)
    console.print(f"wrote {printable(files.html)}"
                  + (f", {printable(files.json)}" if files.json else "")
                  + (f", {printable(files.pdf)}" if files.pdf else "")
                  + f" — {len(an.verdicts)} verdicts, {len(failed)} failed, "
                  f"{len(an.notes)} notes", markup=False)


def find_logs(folder: Path) -> list[Path]:
    """Log files directly in ``folder`` (sorted; a ``.log`` only when it is a DataFlash dump)."""
    from flatuav.logs.reader import is_dataflash_text

    from .report import LOG_SUFFIXES

    return sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in LOG_SUFFIXES
                  and (p.suffix.lower() != ".log" or is_dataflash_text(p)))


def _report_one(log: str, out_dir: str, plan: str | None, offset: float | None,
                align: str | None = None, system: int | None = None) -> dict:
    """Worker: one report; returns a row for the index (never raises)."""
    from flatuav.outputs import printable

    from .report import make_report

    name = printable(Path(log).name)  # rows go into index.html (UTF-8) and the summary table
    stem = name.replace(".", "_")
    html_path = Path(out_dir) / f"{stem}.html"
    try:
        an, _ = make_report(log, html_path, plan, offset, Path(out_dir) / f"{stem}.json",
                            align=align, system=system)
    except InputError as exc:
        return {"log": name, "error": printable(str(exc))[:300], "status": "unreadable"}
    except OutputError as exc:  # the disk is full (or failing): its report could not be written
        return {"log": name, "error": printable(str(exc))[:300], "status": "not written"}
    except Exception as exc:  # noqa: BLE001 - one bad log must not stop the folder
        return {"log": name, "error": printable(f"{type(exc).__name__}: {exc}")[:300],
                "status": "failed"}
    s = an.summary
    return {"log": name, "status": "done", "html": html_path.name, "duration_s": s.duration_s,
            "flight_time_s": s.flight_time_s, "max_tilt_deg": s.max_tilt_deg,
            "vehicle": s.vehicle, "passed": sum(v.passed is True for v in an.verdicts),
            "failed": sum(v.passed is False for v in an.verdicts), "notes": len(an.notes)}


def report_folder(folder: Path, out_dir: Path, plan: Path | None, offset: float | None,
                  jobs: int, console: Console, align: str | None = None,
                  system: int | None = None) -> list[dict]:
    """Report every log of ``folder`` into ``out_dir`` in a process pool; write ``index.html``."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn

    from flatuav.console import progress_bar
    from flatuav.outputs import atomic_output, check_output_dir, printable

    check_output_dir(out_dir, what="-o")
    logs = find_logs(folder)
    if not logs:
        raise InputError(f"{folder}: no log files (*.ulg, *.mcap, *.tlog, *.bin, *.log) in this "
                         "folder")
    if plan is not None:
        from .report import load_plan_file

        load_plan_file(plan)  # a bad plan is one error up front, not one per log
    workers = max(1, min(jobs or os.cpu_count() or 1, len(logs)))
    # fork (Linux): the workers inherit the imported modules instead of importing them again.
    # With fork, the pool starts all workers at the first submit, before the executor's own
    # thread and before the progress bar's refresh thread: no thread is running when it forks.
    method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
    ctx = multiprocessing.get_context(method)
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futures = [pool.submit(_report_one, str(p), str(out_dir), str(plan) if plan else None,
                               offset, align, system) for p in logs]
        with progress_bar(TextColumn("[bold]report"), BarColumn(), MofNCompleteColumn(),
                      TimeElapsedColumn(), TextColumn("{task.description}"), console=console,
                      transient=False) as progress:
            task = progress.add_task("", total=len(logs))
            rows = _collect(futures, progress, task)
    rows.sort(key=lambda r: r["log"])
    with atomic_output(out_dir / "index.html", what="-o") as tmp:
        tmp.write_text(index_html(folder, rows), encoding="utf-8")
    n_bad = sum("error" in r for r in rows)
    print(f"wrote {printable(out_dir / 'index.html')}: {len(rows) - n_bad} reports, {n_bad} failed",
          flush=True)  # a result: stdout, beside the summary table (stderr keeps the error line)
    return rows


def print_summary_table(rows: list[dict]) -> None:
    """One row per log on stdout: item, status (done / unreadable / failed), reason."""
    from rich.console import Console
    from rich.table import Table

    table = Table(title="report summary", title_justify="left")
    for column in ("item", "status", "reason"):
        table.add_column(column, overflow="fold")
    for r in rows:
        reason = r.get("error") or (f"{r['passed']} verdicts passed, {r['failed']} failed, "
                                    f"{r['notes']} notes")
        table.add_row(r["log"], r.get("status", "failed" if "error" in r else "done"), reason)
    Console(highlight=False, soft_wrap=False).print(table)


def raise_for_failures(rows: list[dict], out_dir: Path | None = None) -> None:
    """Exit code of a folder report: 0 only when every log was reported.

    The error line names the logs that failed and, with ``out_dir``, where the reports that were
    made are (complete files: each was written atomically).

    Raises
    ------
    OutputError
        Some log's report could not be written (exit 4: disk full, I/O error).
    InputError
        Some log could not be read (exit 2).
    FlatuavError
        Some log failed otherwise (exit 1).
    """
    from flatuav.errors import FlatuavError
    from flatuav.outputs import printable

    bad = [r for r in rows if r.get("status") != "done"]
    if not bad:
        return
    unreadable = sum(r.get("status") == "unreadable" for r in bad)
    unwritten = [r for r in bad if r.get("status") == "not written"]
    text = (f"{len(bad)} of {len(rows)} logs not reported ({unreadable} unreadable, "
            + (f"{len(unwritten)} not written: {unwritten[0]['error']}; " if unwritten else "")
            + f"{len(bad) - unreadable - len(unwritten)} failed): {', '.join(r['log'] for r in bad[:5])}"
            + (" ..." if len(bad) > 5 else "")
            + (f"; the other {len(rows) - len(bad)} reports and index.html are in "
               f"{printable(out_dir)}" if out_dir is not None else ""))
    if unwritten:
        raise OutputError(text)
    raise InputError(text) if unreadable else FlatuavError(text)


def _collect(futures, progress: Progress, task) -> list[dict]:
    from concurrent.futures import as_completed

    rows = []
    for fut in as_completed(futures):
        row = fut.result()
        rows.append(row)
        progress.update(task, advance=1, description=row["log"])
    return rows


def index_html(folder: Path, rows: list[dict]) -> str:
    """The folder's index page (self-contained, no script)."""
    from .report_html import CSP, CSS

    def cell(v) -> str:
        if isinstance(v, float):
            return f'<td class="num">{v:.1f}</td>'
        return f"<td>{html.escape(str(v))}</td>"

    body = []
    for r in rows:
        if "error" in r:
            body.append(f"<tr><td>{html.escape(r['log'])}</td><td colspan=\"7\" class=\"FAIL\">"
                        f"{html.escape(r['error'])}</td></tr>")
            continue
        link = f'<td><a href="{html.escape(r["html"])}">{html.escape(r["log"])}</a></td>'
        body.append("<tr>" + link + "".join(cell(r[k]) for k in (
            "vehicle", "duration_s", "flight_time_s", "max_tilt_deg", "passed", "failed",
            "notes")) + "</tr>")
    head = "".join(f"<th>{h}</th>" for h in ("log", "vehicle", "duration (s)", "flight time (s)",
                                              "max tilt (deg)", "verdicts passed", "failed",
                                              "notes"))
    return (f'<!DOCTYPE html><html lang="en"><head><meta charset="utf-8"><meta '
            f'http-equiv="Content-Security-Policy" content="{CSP}"><title>flatuav reports — '
            f"{html.escape(folder.name)}</title><style>{CSS}</style></head><body>"
            f"<h1>flatuav reports — {html.escape(str(folder))}</h1><table><tr>{head}</tr>"
            + "".join(body) + "</table></body></html>\n")
