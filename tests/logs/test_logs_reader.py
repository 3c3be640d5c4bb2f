"""open_log: one FlightLog shape for ULog, converted MCAP, a synthetic ros2-bag-style MCAP
(tests/logs/make_ros2_bag.py; no real bag of PX4 could be recorded here) and crashed files."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from pyulog import ULog

from flatuav import logs
from flatuav.errors import InputError
from flatuav.logs import mcap_log
from flatuav.logs.mcap_writer import LogWriter
from flatuav.logs.px4_topics import PX4_FORMATS
from flatuav.logs.ulog_to_mcap import convert_ulog

DATA = Path(__file__).resolve().parent / "data"


def _bag_module():
    spec = importlib.util.spec_from_file_location("make_ros2_bag",
                                                  Path(__file__).parent / "make_ros2_bag.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_ulog_topics_and_frames_match_pyulog(sample_data) -> None:
    path = sample_data / "ulog" / "pyulog__sample_logging_tagged_and_default_params.ulg"
    log = logs.open_log(path)
    reference = ULog(str(path))
    assert log.format == "ulog"
    assert [(t.name, t.instance, t.count) for t in log.topics] == [
        (d.name, d.multi_id, len(d.data["timestamp"])) for d in reference.data_list]
    attitude = reference.get_dataset("vehicle_attitude").data
    frame = log.frame("vehicle_attitude")
    assert np.array_equal(frame.index.to_numpy(), attitude["timestamp"] / 1e6)
    assert frame["q[0]"].to_numpy().tobytes() == attitude["q[0]"].tobytes()
    rate = [t for t in log.topics if t.name == "vehicle_attitude"][0].rate_hz
    span = (attitude["timestamp"][-1] - attitude["timestamp"][0]) / 1e6
    assert rate == pytest.approx((len(attitude["timestamp"]) - 1) / span)
    assert list(log.frame("vehicle_attitude", fields=["q[1]"]).columns) == ["timestamp", "q[1]"]
    assert log.parameters == reference.initial_parameters
    stamps = [d.data["timestamp"] for d in reference.data_list]
    assert log.duration_s == pytest.approx(
        (max(int(t.max()) for t in stamps) - min(int(t.min()) for t in stamps)) / 1e6)
    tagged = sum(len(v) for v in reference.logged_messages_tagged.values())
    assert len(log.messages) == len(reference.logged_messages) + tagged
    assert (log.messages["tag"] >= 0).sum() == tagged
    assert log.info["sys_name"] == reference.msg_info_dict["sys_name"]
    with pytest.raises(InputError, match="no topic 'nope'"):
        log.frame("nope")
    with pytest.raises(InputError, match="no field"):
        log.frame("vehicle_attitude", fields=["nope"])


def test_converted_mcap_reads_back_like_the_ulog(sample_data, tmp_path) -> None:
    path = sample_data / "ulog" / "frrs__battery_brownout.ulg"
    out = tmp_path / "flight.mcap"
    convert_ulog(path, out)
    ulog, mcap = logs.open_log(path), logs.open_log(out)
    assert mcap.format == "mcap"
    assert [(t.name, t.instance, t.count) for t in mcap.topics] == [
        (t.name, t.instance, t.count) for t in ulog.topics]
    for topic in ulog.topics:
        a, b = ulog.frame(topic.name, topic.instance), mcap.frame(topic.name, topic.instance)
        assert np.array_equal(a.index.to_numpy(), b.index.to_numpy())  # same (file) order
        for column in a.columns:
            if "_padding" in column:
                continue
            assert a[column].to_numpy().tobytes() == b[column].to_numpy().tobytes(), (
                topic.name, column)
    assert mcap.parameters == ulog.parameters
    assert mcap.messages.equals(ulog.messages)
    assert mcap.parameter_changes.equals(ulog.parameter_changes)
    assert mcap.info["sys_name"] == ulog.info["sys_name"]


def test_reading_one_topic_decompresses_only_its_chunks(sample_data, tmp_path, monkeypatch) -> None:
    out = tmp_path / "big.mcap"
    convert_ulog(sample_data / "ulog" / "px4sih__mission_offboard.ulg", out)
    log = logs.open_log(out)
    calls = []
    real = mcap_log._decompress
    monkeypatch.setattr(mcap_log, "_decompress", lambda *a: calls.append(1) or real(*a))
    status = log.frame("vehicle_status")
    total_chunks = len({c for d in log._channels.values() for c, _o in d.chunks})
    assert len(status) == [t for t in log.topics if t.name == "vehicle_status"][0].count
    assert 0 < len(calls) < total_chunks / 2


def test_ros2_bag_of_px4_topics_uses_the_same_path() -> None:
    bag = _bag_module()
    log = logs.open_log(DATA / "px4_ros2_bag" / "px4_ros2_bag_0.mcap")
    names = {(t.name, t.instance) for t in log.topics}
    assert {("vehicle_attitude", 0), ("sensor_combined", 0), ("trajectory_setpoint", 0)} <= names
    attitude = log.frame("vehicle_attitude")
    expected = bag.attitude_samples()
    assert np.array_equal(attitude["timestamp"].to_numpy(), expected["timestamp"])
    for i in range(4):
        assert attitude[f"q[{i}]"].to_numpy().tobytes() == expected["q"][:, i].tobytes()
    assert np.allclose(attitude.index.to_numpy(), expected["timestamp"] / 1e6)
    sensors = log.frame("sensor_combined", fields=["accelerometer_m_s2[2]"])
    assert np.all(sensors["accelerometer_m_s2[2]"].to_numpy() == np.float32(-9.81))
    rosout = log.frame("/rosout")
    assert list(rosout["msg"]) == ["offboard node started", "arming", "switching to offboard"]


def test_crashed_writer_file_is_recovered(tmp_path) -> None:
    path = tmp_path / "crash.mcap"
    writer = LogWriter(path)
    arm = writer.topic("arm_state", PX4_FORMATS["arm_state"])
    writer.write_batch(arm, {"timestamp": np.arange(1, 501) * 1000,
                             "alpha_rad": np.linspace(0, 1, 500, dtype=np.float32)})
    writer.flush()
    writer._stream.flush()  # the process dies here: no summary, no footer
    log = logs.open_log(path)
    frame = log.frame("arm_state")
    assert len(frame) == 500
    assert frame["alpha_rad"].to_numpy()[-1] == np.float32(1.0)
    assert "recovered 500 messages" in log.problems[-1]


@pytest.mark.parametrize("name, content, message", [
    ("empty.mcap", b"", "empty file"),
    ("text.mcap", b"this is not an mcap file", "not an MCAP file"),
    ("text.ulg", b"this is not a ulog", "not a ULog file"),
    ("what.bin", b"\x00\x01\x02", "not an ArduPilot DataFlash log"),
    ("what.xyz", b"\x00\x01\x02", "unrecognised log format"),
])
def test_bad_files(tmp_path, name, content, message) -> None:
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(InputError, match=message):
        logs.open_log(path)
    with pytest.raises(InputError, match="not found"):
        logs.open_log(tmp_path / "missing.ulg")


@pytest.mark.parametrize("topic, schema, expected", [
    ("/fmu/out/vehicle_attitude", "px4_msgs/msg/VehicleAttitude", ("vehicle_attitude", 0)),
    ("/fmu/out/actuator_outputs1", "px4_msgs/msg/ActuatorOutputs", ("actuator_outputs", 1)),
    ("/fmu/out/vehicle_status_v1", "px4_msgs/msg/VehicleStatus", ("vehicle_status", 0)),
    ("/px4_1/fmu/out/vehicle_local_position", "px4_msgs/msg/VehicleLocalPosition",
     ("vehicle_local_position", 0)),
    ("/fmu/out/vehicle_gps_position", "px4_msgs/msg/SensorGps", ("vehicle_gps_position", 0)),
    ("/fmu/in/trajectory_setpoint", "px4_msgs/msg/TrajectorySetpoint", ("trajectory_setpoint", 0)),
    ("/rosout", "rcl_interfaces/msg/Log", ("/rosout", 0)),
])
def test_uorb_names_from_uxrce_dds_topics(topic, schema, expected) -> None:
    assert mcap_log.uorb_name_instance(topic, schema, {}) == expected
    assert mcap_log.uorb_name_instance(topic, schema, {"px4.uorb_name": "x",
                                                       "px4.instance": "3"}) == ("x", 3)
