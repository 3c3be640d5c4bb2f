"""SIGINT/SIGTERM at a seeded moment while every subcommand runs, and two instances at once.

Each run is ``python -m flatuav ...`` started with :class:`subprocess.Popen` (a Popen child gets
signals; a bash background job ignores SIGINT). The signal is sent at a seeded fraction (0.1-0.6)
of the command's own duration, counted from when the command installed its handlers (SIGTERM
appears in ``SigCgt`` of ``/proc/PID/status``) or, where its work starts later, from its first file.
The duration is the profile's ``expected_s`` (how long it works, at least) until a run measures it:
a run that ends before its moment (checked as a complete run: exit 0, every output written) gives
the command's measured duration, and the case runs again at the same fraction of that, up to
:data:`RUNS_PER_CASE` runs. Every case must end up signalled while it runs, and
:func:`test_every_case_was_signalled_while_running` reports how many were and after how many runs.
Asserted of the signalled run: exit 130 / 143, exactly one stderr line ``error: interrupted by
SIG...`` naming what was kept, no traceback, inputs byte-identical, no ``.partial`` file and no
output that the line does not name; a kept flight log reads back with ``flatuav info``.

Two instances: two ``sim`` on the same UDP ports (and, in the sweep, two ``hil`` on the same TCP
port): the second is refused with the port named, the first keeps running; two ``convert`` to the
same output: the output is one complete MCAP, no temporary file left.

``FLATUAV_FAULT_SWEEP=1``: both signals at three moments per subcommand (CI: one signal, chosen by
the seed, at one moment).
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

import faultkit  # noqa: E402

pytestmark = pytest.mark.realtime  # on the wall clock: see tests/conftest.py

REPO = Path(__file__).resolve().parents[2]
#: seconds a command may take to end after the signal (generous: 2 cores shared with other work)
END_WITHIN_S = 20.0
#: the moment is this fraction of the command's duration (seeded, uniform)
MOMENT_FRACTION = (0.1, 0.6)
#: runs of one case at most: each run that ends before its moment measures the duration again (the
#: machine's load changes between runs; a second run more than 40 % faster than the first is rare)
RUNS_PER_CASE = 3


@dataclass
class SignalProfile:
    """A real run of one subcommand that lasts long enough to be interrupted."""

    command: str
    argv: list  # tokens as in faultkit: In / Out / Port / Pty / str
    #: seconds it works at least, before a run has measured it: the moment is a fraction of this
    #: until a run ends first. sim runs until stopped, and hil, upload and servo wait for a partner
    #: that never comes until their own timeouts (60, 60 and 30 s), so theirs is the part of that
    #: wait the test uses.
    expected_s: float
    #: outputs that may be kept (a streamed log): they must be named and read back
    streamed: tuple[str, ...] = ()
    #: the work has started when a file appears in the case folder (a log, a temp file, the output
    #: folder): the moment is then counted from there, not from the handlers
    file_marks_start: bool = False


SIGNAL_PROFILES = [
    SignalProfile("plan", ["plan", faultkit.In("spec", "spec.toml"), "-o", faultkit.Out("PLAN.json"),
                           "--csv", faultkit.Out("plan.csv")], 5.0),
    SignalProfile("paper-sim", ["paper-sim", "--out", faultkit.Out("papersim", folder=True)], 6.0,
                  file_marks_start=True),
    SignalProfile("sim", ["sim", "--no-gcs", "--api-port", faultkit.Port("udp"),
                          "--api-remote", faultkit.Port("udp", remote=True), "-o", faultkit.Out("sim.mcap")],
                  2.5, streamed=("sim.mcap",), file_marks_start=True),
    SignalProfile("hil", ["hil", "--port", faultkit.Port("tcp"), "--connect-timeout", "60",
                          "-o", faultkit.Out("hil.mcap")], 2.0, streamed=("hil.mcap",),
                  file_marks_start=True),
    SignalProfile("export", ["export", faultkit.In("plan", "PLAN.json"), "--mission", faultkit.Out("mission.plan"),
                             "--servo", faultkit.Out("servo.csv"), "--offboard", faultkit.Out("offboard.csv"),
                             "--waypoints", faultkit.Out("waypoints.txt"),
                             "--mission-json", faultkit.Out("MISSION.json")], 1.0),
    SignalProfile("upload", ["upload", faultkit.In("plan", "PLAN.json"), "--connect", faultkit.Port("udp"),
                             "--timeout", "60"], 3.0),
    SignalProfile("servo", ["servo", faultkit.In("plan", "PLAN.json"), "--port", faultkit.Pty(),
                            "--boot-wait", "30"], 2.0),
    SignalProfile("convert", ["convert", faultkit.In("big_ulog", "big.ulg"), "-o", faultkit.Out("big.mcap")],
                  1.5, file_marks_start=True),
    SignalProfile("info", ["info", faultkit.In("big_ulog", "big.ulg")], 1.5),
    SignalProfile("replay", ["replay", faultkit.In("ulog", "log.ulg"), "--save", faultkit.Out("replay.rrd")],
                  3.0),
    SignalProfile("report", ["report", faultkit.In("ulog", "log.ulg"), "-o", faultkit.Out("REPORT.html"),
                             "--json", faultkit.Out("SUMMARY.json")], 4.0),
    SignalProfile("campaign", ["campaign", faultkit.In("campaign", "campaign.toml"), "-o",
                               faultkit.Out("campaign", folder=True), "--workers", "1"], 6.0,
                  file_marks_start=True),
    SignalProfile("demo", ["demo", "--out", faultkit.Out("demo", folder=True), "--speed", "4"], 6.0,
                  file_marks_start=True),
]


@dataclass
class SignalCase:
    id: str
    profile: SignalProfile
    signum: int
    #: the moment, as a fraction of the command's duration
    fraction: float


def signal_cases() -> list[SignalCase]:
    rng = random.Random(faultkit.SEED)
    cases = []
    for p in SIGNAL_PROFILES:
        signums = (signal.SIGINT, signal.SIGTERM) if faultkit.SWEEP else (rng.choice([signal.SIGINT, signal.SIGTERM]),)
        for signum in signums:
            for _k in range(3 if faultkit.SWEEP else 1):
                fraction = rng.uniform(*MOMENT_FRACTION)
                cases.append(SignalCase(f"{p.command}:{signum.name}:at{fraction:.2f}", p, signum, fraction))
    return cases


CASES = signal_cases()


@dataclass
class Run:
    """What a subprocess run showed."""

    argv: list[str]
    folder: Path
    before: dict[str, str]
    outputs: list[Path]
    code: int | None = None
    out: str = ""
    err: str = ""
    signalled: bool = False
    handlers_after_s: float | None = None
    work_started: bool | None = None
    #: seconds after the start (handlers, or first file) at which the signal was due
    moment_s: float | None = None
    #: seconds from the start to the end of a run that ended before its moment (its duration)
    duration_s: float | None = None
    ended_after_signal_s: float | None = None
    held: list = field(default_factory=list)


def start(argv_tokens: list, goods: dict[str, Path], folder: Path) -> tuple[Run, subprocess.Popen]:
    case = faultkit.Case(id="signal", command=str(argv_tokens[0]), family="interrupt", argv=argv_tokens)
    prep = faultkit.prepare(case, goods, folder)
    run = Run(argv=prep.argv, folder=folder, before=prep.before, outputs=prep.outputs, held=prep.keep_open)
    env = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONFAULTHANDLER="1")  # SIGABRT dumps every thread
    proc = subprocess.Popen([sys.executable, "-m", "flatuav", *prep.argv], cwd=folder, env=env,
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    return run, proc


def wait_for_handlers(proc: subprocess.Popen, limit_s: float = 40.0) -> float | None:
    """Seconds until the CLI caught SIGTERM (its handlers are installed), or None if it ended first."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < limit_s:
        if proc.poll() is not None:
            return None
        try:
            status = Path(f"/proc/{proc.pid}/status").read_text()
        except FileNotFoundError:
            return None
        caught = int(next(line for line in status.splitlines() if line.startswith("SigCgt:")).split()[1], 16)
        if caught & (1 << (signal.SIGTERM - 1)):
            return time.monotonic() - t0
        time.sleep(0.02)
    return None


