"""tlogs of any MAVLink autopilot: which sender is the vehicle, --system, modes named as the
autopilot names them, ATTITUDE as vehicle_attitude, MAVLink 1 and 2 in one file, damage.

Real logs from other people's vehicles (../shared/data/mavlink, MANIFEST.tsv) and a two-vehicle
tlog written here with pymavlink's encoder (tests/logs/make_tlog.py); numbers are compared with
pymavlink reading the same file itself.
"""

from __future__ import annotations

import csv
import importlib.util
import json
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from flatuav import logs
from flatuav.cli import main
from flatuav.frames import quaternion_to_euler

_spec = importlib.util.spec_from_file_location("make_tlog", Path(__file__).parent / "make_tlog.py")
make_tlog = sys.modules.setdefault("make_tlog", importlib.util.module_from_spec(_spec))
_spec.loader.exec_module(make_tlog)


def manifest(sample_data: Path) -> dict[str, dict[str, str]]:
    """MANIFEST.tsv of the MAVLink sample logs, by file name."""
    with (sample_data / "mavlink" / "MANIFEST.tsv").open() as handle:
        return {row["filename"]: row for row in csv.DictReader(handle, delimiter="\t")}


def pymavlink_messages(path: Path) -> list:
    """Every message pymavlink itself reads from a tlog (its own framing and dialect)."""
    connection = mavutil.mavlink_connection(str(path), dialect="all")
    out = []
    while (message := connection.recv_msg()) is not None:
        if message.get_type() != "BAD_DATA":
            out.append(message)
    connection.close()
    return out


@pytest.fixture(scope="module")
def two_vehicles(tmp_path_factory) -> tuple[Path, dict]:
    path = tmp_path_factory.mktemp("tlog") / "two_vehicles.tlog"
    return path, make_tlog.write_two_vehicle_tlog(path)


# -- which sender is the vehicle (real logs) -------------------------------------------------
@pytest.mark.parametrize("name, system, what, others", [
    ("cleverml__2013-10-13_16-58-51.tlog", 1, "ArduPilot quadrotor",
     ["51.68 telemetry radio (no HEARTBEAT)", "255.190 ground station"]),
    ("afrlpx4__mav.tlog", 1, "PX4 fixed wing", ["255.230 ground station"]),
    ("bomav__20211202-132614.tlog", 10, "ArduPilot quadrotor", []),
])
def test_the_vehicle_is_the_autopilot_not_the_ground_station(sample_data, capsys, name, system,
                                                             what, others):
    path = sample_data / "mavlink" / name
    log = logs.open_log(path)
    assert (log.vehicle.system, log.vehicle.what) == (system, what)
    assert log.info["mav_autopilot"] != 8 and log.info["mav_type"] != 6  # not the GCS's HEARTBEAT
    # the MANIFEST's count of the vehicle's HEARTBEATs (apA/typeT:N), read independently
    beats = dict(part.split(":") for part in manifest(sample_data)[name]["what"].split(
        "HEARTBEAT ")[1].split(";")[0].split(","))
    key = f"ap{log.info['mav_autopilot']}/type{log.info['mav_type']}"
    assert len(log.frame("HEARTBEAT")) == int(beats[key])
    assert main(["info", str(path)]) == 0
    printed = capsys.readouterr().out
    assert f"system {system} ({what}, component 1), the only vehicle" in printed
    for other in others:
        assert other in printed


def test_report_header_names_the_vehicle_and_its_modes(sample_data, tmp_path, capsys):
    path = sample_data / "mavlink" / "cleverml__2013-10-13_16-58-51.tlog"
    out, summary = tmp_path / "r.html", tmp_path / "r.json"
    assert main(["report", str(path), "-o", str(out), "--json", str(summary),
                 "--figures", str(tmp_path / "fig")]) == 0
    assert "vehicle: system 1 (ArduPilot quadrotor" in capsys.readouterr().err
    doc = json.loads(summary.read_text())
    assert doc["summary"]["vehicle"] == "ArduPilot quadrotor, system 1"
    # the modes pymavlink names from the vehicle's own HEARTBEATs (mode_string_v10)
    expected = {mavutil.mode_string_v10(m) for m in pymavlink_messages(path)
                if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1}
    assert {p["name"] for p in doc["phases"]} == expected == {"STABILIZE", "LOITER", "AUTO"}
    assert {(p["name"], p["nav_state"]) for p in doc["phases"]} == {
        ("STABILIZE", 15), ("LOITER", 2), ("AUTO", 3)}
    assert doc["window_reason"] == "Mission phase"  # AUTO is related to PX4's Mission
    assert not any("no vehicle_attitude" in n for n in doc["notes"])
    page = out.read_text()
    assert "<td>AUTO</td><td>Mission (3)</td>" in page.replace("\n", "")


