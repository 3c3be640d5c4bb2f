"""``flatuav report``: post-flight report of one log, or of every log in a folder (in parallel on
Dask: an embedded LocalCluster, or an existing scheduler with ``--scheduler``)."""

from __future__ import annotations

import html
import os
from pathlib import Path
from typing import TYPE_CHECKING

from flatuav.commandline import App, Argument, Option
from flatuav.errors import InputError, OutputError

if TYPE_CHECKING:
    from rich.console import Console


MAX_JOBS = 256  # --jobs


def register(app: App) -> None:
    """Add the ``report`` command.

    Notes
    -----
    ``flatuav report LOG [--plan PLAN.json] -o REPORT.html [--pdf REPORT.pdf] [--json SUMMARY.json]
    [--offset S] [--align time|geometry] [--figures DIR] [--truth LOG] [--system N]`` writes one
    self-contained HTML page (``--truth``: the plant's ground truth from another log of the flight;
    ``--system``: the MAVLink system read as the vehicle of a tlog); ``flatuav report DIR/ -o OUT/``
    writes ``OUT/<log>.html`` and ``.json`` for each log (``*.ulg``, ``*.mcap``, ``*.tlog``, ``*.bin``,
    ``*.log``) on Dask workers (an embedded LocalCluster of ``--jobs`` processes, or ``--scheduler
    ADDRESS``; each log travels to its worker and its report comes back: no shared file system),
    then ``OUT/index.html`` linking them and ``OUT/logs.parquet``, one row per log with its
    SUMMARY.json numbers.
    """
    app.command("report")(report)


