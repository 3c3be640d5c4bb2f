"""What a Dask worker runs for one run: plan it when its limits vary, fly it on the backend behind a
wall-clock watchdog, and report its log with the same analysis as ``flatuav report`` (SUMMARY.json).
"""

from __future__ import annotations

import json
import socket
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flatuav.errors import InputError

from .backend import BACKENDS, RunOutcome, RunRequest

__all__ = ["EVENT_TOPIC", "RunResult", "metrics_from_summary", "plan_for_run", "report_inputs",
           "run_task", "stop_event_name"]

#: The Dask event topic each attempt's start is announced on (the campaign records it).
EVENT_TOPIC = "flatuav-campaign"


@dataclass
class RunResult:
    """One attempt's result, sent back to the campaign through Dask.

    Attributes
    ----------
    run, attempt, seed:
        As in the request.
    worker:
        The Dask worker's address (or this host's name outside Dask).
    outcome:
        The backend's :class:`~flatuav.campaign.backend.RunOutcome` (its files included).
    summary:
        SUMMARY.json of the run's log (:func:`flatuav.analysis.summary_json`), or None.
    metrics:
        The runs.parquet numbers taken from ``summary`` (:func:`metrics_from_summary`).
    analysis_error:
        Why the log could not be analysed ("" when it was).
    """

    run: int
    attempt: int
    seed: int
    worker: str
    outcome: RunOutcome
    summary: dict[str, Any] | None = None
    metrics: dict[str, Any] = field(default_factory=dict)
    analysis_error: str = ""
    plan_json: bytes | None = None


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        return socket.gethostname()


def _announce(request: RunRequest, worker: str) -> None:
    """Tell the campaign this attempt started here (a lost worker leaves a start with no end)."""
    try:
        from distributed import get_worker

        get_worker().log_event(EVENT_TOPIC, {"event": "started", "campaign": request.campaign,
                                             "run": request.run, "attempt": request.attempt,
                                             "worker": worker, "time": time.time()})
    except (ImportError, ValueError):
        pass


def plan_for_run(request: RunRequest) -> bytes:
    """PLAN.json of this run: the campaign's own plan, or the task planned anew with the run's
    plan limits and vehicle-file values (``task.toml`` in the inputs)."""
    if "plan.json" in request.inputs:
        return request.inputs["plan.json"]
    import dataclasses

    from flatuav.planning.plan_io import save_plan
    from flatuav.planning.planner import plan_task
    from flatuav.planning.spec import parse_task
    from flatuav.planning.vehicle import load_vehicle

    from .sampling import run_inputs

    values = run_inputs(request.params, request.seed)
    with tempfile.TemporaryDirectory(prefix="flatuav-plan-") as tmp:
        import tomllib

        doc = tomllib.loads(request.inputs["task.toml"].decode())
        doc.get("task", {}).pop("vehicle", None)  # shipped as vehicle.toml instead
        if values.limits:
            doc["limits"] = {**doc.get("limits", {}), **values.limits}
        spec = parse_task(doc, "task.toml")
        vehicle = None
        if "vehicle.toml" in request.inputs:
            (Path(tmp) / "vehicle.toml").write_bytes(request.inputs["vehicle.toml"])
            vehicle = load_vehicle(Path(tmp) / "vehicle.toml")
        if values.model:
            vehicle = dataclasses.replace(vehicle or load_vehicle(), **values.model)
        result = plan_task(spec, vehicle)
        path = save_plan(result.plan, Path(tmp) / "plan.json")
        return path.read_bytes()


#: How often the watchdog looks for the campaign's stop event, wall s.
STOP_POLL_S = 2.0


def stop_event_name(campaign: str, session: str) -> str:
    """The Dask ``Event`` a campaign session sets when it stops: its runs still flying on the
    workers stop too (cooperatively, through their cancel flag)."""
    return f"flatuav-stop-{campaign}-{session}"


def _stop_check(request: RunRequest):
    """A function telling whether the campaign has stopped (its Dask event is set), or None
    outside Dask or without an event name."""
    name = request.options.get("stop_event")
    if not name:
        return None
    try:
        from distributed import Event, get_worker

        worker = get_worker()  # the task's context: the watchdog's thread has none
    except (ImportError, ValueError):
        return None

    def stopped() -> bool:
        try:
            return Event(name, client=worker.client).is_set()
        except Exception:  # noqa: BLE001 - the scheduler is gone: the campaign is gone
            return True

    return stopped


def _watchdog(request: RunRequest, done: threading.Event, stopped=None) -> threading.Thread:
    """Set the run's cancel flag when the wall-clock limit passes or ``stopped()`` says the
    campaign has stopped (polled every :data:`STOP_POLL_S`)."""
    def watch() -> None:
        deadline = time.monotonic() + request.wall_timeout_s
        while True:
            left = deadline - time.monotonic()
            if done.wait(max(0.0, min(left, STOP_POLL_S if stopped else left))):
                return
            if time.monotonic() >= deadline:
                request.cancel.set(f"wall-clock watchdog: the run took longer than "
                                   f"{request.wall_timeout_s:g} s")
                return
            if stopped is not None and stopped():
                request.cancel.set("the campaign was stopped")
                return

    thread = threading.Thread(target=watch, name=f"watchdog-run-{request.run}", daemon=True)
    thread.start()
    return thread


