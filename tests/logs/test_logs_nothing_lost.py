"""Proof of nothing lost: every sample ULog converted to MCAP, read back with the independent
mcap / mcap_ros2 decoders (not flatuav code), equals pyulog field by field, bit for bit."""

from __future__ import annotations

import json
import os
from collections import defaultdict

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from pyulog import ULog

from flatuav.logs.ulog_to_mcap import convert_ulog


def _columns(messages: list, prefix: str = "") -> dict[str, np.ndarray]:
    """Flatten decoded ROS 2 messages into pyulog-style columns, one field at a time."""
    out: dict[str, np.ndarray] = {}
    if not messages:
        return out
    for name in messages[0].__slots__:
        values = [getattr(m, name) for m in messages]
        first = values[0]
        if hasattr(first, "__slots__"):
            out.update(_columns(values, f"{prefix}{name}."))
        elif isinstance(first, (list, tuple)) and first and hasattr(first[0], "__slots__"):
            for index in range(len(first)):
                out.update(_columns([v[index] for v in values], f"{prefix}{name}[{index}]."))
        elif isinstance(first, (list, tuple, bytes)):
            array = np.array([list(v) for v in values])
            for index in range(array.shape[1]):
                out[f"{prefix}{name}[{index}]"] = array[:, index]
        else:
            out[prefix + name] = np.array(values)
    return out


#: Messages decoded per log by mcap_ros2. Default: all of them, every message of every topic
#: compared field by field (about 20 s for the 17 sample logs). FLATUAV_PROOF_BUDGET=N decodes
#: only every k-th message of a log with more than N (counts and log times still of all).
DECODE_BUDGET = int(os.environ.get("FLATUAV_PROOF_BUDGET", 10**9))


def _read_back(path):
    decoded = defaultdict(list)
    log_times = defaultdict(list)
    with open(path, "rb") as handle:
        reader = make_reader(handle)
        summary = reader.get_summary()
        channels = {c.id: c for c in summary.channels.values()}
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        total = summary.statistics.message_count
        stride = max(1, -(-total // DECODE_BUDGET))
        factory = DecoderFactory()
        seen = defaultdict(int)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            topic = channel.topic
            log_times[topic].append(message.log_time)
            if seen[topic] % stride == 0 or topic.startswith("/ulog/"):
                decode = factory.decoder_for(channel.message_encoding, schema)
                decoded[topic].append(decode(message.data))
            seen[topic] += 1
    return channels, decoded, log_times, metadata, stride
def test_every_sample_log_survives_conversion_bit_for_bit(sample_data, tmp_path) -> None:
    logs = sorted((sample_data / "ulog").glob("*.ulg"))
    assert len(logs) >= 17
    for source in logs:
        out = tmp_path / (source.stem + ".mcap")
        report = convert_ulog(source, out, salvage=False)  # pyulog's messages exactly
        reference = ULog(str(source))
        channels, decoded, log_times, metadata, stride = _read_back(out)
        px4_topics = {c.topic for c in channels.values() if c.topic.startswith("/fmu/out/")}
        renamed = {c.topic: json.loads(c.metadata.get("px4.renamed_fields", "{}"))
                   for c in channels.values()}
        expected_topics = set()
        for data in reference.data_list:
            topic = f"/fmu/out/{data.name}" + (str(data.multi_id) if data.multi_id else "")
            expected_topics.add(topic)
            got = {renamed[topic].get(k, k): v for k, v in _columns(decoded[topic]).items()}
            count = len(data.data["timestamp"])
            times = np.array(log_times[topic], dtype=np.uint64)
            assert len(times) == count, (source.name, topic)
            # file order is kept per topic: the k-th message read back is pyulog's k-th
            stamps = data.data["timestamp"].astype(np.uint64)
            assert np.array_equal(times, stamps * np.uint64(1000)), (source.name, topic)
            rows = np.arange(0, count, stride)
            assert len(decoded[topic]) == len(rows), (source.name, topic)
            for name, values in data.data.items():
                if "_padding" in name:
                    continue  # padding is dropped from the schema by design
                mine = got[name]
                expected = values[rows]
                if mine.dtype == bool:
                    # mcap_ros2 canonicalises bool bytes to True/False; the raw byte is in the
                    # file (checked by test_logs_reader against our own reader)
                    assert np.array_equal(mine, expected != 0), (source.name, name)
                    continue
                assert mine.astype(values.dtype).tobytes() == expected.tobytes(), (
                    source.name, topic, name)
        assert px4_topics == expected_topics, source.name
        assert report.messages == sum(len(d.data["timestamp"]) for d in reference.data_list)
        info = metadata["ulog.info"]
        for key, value in reference.msg_info_dict.items():
            assert info[key] == (value if isinstance(value, str) else repr(value)), key
        params = metadata["ulog.parameters"]
        assert {k: float(v) for k, v in params.items()} == {
            k: float(v) for k, v in reference.initial_parameters.items()}
        multi = {k: json.loads(v) for k, v in metadata["ulog.info_multiple"].items()}
        assert set(multi) == set(reference.msg_info_multiple_dict), source.name
        texts = [m.text for m in decoded["/ulog/logged_messages"]]
        expected_texts = [m.message for m in reference.logged_messages] + [
            m.message for items in reference.logged_messages_tagged.values() for m in items]
        assert sorted(texts) == sorted(expected_texts), source.name
        changes = [(m.timestamp, m.name, m.value) for m in decoded["/ulog/parameter_changes"]]
        assert changes == [(t, k, float(v)) for t, k, v in reference.changed_parameters]
        drops = [(m.timestamp, m.duration_ms) for m in decoded["/ulog/dropouts"]]
        assert drops == [(d.timestamp, d.duration) for d in reference.dropouts]
        for bit, values in reference._default_parameters.items():
            stored = metadata[f"ulog.parameters_default.{bit}"]
            assert {k: float(v) for k, v in stored.items()} == {
                k: float(v) for k, v in values.items()}


@pytest.mark.parametrize("name", ["pyulog__sample_appended_multiple.ulg"])
def test_appended_crash_dumps_are_kept(sample_data, tmp_path, name) -> None:
    source = sample_data / "ulog" / name
    reference = ULog(str(source))
    assert reference.has_data_appended
    out = tmp_path / "appended.mcap"
    convert_ulog(source, out)
    _channels, _decoded, _times, metadata, _stride = _read_back(out)
    multi = {k: json.loads(v) for k, v in metadata["ulog.info_multiple"].items()}
    assert multi["hardfault_plain"] == reference.msg_info_multiple_dict["hardfault_plain"]
    header = metadata["ulog.header"]
    assert json.loads(header["appended_offsets"]) == [434369, 451825, 469281]
