"""The self-contained HTML report page: one file, images inline (base64 PNG), no script, no
external resource of any kind, so it opens offline and prints to PDF as is.
"""

from __future__ import annotations

import base64
import html
import math
from typing import Any

from .analyse import Analysis
from .flight_data import LogMessage

CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0 auto;max-width:1180px;
padding:16px 24px;color:#212529;background:#fff}
h1{font-size:1.5em;margin:.2em 0}h2{font-size:1.2em;border-bottom:1px solid #dee2e6;padding-bottom:3px;
margin-top:1.6em}table{border-collapse:collapse;margin:.5em 0;font-size:.9em}
td,th{border:1px solid #dee2e6;padding:3px 8px;text-align:left;vertical-align:top}
th{background:#f1f3f5}td.num{text-align:right;font-variant-numeric:tabular-nums}
.PASS{background:#d3f9d8;font-weight:600}.FAIL{background:#ffe3e3;font-weight:600}
.na{background:#f1f3f5;color:#868e96}.notes li{color:#a61e4d}
.lvl-ERROR,.lvl-CRITICAL,.lvl-ALERT,.lvl-EMERGENCY{color:#c92a2a;font-weight:600}
.lvl-WARNING{color:#e67700;font-weight:600}figure{margin:1em 0}figure img{max-width:100%;
border:1px solid #e9ecef}figcaption{font-size:.85em;color:#495057}.small{font-size:.85em;color:#495057}
details summary{cursor:pointer;color:#1c7ed6}
.grasp{border:2px solid #adb5bd;border-radius:6px;padding:6px 14px;margin:10px 0}
.grasp.PASS-box{border-color:#2b8a3e}.grasp.FAIL-box{border-color:#c92a2a}
.grasp h2{margin-top:.3em;border:none}.grasp img{max-width:100%}
@media print{body{max-width:none}figure{page-break-inside:avoid}}
"""

CSP = "default-src 'none'; img-src data:; style-src 'unsafe-inline'"


def escape(value: Any) -> str:
    """``value`` as HTML text (quotes escaped too)."""
    return html.escape(str(value), quote=True)


def format_value(value: Any, unit: str = "", digits: int = 2) -> str:
    """A number with its unit for a page (``—`` for None or nan)."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "—"
    if isinstance(value, float):
        return f"{value:.{digits}f}{(' ' + unit) if unit else ''}"
    return f"{value}{(' ' + unit) if unit else ''}"


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "—"
    m, s = divmod(int(round(seconds)), 60)
    h, m = divmod(m, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


def html_table(rows: list[list[str]], header: list[str] | None = None, num_cols: set[int] = frozenset(),
               raw: bool = False) -> str:
    """A table; ``num_cols`` right-aligned; ``raw`` cells are HTML already (else escaped)."""
    out = ["<table>"]
    if header:
        out.append("<tr>" + "".join(f"<th>{escape(h)}</th>" for h in header) + "</tr>")
    for row in rows:
        cells = []
        for i, cell in enumerate(row):
            cls = ' class="num"' if i in num_cols else ""
            cells.append(f"<td{cls}>{cell if raw else escape(cell)}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def img_tag(data: bytes, mime: str, alt: str) -> str:
    """An <img> with the image inline as a base64 data: URI."""
    return f'<img alt="{escape(alt)}" src="data:{mime};base64,{base64.b64encode(data).decode()}">'


def _header(an: Analysis) -> str:
    s = an.summary
    rows = [
        ["Log", an.flight.source], ["Vehicle", s.vehicle], ["Firmware", s.firmware],
        ["Log duration", _duration(s.duration_s)],
        ["Flight time", f"{_duration(s.flight_time_s)} ({s.flight_time_source})"],
        ["Distance flown", format_value(s.distance_m, "m", 1)],
        ["Max speed (horizontal / 3-D)", f"{format_value(s.max_horizontal_speed_m_s, 'm/s')} / "
                                         f"{format_value(s.max_speed_m_s, 'm/s')}"],
        ["Max tilt", format_value(s.max_tilt_deg, "°", 1)],
        ["Max height above take-off", format_value(s.max_height_m, "m", 1)],
        ["Max altitude AMSL", format_value(s.max_altitude_amsl_m, "m", 1)],
    ]
    if an.flight.vehicle_choice:  # a MAVLink log: which sender was read as the vehicle
        rows.insert(2, ["MAVLink senders", an.flight.vehicle_choice.removeprefix("vehicle: ")])
    return html_table(rows)


def _verdicts(an: Analysis) -> str:
    parts = []
    if an.window_s is not None:
        parts.append(f'<p class="small">Checked over {an.window_s[0]:.2f}–{an.window_s[1]:.2f} s '
                     f"since boot ({escape(an.window_reason)}).</p>")
    if not an.verdicts:
        return "".join(parts) + "<p>No verdict could be computed (see the notes).</p>"
    rows = []
    for v in an.verdicts:
        cls = "na" if v.passed is None else v.label
        rows.append([escape(v.name), format_value(v.value, v.unit, 3 if v.unit == "m" else 2),
                     f"{v.relation} {format_value(v.limit, v.unit)}",
                     f'<span class="{cls}">&nbsp;{v.label}&nbsp;</span>', escape(v.source),
                     escape(v.detail)])
    parts.append(html_table(rows, ["check", "measured", "limit", "verdict", "limit from",
                               "reference"], {1, 2}, raw=True))
    return "".join(parts)


def alignment_sentence(an: Analysis) -> str:
    """One plain sentence: which alignment was used and why (empty without a plan)."""
    al = an.alignment
    if al is None:
        return ""
    name = "geometry (path only)" if al.mode == "geometry" else "time (equal times)"
    return f"Alignment: {name}, because {al.reason}."


def _tracking(an: Analysis) -> str:
    if an.plan is None:
        return "<p>No plan compared (run with <code>--plan PLAN.json</code>).</p>"
    p = an.plan
    head = f"<p><b>{escape(alignment_sentence(an))}</b></p>" if an.alignment else ""
    tr = an.tracking
    if tr is not None and tr.alignment == "geometry":
        head += (f'<p class="small">Manoeuvre {tr.window_s[0]:.2f}–{tr.window_s[1]:.2f} s since '
                 f"boot, found from {escape(an.alignment.manoeuvre.source)}. The plan's overlays in "
                 f"the figures are stretched ×{p.time_scale:.2f} onto it.</p>")
    else:
        head += (f'<p class="small">Plan t = 0 at {p.t0_s:.3f} s since boot ({escape(p.t0_reason)}); '
                 f"plan window {p.window_s[0]:.2f}–{p.window_s[1]:.2f} s.</p>")
    if tr is None:
        return head + "<p>Tracking error not computed (see the notes).</p>"
    if tr.alignment == "geometry":
        rows = [["cross-track (distance to planned path, whole manoeuvre)",
                 format_value(tr.cross_track.rms_m, "m", 3), format_value(tr.cross_track.max_m, "m", 3)]]
        out = head + html_table(rows, ["error", "RMS", "max"], {1, 2})
        out += html_table([["planned duration", format_value(tr.planned_duration_s, "s")],
                       ["flown duration (first to last point)", format_value(tr.flown_duration_s, "s")],
                       ["time stretch (flown / planned)", format_value(tr.time_stretch, "×")]],
                      None, {1})
        out += ('<p class="small">No time-aligned error: the autopilot flew the mission on its own '
                "timing, so equal-time comparison is not meaningful. Per-axis RMS of flown minus "
                "nearest planned point (N, E, D): " + ", ".join(
                    format_value(v, "m", 3) for v in tr.per_axis_rms_m) + f"; {len(tr.t_s)} samples.</p>")
        return out + _lowest(an)
    rows = [["time-aligned |p − p_plan(t)|", format_value(tr.time_aligned.rms_m, "m", 3),
             format_value(tr.time_aligned.max_m, "m", 3)],
            ["cross-track (distance to planned path)", format_value(tr.cross_track.rms_m, "m", 3),
             format_value(tr.cross_track.max_m, "m", 3)]]
    out = head + html_table(rows, ["error", "RMS", "max"], {1, 2}) + _lowest(an)
    out += '<p class="small">Per-axis RMS (N, E, D): ' + ", ".join(
        format_value(v, "m", 3) for v in tr.per_axis_rms_m) + f"; {tr.time_aligned.samples} samples.</p>"
    if tr.per_phase:
        rows = [[n, format_value(a.rms_m, "m", 3), format_value(a.max_m, "m", 3), format_value(c.rms_m, "m", 3),
                 format_value(c.max_m, "m", 3)] for n, a, c in tr.per_phase]
        out += html_table(rows, ["phase", "time-aligned RMS", "max", "cross-track RMS", "max"],
                      {1, 2, 3, 4})
    return out


def lowest_sentence(an: Analysis) -> str:
    """"Lowest height 0.07 m (plan's floor 0.30 m) at ... : FAIL" or empty."""
    lo = an.lowest
    if lo is None:
        return ""
    text = (f"Lowest height {lo.height_m:.2f} m above the take-off point at {lo.t_s:.2f} s "
            f"(NED N {lo.position_ned_m[0]:.2f}, E {lo.position_ned_m[1]:.2f}, "
            f"D {lo.position_ned_m[2]:.2f} m")
    if lo.grip_horizontal_distance_m is not None:
        text += f"; {lo.grip_horizontal_distance_m:.2f} m horizontally from the grip point"
    text += ")"
    if lo.verdict is not None:
        below = lo.floor_m - lo.height_m
        text += (f"; plan's floor {lo.floor_m:.2f} m: "
                 + (f"{below:.2f} m BELOW the floor, FAIL" if lo.verdict.passed is False
                    else "PASS"))
    else:
        text += "; the plan sets no floor"
    return text


def _lowest(an: Analysis) -> str:
    text = lowest_sentence(an)
    return f"<p>{escape(text)}.</p>" if text else ""


def grasp_lines(an: Analysis) -> list[str]:
    """The grasp's outcome as plain lines (console and HTML), NED metres; empty without a plan.

    The first line is the verdict (:meth:`flatuav.analysis.grasp_verdict.GraspVerdict.sentence`),
    then one line per source of states (the deciding one first), then the grip-time distances.
    """
    if an.plan is None:
        return []
    g = an.grasp
    if g is None:
        return ["Grasp outcome: not computed (see the notes)."]
    lines = [f"Grasp {g.verdict.sentence()} (task.grip_tolerance_m; local NED, m)."]
    for m in g.measures:
        name = ("Plant's ground truth" if m.source == "ground truth"
                else "Autopilot's estimate") + f" ({m.source_detail})"
        role = "decides" if m is g.decided_by else "shown for comparison, does not decide"
        parts = []
        if m.tip is not None:
            parts.append(f"gripper tip closest {m.tip.distance_m:.3f} m from the object (the "
                         f"planned tip at the grip, arm {g.arm_length_m:.2f} m) at {m.tip.t_s:.2f} s")
        if m.centre is not None:
            parts.append(f"vehicle centre closest {m.centre.distance_m:.3f} m from the grip point "
                         f"at {m.centre.t_s:.2f} s")
        lines.append(f"{name}, {role}: " + "; ".join(parts) + f"; {m.arm_source}.")
    d = g.decided_by
    if d.centre_at_grip_m is not None:
        at = (f"At the planned grip time ({d.grip_time_s:.2f} s: {d.grip_time_how}): centre "
              f"{d.centre_at_grip_m:.3f} m")
        if d.tip_at_grip_m is not None:
            at += f", gripper tip {d.tip_at_grip_m:.3f} m"
        lines.append(at + f" ({d.source}).")
    return lines


def _grasp_box(an: Analysis, grasp_png: bytes | None) -> str:
    if an.plan is None:
        return ""
    g = an.grasp
    cls = "" if g is None or g.passed is None else f" {'PASS' if g.passed else 'FAIL'}-box"
    lines = grasp_lines(an)
    body = f"<p><b>{escape(lines[0])}</b></p>" + "".join(f"<p class=\"small\">{escape(x)}</p>"
                                                     for x in lines[1:])
    extra = [x for x in (alignment_sentence(an), lowest_sentence(an)) if x]
    body += "".join(f'<p class="small">{escape(x)}</p>' for x in extra)
    if grasp_png is not None:
        body += (f"<figure>{img_tag(grasp_png, 'image/png', 'grasp_closest_approach')}"
                 "<figcaption>Near the grip point (local NED, m), on the "
                 f"{escape(g.source)} the verdict was taken on: planned path (green dashed), "
                 "flown vehicle centre (blue), gripper tip (orange), grip point (red star), "
                 "object = planned gripper tip at the grip (×) with the task's tolerance around "
                 "it (dotted); each closest approach is the line to its target.</figcaption>"
                 "</figure>")
    return f'<section class="grasp{cls}" id="grasp"><h2>Grasp outcome</h2>{body}</section>'


def _phases(an: Analysis) -> str:
    if not an.flight.phases:
        return "<p>No vehicle_status in this log.</p>"
    from flatuav.logs.flight_modes import NAV_STATE_NAMES

    rows = [[p.name, f"{NAV_STATE_NAMES[p.nav_state]} ({p.nav_state})" if p.nav_state in
             NAV_STATE_NAMES else "none", "armed" if p.armed else "disarmed", format_value(p.start_s, "s"),
             format_value(p.end_s, "s"), format_value(p.end_s - p.start_s, "s", 1)] for p in an.flight.phases]
    table = html_table(rows, ["flight mode", "PX4 nav_state", "arming", "start", "end", "length"],
                   {3, 4, 5})
    if len(rows) > 30:
        return f"<details><summary>{len(rows)} phases</summary>{table}</details>"
    return table


def sort_messages(messages: list[LogMessage]) -> list[LogMessage]:
    """Errors and warnings first (most severe first), then the rest; by time within a level."""
    return sorted(messages, key=lambda m: (m.level if m.level <= 4 else 99, m.t_s))


def _messages(an: Analysis) -> str:
    msgs = sort_messages(an.flight.messages)
    if not msgs:
        return "<p>No logged messages.</p>"
    n_bad = sum(1 for m in msgs if m.level <= 4)
    rows = [[format_value(m.t_s, "s", 3), f'<span class="lvl-{m.level_name}">{m.level_name}</span>',
             escape(m.text)] for m in msgs]
    return (f'<p class="small">{len(msgs)} messages, {n_bad} warnings or worse (listed first).</p>'
            + html_table(rows, ["time", "level", "message"], {0}, raw=True))


def changed_parameters(an: Analysis) -> tuple[list[list[str]], str]:
    """Rows (name, value, default or first value) and what "changed" means for this log."""
    fd = an.flight
    if fd.default_parameters:
        rows = [[k, format_value(v, digits=4), format_value(fd.default_parameters[k], digits=4)]
                for k, v in sorted(fd.parameters.items())
                if k in fd.default_parameters and _differs(v, fd.default_parameters[k])]
        return rows, "differ from the firmware defaults logged in the file"
    rows = []
    for entry in fd.changed_parameters:
        try:
            t, name, value = entry
        except (TypeError, ValueError):
            continue
        rows.append([name, format_value(value, digits=4),
                     f"at {float(t):.2f} s (was {format_value(fd.parameters.get(name), digits=4)})"])
    return rows, "changed while logging (the log has no default values)"


def _differs(a: Any, b: Any) -> bool:
    try:
        return not math.isclose(float(a), float(b), rel_tol=1e-6, abs_tol=1e-9)
    except (TypeError, ValueError):
        return a != b


def _parameters(an: Analysis) -> str:
    rows, meaning = changed_parameters(an)
    out = f'<p class="small">{len(rows)} parameters {escape(meaning)}; {len(an.flight.parameters)} in the log.</p>'
    if rows:
        out += html_table(rows, ["parameter", "value", "default / change"], {1})
    if an.flight.parameters:
        all_rows = [[k, format_value(v, digits=4)] for k, v in sorted(an.flight.parameters.items())]
        out += "<details><summary>All parameters</summary>" + html_table(all_rows, ["parameter", "value"], {1}) + "</details>"
    return out


def render_html(an: Analysis, figures: list[tuple[str, str, bytes]],
                grasp_png: bytes | None = None) -> str:
    """The report page. ``figures``: (title, caption, PNG bytes) in order; ``grasp_png`` the
    grasp box's picture (:func:`flatuav.analysis.figures.figure_grasp`).

    Notes
    -----
    A Content-Security-Policy forbids every fetch but ``data:`` images.

    Sections follow what PX4 Flight Review shows first (header table, plots, logged messages,
    parameters), plus what Flight Review cannot: the plan comparison and the §5.2 verdicts.
    """
    notes = ""
    if an.notes:
        notes = ('<h2>Missing or skipped</h2><ul class="notes">'
                 + "".join(f"<li>{escape(n)}</li>" for n in an.notes) + "</ul>")
    figs = "".join(
        f"<figure>{img_tag(png, 'image/png', title)}<figcaption>{escape(caption)}</figcaption></figure>"
        for title, caption, png in figures)
    title = f"flatuav report — {an.flight.source}"
    body = f"""<p class="small">Frames: PX4 local NED (x north, y east, z down, m); attitude ZYX Euler from the
w-first quaternion (body FRD → NED). Times are seconds since boot.</p>
{_grasp_box(an, grasp_png)}
{_header(an)}
{notes}
<h2>Verdicts (paper §5.2 and the plan's limits)</h2>
{_verdicts(an)}
<h2>Tracking against the plan</h2>
{_tracking(an)}
<h2>Flight phases</h2>
{_phases(an)}
<h2>Figures</h2>
{figs}
<h2>Logged messages</h2>
{_messages(an)}
<h2>Parameters</h2>
{_parameters(an)}
<p class="small">Made by flatuav report; self-contained, no network access needed.</p>"""
    return page(title, body)


def page(title: str, body: str) -> str:
    """A whole self-contained page: ``title`` (text) as its title and heading, ``body`` (HTML)
    below, with the report's style and a Content-Security-Policy that forbids every fetch but
    ``data:`` images."""
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta http-equiv="Content-Security-Policy" content="{CSP}">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{escape(title)}</title><style>{CSS}</style></head>
<body>
<h1>{escape(title)}</h1>
{body}
</body></html>
"""