def test_attitude_from_euler_when_there_is_no_quaternion(sample_data):
    path = sample_data / "mavlink" / "phoenix__2018-09-17_16-44-06.tlog"
    log = logs.open_log(path)
    assert not log.has("ATTITUDE_QUATERNION")
    q = log.frame("vehicle_attitude")[[f"q[{i}]" for i in range(4)]].to_numpy(np.float64)
    reference = np.array([(m.roll, m.pitch, m.yaw) for m in pymavlink_messages(path)
                          if m.get_type() == "ATTITUDE" and m.get_srcSystem() == 1])
    assert len(q) == len(reference) == int(manifest(sample_data)[path.name]["what"].split(
        "ATTITUDE ")[1].split(",")[0])
    rpy = quaternion_to_euler(q)
    assert np.allclose(rpy[:, :2], reference[:, :2], atol=1e-5)
    assert np.allclose(np.angle(np.exp(1j * (rpy[:, 2] - reference[:, 2]))), 0.0, atol=1e-5)
    # the vehicle rebooted once in this log (time_boot_ms restarts): one clock, not two
    assert log.info["vehicle_boots"] == 2
    assert np.all(np.diff(log.frame("ATTITUDE").index.to_numpy()) > -1.0)


def test_every_message_of_every_dialect_read_as_pymavlink_reads_it(sample_data):
    for name in ("phoenix__2018-09-17_16-44-06.tlog", "bomav__20211202-132614.tlog"):
        path = sample_data / "mavlink" / name
        log = logs.open_log(path)
        theirs = Counter((m.get_srcSystem(), m.get_srcComponent(), m.get_type())
                         for m in pymavlink_messages(path) if not m.get_type().startswith("UNK"))
        ours = Counter()
        for (system, component), kinds in log.data.by_source.items():
            for kind, (times, _messages) in kinds.items():
                ours[(system, component, kind)] = len(times)
        assert ours == theirs
        assert log.has("AHRS2")  # ArduPilot's own dialect message
        assert sum(log.data.packets.versions.values()) == int(
            manifest(sample_data)[name]["what"].split(" msgs/")[0].split("; ")[-1])
    assert "MAVLink 1: 29474 packets, MAVLink 2: 1 packets" in logs.open_log(
        sample_data / "mavlink" / "phoenix__2018-09-17_16-44-06.tlog").info["mavlink_versions"]


# -- several vehicles, --system (a tlog written here) ----------------------------------------
def test_two_vehicles_lowest_by_default_and_the_output_says_so(two_vehicles, capsys):
    path, sent = two_vehicles
    log = logs.open_log(path)
    assert log.vehicle.system == 1 and log.vehicle.what == "PX4 quadrotor"
    assert "the lowest of 2 vehicles (systems 1, 2); --system N reads another" in log.vehicle_choice
    # MAVLink 1 (system 2, the GCS) and MAVLink 2 (system 1) frames, every packet read
    assert log.data.packets.versions == Counter({1: 460, 2: 460})
    assert len(log.frame("ATTITUDE_QUATERNION")) == sent["px4"].sent["ATTITUDE_QUATERNION"]
    assert len(log.frame("sys2_comp1/AHRS2")) == sent["ardupilot"].sent["AHRS2"]
    assert len(log.frame("sys255_comp190/RC_CHANNELS_OVERRIDE")) == 20
    status = log.frame("vehicle_status")
    assert len(status) == 20  # the vehicle's HEARTBEATs only: not the GCS's, gimbal's, companion's
    assert status["flight_mode"].tolist() == ["Mission"] * 10 + ["Offboard"] * 10
    assert (status["arming_state"].to_numpy() == 2).sum() == 15
    assert main(["info", str(path)]) == 0
    printed = capsys.readouterr().out
    for line in ("1.191 companion computer", "1.154 gimbal", "255.190 ground station",
                 "another vehicle (--system 2)"):
        assert line in printed


