"""Running a campaign: sample every run, send each to Dask with its inputs, retry what the
infrastructure broke (at most twice), commit each run once, resume, and decide the exit code.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from flatuav.errors import FlatuavError, InputError, VehicleError

from .backend import BACKENDS, RunOutcome, RunRequest
from .report import MAX_PAGES
from .sampling import run_inputs, sample_run
from .store import CampaignStore, fingerprint, flown_attempts
from .worker import EVENT_TOPIC, RunResult, stop_event_name

if TYPE_CHECKING:
    from rich.console import Console

    from .spec import CampaignSpec

__all__ = ["CampaignInputs", "CampaignOptions", "MAX_ATTEMPTS", "SuccessTooLow", "prepare_inputs",
           "run_campaign"]

#: A run is flown at most this often: the first attempt and two retries, for infrastructure only.
MAX_ATTEMPTS = 3
WORST = 5
#: Every status line on stderr says whose it is (a pipe or CI log mixes several commands).
PREFIX = "flatuav campaign: "


class SuccessTooLow(FlatuavError):
    """``--require-success P``: the success rate's lower 95 % bound is under P (exit 5)."""

    exit_code = 5


@dataclass
class CampaignOptions:
    """The command line's choices: output folder, where to run, the success required."""

    out_dir: Path
    workers: int = 0
    scheduler: str | None = None
    require_success: float | None = None


@dataclass
class CampaignInputs:
    """What every run gets (as bytes) and what the report needs (the nominal plan)."""

    files: dict[str, bytes]
    plan_json: bytes
    plan_duration_s: float
    sources: dict[str, Path | None] = field(default_factory=dict)


def input_sources(spec: CampaignSpec) -> dict[str, Path | None]:
    """The files that define the runs (the fingerprint hashes them): task, vehicle, gains."""
    vehicle = spec.vehicle
    if vehicle is None and spec.task_kind == "toml":
        from flatuav.planning.spec import load_task

        vehicle = load_task(spec.task).vehicle_path
    return {"task": spec.task, "vehicle": vehicle, "gains": spec.gains}


def prepare_inputs(spec: CampaignSpec) -> CampaignInputs:
    """Read the task, vehicle and gains files and plan the nominal task (a bad task is refused
    here, before anything starts)."""
    from flatuav.planning.plan_io import load_plan, save_plan

    files: dict[str, bytes] = {}
    vehicle_path = spec.vehicle
    if spec.task_kind == "toml":
        import tempfile

        from flatuav.planning.planner import plan_task
        from flatuav.planning.spec import load_task
        from flatuav.planning.vehicle import load_vehicle

        task = load_task(spec.task)
        vehicle_path = vehicle_path or task.vehicle_path
        result = plan_task(task, load_vehicle(vehicle_path) if vehicle_path else None)
        with tempfile.TemporaryDirectory() as tmp:
            plan_json = save_plan(result.plan, Path(tmp) / "plan.json").read_bytes()
        duration = result.plan.duration_s
    else:
        plan_json = spec.task.read_bytes()
        duration = load_plan(spec.task).duration_s
    if spec.plans_per_run:
        files["task.toml"] = spec.task.read_bytes()
    else:
        files["plan.json"] = plan_json
    if vehicle_path is not None:
        files["vehicle.toml"] = Path(vehicle_path).read_bytes()
    if spec.gains is not None:
        files["gains.toml"] = spec.gains.read_bytes()
    return CampaignInputs(files, plan_json, float(duration), input_sources(spec))


def timeouts(spec: CampaignSpec, plan_duration_s: float) -> tuple[float, float]:
    """(simulated timeout, wall-clock watchdog) of each run, s: the spec's, or 3 x (the plan + 17 s
    for the take-off + the hover + the hold) + 60 s, and 4 x that + 120 s on the wall clock."""
    sim = spec.timeout_s or 3.0 * (plan_duration_s + 17.0 + spec.hover_s + spec.hold_s) + 60.0
    wall = spec.wall_timeout_s or 4.0 * sim + 120.0
    return sim, wall


