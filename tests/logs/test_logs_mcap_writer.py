"""LogWriter: px4_msgs schemas + numpy CDR, checked with the independent mcap / mcap_ros2 decoders."""

from __future__ import annotations

import io
import random
import re
import string

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap_ros2._dynamic import serialize_dynamic
from mcap_ros2.decoder import DecoderFactory

from flatuav.logs.cdr import flat_message_encoder
from flatuav.logs.conventions import EXTRA_SCHEMAS
from flatuav.logs.mcap_writer import LogWriter
from flatuav.logs.px4_topics import (
    PX4_FORMATS,
    flat_field_names,
    message_size,
    ros2_field_name,
    topic_name,
)


def _decoded(data: bytes, topics: list[str] | None = None):
    reader = make_reader(io.BytesIO(data), decoder_factories=[DecoderFactory()])
    return [(c.topic, m, d) for _s, c, m, d in reader.iter_decoded_messages(topics=topics)]


def test_topic_names_follow_px4_uxrce_dds_instance_suffix() -> None:
    assert topic_name("vehicle_attitude") == "/fmu/out/vehicle_attitude"
    assert topic_name("actuator_outputs", 1) == "/fmu/out/actuator_outputs1"
    with pytest.raises(ValueError):
        topic_name("x", -1)


def test_px4_formats_have_px4_sizes() -> None:
    # PX4 pads every uORB struct to a multiple of 8 bytes; nested formats resolve.
    for name, fields in PX4_FORMATS.items():
        assert message_size(fields) % 8 == 0, name
    names = [n for n, _t in flat_field_names(PX4_FORMATS["position_setpoint_triplet"])]
    assert "current.lat" in names and "next.valid" in names
    assert not any("_padding" in n for n in names)


def test_batch_round_trip_through_mcap_ros2_decoder() -> None:
    rng = np.random.default_rng(1)
    count = 3000
    timestamp = np.sort(rng.integers(1, 10**9, count)).astype(np.uint64)
    q = rng.standard_normal((count, 4)).astype(np.float32)
    buffer = io.BytesIO()
    writer = LogWriter(buffer, metadata={"ulog.info": {"sys_name": "PX4"}}, chunk_size=20000)
    att = writer.topic("vehicle_attitude", PX4_FORMATS["vehicle_attitude"])
    sp = writer.topic("position_setpoint_triplet", PX4_FORMATS["position_setpoint_triplet"],
                      instance=2)
    columns = {"timestamp": timestamp, "quat_reset_counter": (np.arange(count) % 256).astype(np.uint8)}
    columns.update({f"q[{i}]": q[:, i] for i in range(4)})
    assert writer.write_batch(att, columns) == count
    writer.write_batch(sp, {"timestamp": timestamp[:7], "current.lat": np.arange(7) * 0.25 + 47.0,
                            "next.valid": np.array([1, 0, 1, 0, 1, 0, 1], dtype=bool)})
    writer.write_raw("/mavlink/raw", b"\xfd\x09abc", 42)
    writer.close()
    raw = buffer.getvalue()
    messages = _decoded(raw, ["/fmu/out/vehicle_attitude"])
    assert len(messages) == count
    got_q = np.array([d.q for _t, _m, d in messages], dtype=np.float32)
    assert np.array_equal(got_q.view(np.uint32), q.view(np.uint32))
    assert [m.log_time for _t, m, _d in messages] == list(timestamp.astype(int) * 1000)
    assert [d.quat_reset_counter for _t, _m, d in messages] == list(columns["quat_reset_counter"])
    nested = _decoded(raw, ["/fmu/out/position_setpoint_triplet2"])
    assert [d.current.lat for _t, _m, d in nested] == list(np.arange(7) * 0.25 + 47.0)
    assert [bool(d.next.valid) for _t, _m, d in nested] == [True, False] * 3 + [True]
    reader = make_reader(io.BytesIO(raw))
    summary = reader.get_summary()
    assert summary.statistics.message_count == count + 8
    assert len(summary.chunk_indexes) > 3  # chunk_size forces several chunks
    schemas = {s.name for s in summary.schemas.values()}
    assert {"px4_msgs/msg/VehicleAttitude", "px4_msgs/msg/PositionSetpointTriplet"} <= schemas
    assert [m.name for m in reader.iter_metadata()] == ["ulog.info"]


def test_bad_batches_are_refused() -> None:
    with LogWriter(io.BytesIO()) as writer:
        att = writer.topic("vehicle_attitude", PX4_FORMATS["vehicle_attitude"])
        with pytest.raises(ValueError, match="different lengths"):
            writer.write_batch(att, {"timestamp": np.arange(3), "q[0]": np.zeros(2)})
        with pytest.raises(ValueError, match="unknown fields"):
            writer.write_batch(att, {"timestamp": np.arange(3), "qq": np.zeros(3)})
        with pytest.raises(ValueError, match="twice"):
            writer.topic("vehicle_attitude", PX4_FORMATS["vehicle_attitude"])


