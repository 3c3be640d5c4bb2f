"""MCAP log of a HIL run: plant ground truth, PX4's motor outputs, the arm, raw MAVLink.
Frames: local NED, body FRD; time: simulated µs since start.
"""

from __future__ import annotations

import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from flatuav.frames import quaternion_to_euler

OUTPUT_KEYS = tuple(f"output[{i}]" for i in range(16))
MOTOR_KEYS = tuple(f"control[{i}]" for i in range(4))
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
        """One row per topic of the bridge's step: its truth (``bridge.truth_values``, laid out as
        :data:`flatuav.hil.bridge.step_kernel.TRUTH`), PX4's outputs and the arm."""
        v = bridge.truth_values
        t_us = int(round(bridge.t_s * 1e6))
        home = bridge.cfg.home
        q = v[9:13]
        self._add("vehicle_local_position_groundtruth", {
            "timestamp": t_us, "timestamp_sample": t_us, "x": v[0], "y": v[1], "z": v[2],
            "vx": v[3], "vy": v[4], "vz": v[5], "ax": v[6], "ay": v[7], "az": v[8],
            "heading": float(quaternion_to_euler(np.array(q))[2]), "xy_valid": True, "z_valid": True,
            "v_xy_valid": True, "v_z_valid": True, "ref_lat": home.lat_deg,
            "ref_lon": home.lon_deg, "ref_alt": home.alt_m})
        self._add("vehicle_attitude_groundtruth", {
            "timestamp": t_us, "timestamp_sample": t_us,
            "q[0]": q[0], "q[1]": q[1], "q[2]": q[2], "q[3]": q[3]})
        self._add("vehicle_angular_velocity_groundtruth", {
            "timestamp": t_us, "timestamp_sample": t_us, "xyz[0]": v[13], "xyz[1]": v[14], "xyz[2]": v[15]})
        controls = bridge.controls.tolist()
        self._add("actuator_outputs_sim", {
            "timestamp": t_us, "noutputs": 16, **dict(zip(OUTPUT_KEYS, controls, strict=True))})
        max_thrust = bridge.max_thrust_n
        self._add("actuator_motors", {
            "timestamp": t_us, "timestamp_sample": t_us,
            **{key: thrust / max_thrust for key, thrust in zip(MOTOR_KEYS, bridge.last_thrusts.tolist(),
                                                               strict=True)}})
        x = bridge.plant.x
        self._add("arm_state", {
            "timestamp": t_us, "alpha_rad": float(x[6]), "alpha_rate_rad_s": float(x[13]),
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
