"""The PX4 SITL bridge against a PX4 stand-in built from our own autopilot, over real TCP and
real MAVLink: lockstep timing, message rates, units, a hover flown through PX4's protocol, and
what happens when PX4 does not come, dies, or is not there."""

from __future__ import annotations

import os
import stat
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from pymavlink.dialects.v20 import common as M

from flatuav.cli import main
from flatuav.errors import InputError
from flatuav.hil.bridge import BridgeConfig, HilBridge
from flatuav.hil.bridge.server import BridgeError
from flatuav.hil.bridge.standin import Px4StandIn
from flatuav.logs import open_log


def run_in_thread(bridge: HilBridge) -> tuple[threading.Thread, dict]:
    result: dict = {}

    def target() -> None:
        try:
            result["stats"] = bridge.run()
        except BaseException as exc:  # handed to the test
            result["error"] = exc

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    return thread, result


def serve_standin(bridge: HilBridge) -> tuple[threading.Thread, dict, Px4StandIn, threading.Thread]:
    """``bridge`` running (:func:`run_in_thread`) with a PX4 stand-in connected and answering on a
    thread of its own for up to 60 s: (bridge thread, its result, the stand-in, its thread)."""
    thread, result = run_in_thread(bridge)
    standin = Px4StandIn("127.0.0.1", bridge.port)
    standin.connect()
    serving = threading.Thread(target=standin.run, args=(60.0,), daemon=True)
    serving.start()
    return thread, result, standin, serving


def test_hover_through_px4_protocol_in_lockstep(tmp_path):
    log_path = tmp_path / "hil.mcap"
    bridge = HilBridge(BridgeConfig(port=0, speed=0, duration_s=6.0, connect_timeout_s=20,
                                    record=log_path))
    thread, result = run_in_thread(bridge)
    standin = Px4StandIn("127.0.0.1", bridge.port, target_ned_m=(0.0, 0.0, -2.0))
    standin.connect()
    report = standin.run(60.0)
    thread.join(30)
    assert "error" not in result, result
    stats = result["stats"]
    # lockstep: one HIL_SENSOR per 4 ms step, one HIL_ACTUATOR_CONTROLS answer per step after
    # PX4's outputs start (0.1 s), time strictly increasing in 4000 us steps
    assert stats.sensor_msgs == report.sensors == stats.steps == 1500
    assert report.min_dt_us == report.max_dt_us == 4000 and report.time_errors == 0
    assert report.first_time_us == 4000 and report.last_time_us == 6_000_000
    assert stats.actuator_msgs == report.actuator_sent == 1500 - 24
    assert 0.1 <= stats.lockstep_started_s <= 0.12  # PX4 answers from ~0.1 s; until then the
    # simulator does not wait, so the first answer may land a step or two later
    # message groups and rates
    assert report.incomplete_groups == 0
    assert set(report.groups_seen) == {"accel", "gyro", "mag", "baro"}
    assert report.gps / 6.0 >= 5.0
    assert stats.state_interval_s == pytest.approx(0.005)  # PX4 asked for 200 Hz ground truth
    assert report.states / 6.0 == pytest.approx(200.0, rel=0.02)
    assert report.rest_accel_z == pytest.approx(-9.81, abs=0.1)  # specific force at rest
    # the stand-in's SM-PID flew the plant to 2 m through the iris motor outputs
    z = bridge.plant.state.position_ned_m[2]
    assert z == pytest.approx(-2.0, abs=0.1)
    assert stats.armed_steps > 1000
    log = open_log(log_path)
    truth = log.frame("vehicle_local_position_groundtruth")
    assert truth["z"].iloc[0] == 0.0 and truth["z"].iloc[-1] == pytest.approx(-2.0, abs=0.1)
    outputs = log.frame("actuator_outputs_sim")
    hover = outputs[outputs.index > 5.0][[f"output[{i}]" for i in range(4)]].to_numpy()
    assert np.all((hover > 0.3) & (hover < 0.9))
    raw_types = set()
    parser = M.MAVLink(None)
    with log_path.open("rb") as fh:
        for _s, _channel, message in make_reader(fh).iter_messages(topics=["/mavlink/hil/tx"]):
            raw_types |= {m.get_type() for m in parser.parse_buffer(message.data) or []}
    assert {"HIL_SENSOR", "HIL_GPS", "HIL_STATE_QUATERNION"} <= raw_types


