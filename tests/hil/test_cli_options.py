"""`flatuav sim` and `flatuav hil` refuse absurd options before anything starts: one line naming the
option (and its unit), exit 2, no traceback, no log written, no port bound. Both commands use the
same checks of :mod:`flatuav.validate`, so the same value gets the same message from each."""

from __future__ import annotations

import socket
import time
from pathlib import Path

import pytest

from flatuav.cli import main


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _refused(argv: list[str], out: Path, capsys: pytest.CaptureFixture[str]) -> str:
    started = time.monotonic()
    code = main([*argv, "-o", str(out)])
    took = time.monotonic() - started
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith("error: ") and "Traceback" not in err, err
    assert not out.exists(), "a log was written for a refused option"
    assert took < 5.0  # refused up front, not after a wait for PX4 or a run
    return err.strip()


SHARED = [  # (option, value, message): the same for sim and hil
    ("--home", "91,0,0", "--home latitude must be >= -90 and <= 90 (deg), got 91"),
    ("--home", "0,181,0", "--home longitude must be >= -180 and <= 180 (deg), got 181"),
    ("--home", "nan,0,0", "--home must be a finite number"),
    ("--home", "47,8", "--home must be LAT,LON,ALT (deg, deg, m AMSL)"),
    ("--home", "47,8,1e300", "--home altitude must be >= -500 and <= 12000 (m AMSL)"),
    ("--speed", "nan", "--speed must be a finite number (simulated s per wall s"),
    ("--speed", "inf", "--speed must be a finite number"),
    ("--speed", "-1", "--speed must be"),
    ("--duration", "nan", "--duration must be a finite number (s simulated)"),
    ("--duration", "0", "--duration must be > 0"),
    ("--connect", "rerun+http://localhsot:9876/proxy", "--connect: host 'localhsot' not found"),
    ("--connect", "rerun+http://127.0.0.1:99999/proxy", "--connect must be a URL such as rerun+http://"),
]


@pytest.mark.parametrize(("option", "value", "message"), SHARED)
@pytest.mark.parametrize("command", ["sim", "hil"])
def test_sim_and_hil_refuse_the_same_values_with_the_same_message(
        command: str, option: str, value: str, message: str, tmp_path: Path, capsys) -> None:  # fmt: skip
    ports = (["--api-port", "0", "--no-gcs"] if command == "sim" else
             ["--port", str(_free_port(socket.SOCK_STREAM))])  # fmt: skip
    live = ["--rerun"] if option == "--connect" else []  # the live viewer's URL
    err = _refused([command, *ports, *live, option, value], tmp_path / "x.mcap", capsys)
    assert message in err, err


@pytest.mark.parametrize(("args", "message"), [
    (["--mag", "nan,0,0"], "--mag must be a finite number (gauss), got 'nan'"),
    (["--mag", "0.2,0"], "--mag must be three numbers X,Y,Z (gauss, NED)"),
    (["--accel-bias", "0,inf,0"], "--accel-bias must be a finite number (m/s^2)"),
    (["--gyro-bias", "x,0,0"], "--gyro-bias must be a number"),
    (["--port", "-1"], "--port must be a port number 0..65535 (0: any free port), got -1"),
    (["--port", "70000"], "--port must be a port number 0..65535 (0: any free port), got 70000"),
    (["--instance", "-1"], "--instance must be >= 0 and <= 46965"),
    (["--instance", "50000"], "--instance must be >= 0 and <= 46965"),
    (["--seed", "-1"], "--seed must be >= 0"),
    (["--host", "localhsot"], "--host: host 'localhsot' not found"),
    (["--gps-rate", "nan"], "--gps-rate must be a finite number (Hz"),
    (["--gps-rate", "2"], "--gps-rate must be >= 5 and <= 100 (Hz; PX4's EKF2 needs >= 5)"),
    (["--imu-rate", "0"], "--imu-rate must be > 0 and <= 4000 (Hz)"),
    (["--accel-noise", "-1"], "--accel-noise must be >= 0"),
    (["--gyro-noise", "nan"], "--gyro-noise must be a finite number (rad/s)"),
    (["--connect-timeout", "0"], "--connect-timeout must be > 0"),
    (["--arm-angle", "nan"], "--arm-angle must be a finite number (rad)"),
])  # fmt: skip
def test_hil_refuses_bad_options_before_listening(args: list[str], message: str, tmp_path: Path, capsys) -> None:
    err = _refused(["hil", *args], tmp_path / "x.mcap", capsys)
    assert message in err, err


@pytest.mark.parametrize(("args", "message"), [
    (["--api-remote", "localhsot:14540"], "--api-remote: host 'localhsot' not found"),
    (["--gcs-remote", "nohost.invalid:14550"], "--gcs-remote: host 'nohost.invalid' not found"),
    (["--api-remote", "127.0.0.1:0"], "--api-remote must be a port number 1..65535, got 0"),
    (["--api-remote", "14540"], "--api-remote must be HOST:PORT"),
    (["--api-port", "-1"], "--api-port must be a port number 0..65535 (0: any free port), got -1"),
    (["--gcs-port", "65536"], "--gcs-port must be a port number 0..65535"),
    (["--loss", "nan"], "--loss must be a finite number (fraction of datagrams)"),
    (["--loss", "1"], "--loss must be >= 0 and < 1"),
])  # fmt: skip
def test_sim_refuses_bad_options_and_unknown_hosts_before_binding(args: list[str], message: str, tmp_path: Path,
                                                                  capsys) -> None:  # fmt: skip
    err = _refused(["sim", "--duration", "1", "--lockstep", *args], tmp_path / "x.mcap", capsys)
    assert message in err, err