def build_request(spec: CampaignSpec, inputs: CampaignInputs, campaign_id: str, run: int,
                  attempt: int, stop_event: str = "") -> RunRequest:
    """The request of one attempt of one run (parameters from (seed, run) alone); ``stop_event``
    names the Dask event whose setting stops it (:func:`flatuav.campaign.worker.stop_event_name`)."""
    seed, values = sample_run(spec, run)
    sorted_values = run_inputs(values, seed)
    sim, wall = timeouts(spec, inputs.plan_duration_s)
    return RunRequest(campaign=campaign_id, run=run, attempt=attempt, seed=seed,
                      backend=spec.backend, inputs=dict(inputs.files), params=values,
                      conditions=sorted_values.conditions,
                      options={"controller": spec.controller, "hold_s": spec.hold_s,
                               "hover_s": spec.hover_s, "stop_event": stop_event,
                               "drag_feedforward": spec.drag_feedforward},
                      px4_params=dict(sorted_values.px4),
                      px4_build=None if spec.px4 is None else str(spec.px4),
                      sim_timeout_s=sim, wall_timeout_s=wall)


@dataclass
class _Tally:
    """Counts for the progress line."""

    total: int
    done: int = 0
    hits: int = 0
    judged: int = 0
    errors: int = 0

    def add(self, record: dict[str, Any]) -> None:
        self.done += 1
        if record["status"] == "error":
            self.errors += 1
            return
        self.judged += 1
        self.hits += bool((record.get("metrics") or {}).get("grasp"))

    def text(self) -> str:
        rate = f"success {100 * self.hits / self.judged:.1f} % ({self.hits}/{self.judged})" \
            if self.judged else "success -"
        return rate + (f", {self.errors} error{'s' if self.errors != 1 else ''}" if self.errors else "")


def _record(spec: CampaignSpec, result: RunResult | None, run: int, seed: int,
            params: dict[str, Any], attempts: list[dict[str, Any]], session: str) -> dict[str, Any]:
    outcome = result.outcome if result is not None else RunOutcome("error")
    last = attempts[-1] if attempts else {}
    return {
        "format": "flatuav-campaign-run", "version": 1, "run": run, "seed": seed,
        "backend": spec.backend, "status": outcome.status,
        "message": outcome.message or last.get("message", ""),
        "worker": result.worker if result is not None else last.get("worker", ""),
        "params": params, "sim_s": outcome.sim_s, "wall_s": outcome.wall_s,
        "metrics": result.metrics if result is not None else {},
        "analysis_error": result.analysis_error if result is not None else "",
        "attempts": attempts, "session": session,
        "log": outcome.log, "report_options": outcome.report_options,
        "frames": "PX4 local NED about the plan's home, m; body FRD",
    }


def _failure_line(record: dict[str, Any], tolerance_m: float | None) -> str | None:
    """One console line for a run that is not a success (None for a success)."""
    metrics = record.get("metrics") or {}
    if record["status"] == "ok" and metrics.get("grasp"):
        return None
    head = f"{PREFIX}run {record['run']} (seed {record['seed']})"
    params = ", ".join(f"{k}={_value(v)}" for k, v in list(record["params"].items())[:4])
    tip = metrics.get("tip_closest_approach_m")
    if record["status"] == "ok":
        what = "MISS"
        if tip is not None:
            tol = f" > tolerance {tolerance_m:.3f} m" if tolerance_m is not None else ""
            what += f": gripper tip {tip:.3f} m from the object{tol}"
        elif metrics.get("grasp_verdict") == "n/a":
            what += f": no grasp verdict ({record.get('analysis_error') or 'see its SUMMARY.json'})"
    else:
        what = f"{record['status'].upper()} after {flown_attempts(record)} attempt(s): " \
               f"{record['message'] or 'no message'}"
    return f"{head}: {what}" + (f" [{params}]" if params else "")


def _value(value: Any) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)


