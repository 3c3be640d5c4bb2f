"""Minimal vectorised ULog writer (format of PX4's ``dev-guide/log/ulog_file_format.md``).
Times: ``timestamp`` µs since boot; frames as the topics of :mod:`flatuav.logs.px4_topics` (NED, FRD).
"""

from __future__ import annotations

import struct
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from .px4_topics import PX4_FORMATS, Field, flat_field_names

MAGIC = b"\x55\x4c\x6f\x67\x01\x12\x35"
_NUMPY = {"int8_t": "i1", "uint8_t": "u1", "int16_t": "<i2", "uint16_t": "<u2",
          "int32_t": "<i4", "uint32_t": "<u4", "int64_t": "<i8", "uint64_t": "<u8",
          "float": "<f4", "double": "<f8", "bool": "u1", "char": "i1"}


def _message(msg_type: bytes, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), msg_type[0]) + payload


def packed_dtype(fields: list[Field], formats: dict[str, list[Field]] | None = None) -> np.dtype:
    """Packed numpy dtype of a ULog data message, flat pyulog names.

    Inner padding is kept, trailing padding dropped: PX4's logger does not write it, and pyulog
    rejects longer messages (``max_data_size`` excludes it).
    """
    flat = flat_field_names(fields, formats, keep_padding=True)
    while flat and flat[-1][0].startswith("_padding"):
        flat.pop()
    return np.dtype([(name, _NUMPY[t]) for name, t in flat])


def _format_text(name: str, fields: list[Field]) -> bytes:
    parts = [f"{t}[{n}] {f}" if n else f"{t} {f}" for t, n, f in fields]
    return f"{name}:{';'.join(parts)};".encode()


class UlogWriter:
    """Write a ULog file.

    Parameters
    ----------
    path:
        Output ``.ulg``.
    topics:
        ``{uorb_name: fields}``; nested types are looked up in :data:`PX4_FORMATS`.
    info, parameters:
        ``I`` info strings and ``P`` parameters (int -> int32_t, float -> float).
    start_us:
        Header timestamp (µs since boot).

    Notes
    -----
    Writes the header, FLAG_BITS, ``F`` formats, ``I`` info, ``P`` parameters, ``A`` subscriptions,
    then data (``D``) messages of all topics merged in timestamp order, block by block with numpy, plus
    optional ``L`` logged strings. Used for synthetic logs (benchmarks, tests) and by simulators that
    want PX4-style ULog output. Field layouts come from :mod:`flatuav.logs.px4_topics` (packed, as ULog is).
    """

    def __init__(self, path: str | Path, topics: dict[str, list[Field]],
                 info: dict[str, str] | None = None,
                 parameters: dict[str, int | float] | None = None, start_us: int = 0) -> None:
        self._file = open(path, "wb")  # noqa: SIM115 - closed in close()
        self.topics = dict(topics)
        self.msg_ids = {name: index for index, name in enumerate(self.topics)}
        self.dtypes = {name: packed_dtype(fields) for name, fields in self.topics.items()}
        out = bytearray(MAGIC + b"\x01" + struct.pack("<Q", start_us))
        out += _message(b"B", bytes(40))
        nested = {t for fields in self.topics.values() for t, _n, _f in fields
                  if t in PX4_FORMATS and t not in self.topics}
        for name in sorted(nested):
            out += _message(b"F", _format_text(name, PX4_FORMATS[name]))
        for name, fields in self.topics.items():
            out += _message(b"F", _format_text(name, fields))
        for key, value in (info or {}).items():
            data = value.encode()
            key_text = f"char[{len(data)}] {key}".encode()
            out += _message(b"I", bytes([len(key_text)]) + key_text + data)
        for key, value in (parameters or {}).items():
            if isinstance(value, int):
                key_text, data = f"int32_t {key}".encode(), struct.pack("<i", value)
            else:
                key_text, data = f"float {key}".encode(), struct.pack("<f", value)
            out += _message(b"P", bytes([len(key_text)]) + key_text + data)
        for name, msg_id in self.msg_ids.items():
            out += _message(b"A", bytes([0]) + struct.pack("<H", msg_id) + name.encode())
        self._file.write(out)

    def write_block(self, columns: dict[str, dict[str, np.ndarray]],
                    logged: Iterable[tuple[int, int, str]] = ()) -> None:
        """Write one time block: ``{topic: {flat field: array}}`` merged by ``timestamp``.

        ``logged``: ``(timestamp_us, level_digit, text)`` ``L`` messages placed in time order.
        """
        records, times = [], []
        for name, fields in columns.items():
            dtype = self.dtypes[name]
            count = len(fields["timestamp"])
            record = np.zeros(count, dtype=[("size", "<u2"), ("type", "u1"), ("msg_id", "<u2"),
                                            ("data", dtype)])
            record["size"] = 2 + dtype.itemsize
            record["type"] = ord("D")
            record["msg_id"] = self.msg_ids[name]
            for key, values in fields.items():
                record["data"][key] = values
            records.append(record.view(np.uint8).reshape(count, -1))
            times.append(np.asarray(fields["timestamp"], dtype=np.uint64))
        for stamp, level, text in logged:
            payload = bytes([level]) + struct.pack("<Q", stamp) + text.encode()
            raw = np.frombuffer(_message(b"L", payload), dtype=np.uint8).reshape(1, -1)
            records.append(raw)
            times.append(np.array([stamp], dtype=np.uint64))
        if not records:
            return
        sizes = np.concatenate([np.full(len(r), r.shape[1]) for r in records])
        flat = np.concatenate([r.reshape(-1) for r in records])
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        order = np.argsort(np.concatenate(times), kind="stable")
        out_sizes = sizes[order]
        out_starts = np.concatenate([[0], np.cumsum(out_sizes)[:-1]])
        gather = np.repeat(starts[order] - out_starts, out_sizes) + np.arange(out_sizes.sum())
        self._file.write(flat[gather].tobytes())

    def close(self) -> None:
        """Close the file."""
        self._file.close()

    def __enter__(self) -> UlogWriter:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