@pytest.mark.parametrize("close", ["fin", "reset"])
def test_px4_dying_mid_run_is_reported_and_log_closed(tmp_path, close):
    # a dying process's socket ends with FIN, or with RST when bytes were still unread (a loaded
    # machine): both are "PX4 closed the connection", not a network failure
    import socket
    import struct

    log_path = tmp_path / "died.mcap"
    bridge = HilBridge(BridgeConfig(port=0, speed=0, connect_timeout_s=20, record=log_path))
    thread, result = run_in_thread(bridge)
    standin = Px4StandIn("127.0.0.1", bridge.port)
    standin.connect()
    if close == "reset":
        standin.sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    standin.run(60.0, exit_after_s=1.0)
    thread.join(30)
    err = result.get("error")
    assert isinstance(err, BridgeError) and "closed the connection" in str(err), err
    assert close == "fin" or "reset" in str(err), err  # a plain close may reset too (bytes unread)
    assert "t=1.0" in str(err)
    log = open_log(log_path)
    assert not log.problems
    truth = log.frame("vehicle_attitude_groundtruth")
    assert truth.index[-1] == pytest.approx(1.0, abs=0.01)


def test_px4_dying_while_a_client_holds_its_clock_is_reported_at_once(tmp_path):
    """A client holding PX4's clock (HilBridge.run_until) waits for PX4 between two steps, when
    PX4 sends nothing: PX4 closing its connection then is its death, reported as such, not as the
    client's hold running out 30 s (wall) later."""
    import socket

    bridge = HilBridge(BridgeConfig(port=0, speed=0, connect_timeout_s=20))
    thread, result, standin, serving = serve_standin(bridge)
    bridge.run_until(0.5)
    assert bridge.wait_until(0.5, 20.0) and bridge.parked_s == pytest.approx(0.5)
    standin.sock.shutdown(socket.SHUT_RDWR)  # PX4's end of the connection closes
    thread.join(10)
    err = result.get("error")
    assert isinstance(err, BridgeError), result
    assert "closed the connection while its clock was held" in str(err) and "t=0.500" in str(err), err
    serving.join(10)


def test_a_client_waiting_on_the_clock_is_woken_by_the_bridge_not_by_polling():
    """HilBridge.wait_until is a notified wait: it returns once the free-running clock passes the
    time asked for, and at once when the bridge stops, never after its own (long) timeout."""
    import time

    bridge = HilBridge(BridgeConfig(port=0, speed=0, connect_timeout_s=20))
    thread, result, standin, serving = serve_standin(bridge)
    waiters: dict[str, tuple[bool, float, float]] = {}

    def wait(name: str, t_s: float) -> None:
        ok = bridge.wait_until(t_s, 60.0)
        waiters[name] = (ok, bridge.t_s, time.monotonic())

    early, late = (threading.Thread(target=wait, args=(name, t)) for name, t in (("1 s", 1.0), ("never", 1e6)))
    early.start()
    late.start()
    early.join(30)
    ok, t_woken, _ = waiters["1 s"]
    assert ok and t_woken >= 1.0 - 1e-9  # no hold: the clock ran on, the waiter saw it pass
    assert late.is_alive()  # the later waiter still waits (woken too, it waited again)
    stopped = time.monotonic()
    bridge.stop()
    late.join(30)
    ok, _, woken = waiters["never"]
    assert not ok and woken - stopped < 2.0  # the stop woke it, not its 60 s timeout
    thread.join(10)
    assert "error" not in result, result
    serving.join(10)


def test_px4_that_stops_answering_in_lockstep_is_reported_after_the_step_timeout():
    """PX4 connected and in lockstep that sends no HIL_ACTUATOR_CONTROLS for step_timeout_s
    (its connection still open) ends the run with a stall error, after that long and not much
    later (the kernel's receive timeout on the connection)."""
    import socket
    import time

    bridge = HilBridge(BridgeConfig(port=0, speed=0, connect_timeout_s=20, step_timeout_s=0.5))
    thread, result = run_in_thread(bridge)
    px4 = socket.create_connection(("127.0.0.1", bridge.port), timeout=10)
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.robust_parsing = True
    try:
        sensor_us = None
        while sensor_us is None:  # one answer to a HIL_SENSOR: lockstep begins
            for msg in mav.parse_buffer(px4.recv(65536)) or []:
                if msg.get_type() == "HIL_SENSOR":
                    sensor_us = msg.time_usec
        px4.sendall(mav.hil_actuator_controls_encode(sensor_us, [0.0] * 16, 0, 0).pack(mav))
        silent_from = time.monotonic()
        thread.join(10)  # then nothing more
        waited = time.monotonic() - silent_from
    finally:
        px4.close()
    err = result.get("error")
    assert isinstance(err, BridgeError) and "sent no HIL_ACTUATOR_CONTROLS for 0.5 s (stalled)" in str(err), result
    assert 0.45 <= waited < 3.0, waited