def test_system_picks_the_other_vehicle_and_names_its_modes(two_vehicles, tmp_path, capsys):
    path, sent = two_vehicles
    log = logs.open_log(path, system=2)
    assert log.vehicle.what == "ArduPilot quadrotor"
    assert "chosen with --system 2" in log.vehicle_choice
    status = log.frame("vehicle_status")
    assert status["flight_mode"].tolist() == ["LOITER"] * 8 + ["GUIDED"] * 6 + ["AUTO"] * 6
    assert status["custom_mode"].tolist()[8:15] == [make_tlog.COPTER_GUIDED] * 6 + [make_tlog.COPTER_AUTO]
    assert set(status["nav_state"]) == {2, 14, 3}
    att = log.frame("vehicle_attitude")  # from ATTITUDE: this vehicle sends no quaternion
    euler = quaternion_to_euler(att[[f"q[{i}]" for i in range(4)]].to_numpy(np.float64))
    raw = log.frame("ATTITUDE")
    assert np.allclose(euler[:, 0], raw["roll"], atol=1e-6)
    assert np.allclose(att.index.to_numpy(), raw["time_boot_ms"].to_numpy() / 1e3)
    assert len(log.frame("AHRS2")) == sent["ardupilot"].sent["AHRS2"]
    out = tmp_path / "two.mcap"
    assert main(["convert", str(path), "-o", str(out), "--system", "2", "-q"]) == 0
    assert "chosen with --system 2" in capsys.readouterr().out
    converted = logs.open_log(out)
    assert converted.vehicle.system == 2
    for topic in ("vehicle_status", "vehicle_attitude", "AHRS2", "sys1_comp1/ATTITUDE"):
        a, b = log.frame(topic), converted.frame(topic)
        assert a.index.equals(b.index), topic
        for column in a.columns:
            assert list(map(str, a[column])) == list(map(str, b[column])), (topic, column)
    rrd = tmp_path / "two.rrd"
    assert main(["replay", str(path), "--system", "2", "--save", str(rrd)]) == 0
    printed = capsys.readouterr().out
    assert "chosen with --system 2" in printed
    assert f"plots/attitude/roll: {sent['ardupilot'].sent['ATTITUDE']} samples" in printed
    # the other vehicle of the same MCAP, on its own clock as the tlog reader gives it
    first, again = logs.open_log(path, system=1), logs.open_log(out, system=1)
    for topic in ("vehicle_attitude", "HEARTBEAT", "sys2_comp1/ATTITUDE"):
        assert np.array_equal(first.frame(topic).index, again.frame(topic).index), topic


@pytest.mark.parametrize("system, message", [
    (255, "--system 255 is not a vehicle (255.190 ground station); vehicles in this log: "
          "1.1 PX4 quadrotor, 2.1 ArduPilot quadrotor"),
    (7, "--system 7: no MAVLink system 7 in this log"),
])
def test_system_that_is_not_a_vehicle_is_one_line_exit_2(two_vehicles, tmp_path, capsys, system,
                                                          message):
    path, _sent = two_vehicles
    for argv in (["info", str(path)], ["report", str(path), "-o", str(tmp_path / "r.html")],
                 ["replay", str(path), "--save", str(tmp_path / "r.rrd")],
                 ["convert", str(path), "-o", str(tmp_path / "c.mcap")]):
        assert main([*argv, "--system", str(system)]) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, err
    assert not list(tmp_path.iterdir())


def test_system_on_a_single_vehicle_log_must_be_its_own(sample_data, capsys):
    ulog = sample_data / "ulog" / "pyulog__sample.ulg"
    assert main(["info", str(ulog), "--system", "1"]) == 0
    capsys.readouterr()
    assert main(["info", str(ulog), "--system", "3"]) == 2
    assert "written by one vehicle, MAVLink system 1" in capsys.readouterr().err


# -- damage ----------------------------------------------------------------------------------
def test_damaged_tlog_keeps_every_whole_record_and_says_what_was_skipped(two_vehicles, tmp_path):
    path, _sent = two_vehicles
    data = path.read_bytes()
    whole = logs.open_log(path).data.packets
    cut = int(len(data) * 0.4)
    cut = cut - (cut % 7)
    damaged = tmp_path / "damaged.tlog"
    damaged.write_bytes(data[:cut] + b"\x00\xfd\x33garbage bytes" * 5 + data[cut:-9])
    log = logs.open_log(damaged)
    packets = log.data.packets
    # the record the garbage landed in and the last one are lost; every other is read
    assert len(whole.packets) - 2 <= len(packets.packets) < len(whole.packets)
    kept = set(packets.packets)
    assert sum(p in kept for p in whole.packets) == len(packets.packets)
    assert any("bytes skipped" in p for p in log.problems)
    assert any("truncated: the last" in p for p in log.problems)
    # one line per problem on the CLI, no pymavlink noise, exit 0
    result = subprocess.run([sys.executable, "-m", "flatuav", "info", str(damaged)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0 and result.stderr == "", result.stderr
    assert "bytes skipped" in result.stdout


def test_not_a_tlog_is_one_line(tmp_path, capsys):
    path = tmp_path / "noise.tlog"
    path.write_bytes(bytes(range(256)) * 8)
    assert main(["info", str(path)]) == 2
    err = capsys.readouterr().err
    assert "no MAVLink record found" in err and len(err.strip().splitlines()) == 1


def test_px4_tlog_still_reads_its_setpoints(sample_data, tmp_path):
    path = sample_data / "tlog" / "px4_sih_mission.tlog"
    log = logs.open_log(path)
    assert log.vehicle.what == "PX4 quadrotor"
    assert {"Mission", "Offboard", "Hold", "Land"} <= set(log.frame("vehicle_status")["flight_mode"])
    assert log.has("trajectory_setpoint") and log.has("vehicle_attitude_setpoint")
    shutil.copy(path, tmp_path / "x.tlog")  # a copy in tmp (never into the repository)
    assert logs.open_log(tmp_path / "x.tlog").frame("vehicle_local_position").equals(
        log.frame("vehicle_local_position"))
