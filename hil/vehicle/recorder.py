"""MCAP recording of a built-in vehicle run: uORB-shaped telemetry plus the raw MAVLink traffic.

Topics use the shared schema of :mod:`logs.px4_topics` through :class:`logs.mcap_writer.LogWriter`
(``/fmu/out/vehicle_attitude`` ...; timestamps in µs of simulated time since boot). Raw MAVLink
packets go to ``/mavlink/<link>/<rx|tx>`` (encoding ``mavlink``, one datagram per message, log time
= simulated time). Rows are buffered and written in batches; the file is flushed every
``flush_interval_s`` of wall time so a killed run still leaves a readable log.
"""

from __future__ import annotations

import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from hil.vehicle.px4_modes import FlightMode

#: PX4 vehicle_status.nav_state values (msg/VehicleStatus.msg, v1.14).
NAV_STATE = {
    FlightMode.MANUAL: 0, FlightMode.ALTCTL: 1, FlightMode.POSCTL: 2,
    FlightMode.AUTO_MISSION: 3, FlightMode.AUTO_LOITER: 4, FlightMode.AUTO_RTL: 5,
    FlightMode.OFFBOARD: 14, FlightMode.STABILIZED: 15, FlightMode.AUTO_TAKEOFF: 17,
    FlightMode.AUTO_LAND: 18, FlightMode.AUTO_READY: 4,
}

TOPICS = ("vehicle_attitude", "vehicle_local_position", "vehicle_angular_velocity",
          "trajectory_setpoint", "vehicle_status", "actuator_motors", "arm_state")


class Recorder:
    """Buffers per-tick rows and raw packets; writes them to an MCAP file."""

    def __init__(self, path: str | Path, metadata: dict[str, str] | None = None,
                 flush_interval_s: float = 1.0) -> None:
        from logs.mcap_writer import LogWriter
        from logs.px4_topics import PX4_FORMATS, SCHEMA_OVERRIDES

        self.path = Path(path)
        self.writer = LogWriter(self.path, metadata={"flatuav": dict(metadata or {})})
        self.handles = {
            name: self.writer.topic(name, PX4_FORMATS[name],
                                    schema_name=SCHEMA_OVERRIDES.get(name))
            for name in TOPICS
        }
        self.rows: dict[str, dict[str, list]] = {n: defaultdict(list) for n in TOPICS}
        self.raw: dict[str, tuple[list[bytes], list[int]]] = {}
        self.flush_interval_s = flush_interval_s
        self._last_flush = time.monotonic()
        self.closed = False
        self.messages_written = 0

    def add(self, topic: str, values: dict[str, float]) -> None:
        cols = self.rows[topic]
        for key, value in values.items():
            cols[key].append(value)

    def add_raw(self, link: str, direction: str, data: bytes, t_s: float) -> None:
        key = f"/mavlink/{link}/{direction}"
        payloads, times = self.raw.setdefault(key, ([], []))
        payloads.append(bytes(data))
        times.append(int(t_s * 1e9))

    def maybe_flush(self) -> None:
        if time.monotonic() - self._last_flush >= self.flush_interval_s:
            self.flush()

    def flush(self) -> None:
        if self.closed:
            return
        for name, cols in self.rows.items():
            if cols and cols.get("timestamp"):
                batch = {k: np.asarray(v) for k, v in cols.items()}
                self.messages_written += self.writer.write_batch(self.handles[name], batch)
            self.rows[name] = defaultdict(list)
        for topic, (payloads, times) in self.raw.items():
            if payloads:
                handle = self.writer.raw_topic(topic, "mavlink")
                self.messages_written += self.writer.write_encoded(
                    handle, payloads, np.asarray(times, dtype=np.uint64))
        self.raw = {}
        self.writer.flush()
        self._last_flush = time.monotonic()

    def close(self) -> None:
        if self.closed:
            return
        self.flush()
        self.writer.close()
        self.closed = True
