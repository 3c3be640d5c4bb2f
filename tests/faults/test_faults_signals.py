"""SIGINT/SIGTERM at a seeded random moment in every subcommand, and two instances at once.

Each run is ``python -m flatuav ...`` started with :class:`subprocess.Popen` (a Popen child gets
signals; a bash background job ignores SIGINT). The signal is sent a seeded random delay after the
command installed its handlers (SIGTERM appears in ``SigCgt`` of ``/proc/PID/status``), inside
the window in which the command does its work. Asserted: exit 130 / 143, exactly one stderr line
``error: interrupted by SIG...`` naming what was kept, no traceback, inputs byte-identical, no
``.partial`` file and no output that the line does not name; a kept flight log reads back with
``flatuav info``. A run that finished before its moment must have exited 0 with its outputs.

Two instances: two ``sim`` on the same UDP ports and two ``hil`` on the same TCP port (the
second is refused with the port named, the first keeps running); two ``convert`` to the same
output (the output is one complete MCAP, no temporary file left).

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

REPO = Path(__file__).resolve().parents[2]
#: seconds a command may take to end after the signal (generous: 2 cores shared with other work)
END_WITHIN_S = 20.0


@dataclass
class SignalProfile:
    """A real run of one subcommand that lasts long enough to be interrupted."""

    command: str
    argv: list  # tokens as in faultkit: In / Out / Port / Pty / str
    window_s: tuple[float, float]
    #: outputs that may be kept (a streamed log): they must be named and read back
    streamed: tuple[str, ...] = ()
    #: the work has started when a file appears in the case folder (a log, a temp file, the output
    #: folder): the moment is then counted from there, not from the handlers
    file_marks_start: bool = False


SIGNAL_PROFILES = [
    SignalProfile("plan", ["plan", faultkit.In("spec", "spec.toml"), "-o", faultkit.Out("PLAN.json"),
                           "--csv", faultkit.Out("plan.csv")], (0.5, 5.0)),
    SignalProfile("paper-sim", ["paper-sim", "--out", faultkit.Out("papersim", folder=True)], (0.5, 6.0),
                  file_marks_start=True),
    SignalProfile("sim", ["sim", "--no-gcs", "--api-port", faultkit.Port("udp"),
                          "--api-remote", faultkit.Port("udp", remote=True), "-o", faultkit.Out("sim.mcap")],
                  (0.3, 2.5), streamed=("sim.mcap",), file_marks_start=True),
    SignalProfile("hil", ["hil", "--port", faultkit.Port("tcp"), "--connect-timeout", "60",
                          "-o", faultkit.Out("hil.mcap")], (0.2, 2.0), streamed=("hil.mcap",),
                  file_marks_start=True),
    SignalProfile("export", ["export", faultkit.In("plan", "PLAN.json"), "--mission", faultkit.Out("mission.plan"),
                             "--servo", faultkit.Out("servo.csv"), "--offboard", faultkit.Out("offboard.csv"),
                             "--waypoints", faultkit.Out("waypoints.txt"),
                             "--mission-json", faultkit.Out("MISSION.json")], (0.2, 1.0)),
    SignalProfile("upload", ["upload", faultkit.In("plan", "PLAN.json"), "--connect", faultkit.Port("udp"),
                             "--timeout", "60"], (0.5, 3.0)),
    SignalProfile("servo", ["servo", faultkit.In("plan", "PLAN.json"), "--port", faultkit.Pty(),
                            "--boot-wait", "30"], (0.5, 2.0)),
    SignalProfile("convert", ["convert", faultkit.In("big_ulog", "big.ulg"), "-o", faultkit.Out("big.mcap")],
                  (0.0, 1.5), file_marks_start=True),
    SignalProfile("info", ["info", faultkit.In("big_ulog", "big.ulg")], (0.2, 1.5)),
    SignalProfile("replay", ["replay", faultkit.In("ulog", "log.ulg"), "--save", faultkit.Out("replay.rrd")],
                  (0.5, 3.0)),
    SignalProfile("report", ["report", faultkit.In("ulog", "log.ulg"), "-o", faultkit.Out("REPORT.html"),
                             "--json", faultkit.Out("SUMMARY.json")], (0.5, 4.0)),
    SignalProfile("demo", ["demo", "--out", faultkit.Out("demo", folder=True), "--speed", "4"], (1.0, 6.0),
                  file_marks_start=True),
]


@dataclass
class SignalCase:
    id: str
    profile: SignalProfile
    signum: int
    delay_s: float


def signal_cases() -> list[SignalCase]:
    rng = random.Random(faultkit.SEED)
    cases = []
    for p in SIGNAL_PROFILES:
        lo, hi = p.window_s
        if faultkit.SWEEP:
            for signum in (signal.SIGINT, signal.SIGTERM):
                for _k in range(3):
                    delay = rng.uniform(lo, hi)
                    cases.append(SignalCase(f"{p.command}:{signum.name}:{delay:.2f}s", p, signum, delay))
        else:
            signum = rng.choice([signal.SIGINT, signal.SIGTERM])
            delay = rng.uniform(lo, hi)
            cases.append(SignalCase(f"{p.command}:{signum.name}:{delay:.2f}s", p, signum, delay))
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
    ended_after_signal_s: float | None = None
    held: list = field(default_factory=list)


def start(argv_tokens: list, goods: dict[str, Path], folder: Path) -> tuple[Run, subprocess.Popen]:
    case = faultkit.Case(id="signal", command=str(argv_tokens[0]), family="interrupt", argv=argv_tokens)
    prep = faultkit.prepare(case, goods, folder)
    run = Run(argv=prep.argv, folder=folder, before=prep.before, outputs=prep.outputs, held=prep.keep_open)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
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


def wait_for_new_file(proc: subprocess.Popen, folder: Path, before: set[str], limit_s: float = 30.0) -> None:
    """Return once a file or folder not in ``before`` appears under ``folder`` (the work began)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < limit_s and proc.poll() is None:
        if any(str(p.relative_to(folder)) not in before for p in folder.rglob("*")):
            return
        time.sleep(0.02)