def test_file_not_closed_keeps_flushed_chunks() -> None:
    buffer = io.BytesIO()
    writer = LogWriter(buffer)
    arm = writer.topic("arm_state", PX4_FORMATS["arm_state"])
    writer.write_batch(arm, {"timestamp": np.arange(1, 101), "alpha_rad": np.linspace(0, 1, 100)})
    writer.flush()
    writer.write_batch(arm, {"timestamp": np.arange(101, 111)})  # never flushed: lost in a crash
    crashed = buffer.getvalue()  # no close(): no summary, no footer
    records = []
    try:
        for record in StreamReader(io.BytesIO(crashed), skip_magic=False).records:
            records.append(record)
    except Exception:  # the stream ends mid-file, as after a crash
        pass
    messages = [r for r in records if type(r).__name__ == "Message"]
    assert len(messages) == 100


def test_many_small_batches_keep_write_order_and_share_chunks() -> None:
    buffer = io.BytesIO()
    writer = LogWriter(buffer)
    arm = writer.topic("arm_state", PX4_FORMATS["arm_state"])
    rates = writer.topic("vehicle_angular_velocity", PX4_FORMATS["vehicle_angular_velocity"])
    stamps = []
    for step in range(50):  # a simulator logging one step at a time
        t = np.array([1000 + step * 20_000], dtype=np.uint64)
        writer.write_batch(arm, {"timestamp": t, "alpha_rad": np.float32([step / 50])})
        writer.write_batch(rates, {"timestamp": t, "xyz[2]": np.float32([step])})
        stamps.append(int(t[0]))
    writer.close()
    got = _decoded(buffer.getvalue(), ["/fmu/out/arm_state"])
    assert [d.timestamp for _t, _m, d in got] == stamps
    assert [m.sequence for _t, m, _d in got] == list(range(50))
    summary = make_reader(io.BytesIO(buffer.getvalue())).get_summary()
    assert len(summary.chunk_indexes) == 1  # two small channels share one chunk
    assert set(summary.chunk_indexes[0].message_index_offsets) == {arm.channel_id,
                                                                   rates.channel_id}


@pytest.mark.parametrize("schema", sorted(EXTRA_SCHEMAS))
def test_flat_message_encoder_writes_mcap_ros2s_bytes(schema: str) -> None:
    """The converters' extra channels (parameter changes, logged messages, dropouts) are encoded
    without mcap_ros2's generator; a Foxglove-style decoder must see the same bytes."""
    ours = flat_message_encoder(schema, EXTRA_SCHEMAS[schema])
    theirs = serialize_dynamic(schema, EXTRA_SCHEMAS[schema])[schema.replace("/msg/", "/")]
    rng = np.random.default_rng(len(schema))
    texts = ["", "a", "abc", "abcd", "Ready for takeoff", "héllo wörld ✈", "x" * 257]
    for case in range(200):
        message = {"timestamp": int(rng.integers(0, 2**63)), "name": texts[case % len(texts)],
                   "type": texts[(case * 3) % len(texts)], "value": float(rng.normal() * 1e6),
                   "level": int(rng.integers(48, 56)), "tagged": bool(case % 2),
                   "tag": int(rng.integers(0, 2**16)), "text": texts[(case * 5) % len(texts)],
                   "duration_ms": int(rng.integers(0, 2**16))}
        assert ours(message) == theirs(message), (schema, message)


def test_flat_message_encoder_refuses_what_it_cannot_encode() -> None:
    with pytest.raises(ValueError, match="points.*not a primitive or a string"):
        flat_message_encoder("a/msg/B", "uint8 level\nfloat64[3] points\n")
    with pytest.raises(ValueError, match="pose.*not a primitive"):
        flat_message_encoder("a/msg/B", "geometry_msgs/Pose pose\n")


def test_ros2_field_names_are_valid_and_valid_names_stay() -> None:
    """Every ULog field name becomes a name ROS 2 accepts (rosidl's rule); one that already is
    one (nearly every PX4 name) is kept as it is, so no rename is recorded for it."""
    rosidl = re.compile(r"^(?!.*__)(?!.*_$)[a-z][a-z0-9_]*$")
    rng = random.Random(3)
    alphabet = string.ascii_letters + string.digits + "_[]."
    names = ["".join(rng.choice(alphabet) for _ in range(rng.randint(1, 12))) for _ in range(5000)]
    names += ["voltage5V_v", "a__b", "trailing_", "_leading", "9lives", "timestamp", "q", "é"]
    for name in names:
        renamed = ros2_field_name(name)
        assert rosidl.match(renamed), (name, renamed)
        assert (renamed == name) == bool(rosidl.match(name)), name
    assert ros2_field_name("voltage5V_v") == "voltage5v_v"
