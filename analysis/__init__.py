"""analysis: post-flight metrics, the paper's Figures 16–19 and self-contained reports.

Public API:

- :func:`analysis.report.make_report` (log, out_html, plan_path=None, offset_s=None,
  json_path=None, pdf_path=None, figures_dir=None) -> (Analysis, ReportFiles);
  :func:`analysis.report.load_flight` (path -> FlightData, through ``logs.open_log``).
- :func:`analysis.analyse.analyse` (FlightData, Plan|None, offset_s) -> Analysis;
  :func:`analysis.analyse.summary_json`.
- metrics on plain frames/arrays: :mod:`analysis.metrics_tracking`,
  :mod:`analysis.metrics_attitude`, :mod:`analysis.metrics_velocity`, :mod:`analysis.phases`,
  :mod:`analysis.attitude`; figures: :mod:`analysis.figures`; Chromium: :mod:`analysis.browser`.

Frames: PX4 local NED (m, m/s), quaternions w-first body FRD → NED, time in s since boot.
"""