def finish(run: Run, proc: subprocess.Popen, limit_s: float = END_WITHIN_S) -> Run:
    try:
        out, err = proc.communicate(timeout=limit_s)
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


def interrupt(case: SignalCase, goods: dict[str, Path], folder: Path) -> Run:
    run, proc = start(case.profile.argv, goods, folder)
    run.handlers_after_s = wait_for_handlers(proc)
    if run.handlers_after_s is not None and case.profile.file_marks_start:
        wait_for_new_file(proc, folder, set(run.before))
    if run.handlers_after_s is not None:
        time.sleep(case.delay_s)
        if proc.poll() is None:
            proc.send_signal(case.signum)
            run.signalled = True
            t0 = time.monotonic()
            finish(run, proc)
            run.ended_after_signal_s = time.monotonic() - t0
            return run
    return finish(run, proc)


@pytest.fixture(scope="module")
def interrupted(goods, tmp_path_factory) -> dict[str, Run]:
    """Every signal case, run concurrently (each mostly waits for its moment)."""
    root = tmp_path_factory.mktemp("signals")
    with ThreadPoolExecutor(max_workers=6) as pool:
        futures = {}
        for i, case in enumerate(CASES):
            folder = root / f"{i:02d}-{case.profile.command}"
            folder.mkdir()
            futures[case.id] = pool.submit(interrupt, case, goods, folder)
        return {cid: f.result() for cid, f in futures.items()}


def run_problems(run: Run, signum: int | None, streamed: tuple[str, ...] = ()) -> list[str]:
    """Broken guarantees of a subprocess run (signalled with ``signum``, or run to its end)."""
    found = []
    lines = faultkit.error_lines(run.err)
    if faultkit.TRACEBACK in run.out + run.err:
        found.append("traceback printed: " + faultkit._last_traceback_line(run.out + run.err)
                     if hasattr(faultkit, "_last_traceback_line") else "traceback printed")
    if run.code is None:
        found.append(f"still running {END_WITHIN_S:.0f} s after the signal (killed)")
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


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_interrupt(case: SignalCase, interrupted, capfd) -> None:
    run = interrupted[case.id]
    signum = case.signum if run.signalled else None
    found = run_problems(run, signum, case.profile.streamed)
    if run.handlers_after_s is None and run.code not in (0, None):
        found.append(f"ended (exit {run.code}) before installing its signal handlers")
    for name in case.profile.streamed:
        log = run.folder / name
        if run.signalled and log.exists():
            seen = faultkit.run_in_process(["info", str(log)], capfd, 20.0)
            if seen.code != 0:
                found.append(f"kept {name} does not read back: info exits {seen.code}: "
                             + (faultkit.error_lines(seen.err) or [""])[0][:160])
            elif "incomplete" not in (seen.out + seen.err).lower():
                found.append(f"kept {name}: 'flatuav info' does not say the recording is incomplete")
    note = (f"{case.signum.name} sent {case.delay_s:.2f} s after its start, ended {run.ended_after_signal_s:.1f} s later"
            if run.signalled else "finished before its moment")
    faultkit.record(f"{case.profile.command}:interrupt:{case.id}", "interrupt", ["python -m flatuav", *run.argv],
                    run.code, run.ended_after_signal_s or 0.0, faultkit.error_line(run.err), found, note)
    assert not found, (f"python -m flatuav {' '.join(run.argv)}  ({case.profile.command}, "
                       f"{case.signum.name} {case.delay_s:.2f} s after its handlers)\n  exit {run.code}; "
                       f"stderr: {(faultkit.error_lines(run.err) or [''])[-1][:200]}\n  " + "\n  ".join(found))