def report(
    log: Path = Argument(..., help="Flight log (.ulg, .mcap, .tlog) or a folder of logs."),
    plan: Path | None = Option(None, "--plan", help="PLAN.json to compare against."),
    out: Path | None = Option(None, "-o", "--out",
                              help="REPORT.html (folder mode: output folder)."),
    pdf: Path | None = Option(None, "--pdf", help="Also print the page to this PDF."),
    json_out: Path | None = Option(None, "--json", help="Also write SUMMARY.json here."),
    offset: float | None = Option(None, "--offset",
                                  help="Log time (s since boot) of plan t = 0."),
    figures: Path | None = Option(None, "--figures",
                                  help="Also write Figures 16-19 as PNG + SVG here."),
    jobs: int = Option(0, "--jobs", "-j", help="Folder mode: worker processes of the "
                       "embedded Dask cluster (0: CPUs)."),
    scheduler: str | None = Option(None, "--scheduler", help="Folder mode: run on an "
                                   "existing Dask scheduler (HOST:PORT) instead."),
    align: str | None = Option(
        None, "--align", help="Compare with the plan by 'time' (equal times, Offboard) or "
        "'geometry' (path only, from reaching its first point to its last: Mission); default: "
        "decided from the log's flight modes."),
    truth: Path | None = Option(
        None, "--truth", help="Another log of the same flight with the plant's ground truth, on "
        "the same clock (flatuav hil's MCAP beside PX4's ULog): the grasp is judged on it."),
    system: int | None = Option(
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
    if scheduler is not None:
        from flatuav.cluster import parse_scheduler_address

        parse_scheduler_address(scheduler)
        if not log.is_dir():
            raise InputError(f"--scheduler is for folder mode (a folder of logs); {log} is one file")
    if log.is_dir():
        if pdf is not None or json_out is not None or truth is not None:
            raise InputError(f"{log}: --pdf/--json/--truth take one file; folder mode writes "
                             "<log>.html and <log>.json into -o")
        out_dir = out or Path("reports")
        rows = report_folder(log, out_dir, plan, offset, jobs, console, align, scheduler, system)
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


def _report_one(log: bytes, name: str, plan: bytes | None, offset: float | None,
                align: str | None = None, system: int | None = None
                ) -> tuple[dict, dict[str, bytes]]:
    """Worker: one report from the log's bytes; returns a row for the index and the files
    (``<stem>.html``, ``<stem>.json``) as bytes (never raises)."""
    import json
    import tempfile

    from flatuav.outputs import printable

    from .analyse import summary_json
    from .report import make_report

    name = printable(name)  # rows go into index.html (UTF-8) and the summary table
    stem = name.replace(".", "_")
    with tempfile.TemporaryDirectory(prefix="flatuav-report-") as tmp:
        folder = Path(tmp)
        (folder / "log").mkdir()
        log_path = folder / "log" / name
        log_path.write_bytes(log)
        plan_path = None
        if plan is not None:
            plan_path = folder / "plan.json"
            plan_path.write_bytes(plan)
        try:
            an, _ = make_report(log_path, folder / f"{stem}.html", plan_path, offset,
                                folder / f"{stem}.json", align=align, system=system)
        except InputError as exc:
            return {"log": name, "error": printable(str(exc))[:300], "status": "unreadable"}, {}
        except OutputError as exc:  # the worker's disk is full (or failing)
            return {"log": name, "error": printable(str(exc))[:300], "status": "not written"}, {}
        except Exception as exc:  # noqa: BLE001 - one bad log must not stop the folder
            return {"log": name, "error": printable(f"{type(exc).__name__}: {exc}")[:300],
                    "status": "failed"}, {}
        files = {f"{stem}.{ext}": (folder / f"{stem}.{ext}").read_bytes() for ext in ("html", "json")}
    s = an.summary
    row = {"log": name, "status": "done", "html": f"{stem}.html", "duration_s": s.duration_s,
           "flight_time_s": s.flight_time_s, "max_tilt_deg": s.max_tilt_deg,
           "vehicle": s.vehicle, "passed": sum(v.passed is True for v in an.verdicts),
           "failed": sum(v.passed is False for v in an.verdicts), "notes": len(an.notes),
           "summary": json.loads(json.dumps(summary_json(an)))}
    return row, files


def report_folder(folder: Path, out_dir: Path, plan: Path | None, offset: float | None,
                  jobs: int, console: Console, align: str | None = None,
                  scheduler: str | None = None, system: int | None = None) -> list[dict]:
    """Report every log of ``folder`` into ``out_dir`` on Dask (:func:`flatuav.cluster.dask_client`:
    ``jobs`` local worker processes, or the cluster at ``scheduler``); write ``index.html`` and
    ``logs.parquet``."""
    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn

    from flatuav.cluster import dask_client
    from flatuav.console import progress_bar
    from flatuav.outputs import atomic_output, check_output_dir, printable

    check_output_dir(out_dir, what="-o")
    logs = find_logs(folder)
    if not logs:
        raise InputError(f"{folder}: no log files (*.ulg, *.mcap, *.tlog, *.bin, *.log) in this "
                         "folder")
    plan_bytes = None
    if plan is not None:
        from .report import load_plan_file

        load_plan_file(plan)  # a bad plan is one error up front, not one per log
        plan_bytes = plan.read_bytes()
    workers = max(1, min(jobs or os.cpu_count() or 1, len(logs)))
    with dask_client(scheduler, 0 if scheduler else workers) as (client, _info):
        from distributed import as_completed

        from flatuav.cluster import submit_with_bytes

        futures = [submit_with_bytes(client, _report_one, p.read_bytes(), p.name, plan_bytes, offset,
                                     align, system, pure=False) for p in logs]
        with progress_bar(TextColumn("[bold]report"), BarColumn(), MofNCompleteColumn(),
                          TimeElapsedColumn(), TextColumn("{task.description}"), console=console,
                          transient=False) as progress:
            task = progress.add_task("", total=len(logs))
            rows = []
            for future in as_completed(futures, loop=client.loop):
                row, files = future.result()
                future.release()
                try:
                    for name, data in files.items():
                        with atomic_output(out_dir / name, what="-o") as tmp:
                            tmp.write_bytes(data)
                except OutputError as exc:  # the disk is full (or failing): say so, go on
                    row = {"log": row["log"], "error": printable(str(exc))[:300],
                           "status": "not written"}
                rows.append(row)
                progress.update(task, advance=1, description=row["log"])
    rows.sort(key=lambda r: r["log"])
    with atomic_output(out_dir / "index.html", what="-o") as tmp:
        tmp.write_text(index_html(folder, rows), encoding="utf-8")
    with atomic_output(out_dir / "logs.parquet", what="-o") as tmp:
        logs_table(rows).to_parquet(tmp, index=False, engine="pyarrow")
    n_bad = sum("error" in r for r in rows)
    print(f"wrote {printable(out_dir / 'index.html')}, logs.parquet: {len(rows) - n_bad} reports, "
          f"{n_bad} failed", flush=True)  # a result: stdout, beside the summary table
    return rows


#: logs.parquet's columns taken from each log's SUMMARY.json (beside ``summary.*``, every number
#: of its header): section -> keys.
SUMMARY_COLUMNS = {
    "tracking": ("time_aligned_rms_m", "time_aligned_max_m", "cross_track_rms_m",
                 "cross_track_max_m", "alignment"),
    "attitude": ("max_dev_deg", "rms_dev_deg", "max_tilt_deg"),
    "velocity": ("max_horizontal_m_s", "max_climb_m_s", "max_descent_m_s"),
    "lowest_height": ("height_m", "floor_m", "verdict"),
    "grasp": ("verdict", "tolerance_m", "source"),
}


def logs_table(rows: list[dict]):
    """logs.parquet: one row per log, its status and SUMMARY.json's numbers (SI units, local NED)."""
    import pandas as pd

    out = []
    for r in rows:
        doc = r.get("summary") or {}
        row = {"log": r["log"], "status": r.get("status", "failed" if "error" in r else "done"),
               "error": r.get("error", ""), "report": r.get("html", ""),
               "verdicts_passed": r.get("passed"), "verdicts_failed": r.get("failed"),
               "notes": r.get("notes")}
        for key, value in (doc.get("summary") or {}).items():
            row[f"summary.{key}"] = value
        for section, keys in SUMMARY_COLUMNS.items():
            part = doc.get(section) or {}
            for key in keys:
                row[f"{section}.{key}"] = part.get(key)
        grasp = doc.get("grasp") or {}
        for key in ("centre_closest", "gripper_closest"):
            row[f"grasp.{key}_m"] = (grasp.get(key) or {}).get("distance_m")
        out.append(row)
    frame = pd.DataFrame(out)
    for column in frame.columns:
        if frame[column].dtype == object and column not in ("log", "status", "error", "report"):
            numeric = pd.to_numeric(frame[column], errors="coerce")
            if numeric.notna().sum() == frame[column].notna().sum():
                frame[column] = numeric
            else:
                frame[column] = frame[column].astype("string")
    return frame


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


def index_html(folder: Path, rows: list[dict]) -> str:
    """The folder's index page (self-contained, no script: the report's page machinery)."""
    from .report_html import page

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
    title = f"flatuav reports — {folder}"
    return page(title, f'<table><tr>{head}</tr>' + "".join(body) + "</table>")