def test_no_px4_within_timeout(tmp_path):
    bridge = HilBridge(BridgeConfig(port=0, connect_timeout_s=0.3, record=tmp_path / "n.mcap"))
    with pytest.raises(BridgeError, match="no PX4 connected .* within 0.3 s"):
        bridge.run()
    assert open_log(tmp_path / "n.mcap").topics == []  # a valid, empty log


def test_px4_not_found(tmp_path):
    with pytest.raises(InputError, match="PX4 not found"):
        HilBridge(BridgeConfig(port=0, px4_dir=tmp_path / "nope"))
    with pytest.raises(InputError, match="make px4_sitl_default"):
        HilBridge(BridgeConfig(port=0, px4_dir=tmp_path))
    assert main(["hil", "--px4", str(tmp_path / "nope"), "-o", str(tmp_path / "x.mcap")]) == 2


def fake_px4_tree(root: Path, *standin_args: str) -> Path:
    """A PX4-Autopilot tree whose SITL binary is our stand-in (PX4's flags are accepted)."""
    bin_dir = root / "build" / "px4_sitl_default" / "bin"
    bin_dir.mkdir(parents=True)
    (root / "build" / "px4_sitl_default" / "etc").mkdir()
    script = bin_dir / "px4"
    script.write_text("#!/bin/sh\nexec " + sys.executable + " -m flatuav.hil.bridge.standin "
                      + " ".join(standin_args) + ' "$@"\n')
    script.chmod(script.stat().st_mode | stat.S_IXUSR)
    return root


def test_px4_dir_starts_sitl_in_fresh_folder(tmp_path):
    report = tmp_path / "report.json"
    tree = fake_px4_tree(tmp_path / "PX4-Autopilot", "--report", str(report), "--duration", "99")
    env_before = dict(os.environ)
    bridge = HilBridge(BridgeConfig(port=0, speed=0, duration_s=1.0, px4_dir=tree,
                                    connect_timeout_s=30, record=tmp_path / "p.mcap"))
    stats = bridge.run()
    assert stats.steps == 250 and stats.actuator_msgs == 250 - 24
    import json

    rep = json.loads(report.read_text())
    assert rep["env_autostart"] == "10016"
    assert rep["argv"][-4:] == ["-i", "0", "-d",
                                str(tree / "build" / "px4_sitl_default" / "etc")]
    assert Path(rep["cwd"]).name.startswith("flatuav-px4-0-") and Path(rep["cwd"]) != Path.cwd()
    assert dict(os.environ) == env_before


def test_px4_exiting_mid_run(tmp_path):
    tree = fake_px4_tree(tmp_path / "PX4-Autopilot", "--exit-after", "0.5")
    bridge = HilBridge(BridgeConfig(port=0, speed=0, px4_dir=tree, connect_timeout_s=30,
                                    record=tmp_path / "d.mcap"))
    with pytest.raises(BridgeError, match="PX4 exited with code 3"):
        bridge.run()
    assert open_log(tmp_path / "d.mcap").frame("arm_state").index[-1] == pytest.approx(0.5,
                                                                                       abs=0.01)


def test_hil_cli_reports_missing_px4_connection(tmp_path, capsys):
    code = main(["hil", "--port", "0", "--connect-timeout", "0.3", "-o", str(tmp_path / "c.mcap")])
    assert code == 3  # a run-time failure (VehicleError), not bad input
    assert "no PX4 connected" in capsys.readouterr().err
    assert main(["hil", "--gps-rate", "2", "-o", str(tmp_path / "g.mcap")]) == 2