# ----------------------------------------------------------------------------------------------
# two instances at once
# ----------------------------------------------------------------------------------------------

def test_two_sims_on_the_same_ports(goods, tmp_path) -> None:
    """The second ``sim`` on a busy port is refused, naming it; the first keeps flying."""
    api, gcs = faultkit.free_port("udp"), faultkit.free_port("udp")
    argv = ["sim", "--api-port", str(api), "--gcs-port", str(gcs), "--api-remote",
            f"127.0.0.1:{faultkit.free_port('udp')}", "--gcs-remote", f"127.0.0.1:{faultkit.free_port('udp')}"]
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    first, p1 = start([*argv, "-o", faultkit.Out("a.mcap")], goods, tmp_path / "a")
    try:
        assert wait_for_handlers(p1) is not None, "the first sim ended before it started"
        time.sleep(1.0)  # its sockets are bound by now
        second, p2 = start([*argv, "-o", faultkit.Out("b.mcap")], goods, tmp_path / "b")
        finish(second, p2, limit_s=8.0)  # still running then: it started on the busy ports
        assert p1.poll() is None, "the first sim stopped when the second started"
    finally:
        if p1.poll() is None:
            p1.send_signal(signal.SIGINT)
        finish(first, p1)
    lines = faultkit.error_lines(second.err)
    assert second.code not in (0, None), f"two sims on ports {api}/{gcs} both started"
    assert len(lines) == 1 and str(api) in lines[0], f"second sim: expected one line naming port {api}: {lines}"
    assert faultkit.TRACEBACK not in second.err + first.err
    assert not (tmp_path / "b" / "b.mcap").exists() or "b.mcap" in lines[0], "the refused sim left a log"
    assert first.code == 130, f"first sim: exit {first.code} after SIGINT: {first.err[-300:]}"


def test_two_hils_on_the_same_port(goods, tmp_path) -> None:
    """The second ``hil`` bridge on a busy TCP port is refused, naming it."""
    port = faultkit.free_port("tcp")
    argv = ["hil", "--port", str(port), "--connect-timeout", "60"]
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    first, p1 = start([*argv, "-o", faultkit.Out("a.mcap")], goods, tmp_path / "a")
    try:
        assert wait_for_handlers(p1) is not None, "the first hil ended before it started"
        time.sleep(1.0)
        second, p2 = start([*argv, "-o", faultkit.Out("b.mcap")], goods, tmp_path / "b")
        finish(second, p2, limit_s=8.0)
    finally:
        if p1.poll() is None:
            p1.send_signal(signal.SIGINT)
        finish(first, p1)
    lines = faultkit.error_lines(second.err)
    assert second.code not in (0, None), f"two hil bridges on TCP port {port} both started"
    assert len(lines) == 1 and str(port) in lines[0], f"second hil: expected one line naming port {port}: {lines}"
    assert faultkit.TRACEBACK not in second.err + first.err


def test_two_converts_to_the_same_output(goods, tmp_path, capfd) -> None:
    """Two ``convert`` of one log to one MCAP at once: a complete MCAP, no temporary file left."""
    (tmp_path / "big.ulg").write_bytes(goods["medium_ulog"].read_bytes())
    before = faultkit.sha256(tmp_path / "big.ulg")
    argv = [sys.executable, "-m", "flatuav", "convert", "big.ulg", "-o", "big.mcap", "-q"]
    procs = [subprocess.Popen(argv, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE) for _ in range(2)]
    results = [(p.wait(timeout=120), p.stdout.read().decode(), p.stderr.read().decode()) for p in procs]
    for p in procs:
        p.stdout.close()
        p.stderr.close()
    for code, out, err in results:
        assert faultkit.TRACEBACK not in out + err
        if code != 0:
            assert len(faultkit.error_lines(err)) == 1, err
    assert any(code == 0 for code, _, _ in results), f"neither convert succeeded: {results}"
    assert faultkit.sha256(tmp_path / "big.ulg") == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["big.mcap", "big.ulg"], list(tmp_path.iterdir())
    seen = faultkit.run_in_process(["info", str(tmp_path / "big.mcap")], capfd, 30.0)
    direct = faultkit.run_in_process(["info", str(tmp_path / "big.ulg")], capfd, 30.0)
    assert seen.code == 0 and direct.code == 0, seen.err + direct.err
    assert faultkit.finite_duration_s(seen.out) == pytest.approx(faultkit.finite_duration_s(direct.out), abs=0.02)