class _Campaign:
    """One execution: the futures in flight, their attempts, the commits."""

    def __init__(self, spec: CampaignSpec, inputs: CampaignInputs, store: CampaignStore,
                 campaign_id: str, console: Console, tolerance_m: float | None) -> None:
        self.spec, self.inputs, self.store = spec, inputs, store
        self.campaign_id = campaign_id
        self.console = console
        self.tolerance_m = tolerance_m
        self.entry = BACKENDS[spec.backend]
        self.attempts: dict[int, list[dict[str, Any]]] = store.earlier_attempts()
        self.inflight: dict[Any, tuple[int, int]] = {}
        self.started_on: dict[tuple[int, int], str] = {}  # (run, attempt) -> worker
        self.committed = 0
        self.submissions = 0

    def on_event(self, event: Any) -> None:
        """A worker announced an attempt's start (Dask event; runs on the client's thread)."""
        _, msg = event if isinstance(event, tuple) else (None, event)
        if isinstance(msg, dict) and msg.get("campaign") == self.campaign_id:
            self.started_on[(msg.get("run"), msg.get("attempt"))] = str(msg.get("worker"))
            self.store.record_attempt({k: msg.get(k) for k in ("event", "run", "attempt",
                                                               "worker", "time")})

    def submit(self, client: Any, run: int, attempt: int, completed: Any) -> None:
        from .worker import run_task

        request = build_request(self.spec, self.inputs, self.campaign_id, run, attempt,
                                stop_event_name(self.campaign_id, self.store.session))
        self.submissions += 1
        future = client.submit(run_task, request, key=f"flatuav-run-{self.campaign_id}-{run}-"
                               f"{attempt}-{self.store.session}-{self.submissions}", pure=False,
                               retries=0,
                               resources=self.entry.resources or None)
        self.inflight[future] = (run, attempt)
        completed.add(future)

    def finish(self, future: Any) -> tuple[int, int, RunResult | None, dict[str, Any]]:
        """The result of one finished future and its attempt's record."""
        run, attempt = self.inflight.pop(future)
        result: RunResult | None = None
        if future.status == "finished":
            result = future.result()
            entry = {"attempt": attempt, "worker": result.worker, "status": result.outcome.status,
                     "retryable": result.outcome.retryable, "message": result.outcome.message,
                     "wall_s": result.outcome.wall_s}
        else:
            exc = future.exception() if future.status == "error" else None
            name = type(exc).__name__ if exc is not None else "cancelled"
            lost = name in ("KilledWorker", "CommClosedError", "cancelled", "FutureCancelledError")
            started = (run, attempt) in self.started_on
            text = (f"the worker running it was lost ({name})" if lost and started
                    else f"not started: the worker it waited on was lost ({name})" if lost
                    else f"the run raised {name}: {exc}")
            entry = {"attempt": attempt, "worker": self.started_on.get((run, attempt), ""),
                     "status": "error" if started or not lost else "not started",
                     "retryable": lost, "message": text, "wall_s": None}
        future.release()
        entry["session"] = self.store.session
        self.attempts.setdefault(run, []).append(entry)
        self.store.record_attempt({"event": entry["status"], "run": run, "attempt": attempt,
                                   "worker": entry["worker"], "message": entry["message"],
                                   "time": time.time()})
        return run, attempt, result, entry

    def commit(self, run: int, result: RunResult | None) -> dict[str, Any]:
        seed, values = sample_run(self.spec, run)
        record = _record(self.spec, result, run, seed, values, self.attempts.get(run, []),
                         self.store.session)
        files: dict[str, bytes] = {}
        if result is not None:
            files.update(result.outcome.files)
            if result.summary is not None:
                import json

                files["SUMMARY.json"] = json.dumps(result.summary, indent=1).encode()
            if result.plan_json is not None:
                files["plan.json"] = result.plan_json
        if self.store.commit(run, record, files):
            self.committed += 1
        return record


def _progress(console: Console):
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from flatuav.console import progress_bar

    return progress_bar(TextColumn("[bold]campaign"), BarColumn(), MofNCompleteColumn(),
                        TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
                        TextColumn("{task.description}"), console=console, transient=False)


