"""MCAP log of a HIL run: plant ground truth, PX4's motor outputs, the arm, raw MAVLink.
Frames: local NED, body FRD; time: simulated µs since start.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from flatuav.geodesy import PX4_SITL_HOME, Home

#: One row of :meth:`BridgeRecorder.add_step`: time (µs), the step's truth (NED m, m/s, m/s^2,
#: quaternion, body FRD rad/s), heading (rad), PX4's 16 outputs, the iris thrusts / max thrust, the arm.
STEP_COLUMNS = ("t_us", "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az",
                *(f"q[{i}]" for i in range(4)), *(f"xyz[{i}]" for i in range(3)), "heading",
                *(f"output[{i}]" for i in range(16)), *(f"control[{i}]" for i in range(4)),
                "alpha_rad", "alpha_rate_rad_s", "alpha_setpoint_rad", "torque_nm")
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
                 flush_interval_s: float = 1.0, home: Home = PX4_SITL_HOME) -> None:
        from flatuav.logs.mcap_writer import LogWriter
        from flatuav.logs.px4_topics import PX4_FORMATS, schema_name

        self.writer = LogWriter(Path(path), metadata={"flatuav": metadata}, recording="flatuav hil")
        self.stop_reason = "end of run"  # written at close (a killed run leaves "incomplete")
        self.handles = {
            name: self.writer.topic(name, PX4_FORMATS[fmt],
                                    schema_name=schema_name(fmt))
            for name, fmt in TOPICS.items()
        }
        self.steps: list[tuple] = []  # add_step's rows, columns STEP_COLUMNS
        self.home = home  # the NED origin: the local position's ref_lat/ref_lon/ref_alt
        self.raw: dict[str, tuple[list[bytes], list[int]]] = {}
        self.flush_interval_s = flush_interval_s
        self._last = time.monotonic()
        self.closed = False
        self.sink = None  # e.g. flatuav.logs.replay_live.LiveReplay: gets each flushed batch

    def add_raw(self, direction: str, data: bytes, t_s: float) -> None:
        payloads, times = self.raw.setdefault(f"/mavlink/hil/{direction}", ([], []))
        payloads.append(bytes(data))
        times.append(int(t_s * 1e9))

    def add_step(self, bridge) -> None:
        """One row of the bridge's step (columns as :data:`STEP_COLUMNS`): its truth
        (``bridge.truth_values``, laid out as :data:`flatuav.hil.bridge.step_kernel.TRUTH`), PX4's
        outputs and the arm; :meth:`flush` turns the rows into each topic's columns."""
        v = bridge.truth_values
        x = bridge.plant.x
        max_thrust = bridge.max_thrust_n
        self.steps.append((
            int(round(bridge.t_s * 1e6)), *v[0:16], v[23],
            *bridge.controls.tolist(), *(thrust / max_thrust for thrust in bridge.last_thrusts.tolist()),
            float(x[6]), float(x[13]), bridge.arm_setpoint_rad, bridge.plant.arm_torque))

    def _step_batches(self) -> dict[str, dict[str, np.ndarray]]:
        """Each topic's columns of the rows :meth:`add_step` collected."""
        rows = np.array(self.steps, dtype=float)
        count = len(rows)
        col = {name: rows[:, i] for i, name in enumerate(STEP_COLUMNS)}
        t_us = col["t_us"].astype(np.int64)  # exact: µs below 2**53
        valid = np.ones(count, dtype=bool)
        home = self.home
        position = {"timestamp": t_us, "timestamp_sample": t_us,
                    **{key: col[key] for key in ("x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az",
                                                 "heading")},
                    "xy_valid": valid, "z_valid": valid, "v_xy_valid": valid, "v_z_valid": valid,
                    "ref_lat": np.full(count, home.lat_deg), "ref_lon": np.full(count, home.lon_deg),
                    "ref_alt": np.full(count, home.alt_m)}
        return {
            "vehicle_local_position_groundtruth": position,
            "vehicle_attitude_groundtruth": {"timestamp": t_us, "timestamp_sample": t_us,
                                             **{f"q[{i}]": col[f"q[{i}]"] for i in range(4)}},
            "vehicle_angular_velocity_groundtruth": {"timestamp": t_us, "timestamp_sample": t_us,
                                                     **{f"xyz[{i}]": col[f"xyz[{i}]"] for i in range(3)}},
            "actuator_outputs_sim": {"timestamp": t_us, "noutputs": np.full(count, 16),
                                     **{f"output[{i}]": col[f"output[{i}]"] for i in range(16)}},
            "actuator_motors": {"timestamp": t_us, "timestamp_sample": t_us,
                                **{f"control[{i}]": col[f"control[{i}]"] for i in range(4)}},
            "arm_state": {"timestamp": t_us, **{key: col[key] for key in (
                "alpha_rad", "alpha_rate_rad_s", "alpha_setpoint_rad", "torque_nm")}},
        }

    def maybe_flush(self) -> None:
        if time.monotonic() - self._last >= self.flush_interval_s:
            self.flush()

    def flush(self) -> None:
        if self.closed:
            return
        batches = self._step_batches() if self.steps else {}
        self.steps = []
        for name, batch in batches.items():
            self.writer.write_batch(self.handles[name], batch)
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