def synthetic_flight(path: str | Path, duration_s: float, block_s: float = 10.0,
                     seed: int = 0) -> dict[str, int]:
    """Write a synthetic PX4-like ULog (11 topics at PX4-like rates); returns counts per topic.

    Motion: a 10 m circle at 2 m altitude (NED z = -2) with yaw along the path, period 30 s.
    """
    rates = {"vehicle_attitude": 100, "vehicle_local_position": 50, "sensor_combined": 100,
             "actuator_motors": 50, "actuator_outputs": 50, "vehicle_attitude_setpoint": 50,
             "trajectory_setpoint": 20, "vehicle_angular_velocity": 100, "vehicle_status": 2,
             "vehicle_global_position": 20, "arm_state": 50}
    topics = {name: PX4_FORMATS[name] for name in rates}
    rng = np.random.default_rng(seed)
    counts = dict.fromkeys(rates, 0)
    with UlogWriter(path, topics, info={"sys_name": "flatuav-synthetic", "ver_hw": "SYNTH"},
                    parameters={"MPC_XY_VEL_MAX": 12.0, "SYS_AUTOSTART": 4001}) as writer:
        for block_start in np.arange(0.0, duration_s, block_s):
            block_end = min(block_start + block_s, duration_s)
            columns = {}
            for name, rate in rates.items():
                t = np.arange(np.ceil(block_start * rate), np.ceil(block_end * rate)) / rate
                stamps = (1_000_000 + t * 1e6).astype(np.uint64)
                phase = 2 * np.pi * t / 30.0
                fields = {"timestamp": stamps}
                if name in ("vehicle_attitude", "vehicle_attitude_setpoint"):
                    key = "q" if name == "vehicle_attitude" else "q_d"
                    yaw = phase + np.pi / 2
                    fields[f"{key}[0]"] = np.cos(yaw / 2).astype(np.float32)
                    fields[f"{key}[3]"] = np.sin(yaw / 2).astype(np.float32)
                elif name == "vehicle_local_position":
                    fields.update(x=10 * np.cos(phase), y=10 * np.sin(phase),
                                  z=np.full(len(t), -2.0) + 0.01 * rng.standard_normal(len(t)),
                                  vx=-10 * np.sin(phase) * 2 * np.pi / 30,
                                  vy=10 * np.cos(phase) * 2 * np.pi / 30)
                elif name == "trajectory_setpoint":
                    fields.update({"position[0]": 10 * np.cos(phase),
                                   "position[1]": 10 * np.sin(phase),
                                   "position[2]": np.full(len(t), -2.0)})
                elif name in ("actuator_motors", "actuator_outputs"):
                    key = "control" if name == "actuator_motors" else "output"
                    for i in range(4):
                        fields[f"{key}[{i}]"] = 0.5 + 0.05 * np.sin(phase + i)
                elif name == "sensor_combined":
                    fields["accelerometer_m_s2[2]"] = -9.81 + 0.1 * rng.standard_normal(len(t))
                elif name == "vehicle_status":
                    fields["nav_state"] = np.full(len(t), 14, dtype=np.uint8)
                elif name == "arm_state":
                    fields["alpha_rad"] = 0.5 * np.sin(phase)
                columns[name] = fields
                counts[name] += len(t)
            logged = [(int(1_000_000 + block_start * 1e6), ord("6"), f"block at {block_start} s")]
            writer.write_block(columns, logged)
    return counts
