"""Every built-in vehicle run records MCAP in the shared schema (read back with logs.open_log),
including the raw MAVLink traffic; a killed run leaves a readable file; the ``flatuav sim`` CLI."""

from __future__ import annotations

import math
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from pymavlink.dialects.v20 import common as M

from flatuav.cli import main
from flatuav.hil.vehicle.testing import connected_vehicle, free_udp_port
from flatuav.logs import open_log

pytestmark = pytest.mark.realtime  # on the wall clock: see tests/conftest.py

FLATUAV = Path(sys.executable).parent / "flatuav"


def raw_mavlink(path: Path) -> dict[str, list[str]]:
    """Message types per raw MAVLink channel of an MCAP file."""
    out: dict[str, list[str]] = {}
    parser = M.MAVLink(None)
    with path.open("rb") as fh:
        for _schema, channel, message in make_reader(fh).iter_messages():
            if channel.topic.startswith("/mavlink/"):
                assert channel.message_encoding == "mavlink"
                msgs = parser.parse_buffer(message.data) or []
                out.setdefault(channel.topic, []).extend(m.get_type() for m in msgs)
    return out


def test_flight_is_recorded_with_raw_mavlink(tmp_path):
    log_path = tmp_path / "flight.mcap"
    with connected_vehicle(speed=10.0, record=log_path) as (vehicle, client):
        assert client.recv_match("HEARTBEAT", 3.0) is not None  # the vehicle is ticking
        assert client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        assert client.command(M.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7).result == \
            M.MAV_RESULT_ACCEPTED
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and vehicle.status.mode.name != "AUTO_LOITER":
            time.sleep(0.05)
        client.command(M.MAV_CMD_DO_SET_SERVO, 1, 2000)
        time.sleep(0.3)
    assert vehicle.error is None and vehicle.handler_errors == []
    log = open_log(log_path)
    names = {t.name for t in log.topics}
    assert {"vehicle_attitude", "vehicle_local_position", "vehicle_status", "arm_state",
            "trajectory_setpoint", "actuator_motors", "vehicle_angular_velocity",
            "vehicle_attitude_setpoint"} <= names
    att_sp = log.frame("vehicle_attitude_setpoint")  # recorded while flying, from the controller
    q_d = att_sp[["q_d[0]", "q_d[1]", "q_d[2]", "q_d[3]"]].to_numpy()
    assert abs((q_d**2).sum(axis=1) - 1.0).max() < 1e-5
    assert att_sp.index[0] > 0 and (att_sp["thrust_body[2]"] < 0).all()  # thrust points up (-z)
    pos = log.frame("vehicle_local_position")
    assert pos["z"].min() < -2.0 and abs(pos["z"].iloc[0]) < 0.01  # took off from the ground
    assert abs(pos.index[-1] - vehicle.t_s) < 0.05  # time base: simulated seconds since boot
    status = log.frame("vehicle_status")
    assert set(status["arming_state"]) == {1, 2} and 17 in set(status["nav_state"])  # TAKEOFF
    arm = log.frame("arm_state")
    assert arm["servo_pulse_us[0]"].iloc[-1] == 2000
    assert arm["alpha_rad"].iloc[-1] > 1.0  # the arm swung towards +90 deg
    q = log.frame("vehicle_attitude")[["q[0]", "q[1]", "q[2]", "q[3]"]].to_numpy()
    assert abs((q**2).sum(axis=1) - 1.0).max() < 1e-5
    assert log.parameters["MIS_TAKEOFF_ALT"] == 2.5 and log.parameters["MAV_SYS_ID"] == 1
    texts = list(log.messages["text"])  # STATUSTEXTs, as PX4's logged messages
    assert "Armed by external command" in texts
    assert log.messages.set_index("text").loc["Armed by external command", "level"] == "INFO"
    raw = raw_mavlink(log_path)
    assert "COMMAND_LONG" in raw["/mavlink/api/rx"]
    assert {"HEARTBEAT", "COMMAND_ACK", "ATTITUDE", "GLOBAL_POSITION_INT"} <= set(
        raw["/mavlink/api/tx"])