def run_task(request: RunRequest) -> RunResult:
    """Fly one attempt of one run and analyse it (the function the campaign submits to Dask).

    Never raises for what happens to the run: a bad input is an ``error`` outcome (not retried),
    a stopped run an ``error`` (retried). A bug in a backend raises, and the campaign records it
    as an ``error`` with the exception's words.
    """
    worker = _worker_name()
    _announce(request, worker)
    started = time.perf_counter()
    planned: bytes | None = None
    try:
        planned = plan_for_run(request)
    except InputError as exc:  # the sampled limits leave no feasible plan: a result, not retried
        outcome = RunOutcome("failed", message=f"planning failed: {exc}",
                             wall_s=time.perf_counter() - started)
        return RunResult(request.run, request.attempt, request.seed, worker, outcome)
    request.inputs = {**request.inputs, "plan.json": planned}
    done = threading.Event()
    _watchdog(request, done, _stop_check(request))
    try:
        outcome = BACKENDS[request.backend].fly_function()(request)
    finally:
        done.set()
    outcome.wall_s = time.perf_counter() - started
    result = RunResult(request.run, request.attempt, request.seed, worker, outcome,
                       plan_json=planned if "task.toml" in request.inputs else None)
    if outcome.log is not None and outcome.status != "error":
        try:
            result.summary = analyse_log(outcome.files[outcome.log], outcome.log, planned,
                                         **report_inputs(outcome.report_options, outcome.files))
            result.metrics = metrics_from_summary(result.summary, outcome.status)
        except InputError as exc:
            result.analysis_error = str(exc)
    return result


def report_inputs(options: dict[str, Any], files: dict[str, bytes]) -> dict[str, Any]:
    """The keyword arguments of :func:`analyse_log` and :func:`run_pages` for a run's
    :attr:`~flatuav.campaign.backend.RunOutcome.report_options`, its truth log as ``(name, bytes)``
    from ``files``."""
    out = {k: v for k, v in options.items() if k != "truth"}
    if options.get("truth") is not None:
        out["truth"] = (options["truth"], files[options["truth"]])
    return out


def _write_logs(folder: Path, log: bytes, name: str, plan_json: bytes,
                truth: tuple[str, bytes] | None) -> tuple[Path, Path | None]:
    log_path = folder / name
    log_path.write_bytes(log)
    (folder / "plan.json").write_bytes(plan_json)
    truth_path = None
    if truth is not None:
        truth_path = folder / truth[0]
        truth_path.write_bytes(truth[1])
    return log_path, truth_path


def analyse_log(log: bytes, name: str, plan_json: bytes, truth: tuple[str, bytes] | None = None,
                offset_s: float | None = None, align: str | None = None) -> dict[str, Any]:
    """SUMMARY.json of a log given as bytes, against PLAN.json bytes (``flatuav report``'s code).

    ``truth`` (name, bytes): another log of the same flight with the plant's ground truth, as
    ``flatuav report --truth`` (the grasp is judged on it); ``offset_s`` and ``align`` as
    ``--offset`` (log time of the plan's t = 0, s) and ``--align``."""
    from flatuav.analysis.analyse import analyse, summary_json
    from flatuav.analysis.report import load_flight
    from flatuav.planning.plan_io import load_plan

    with tempfile.TemporaryDirectory(prefix="flatuav-analyse-") as tmp:
        log_path, truth_path = _write_logs(Path(tmp), log, name, plan_json, truth)
        an = analyse(load_flight(log_path, truth_path), load_plan(Path(tmp) / "plan.json"),
                     offset_s, "plan.json", align)
        return json.loads(json.dumps(summary_json(an)))


def metrics_from_summary(summary: dict[str, Any], status: str) -> dict[str, Any]:
    """The runs.parquet numbers of one run from its SUMMARY.json (m; None where not computed).

    ``grasp`` is the report's own verdict (``grasp.verdict == "PASS"``); a flight that did not
    finish (``failed``) is a miss whatever it passed on the way.
    """
    grasp = summary.get("grasp") or {}
    tracking = summary.get("tracking") or {}
    lowest = summary.get("lowest_height") or {}

    def distance(key: str) -> float | None:
        value = grasp.get(key)
        return value.get("distance_m") if isinstance(value, dict) else None

    rms = tracking.get("time_aligned_rms_m") if tracking.get("alignment") != "geometry" else \
        tracking.get("cross_track_rms_m")
    verdict = grasp.get("verdict")
    return {
        "tracking_rms_m": rms,
        "closest_approach_m": distance("centre_closest"),
        "tip_closest_approach_m": distance("gripper_closest"),
        "grip_time_distance_m": grasp.get("gripper_at_grip_time_m"),
        "lowest_height_m": lowest.get("height_m"),
        "grasp": bool(verdict == "PASS" and status == "ok"),
        "grasp_verdict": verdict or "n/a",
    }


def run_pages(log: bytes, name: str, plan_json: bytes, truth: tuple[str, bytes] | None = None,
              offset_s: float | None = None, align: str | None = None) -> dict[str, bytes]:
    """A run's own report page and Rerun recording, from its log and PLAN.json as bytes:
    ``{"report.html": ..., "flight.rrd": ...}`` (``flatuav report`` and ``flatuav replay``'s code;
    ``truth``, ``offset_s``, ``align`` as in :func:`analyse_log`)."""
    from flatuav.analysis.report import make_report
    from flatuav.logs import open_log
    from flatuav.logs.replay import replay
    from flatuav.planning.plan_io import load_plan

    with tempfile.TemporaryDirectory(prefix="flatuav-pages-") as tmp:
        folder = Path(tmp)
        log_path, truth_path = _write_logs(folder, log, name, plan_json, truth)
        make_report(log_path, folder / "report.html", folder / "plan.json", offset_s=offset_s,
                    align=align, truth_path=truth_path)
        replay(open_log(log_path), save=folder / "flight.rrd", plan=load_plan(folder / "plan.json"))
        return {n: (folder / n).read_bytes() for n in ("report.html", "flight.rrd")}