def wait_for_new_file(proc: subprocess.Popen, folder: Path, before: set[str], limit_s: float = 90.0) -> bool:
    """Wait until a file or folder not in ``before`` appears under ``folder`` (the work began)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < limit_s and proc.poll() is None:
        if any(str(p.relative_to(folder)) not in before for p in folder.rglob("*")):
            return True
        time.sleep(0.02)
    return False


def finish(run: Run, proc: subprocess.Popen, limit_s: float = END_WITHIN_S) -> Run:
    try:
        out, err = proc.communicate(timeout=limit_s)
    except subprocess.TimeoutExpired:  # hung: SIGABRT makes faulthandler print where each thread is
        proc.send_signal(signal.SIGABRT)
        try:
            out, err = proc.communicate(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
        run.code = None
    else:
        run.code = proc.returncode
    run.out, run.err = out.decode(errors="replace"), err.decode(errors="replace")
    for held in run.held:
        held.close() if hasattr(held, "close") else os.close(held)
    return run


def interrupt_once(case: SignalCase, duration_s: float, goods: dict[str, Path], folder: Path) -> Run:
    """One run of ``case``: the signal ``case.fraction * duration_s`` after the work started."""
    run, proc = start(case.profile.argv, goods, folder)
    run.handlers_after_s = wait_for_handlers(proc)
    if run.handlers_after_s is not None and case.profile.file_marks_start:
        run.work_started = wait_for_new_file(proc, folder, set(run.before))
    if run.handlers_after_s is None:
        return finish(run, proc)
    run.moment_s = case.fraction * duration_s
    t0 = time.monotonic()
    try:  # wait for the moment, or for the end of a run faster than that
        proc.wait(timeout=run.moment_s)
    except subprocess.TimeoutExpired:
        proc.send_signal(case.signum)
        run.signalled = True
        t1 = time.monotonic()
        finish(run, proc)
        run.ended_after_signal_s = time.monotonic() - t1
        return run
    run.duration_s = time.monotonic() - t0
    return finish(run, proc)


def interrupt(case: SignalCase, goods: dict[str, Path], folder: Path) -> list[Run]:
    """Runs of ``case`` until one is signalled while it works (at most :data:`RUNS_PER_CASE`):
    each run that ends before its moment measures the duration the next moment is drawn from."""
    runs: list[Run] = []
    duration_s = case.profile.expected_s
    for k in range(RUNS_PER_CASE):
        sub = folder / f"run{k + 1}"
        sub.mkdir()
        run = interrupt_once(case, duration_s, goods, sub)
        runs.append(run)
        if run.handlers_after_s is None or run.code is None:
            break  # it failed before its handlers, or hung: nothing to learn from another run
        if run.signalled and not _signal_came_after_the_end(run, case.signum):
            break
        if not run.signalled and run.code != 0:
            break  # it failed on its own: reported as it is
        if run.signalled:  # the signal met its exit: it ended at about its moment
            run.duration_s = run.moment_s
        duration_s = run.duration_s
    return runs


@pytest.fixture(scope="module")
def concurrent(goods, tmp_path_factory) -> dict[str, object]:
    """Every signal case and the two-instance scenarios, run at once (each mostly waits)."""
    root = tmp_path_factory.mktemp("signals")
    jobs = {case.id: (interrupt, case) for case in CASES}
    jobs.update({name: (fn, None) for name, fn in SCENARIOS.items()})
    with ThreadPoolExecutor(max_workers=6) as pool:  # 2 cores: more only queue in the CPU
        futures = {}
        for i, (name, (fn, case)) in enumerate(jobs.items()):
            folder = root / f"{i:02d}-{name.split(':')[0]}"
            folder.mkdir()
            futures[name] = pool.submit(fn, case, goods, folder) if case is not None else pool.submit(fn, goods, folder)
        return {name: f.result() for name, f in futures.items()}


def run_problems(run: Run, signum: int | None, streamed: tuple[str, ...] = ()) -> list[str]:
    """Broken guarantees of a subprocess run (signalled with ``signum``, or run to its end)."""
    found = []
    lines = faultkit.error_lines(run.err)
    if faultkit.TRACEBACK in run.out + run.err:
        found.append("traceback printed: " + faultkit._last_traceback_line(run.out + run.err)
                     if hasattr(faultkit, "_last_traceback_line") else "traceback printed")
    if run.code is None:
        found.append(f"still running {END_WITHIN_S:.0f} s after the signal (killed); its threads:\n"
                     + run.err[-6000:])
        return found
    if signum is not None:
        if run.code != 128 + signum:
            found.append(f"exit {run.code} after {signal.Signals(signum).name}, expected {128 + signum}")
        unmarked = [line for line in lines if not faultkit.is_marked(line, run.argv[0])]
        errors = [line for line in lines if line.startswith("error: ")]
        if len(errors) != 1 or unmarked:
            found.append(f"{len(errors)} error line(s) and {len(unmarked)} unmarked line(s) on stderr, "
                         "expected one error line: " + " | ".join(lines)[-300:])
        if not lines or not lines[-1].startswith(f"error: interrupted by {signal.Signals(signum).name}"):
            found.append(f"last stderr line is not 'error: interrupted by {signal.Signals(signum).name}...': "
                         + (lines[-1][:160] if lines else "(nothing)"))
    elif run.code != 0:
        found.append(f"finished before the signal with exit {run.code}: " + (lines[-1][:160] if lines else ""))
    after = faultkit.snapshot(run.folder)
    partial = [p for p in after if ".partial" in Path(p).name]
    if partial:
        found.append("partial output left: " + ", ".join(partial))
    for rel, digest in run.before.items():
        if after.get(rel) != digest:
            found.append(f"input {rel} changed")
    message = lines[-1] if lines else ""
    for rel, digest in after.items():
        if rel in run.before or digest == "<dir>":
            continue
        if signum is not None and Path(rel).name not in message and rel.split("/")[0] not in message:
            found.append(f"{rel} left behind but not named in the interrupt line")
    return found


#: A run that exits 0 this soon after its signal, saying nothing of it, had already called
#: ``exit_group`` (strace: such processes got no signal at all; the kernel was tearing them down).
#: A lost interrupt shows as a command that goes on working for longer than this.
EXITING_WITHIN_S = 0.3


def _signal_came_after_the_end(run: Run, signum: signal.Signals) -> bool:
    """The command had finished when the signal came: its exit path says so on its last line
    (:func:`flatuav.cli.run`), or the process was already exiting (exit 0 within
    ``EXITING_WITHIN_S``, no line about the signal). Such a run is judged as one that finished
    before its moment: exit 0 with every output in place."""
    lines = faultkit.error_lines(run.err)
    said = bool(lines) and lines[-1] == (f"flatuav {run.argv[0]}: {signum.name} arrived after the command had "
                                         f"finished; exit {run.code} as it ended")  # fmt: skip
    exiting = (run.code == 0 and run.ended_after_signal_s is not None and run.ended_after_signal_s < EXITING_WITHIN_S
               and not any(signum.name in line for line in lines))  # fmt: skip
    return said or exiting


def signalled_while_running(run: Run, case: SignalCase) -> bool:
    """The run got its signal while it worked (not after it had ended)."""
    return run.signalled and not _signal_came_after_the_end(run, case.signum)


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_interrupt(case: SignalCase, concurrent, capfd) -> None:
    runs: list[Run] = concurrent[case.id]
    run = runs[-1]
    found = []
    for early in runs[:-1]:  # each ended before its moment: a complete run, exit 0 with its outputs
        found += [f"run {runs.index(early) + 1} (ended {early.duration_s:.2f} s after its start, before its "
                  f"{early.moment_s:.2f} s moment): {problem}" for problem in run_problems(early, None)]
    interrupted = signalled_while_running(run, case)
    found += run_problems(run, case.signum if interrupted else None, case.profile.streamed)
    if run.handlers_after_s is None and run.code not in (0, None):
        found.append(f"ended (exit {run.code}) before installing its signal handlers")
    elif run.work_started is False and run.signalled:
        found.append("its work (first file) never started within 90 s of its handlers")
    elif not interrupted and run.code is not None:
        ended = ("ended before its handlers" if run.handlers_after_s is None else
                 f"exited {run.code} as its signal came, {run.moment_s:.2f} s after its start, without a "
                 f"word of it" if run.signalled else f"ended {run.duration_s:.2f} s after its start, before "
                 f"its {run.moment_s:.2f} s moment")  # fmt: skip
        found.append(f"never signalled while running in {len(runs)} run(s): the last {ended}")
    for name in case.profile.streamed:
        log = run.folder / name
        if interrupted and log.exists():
            seen = faultkit.run_in_process(["info", str(log)], capfd, 20.0)
            if seen.code != 0:
                found.append(f"kept {name} does not read back: info exits {seen.code}: "
                             + (faultkit.error_lines(seen.err) or [""])[0][:160])
            elif "incomplete" not in (seen.out + seen.err).lower():
                found.append(f"kept {name}: 'flatuav info' does not say the recording is incomplete")
    note = (f"{case.signum.name} sent {run.moment_s:.2f} s after its start (run {len(runs)}), "
            f"ended {run.ended_after_signal_s:.1f} s later" if interrupted else "never signalled while running")
    faultkit.record(f"{case.profile.command}:interrupt:{case.id}", "interrupt", ["python -m flatuav", *run.argv],
                    run.code, run.ended_after_signal_s or 0.0, faultkit.error_line(run.err), found, note)
    moment = f"{run.moment_s:.2f} s" if run.moment_s is not None else "-"
    assert not found, (f"python -m flatuav {' '.join(run.argv)}  ({case.profile.command}, "
                       f"{case.signum.name} at {moment} after its start, run {len(runs)})\n  exit {run.code}; "
                       f"stderr: {(faultkit.error_lines(run.err) or [''])[-1][:200]}\n  " + "\n  ".join(found))


def test_every_case_was_signalled_while_running(concurrent, request, capsys) -> None:
    """How many cases were signalled while they ran (all must be), and after how many runs."""
    signalled = [c for c in CASES if signalled_while_running(concurrent[c.id][-1], c)]
    rerun = [f"{c.profile.command} ({', '.join(f'{r.duration_s:.2f} s' for r in concurrent[c.id][:-1])})"
             for c in CASES if len(concurrent[c.id]) > 1]
    line = (f"signal cases: {len(signalled)} of {len(CASES)} signalled while running; "
            + (f"{len(rerun)} after runs that ended before (or as) their moment came: {', '.join(rerun)}"
               if rerun else "each in its first run"))
    reporter = request.config.pluginmanager.getplugin("terminalreporter")
    if reporter is not None:  # shown in the run's output, not only on failure
        with capsys.disabled():
            reporter.write_line("\n" + line)
    faultkit.record("signals:summary", "interrupt", [], 0, 0.0, line, [] if len(signalled) == len(CASES) else [line])
    missing = [c.id for c in CASES if c not in signalled]
    assert not missing, f"{line}; not signalled while running: {', '.join(missing)}"


# ----------------------------------------------------------------------------------------------
# two instances at once
# ----------------------------------------------------------------------------------------------

@dataclass
class Pair:
    """Two runs of one command at once, and what the first did meanwhile."""

    first: Run
    second: Run
    port: int
    first_alive: bool


def _pair(goods: dict[str, Path], folder: Path, argv: list, port: int, proto: str) -> Pair:
    (folder / "a").mkdir()
    (folder / "b").mkdir()
    first, p1 = start([*argv, "-o", faultkit.Out("a.mcap")], goods, folder / "a")
    try:
        up = wait_for_handlers(p1) is not None
        if up:  # the second starts once the first holds its port (hil's log keeps its temporary
            # name until PX4 connects, so the file is no sign of that)
            t0 = time.monotonic()
            while not faultkit.port_in_use(proto, port) and p1.poll() is None and time.monotonic() - t0 < 90:
                time.sleep(0.02)
        second, p2 = start([*argv, "-o", faultkit.Out("b.mcap")], goods, folder / "b")
        finish(second, p2, limit_s=10.0)  # still running then: it started on the busy port
        alive = p1.poll() is None
    finally:
        if p1.poll() is None:
            p1.send_signal(signal.SIGINT)
        finish(first, p1)
    return Pair(first, second, port, alive)


def two_sims(goods: dict[str, Path], folder: Path) -> Pair:
    api, gcs = faultkit.free_port("udp"), faultkit.free_port("udp")
    argv = ["sim", "--api-port", str(api), "--gcs-port", str(gcs), "--api-remote",
            f"127.0.0.1:{faultkit.free_port('udp')}", "--gcs-remote", f"127.0.0.1:{faultkit.free_port('udp')}"]
    return _pair(goods, folder, argv, api, "udp")


def two_hils(goods: dict[str, Path], folder: Path) -> Pair:
    port = faultkit.free_port("tcp")
    return _pair(goods, folder, ["hil", "--port", str(port), "--connect-timeout", "60"], port, "tcp")


def two_converts(goods: dict[str, Path], folder: Path) -> tuple[Path, list[tuple[int | None, str, str]]]:
    (folder / "big.ulg").write_bytes(goods["medium_ulog"].read_bytes())
    argv = [sys.executable, "-m", "flatuav", "convert", "big.ulg", "-o", "big.mcap", "-q"]
    procs = [subprocess.Popen(argv, cwd=folder, stdout=subprocess.PIPE, stderr=subprocess.PIPE) for _ in range(2)]
    results = []
    for p in procs:
        out, err = p.communicate(timeout=180)
        results.append((p.returncode, out.decode(errors="replace"), err.decode(errors="replace")))
    return folder, results


#: two hil bridges on one port: the sweep only (CI time; two sims cover the port check)
SCENARIOS = {"two-sims": two_sims, "two-converts": two_converts} | ({"two-hils": two_hils} if faultkit.SWEEP else {})


@pytest.mark.parametrize("name", [n for n in SCENARIOS if n != "two-converts"])
def test_second_instance_on_a_busy_port_is_refused(name: str, concurrent) -> None:
    """The second ``sim`` / ``hil`` on a busy port is refused, naming it; the first keeps running."""
    pair: Pair = concurrent[name]
    lines = faultkit.error_lines(pair.second.err)
    found = []
    if pair.second.code in (0, None):
        found.append(f"both started on port {pair.port} (the second {'ran on' if pair.second.code is None else 'exited 0'})")
    elif not lines or str(pair.port) not in lines[-1] or not lines[-1].startswith("error: "):
        found.append(f"the refusal does not name port {pair.port}: {lines[-1:] }")
    if faultkit.TRACEBACK in pair.second.err + pair.first.err:
        found.append("traceback printed")
    if not pair.first_alive:
        found.append(f"the first stopped when the second started (exit {pair.first.code})")
    if pair.first.code != 130:
        found.append(f"the first: exit {pair.first.code} after SIGINT, expected 130")
    left = [p.name for p in (pair.second.folder).iterdir()]
    if left and not all(n in (lines[-1] if lines else "") for n in left):
        found.append(f"the refused one left {left} without naming it")
    faultkit.record(f"{name.split('-')[1][:-1]}:two-instances:{name}", "two-instances", pair.second.argv,
                    pair.second.code, 0.0, faultkit.error_line(pair.second.err), found)
    assert not found, f"{name}: python -m flatuav {' '.join(pair.second.argv)}\n  " + "\n  ".join(found)


def test_two_converts_to_the_same_output(concurrent, capfd) -> None:
    """Two ``convert`` of one log to one MCAP at once: a complete MCAP, no temporary file left."""
    folder, results = concurrent["two-converts"]
    found = []
    for code, out, err in results:
        if faultkit.TRACEBACK in out + err:
            found.append("traceback printed")
        if code != 0 and len(faultkit.error_lines(err)) != 1:
            found.append(f"exit {code} with {len(faultkit.error_lines(err))} stderr lines")
    if not any(code == 0 for code, _, _ in results):
        found.append(f"neither convert succeeded: {[r[0] for r in results]}")
    names = sorted(p.name for p in folder.iterdir())
    if names != ["big.mcap", "big.ulg"]:
        found.append(f"folder holds {names}, expected big.mcap and big.ulg only")
    if (folder / "big.mcap").exists():
        seen = faultkit.run_in_process(["info", str(folder / "big.mcap")], capfd, 30.0)
        direct = faultkit.run_in_process(["info", str(folder / "big.ulg")], capfd, 30.0)
        got, want = faultkit.finite_duration_s(seen.out), faultkit.finite_duration_s(direct.out)
        if seen.code != 0 or got is None or want is None or abs(got - want) > 0.05:
            found.append(f"the MCAP reads back as exit {seen.code}, {got} s; the log lasts {want} s")
    faultkit.record("convert:two-instances:two-converts", "two-instances", ["convert", "big.ulg", "-o", "big.mcap"],
                    results[0][0], 0.0, faultkit.error_line(results[0][2]), found)
    assert not found, "two converts to one output:\n  " + "\n  ".join(found)