def test_killed_sim_leaves_a_readable_log(tmp_path, capsys):
    log_path = tmp_path / "killed.mcap"
    proc = subprocess.Popen(
        [str(FLATUAV), "sim", "--api-port", "0", "--no-gcs", "--api-remote",
         f"127.0.0.1:{free_udp_port()}", "--speed", "5", "-o", str(log_path)],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and (not log_path.exists()
                                               or log_path.stat().st_size < 20_000):
            time.sleep(0.1)
        time.sleep(1.2)  # at least one more flush (every second)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    log = open_log(log_path)
    status = log.frame("vehicle_status")
    assert len(status) > 100  # > 2 s of simulated time at 50 Hz
    assert (status.index.to_series().diff().dropna() > 0).all()
    assert log.incomplete and log.recording.startswith("incomplete recording (flatuav sim")
    assert not [p for p in tmp_path.iterdir() if "partial" in p.name]
    assert main(["info", str(log_path)]) == 0
    shown = capsys.readouterr().out
    assert "incomplete recording" in shown and "vehicle_status" in shown


def test_interrupted_sim_keeps_a_closed_log_and_names_it(tmp_path):
    log_path = tmp_path / "stopped.mcap"
    proc = subprocess.Popen(
        [str(FLATUAV), "sim", "--api-port", "0", "--no-gcs", "--api-remote",
         f"127.0.0.1:{free_udp_port()}", "--speed", "5", "-o", str(log_path)],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and not log_path.exists():  # renamed once running
            time.sleep(0.05)
        time.sleep(0.5)
    finally:
        proc.send_signal(signal.SIGINT)
        err = proc.communicate(timeout=30)[1]
    assert proc.returncode == 130
    last = err.strip().splitlines()[-1]
    assert last.startswith("error: interrupted by SIGINT: kept ") and str(log_path) in last
    log = open_log(log_path)
    assert log.incomplete and log.recording.startswith("incomplete recording (interrupted by SIGINT at t=")
    assert "closed by the recorder" in log.recording
    assert len(log.frame("vehicle_status")) > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["stopped.mcap"]


def test_sim_cli_runs_for_a_duration_and_records(tmp_path):
    out = tmp_path / "cli.mcap"
    out.write_bytes(b"an earlier run")  # replaced: the run started
    code = main(["sim", "--duration", "2", "--lockstep", "--api-port", "0", "--no-gcs",
                 "--api-remote", f"127.0.0.1:{free_udp_port()}", "-o", str(out)])
    assert code == 0
    log = open_log(out)
    status = log.frame("vehicle_status")
    assert len(status) == 100 and abs(status.index[-1] - 2.0) < 1e-6
    assert log.recording == "complete (end of run)" and not log.incomplete
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cli.mcap"]


def test_sim_cli_bad_input(tmp_path, capsys):
    assert main(["sim", "--speed", "0", "-o", str(tmp_path / "a.mcap")]) == 2
    assert "--speed" in capsys.readouterr().err
    assert main(["sim", "--api-remote", "localhost", "-o", str(tmp_path / "b.mcap")]) == 2
    assert "--api-remote" in capsys.readouterr().err
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        port = busy.getsockname()[1]
        old = tmp_path / "c.mcap"
        old.write_bytes(b"yesterday's flight")
        assert main(["sim", "--api-port", str(port), "--no-gcs", "--duration", "1",
                     "-o", str(old)]) == 3  # run time (VehicleError)
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "cannot bind" in err and "no log written" in err
    assert old.read_bytes() == b"yesterday's flight"  # a failed start keeps the previous log
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.mcap"]


def test_hil_that_px4_never_joins_keeps_the_previous_log(tmp_path, capsys):
    old = tmp_path / "old.mcap"
    old.write_bytes(b"yesterday's flight")
    with socket.socket() as probe:  # a TCP port that was free a moment ago
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    assert main(["hil", "--port", str(port), "--connect-timeout", "0.3", "-o", str(old)]) == 3
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert len(err) == 1 and "no PX4 connected" in err[0] and "no log written" in err[0]
    assert old.read_bytes() == b"yesterday's flight"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.mcap"]
