"""docs/tutorials/campaign.md, run as written: every ``$`` command of its console blocks, in order,
from a folder holding the repository's examples (the scheduler's port changed to a free one). The
cluster half is a real ``dask scheduler`` and ``dask worker`` on 127.0.0.1; the campaign there gives
the same runs as on the embedded cluster."""

from __future__ import annotations

import re
import shlex
import shutil
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from campaign_helpers import REPO, table

pytestmark = pytest.mark.realtime  # a Dask scheduler and workers of its own, waited on

TUTORIAL = REPO / "docs" / "tutorials" / "campaign.md"
PORT = "8786"


def commands() -> list[str]:
    text = TUTORIAL.read_text()
    blocks = re.findall(r"```console\n(.*?)```", text, flags=re.S)
    return [line[2:].strip() for block in blocks for line in block.splitlines()
            if line.startswith("$ ")]


def argv(line: str, port: str) -> tuple[list[str], bool]:
    """The command as argv (flatuav, dask and python from this interpreter's environment) and
    whether it runs in the background (``&``)."""
    background = line.endswith("&")
    words = shlex.split(line.rstrip("&").replace(PORT, port))
    bin_dir = Path(sys.executable).parent
    first = {"flatuav": [sys.executable, "-m", "flatuav"], "dask": [str(bin_dir / "dask")],
             "python": [sys.executable]}[words[0]]
    return first + words[1:], background


def free_port() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return str(s.getsockname()[1])


def wait_for_port(port: str, timeout_s: float = 60.0) -> None:
    import time

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", int(port))) == 0:
                return
        time.sleep(0.2)
    raise AssertionError(f"no scheduler on 127.0.0.1:{port} after {timeout_s:g} s")


@pytest.mark.timeout(1500)
def test_the_tutorial_runs_as_written(tmp_path):
    lines = commands()
    assert [line.split()[0] for line in lines] == ["flatuav", "python", "flatuav", "dask", "dask",
                                                   "flatuav", "flatuav"]
    examples = tmp_path / "examples"
    examples.mkdir()
    for name in ("campaign_speed.toml", "paper_grasp.toml"):
        shutil.copy(REPO / "examples" / name, examples / name)
    port = free_port()
    background: list[subprocess.Popen] = []
    outputs = []
    try:
        for line in lines:
            args, in_background = argv(line, port)
            if in_background:
                background.append(subprocess.Popen(args, cwd=tmp_path, stdout=subprocess.DEVNULL,
                                                   stderr=subprocess.PIPE, text=True))
                if args[1] == "scheduler":
                    wait_for_port(port)
                continue
            proc = subprocess.run(args, cwd=tmp_path, capture_output=True, text=True, timeout=900)
            assert proc.returncode == 0, f"{line}\n{proc.stderr}"
            outputs.append(proc)
    finally:
        for proc in reversed(background):
            proc.send_signal(signal.SIGINT)
        for proc in reversed(background):
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
    laptop, cluster = table(tmp_path / "campaign-out"), table(tmp_path / "campaign-cluster")
    # what the tutorial shows is what the command says
    shown = re.search(r"^flatuav campaign: wrote campaign-out/report.html.*$", TUTORIAL.read_text(), flags=re.M)[0]
    assert outputs[0].stderr.strip().splitlines()[-1] == shown
    assert len(laptop) == 16 and set(laptop["status"]) <= {"ok", "failed"}
    assert "resuming campaign-out: 16 of 16 runs already committed (kept), 0 to fly" in outputs[2].stderr
    assert "tip_closest_approach_m" in outputs[1].stdout and "plan.speed_m_s" in outputs[1].stdout
    # the same spec on another cluster: the same parameters and the same flights
    same = ["run", "seed", "status", "plan.speed_m_s", "gains.pos_kp", "tip_closest_approach_m",
            "closest_approach_m", "grasp"]
    assert laptop[same].equals(cluster[same])
    assert f"Dask scheduler tcp://127.0.0.1:{port}: 2 workers, 2 slots" in outputs[3].stderr
    assert cluster["worker"].str.startswith("tcp://127.0.0.1:").all()
    assert cluster["worker"].nunique() == 2  # both of the tutorial's workers flew runs
    reports = tmp_path / "run0-reports"
    assert (reports / "index.html").is_file() and (reports / "logs.parquet").is_file()
    assert (tmp_path / "campaign-out" / "report.html").stat().st_size > 50_000