def execute(client: Any, campaign: _Campaign, pending: list[int], slots: int,
            tally: _Tally) -> None:
    """Fly ``pending`` on ``client``: a window of runs in flight, retries, commits, progress."""
    from distributed import as_completed

    queue = deque(pending)
    completed = as_completed(loop=client.loop)
    # one run per worker slot (a lost worker loses only the run it flew), and for short runs one
    # more waiting on each slot, so that no worker waits for the campaign between runs
    window = max(1, slots) * (2 if campaign.entry.prefetch else 1)
    console = campaign.console
    next_note = 0.1
    client.subscribe_topic(EVENT_TOPIC, campaign.on_event)
    try:
        with _progress(console) as progress:
            task = progress.add_task(tally.text(), total=tally.total, completed=tally.done)
            while queue and len(campaign.inflight) < window:
                campaign.submit(client, queue.popleft(), 1, completed)
            for future in completed:
                run, attempt, result, entry = campaign.finish(future)
                if entry["status"] == "not started":  # parked on a worker that died: no attempt
                    campaign.submit(client, run, attempt, completed)
                    continue
                if entry["status"] == "error" and entry["retryable"] and attempt < MAX_ATTEMPTS:
                    progress.console.print(f"{PREFIX}run {run}: attempt {attempt} ended in an "
                                           f"infrastructure error ({entry['message']}); flying it "
                                           "again", markup=False, highlight=False)
                    campaign.submit(client, run, attempt + 1, completed)
                    continue
                while queue and len(campaign.inflight) < window:  # the worker flies the next
                    campaign.submit(client, queue.popleft(), 1, completed)  # while we commit
                record = campaign.commit(run, result)
                tally.add(record)
                line = _failure_line(record, campaign.tolerance_m)
                if line:
                    progress.console.print(line, markup=False, highlight=False)
                progress.update(task, advance=1, description=tally.text())
                if not console.is_terminal and tally.done / tally.total >= next_note:
                    console.print(f"{PREFIX}{tally.done}/{tally.total} runs, {tally.text()}",
                                  markup=False, highlight=False)
                    while tally.done / tally.total >= next_note:
                        next_note += 0.1
                while queue and len(campaign.inflight) < window:
                    campaign.submit(client, queue.popleft(), 1, completed)
    finally:
        remaining = list(campaign.inflight)
        completed.clear()
        if remaining:  # runs still flying stop too, on any cluster (their watchdog sees it)
            from distributed import Event

            try:
                Event(stop_event_name(campaign.campaign_id, campaign.store.session),
                      client=client).set()
                client.cancel(remaining)
            except Exception:  # noqa: BLE001 - the cluster may already be gone
                pass
        try:
            client.unsubscribe_topic(EVENT_TOPIC)
        except Exception:  # noqa: BLE001
            pass


def _check_resources(client: Any, spec: CampaignSpec, scheduler: str) -> None:
    from flatuav.cluster import worker_resources

    needed = BACKENDS[spec.backend].resources
    if not needed:
        return
    offers = worker_resources(client)
    if not any(all(res.get(k, 0) >= v for k, v in needed.items()) for res in offers.values()):
        text = " ".join(f"{k}={v:g}" for k, v in needed.items())
        raise InputError(f"--scheduler {scheduler}: no worker offers the resources a "
                         f"{spec.backend} run needs ({text}); start workers with "
                         f"'dask worker ADDRESS --nthreads 1 --resources \"{text}\"'")


def make_pages(client: Any, store: CampaignStore, records: list[dict[str, Any]],
               plan_json: bytes) -> list[int]:
    """Each selected run's own report.html and flight.rrd (made on the workers, written into its
    folder); returns the selected runs."""
    from flatuav.cluster import submit_with_bytes
    from flatuav.outputs import atomic_output

    from .worker import report_inputs, run_pages

    def tip(rec: dict[str, Any]) -> float:
        value = (rec.get("metrics") or {}).get("tip_closest_approach_m")
        return value if value is not None else math.inf

    judged = [r for r in records if r["status"] != "error" and r.get("log")]
    misses = [r for r in judged if not (r.get("metrics") or {}).get("grasp")]
    failed = [r for r in misses if r["status"] == "failed"]
    chosen = {r["run"]: r for r in failed}
    for r in sorted(misses, key=tip, reverse=True):
        if len(chosen) >= MAX_PAGES:
            break
        chosen.setdefault(r["run"], r)
    for r in sorted(judged, key=tip, reverse=True)[:WORST]:
        chosen.setdefault(r["run"], r)
    todo = [r for r in chosen.values()
            if not (store.run_dir(r["run"]) / "report.html").is_file()]
    futures = {}
    for r in todo:
        folder = store.run_dir(r["run"])
        plan = (folder / "plan.json").read_bytes() if (folder / "plan.json").is_file() else plan_json
        options = r.get("report_options") or {}
        truth = {}  # its truth log (PX4's runs: the bridge's MCAP) goes scattered as well
        if options.get("truth"):
            truth = dict(zip([options["truth"]], client.scatter(
                [(folder / options["truth"]).read_bytes()], hash=False), strict=True))
        futures[submit_with_bytes(client, run_pages, (folder / r["log"]).read_bytes(), r["log"], plan,
                                  pure=False, key=f"flatuav-pages-{r['run']}-{store.session}",
                                  **report_inputs(options, truth))] = r
    from distributed import as_completed

    for future in as_completed(list(futures), loop=client.loop):
        r = futures[future]
        if future.status != "finished":
            continue  # the campaign report says the page is missing
        folder = store.run_dir(r["run"])
        for name, data in future.result().items():
            with atomic_output(folder / name, what="-o") as tmp:
                tmp.write_bytes(data)
        future.release()
    return sorted(chosen)


