"""Two vehicles or bridges on one port: the second real process is refused with the port named.

A second ``flatuav sim`` on the first one's UDP ports (SO_REUSEADDR used to let both bind them and
share PX4's datagrams) and a second ``flatuav hil`` on a TCP port a live bridge listens on.
"""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.realtime  # on the wall clock: see tests/conftest.py


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _bound(port: int, table: str) -> bool:
    """True once a socket is bound to ``port`` (``/proc/net/udp`` or ``tcp``: local port in hex)."""
    with open(f"/proc/net/{table}") as rows:
        return any(row.split()[1].endswith(f":{port:04X}") for row in list(rows)[1:])


def _flatuav(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "flatuav", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip


def _wait_bound(proc: subprocess.Popen, port: int, table: str) -> None:
    deadline = time.monotonic() + 60
    while not _bound(port, table):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, f"port {port} never bound"
        time.sleep(0.05)


def _stop(proc: subprocess.Popen) -> int:
    proc.send_signal(signal.SIGINT)
    try:
        proc.communicate(timeout=20)
    finally:
        proc.kill()
    return proc.returncode


def _one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    errors = [line for line in lines if line.startswith("error:")]
    assert len(errors) == 1 and "Traceback" not in err, err
    return errors[0]


@pytest.fixture(scope="module")
def running_sim(tmp_path_factory):
    """A real ``flatuav sim`` process on two free UDP ports: (api port, gcs port, remotes)."""
    api, gcs = _free_port(socket.SOCK_DGRAM), _free_port(socket.SOCK_DGRAM)
    remotes = ["--api-remote", f"127.0.0.1:{_free_port(socket.SOCK_DGRAM)}",
               "--gcs-remote", f"127.0.0.1:{_free_port(socket.SOCK_DGRAM)}"]  # fmt: skip
    first = _flatuav("sim", "--api-port", str(api), "--gcs-port", str(gcs), *remotes,
                     "-o", str(tmp_path_factory.mktemp("first") / "first.mcap"))  # fmt: skip
    try:
        _wait_bound(first, gcs, "udp")
        yield first, api, gcs, remotes
    finally:
        assert _stop(first) == 130


@pytest.mark.timeout(120)
@pytest.mark.parametrize("taken", ["api", "gcs"])
def test_a_second_sim_on_the_same_udp_port_is_refused_naming_it(running_sim, tmp_path: Path, taken: str,
                                                                capsys) -> None:  # fmt: skip
    from flatuav.cli import main

    first, api, gcs, remotes = running_sim
    other = str(_free_port(socket.SOCK_DGRAM))  # the second shares only the port under test
    ports = ["--api-port", str(api), "--gcs-port", other] if taken == "api" else \
            ["--api-port", other, "--gcs-port", str(gcs)]  # fmt: skip
    code = main(["sim", *ports, *remotes, "--duration", "5", "-o", str(tmp_path / "second.mcap")])
    err = capsys.readouterr().err
    line = _one_error_line(err)
    port = api if taken == "api" else gcs
    assert code == 3, err
    assert f"{taken} link: cannot bind UDP port {port} on 127.0.0.1: it is already in use" in line, line
    assert first.poll() is None  # the first vehicle runs on, undisturbed


@pytest.mark.timeout(120)
def test_a_second_hil_bridge_on_a_live_tcp_port_is_refused_naming_it(tmp_path: Path, capsys) -> None:
    from flatuav.cli import main

    port = _free_port(socket.SOCK_STREAM)
    first = _flatuav("hil", "--port", str(port), "--connect-timeout", "60", "-o", str(tmp_path / "first.mcap"))
    try:
        _wait_bound(first, port, "tcp")
        code = main(["hil", "--port", str(port), "--connect-timeout", "5", "-o", str(tmp_path / "second.mcap")])
        err = capsys.readouterr().err
        line = _one_error_line(err)
        assert code == 3, err
        assert f"cannot listen on TCP 127.0.0.1:{port}" in line and "already in use" in line, line
        assert first.poll() is None
    finally:
        assert _stop(first) == 130
