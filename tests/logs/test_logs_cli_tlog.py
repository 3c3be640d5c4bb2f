"""CLI (convert, info) through flatuav.cli.main, and the MAVLink tlog path (pymavlink)."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink import mavutil

from flatuav import logs
from flatuav.cli import main


def test_convert_and_info_report_damage(sample_data, tmp_path, capsys) -> None:
    source = sample_data / "ulog" / "pyulog__sample_2016_orig.ulg"
    out = tmp_path / "flight.mcap"
    assert main(["convert", str(source), "-o", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "@1081257 truncated message at end of file: 84 of 134 bytes present" in printed
    assert main(["info", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "vehicle_attitude" in printed and "truncated message" in printed


@pytest.mark.parametrize("content, message", [
    (b"", "empty file"),
    (b"definitely not a log " * 3, "not a ULog file"),
    (b"ULog\x01\x12\x35\x01" + bytes(8), "header only"),
])
def test_bad_input_is_one_line_exit_2(tmp_path, capsys, content, message) -> None:
    path = tmp_path / "bad.ulg"
    path.write_bytes(content)
    assert main(["convert", str(path), "-o", str(tmp_path / "x.mcap"), "-q"]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert main(["info", str(path)]) == 2


def test_utc_option_shifts_log_time_or_says_why_not(sample_data, tmp_path, capsys) -> None:
    source = sample_data / "ulog" / "pyulog__sample.ulg"  # bench log: no GPS fix
    assert main(["convert", str(source), "-o", str(tmp_path / "u.mcap"), "--utc", "-q"]) == 0
    assert "no GPS UTC time" in capsys.readouterr().out


def test_utc_option_uses_gps_time(sample_data, tmp_path) -> None:
    from mcap.reader import make_reader
    from pyulog import ULog

    source = sample_data / "ulog" / "foxmcap__test_ulog.ulg"
    gps = ULog(str(source), message_name_filter_list=["vehicle_gps_position"]).data_list[0].data
    valid = gps["time_utc_usec"] > 0
    offset = int(np.median(gps["time_utc_usec"][valid].astype(np.int64)
                           - gps["timestamp"][valid].astype(np.int64)))
    out = tmp_path / "utc.mcap"
    assert main(["convert", str(source), "-o", str(out), "--utc", "-q"]) == 0
    with out.open("rb") as handle:
        reader = make_reader(handle)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        _s, _c, message = next(reader.iter_messages(topics=["/fmu/out/vehicle_gps_position"]))
    assert meta["ulog.header"]["log_time_base"] == "utc"
    stamp = int.from_bytes(message.data[4:12], "little")  # first field: uint64 timestamp
    assert message.log_time == (stamp + offset) * 1000
    log = logs.open_log(out)  # frames stay indexed by boot time
    assert log.frame("vehicle_gps_position").index[0] == stamp / 1e6


def test_tlog_topics_frames_and_conversion(sample_data, tmp_path) -> None:
    path = sample_data / "tlog" / "px4_sih_mission.tlog"
    reference = mavutil.mavlink_connection(str(path), dialect="development")
    expected = []
    packets = 0
    while (message := reference.recv_msg()) is not None:
        packets += message.get_type() != "BAD_DATA"
        if message.get_type() == "LOCAL_POSITION_NED":
            expected.append((message.time_boot_ms, message.x, message.z))
    log = logs.open_log(path)
    assert log.format == "tlog"
    position = log.frame("vehicle_local_position")
    assert len(position) == len(expected)
    assert np.array_equal(position["timestamp"].to_numpy(), [e[0] * 1000 for e in expected])
    assert np.array_equal(position["z"].to_numpy(), np.array([e[2] for e in expected], np.float32))
    attitude = log.frame("vehicle_attitude")
    norms = np.linalg.norm(attitude[[f"q[{i}]" for i in range(4)]].to_numpy(), axis=1)
    assert np.allclose(norms, 1.0, atol=1e-4)
    out = tmp_path / "tlog.mcap"
    assert main(["convert", str(path), "-o", str(out), "-q"]) == 0
    converted = logs.open_log(out)
    for topic in ("vehicle_local_position", "ATTITUDE_TARGET", "HEARTBEAT"):
        a, b = log.frame(topic), converted.frame(topic)
        for column in a.columns:
            assert a[column].to_numpy().tobytes() == b[column].to_numpy().astype(
                a[column].dtype).tobytes(), (topic, column)
    raw = converted.frame("/mavlink/raw")
    assert len(raw) == packets  # every packet kept byte for byte, even undecodable types
    assert raw["data"].iloc[0][:1] in (b"\xfd", b"\xfe")  # MAVLink v2 / v1 start byte