def run_campaign(spec: CampaignSpec, options: CampaignOptions, console: Console) -> int:
    """Run (or resume) a campaign into ``options.out_dir``; returns the exit code.

    Returns
    -------
    int
        0 every run ended ``ok`` or ``failed``; 3 some are left in ``error`` after their retries
        (raised as :class:`~flatuav.errors.VehicleError` so the CLI prints one line);
        :class:`SuccessTooLow` (exit 5) for ``--require-success``.
    """
    import hashlib
    import json

    from flatuav.cluster import dask_client
    from flatuav.outputs import keep_output, printable

    from .report import write_report

    store = CampaignStore(options.out_dir)
    print_ = fingerprint(spec, input_sources(spec))
    store.check(print_, spec.runs)  # another campaign in DIR is refused before any planning
    inputs = prepare_inputs(spec)
    campaign_id = hashlib.sha256(json.dumps(print_, sort_keys=True).encode()).hexdigest()[:12]
    state = store.open(print_, spec.runs)
    if not (store.root / "plan.json").is_file():
        from flatuav.outputs import atomic_output

        with atomic_output(store.root / "plan.json", what="-o") as tmp:
            tmp.write_bytes(inputs.plan_json)
    from flatuav.planning.plan_io import load_plan

    tolerance = load_plan(store.root / "plan.json").task.grip_tolerance_m
    done = store.committed()
    pending = [i for i in range(spec.runs) if i not in done]
    tally = _Tally(spec.runs)
    for record in store.records():
        if record["run"] < spec.runs and record["status"] != "error":
            tally.add(record)
    if state == "resume":
        console.print(f"{PREFIX}resuming {printable(store.root)}: {len(done)} of {spec.runs} "
                      f"runs already committed (kept), {len(pending)} to fly", markup=False)
    campaign = _Campaign(spec, inputs, store, campaign_id, console, tolerance)
    entry = BACKENDS[spec.backend]
    with dask_client(options.scheduler, options.workers, entry.resources) as (client, info):
        console.print(f"{PREFIX}{spec.runs} runs of {printable(spec.task.name)} on {spec.backend}; "
                      f"{info.describe()}", markup=False)
        if options.scheduler is not None:
            _check_resources(client, spec, options.scheduler)
        try:
            if pending:
                execute(client, campaign, pending, info.threads, tally)
        finally:
            n = len(store.committed())
            keep_output(store.root, f"{n} of {spec.runs} runs committed; the same command resumes")
        records = [r for r in store.records() if r["run"] < spec.runs]
        store.write_table(records, spec.varied)
        pages = make_pages(client, store, records, inputs.plan_json)
    report = write_report(store, spec, records, pages, tolerance, info)
    console.print(f"{PREFIX}wrote {printable(report.path)}, {printable(store.root / 'runs.parquet')}: "
                  f"{report.rate.text()}", markup=False)
    errors = sum(r["status"] == "error" for r in records)
    if errors:
        raise VehicleError(f"{errors} of {len(records)} runs ended in error after their retries "
                           f"(see {printable(report.path)}); the same command flies them again")
    if options.require_success is not None and not report.rate.low >= options.require_success:
        raise SuccessTooLow(f"--require-success {options.require_success:g}: the success rate's "
                            f"lower 95 % bound is {report.rate.low:.3f} ({report.rate.text()})")
    return 0
