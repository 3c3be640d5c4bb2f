"""analysis: post-flight metrics, the paper's Figures 16–19 and self-contained reports.

Public API:

- :func:`flatuav.analysis.report.make_report` (log, out_html, plan_path=None, offset_s=None,
  json_path=None, pdf_path=None, figures_dir=None, align=None) -> (Analysis, ReportFiles);
  :func:`flatuav.analysis.report.load_flight` (path -> FlightData, through ``logs.open_log``).
- :func:`flatuav.analysis.analyse.analyse` (FlightData, Plan|None, offset_s, plan_name, align)
  -> Analysis;
  :func:`flatuav.analysis.analyse.summary_json`.
- alignment and manoeuvre detection (time for Offboard, geometry for Mission flights):
  :mod:`flatuav.analysis.manoeuvre`; the grasp's outcome and the lowest height:
  :mod:`flatuav.analysis.metrics_grasp`; what is read from a plan: :mod:`flatuav.analysis.plan_facts`.
- metrics on plain frames/arrays: :mod:`flatuav.analysis.metrics_tracking`,
  :mod:`flatuav.analysis.metrics_attitude`, :mod:`flatuav.analysis.metrics_velocity`, :mod:`flatuav.analysis.phases`,
  :mod:`flatuav.analysis.attitude`; figures: :mod:`flatuav.analysis.figures`; Chromium: :mod:`flatuav.analysis.browser`.

Frames: PX4 local NED (m, m/s), quaternions w-first body FRD → NED, time in s since boot.
"""
