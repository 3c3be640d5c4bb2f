"""Helpers of the campaign tests: write a spec, run ``flatuav campaign`` as users do (its own
process), read back what it wrote, and find the processes it started."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq

REPO = Path(__file__).resolve().parents[2]

SPEC = """[campaign]
task = "paper_grasp"
backend = "closed-loop"
runs = {runs}
seed = {seed}
hold_s = {hold_s}

[vary]
"""
#: The default [vary]: a plan made per run, and one run in three losing control.
VARY = """"gains.pos_kp" = { uniform = [1.3, 1.9] }
"plan.speed_m_s" = { choice = [3.0, 4.0] }
"gains.sm_pitch_d" = { choice = [14.0, 14.0, 0.5] }
"""


def write_spec(folder: Path, runs: int, hold_s: float = 2.0, vary: str = VARY,
               seed: int = 5) -> Path:
    path = folder / "spec.toml"
    path.write_text(SPEC.format(runs=runs, hold_s=hold_s, seed=seed) + vary)
    return path


def command(spec: Path, out: Path, *options: str) -> list[str]:
    return [sys.executable, "-m", "flatuav", "campaign", str(spec), "-o", str(out), *options]


def run(spec: Path, out: Path, *options: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run(command(spec, out, *options), capture_output=True, text=True,
                          timeout=timeout, cwd=REPO)


def start(spec: Path, out: Path, *options: str, env: dict | None = None) -> subprocess.Popen:
    """The campaign in its own session (so its process group can be checked afterwards);
    ``env``: variables set on top of this process's."""
    return subprocess.Popen(command(spec, out, *options), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=REPO, start_new_session=True,
                            env={**os.environ, **env} if env else None)


def committed(out: Path) -> list[int]:
    runs = out / "runs"
    if not runs.is_dir():
        return []
    return sorted(int(p.name[4:]) for p in runs.iterdir()
                  if p.name.startswith("run-") and (p / "RUN.json").is_file())


def wait_for(predicate, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")


def table(out: Path):
    return pq.read_table(out / "runs.parquet").to_pandas()


def records(out: Path) -> dict[int, dict]:
    return {r: json.loads((out / "runs" / f"run-{r:06d}" / "RUN.json").read_text())
            for r in committed(out)}


def attempt_events(out: Path) -> list[dict]:
    path = out / "attempts.jsonl"
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _processes():
    """(pid, stat fields after the name, command line) of every process still readable."""
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ")
        except OSError:
            continue
        yield int(entry.name), fields, cmdline


def processes_in(folder: Path) -> list[int]:
    """PIDs whose working directory is inside ``folder`` (PX4 and the clients its rcS started)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if Path(os.readlink(entry / "cwd")).is_relative_to(folder):
                    pids.append(int(entry.name))
            except OSError:
                continue
    return pids


def session_processes(sid: int) -> list[int]:
    """Process ids of session ``sid`` still alive (zombies excluded)."""
    return [pid for pid, fields, _ in _processes() if fields[0] != "Z" and int(fields[3]) == sid]


def worker_processes(parent: int) -> list[int]:
    """The Dask worker processes an embedded cluster started (multiprocessing's spawn children)."""
    return [pid for pid, fields, cmdline in _processes()
            if int(fields[1]) == parent and b"spawn_main" in cmdline and fields[0] != "Z"]


def gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False
