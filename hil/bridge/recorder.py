"""MCAP log of a HIL run: plant ground truth, PX4's motor outputs, the arm, raw MAVLink.
Frames: local NED, body FRD; time: simulated µs since start.
"""

from __future__ import annotations

import time
from collections import defaultdict
from pathlib import Path

import numpy as np

TOPICS = {
    "vehicle_local_position_groundtruth": "vehicle_local_position",
    "vehicle_attitude_groundtruth": "vehicle_attitude",
    "vehicle_angular_velocity_groundtruth": "vehicle_angular_velocity",
    "actuator_outputs_sim": "actuator_outputs",
    "actuator_motors": "actuator_motors",
    "arm_state": "arm_state",
}


class BridgeRecorder:
    """MCAP recorder of one HIL run.

    Notes
    -----
    Topics (shared schema, :mod:`flatuav.logs.px4_topics`): ``vehicle_local_position_groundtruth``,
    ``vehicle_attitude_groundtruth``, ``vehicle_angular_velocity_groundtruth`` (the plant's state, as
    PX4 names its simulator ground truth), ``actuator_outputs_sim`` (HIL_ACTUATOR_CONTROLS controls),
    ``actuator_motors`` (iris rotor thrusts / max thrust) and ``arm_state``; raw MAVLink on
    ``/mavlink/hil/rx`` and ``/mavlink/hil/tx`` (TCP stream chunks). Time: simulated µs since start.
    """

    def __init__(self, path: str | Path, metadata: dict[str, str],
                 flush_interval_s: float = 1.0) -> None:
        from flatuav.logs.mcap_writer import LogWriter
        from flatuav.logs.px4_topics import PX4_FORMATS, schema_name

        self.writer = LogWriter(Path(path), metadata={"flatuav": metadata}, recording="flatuav hil")
        self.stop_reason = "end of run"  # written at close (a killed run leaves "incomplete")
        self.handles = {
            name: self.writer.topic(name, PX4_FORMATS[fmt],
                                    schema_name=schema_name(fmt))
            for name, fmt in TOPICS.items()
        }
        self.rows: dict[str, dict[str, list]] = {n: defaultdict(list) for n in TOPICS}
        self.raw: dict[str, tuple[list[bytes], list[int]]] = {}
        self.flush_interval_s = flush_interval_s
        self._last = time.monotonic()
        self.closed = False
        self.sink = None  # e.g. flatuav.logs.replay_live.LiveReplay: gets each flushed batch

    def _add(self, topic: str, values: dict) -> None:
        cols = self.rows[topic]
        for key, value in values.items():
            cols[key].append(value)

    def add_raw(self, direction: str, data: bytes, t_s: float) -> None:
        payloads, times = self.raw.setdefault(f"/mavlink/hil/{direction}", ([], []))
        payloads.append(bytes(data))
        times.append(int(t_s * 1e9))

    def add_step(self, bridge) -> None:
        st = bridge.state  # the step's state (HilBridge computes it once per step)
        t_us = int(round(bridge.t_s * 1e6))
        p, v, a = st.position_ned_m, st.velocity_ned_m_s, st.acceleration_ned_m_s2
        self._add("vehicle_local_position_groundtruth", {
            "timestamp": t_us, "timestamp_sample": t_us, "x": p[0], "y": p[1], "z": p[2],
            "vx": v[0], "vy": v[1], "vz": v[2], "ax": a[0], "ay": a[1], "az": a[2],
            "heading": float(st.euler_rad[2]), "xy_valid": True, "z_valid": True,
            "v_xy_valid": True, "v_z_valid": True, "ref_lat": bridge.cfg.home.lat_deg,
            "ref_lon": bridge.cfg.home.lon_deg, "ref_alt": bridge.cfg.home.alt_m})
        q = st.quaternion_wxyz
        self._add("vehicle_attitude_groundtruth", {
            "timestamp": t_us, "timestamp_sample": t_us,
            **{f"q[{i}]": float(q[i]) for i in range(4)}})
        w = st.angular_velocity_frd_rad_s
        self._add("vehicle_angular_velocity_groundtruth", {
            "timestamp": t_us, "timestamp_sample": t_us,
            **{f"xyz[{i}]": float(w[i]) for i in range(3)}})
        self._add("actuator_outputs_sim", {
            "timestamp": t_us, "noutputs": 16,
            **{f"output[{i}]": float(bridge.controls[i]) for i in range(16)}})
        thrusts = getattr(bridge, "last_thrusts", np.zeros(4))
        self._add("actuator_motors", {
            "timestamp": t_us, "timestamp_sample": t_us,
            **{f"control[{i}]": float(thrusts[i]) / bridge.max_thrust_n for i in range(4)}})
        self._add("arm_state", {
            "timestamp": t_us, "alpha_rad": st.arm_angle_rad, "alpha_rate_rad_s": st.arm_rate_rad_s,
            "alpha_setpoint_rad": bridge.arm_setpoint_rad, "torque_nm": bridge.plant.arm_torque})

    def maybe_flush(self) -> None:
        if time.monotonic() - self._last >= self.flush_interval_s:
            self.flush()

    def flush(self) -> None:
        if self.closed:
            return
        batches = {}
        for name, cols in self.rows.items():
            if cols.get("timestamp"):
                batches[name] = {k: np.asarray(v) for k, v in cols.items()}
                self.writer.write_batch(self.handles[name], batches[name])
            self.rows[name] = defaultdict(list)
        if self.sink is not None and batches:
            self.sink.send(batches)
        for topic, (payloads, times) in self.raw.items():
            if payloads:
                handle = self.writer.raw_topic(topic, "mavlink")
                self.writer.write_encoded(handle, payloads, np.asarray(times, dtype=np.uint64))
        self.raw = {}
        self.writer.flush()
        self._last = time.monotonic()

    def close(self) -> None:
        """Flush and close the log, marking the recording complete with :attr:`stop_reason`."""
        if not self.closed:
            try:
                if self.writer.failed is None:  # a log that stopped taking bytes is closed as it is
                    self.flush()
            finally:
                self.closed = True
                self.writer.close(self.stop_reason)