@pytest.mark.parametrize("answers", ["once the clock moved", "at once", "never"])
def test_px4_silent_while_its_clock_is_held_gets_one_step_and_answers(answers, monkeypatch):
    """Seen with real PX4 at load 12-14 on 2 cores (9 of 16 campaign attempts): PX4 stopped
    answering the relay's PINGs while a client held its clock for a setpoint, and the bridge gave
    up after 30 s. After NUDGE_AFTER_S of PX4's silence the bridge lets the clock on one step and
    holds again; a PX4 that answers at once is never nudged; one that never answers ends the run
    with an error that says what the hold waited for and what the relay saw. The stand-in API link
    answers a PING once the bridge's clock has moved past the time it came in at, at once, or
    never."""
    import re
    import socket
    import time

    from flatuav.hil.bridge import server
    from flatuav.hil.bridge.px4_process import free_udp_ports
    from flatuav.hil.bridge.relay import RELAY_COMPONENT_ID, RELAY_SYSTEM_ID
    from flatuav.hil.bridge.server import NUDGE_AFTER_S, NUDGE_AGAIN_S

    monkeypatch.setattr(server, "HOLD_LIMIT_S", 3 * NUDGE_AFTER_S + 1.0)

    px4_port, partner_port = free_udp_ports(2)
    api = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    api.bind(("127.0.0.1", px4_port))
    api.settimeout(0.001)
    bridge = HilBridge(BridgeConfig(port=0, speed=0, connect_timeout_s=20, offboard_relay=True,
                                    mavlink_ports={"udp_offboard_port_local": px4_port,
                                                   "udp_offboard_port_remote": partner_port}))
    thread, result, standin, _serving = serve_standin(bridge)
    stop = threading.Event()

    def px4_api_link() -> None:  # answers PINGs as mavlink_receiver.cpp does, or only once t moved
        parser, mav, waiting = M.MAVLink(None), M.MAVLink(None, srcSystem=1, srcComponent=1), []
        while not stop.is_set():
            try:
                data, source = api.recvfrom(4096)
                waiting += [(msg, source, bridge.t_s) for msg in parser.parse_buffer(data) or []
                            if msg.get_type() == "PING"]
            except TimeoutError:
                pass
            for item in [w for w in waiting if answers == "at once" or
                         (answers == "once the clock moved" and bridge.t_s > w[2] + 1e-9)]:
                msg, source, _ = item
                api.sendto(mav.ping_encode(msg.time_usec, msg.seq, RELAY_SYSTEM_ID,
                                           RELAY_COMPONENT_ID).pack(mav), source)
                waiting.remove(item)

    serving = threading.Thread(target=px4_api_link, daemon=True)
    serving.start()
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        bridge.run_until(0.5)
        assert bridge.wait_until(0.5, 20.0)
        host, port = bridge.relay.client_url.removeprefix("udpout://").split(":")
        gcs = M.MAVLink(None, srcSystem=245, srcComponent=190)
        client.sendto(gcs.set_position_target_local_ned_encode(
            1, 1, 1, M.MAV_FRAME_LOCAL_NED, 0, 0.5, 0.25, -2.0, 0, 0, 0, 0, 0, 0, 0, 0).pack(gcs),
            (host, int(port)))
        silent_from = time.monotonic()  # PX4 leaves the setpoint's PING unanswered from here
        if answers != "at once":  # a client's hold at a time is never stepped on, PX4 silent or not
            time.sleep(NUDGE_AFTER_S + 0.5)
            assert bridge.stats.nudges_s == [] and bridge.t_s == pytest.approx(0.5)
        started = time.monotonic()
        bridge.run_until(0.6, setpoint_ned_m=(0.5, 0.25, -2.0))
        if answers == "never":  # nudged every NUDGE_AFTER_S, then the hold's limit
            thread.join(20)
            err = result.get("error")
            assert isinstance(err, BridgeError), result
            # the first step after NUDGE_AFTER_S, the next ones NUDGE_AGAIN_S apart
            assert bridge.stats.nudges_s[0] == pytest.approx(0.5)
            assert len(bridge.stats.nudges_s) >= (server.HOLD_LIMIT_S - NUDGE_AFTER_S) / NUDGE_AGAIN_S / 2
            assert re.search(r"at t=[\d.]+ s simulated .*\(waiting for PX4 to read the setpoint N 0\.500 "
                             r"E 0\.250 D -2\.000 m; PX4 last read N/E/D none; \d+ PING\(s\) unanswered "
                             r"\(for \[\(0\.5, 0\.25, -2\.0\)\]\), \d+ sent again; the client last sent "
                             r"[\d.]+ s ago, PX4 last sent never\)", str(err)), err
            return
        assert bridge.wait_until(0.6, 20.0), result
        waited = time.monotonic() - started
        assert bridge.relay.acknowledged((0.5, 0.25, -2.0))
        if answers == "once the clock moved":
            assert bridge.stats.nudges_s == [pytest.approx(0.5)]  # one step, then PX4 answered
            assert time.monotonic() - silent_from >= NUDGE_AFTER_S
        # PX4's clock when it read the setpoint (the last HIL_SENSOR's time): held, the one
        # before t = 0.5; nudged, one step later
        read_at = bridge.relay.stats.setpoints_read[-1][4]
        if answers == "once the clock moved":
            assert read_at == pytest.approx(0.5)
        else:
            assert bridge.stats.nudges_s == [] and waited < NUDGE_AFTER_S
            assert read_at == pytest.approx(0.5 - bridge.dt_s)
    finally:
        stop.set()
        client.close()
        bridge.stop()
        thread.join(10)
        serving.join(5)
        api.close()
        standin.sock.close()
