"""DIR/report.html: the campaign's verdict on one self-contained page (``flatuav report``'s page
machinery): success rate with its Wilson interval, the closest approach, what drives failure, the
failed and worst runs linked to their own reports and Rerun recordings. Distances in m, local NED.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .stats import Rate, influence, wilson_interval
from .store import flown_attempts

#: Runs that get their own report page and Rerun recording (about 3 s of a worker each): every
#: flight that did not finish, the misses worst first up to this many, and the five worst runs by
#: gripper-tip closest approach (:func:`flatuav.campaign.runner.make_pages`).
MAX_PAGES = 25

if TYPE_CHECKING:
    from flatuav.cluster import ClusterInfo

    from .spec import CampaignSpec
    from .store import CampaignStore

__all__ = ["CampaignReport", "success_rate", "write_report"]

RANKING_METHOD = (
    "Each varied parameter is set against the gripper tip's closest approach to the object over "
    "the runs that have one: Spearman's rank correlation rho (monotone effects of any shape; "
    "positive: larger values, farther from the object). The ranking is by |rho|; for a choice of "
    "texts it is the correlation ratio of the approach's ranks across the choices. Where both "
    "hits and misses occur, P(miss > hit) is the probability that a miss had a larger value "
    "than a hit (Mann-Whitney U / n_miss n_hit; 0.5 = no effect). These are associations over "
    "independently sampled parameters, one at a time; they do not separate interactions."
)


@dataclass
class CampaignReport:
    """What :func:`write_report` wrote and found."""

    path: Path
    rate: Rate
    errors: int


def success_rate(records: list[dict[str, Any]]) -> Rate:
    """Successes over the ``ok`` and ``failed`` runs (a ``failed`` one is a miss), Wilson 95 %."""
    judged = [r for r in records if r["status"] != "error"]
    hits = sum(bool((r.get("metrics") or {}).get("grasp")) for r in judged)
    return wilson_interval(hits, len(judged))


def _metric(records: list[dict[str, Any]], key: str) -> np.ndarray:
    return np.array([(r.get("metrics") or {}).get(key) if (r.get("metrics") or {}).get(key)
                     is not None else np.nan for r in records], float)


def _link(folder: Path, name: str, text: str) -> str:
    from flatuav.analysis.report_html import escape

    if not (folder / name).is_file():
        return '<span class="na">not made</span>'
    rel = os.path.relpath(folder / name, folder.parent.parent)
    return f'<a href="{escape(Path(rel).as_posix())}">{escape(text)}</a>'


def _runs_table(store: CampaignStore, records: list[dict[str, Any]], params: list[str]) -> str:
    from flatuav.analysis.report_html import escape, format_value, html_table

    rows = []
    for r in records:
        m = r.get("metrics") or {}
        folder = store.run_dir(r["run"], r["status"] == "error")
        verdict = "error" if r["status"] == "error" else ("PASS" if m.get("grasp") else "FAIL")
        cls = {"PASS": "PASS", "FAIL": "FAIL"}.get(verdict, "na")
        rows.append([str(r["run"]), str(r["seed"]), escape(r["status"]),
                     f'<span class="{cls}">&nbsp;{verdict}&nbsp;</span>',
                     format_value(m.get("tip_closest_approach_m"), "m", 3),
                     format_value(m.get("closest_approach_m"), "m", 3),
                     *[escape(_short(r["params"].get(p))) for p in params],
                     _link(folder, "report.html", "report"), _link(folder, "flight.rrd", "flight.rrd"),
                     escape(r.get("message") or "")])
    header = ["run", "seed", "status", "grasp", "tip closest", "centre closest", *params,
              "report", "Rerun", "what the vehicle said"]
    return html_table(rows, header, {0, 1, 4, 5}, raw=True)


def _short(value: Any) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def _ranking(spec: CampaignSpec, records: list[dict[str, Any]]) -> tuple[str, list]:
    from flatuav.analysis.report_html import escape, html_table

    judged = [r for r in records if r["status"] != "error"]
    tip = _metric(judged, "tip_closest_approach_m")
    success = np.array([bool((r.get("metrics") or {}).get("grasp")) for r in judged])
    found = [influence(name, [r["params"].get(name) for r in judged], tip, success)
             for name in spec.varied]
    found.sort(key=lambda f: -f.score)
    rows = [[str(i + 1), escape(f.name), escape(spec.vary[f.name].text()),
             "—" if math.isnan(f.rho) else f"{f.rho:+.2f}",
             "—" if math.isnan(f.auc) else f"{f.auc:.2f}", f"{f.score:.2f}"]
            for i, f in enumerate(found)]
    table = html_table(rows, ["rank", "parameter", "distribution", "Spearman rho with tip "
                              "closest approach", "P(miss > hit)", "score"], {0, 3, 4, 5}, raw=True)
    return table, found


def _figures(spec: CampaignSpec, records: list[dict[str, Any]], tolerance_m: float | None) -> str:
    from flatuav.analysis.figures import render
    from flatuav.analysis.report_html import img_tag

    from .report_figures import figure_approach, figure_parameters

    judged = [r for r in records if r["status"] != "error"]
    tip = _metric(judged, "tip_closest_approach_m")
    out = [f"<figure>{img_tag(render(figure_approach(tip, _metric(judged, 'closest_approach_m'), tolerance_m), 'png'), 'image/png', 'closest approach')}"
           "<figcaption>Closest approach of every run that was not an error: the gripper tip to "
           "the object (the verdict's distance) and the vehicle centre to the grip point, with the "
           "task's tolerance.</figcaption></figure>"]
    if spec.varied and judged:
        success = np.array([bool((r.get("metrics") or {}).get("grasp")) for r in judged])
        failed = np.array([r["status"] == "failed" for r in judged])
        values = {n: [r["params"].get(n) for r in judged] for n in spec.varied}
        fig = figure_parameters(spec.varied, values, tip, success, failed, tolerance_m)
        out.append(f"<figure>{img_tag(render(fig, 'png'), 'image/png', 'parameters')}"
                   "<figcaption>Each varied parameter against the gripper tip's closest approach "
                   "(dots: runs; dashed: tolerance) and the success rate in each fifth of its "
                   "sampled values (blue, right axis).</figcaption></figure>")
    return "".join(out)


def write_report(store: CampaignStore, spec: CampaignSpec, records: list[dict[str, Any]],
                 pages: list[int], tolerance_m: float | None, info: ClusterInfo) -> CampaignReport:
    """Write ``report.html`` into the campaign folder (atomically) and return what it says."""
    from flatuav.analysis.report_html import escape, format_value, html_table, page
    from flatuav.outputs import atomic_output

    rate = success_rate(records)
    errors = [r for r in records if r["status"] == "error"]
    failed = [r for r in records if r["status"] == "failed"]
    misses = [r for r in records if r["status"] == "ok" and not (r.get("metrics") or {}).get("grasp")]
    cls = "" if not rate.n else (" PASS-box" if rate.successes == rate.n else " FAIL-box")
    tol = "no tolerance in the plan" if tolerance_m is None else f"{tolerance_m:.3f} m"
    wall = sum(float(r.get("wall_s") or 0.0) for r in records)
    head = (f'<section class="grasp{cls}"><h2>Success rate</h2>'
            f"<p><b>Grasp success {escape(rate.text())}</b> over the {rate.n} runs that flew "
            f"({len(misses)} missed the object, {len(failed)} flights did not finish); "
            f"{len(errors)} run(s) left in error are not counted (listed apart below).</p>"
            '<p class="small">A run succeeds when its own report\'s grasp verdict passes: the '
            "gripper tip's closest approach to the object within task.grip_tolerance_m "
            f"({escape(tol)}), compared unrounded, on the log each run is reported on (the "
            "simulator's ground truth for closed-loop; for px4, PX4's ULog with the plant's ground "
            "truth from the bridge's MCAP); a flight that did not finish is a miss. The interval is Wilson's score interval at 95 %.</p>"
            "</section>")
    setting_rows = [["task", escape(spec.task.name)], ["backend", escape(spec.backend)],
                    ["runs", f"{len(records)} of {spec.runs}"], ["seed", str(spec.seed)],
                    ["where", escape(info.describe())],
                    ["run time (sum over runs)", format_value(wall, "s", 1)]]
    if spec.backend == "closed-loop":
        setting_rows.append(["controller", escape(spec.controller)])
    for name, dist in spec.vary.items():
        setting_rows.append([escape(name), escape(dist.text())])
    settings = html_table(setting_rows, ["setting", "value"], raw=True)
    ranking, _ = _ranking(spec, records) if spec.varied else ("<p>Nothing is varied.</p>", [])
    listed = [r for r in records if r["run"] in set(pages)]
    listed.sort(key=lambda r: -((r.get("metrics") or {}).get("tip_closest_approach_m") or math.inf))
    words = [r for r in records if r["status"] in ("failed", "error")]
    body = [
        '<p class="small">Distances in m, local NED about the plan\'s home; every run\'s files are '
        "in runs/run-NNNNNN/ (RUN.json, SUMMARY.json, its log); runs.parquet has one row per "
        "run.</p>", head, settings,
        "<h2>Closest approach against the tolerance</h2>", _figures(spec, records, tolerance_m),
        "<h2>What drives failure</h2>", f'<p class="small">{escape(RANKING_METHOD)}</p>', ranking,
        "<h2>Failed runs and the five worst</h2>",
        '<p class="small">Every flight that did not finish, the misses worst first (up to '
        f"{MAX_PAGES} runs in all; {len([r for r in misses + failed if r['run'] not in set(pages)])} "
        "more misses are in runs.parquet only) and the five runs whose gripper tip came least close, each "
        "with its own report and Rerun recording (open it with "
        "<code>rerun runs/run-NNNNNN/flight.rrd</code>).</p>",
        _runs_table(store, listed, spec.varied) if listed else "<p>No failed run.</p>",
        "<h2>Failures and errors, in the vehicle's own words</h2>",
        (html_table([[str(r["run"]), escape(r["status"]), str(flown_attempts(r)),
                      escape(r.get("worker") or ""), escape(r.get("message") or "no message")]
                     for r in words], ["run", "status", "attempts", "worker", "message"], {0, 2},
                    raw=True) if words else "<p>None: every flight finished.</p>"),
        "<h2>Errors (infrastructure; not counted)</h2>",
        (html_table([[str(r["run"]), "; ".join(f"attempt {a.get('attempt')}: "
                                                f"{a.get('message') or a.get('status')}"
                                                for a in r.get("attempts") or [])]
                     for r in errors], ["run", "attempts"], {0}) if errors
         else "<p>None.</p>"),
        '<p class="small">Made by flatuav campaign; self-contained, no network access needed. '
        "The same command resumes the campaign; a larger [campaign].runs adds runs.</p>",
    ]
    title = f"flatuav campaign — {spec.task.stem} on {spec.backend}"
    path = store.root / "report.html"
    with atomic_output(path, what="-o") as tmp:
        tmp.write_text(page(title, "\n".join(body)), encoding="utf-8")
    return CampaignReport(path, rate, len(errors))
