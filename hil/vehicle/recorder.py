"""MCAP recording of a built-in vehicle run: uORB-shaped telemetry plus the raw MAVLink traffic.

Frames: local NED, body FRD; timestamps in µs of simulated time since boot.
"""

from __future__ import annotations

import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from ..controllers.core import INFO_NAMES
from .px4_modes import FlightMode

#: Where the controller's attitude setpoint and collective thrust are in ClosedLoop.info.
_INFO_ATTITUDE = tuple(INFO_NAMES.index(name) for name in ("roll_d", "pitch_d", "yaw_d", "U1"))

#: PX4 vehicle_status.nav_state values (msg/VehicleStatus.msg, v1.14).
NAV_STATE = {
    FlightMode.MANUAL: 0, FlightMode.ALTCTL: 1, FlightMode.POSCTL: 2,
    FlightMode.AUTO_MISSION: 3, FlightMode.AUTO_LOITER: 4, FlightMode.AUTO_RTL: 5,
    FlightMode.OFFBOARD: 14, FlightMode.STABILIZED: 15, FlightMode.AUTO_TAKEOFF: 17,
    FlightMode.AUTO_LAND: 18, FlightMode.AUTO_READY: 4,
}

TOPICS = ("vehicle_attitude", "vehicle_attitude_setpoint", "vehicle_local_position",
          "vehicle_angular_velocity", "trajectory_setpoint", "vehicle_status", "actuator_motors",
          "arm_state")

#: The fields :func:`record_tick` writes per topic, in the order of its rows (pyulog-flat names).
TICK_COLUMNS: dict[str, tuple[str, ...]] = {
    "vehicle_attitude": ("timestamp", "timestamp_sample", "q[0]", "q[1]", "q[2]", "q[3]"),
    "vehicle_attitude_setpoint": ("timestamp", "roll_body", "pitch_body", "yaw_body", "q_d[0]",
                                  "q_d[1]", "q_d[2]", "q_d[3]", "thrust_body[2]"),
    "vehicle_local_position": ("timestamp", "timestamp_sample", "ref_lat", "ref_lon", "ref_alt",
                               "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az", "heading",
                               "xy_valid", "z_valid", "v_xy_valid", "v_z_valid", "xy_global",
                               "z_global"),
    "vehicle_angular_velocity": ("timestamp", "timestamp_sample", "xyz[0]", "xyz[1]", "xyz[2]"),
    "trajectory_setpoint": ("timestamp", "position[0]", "position[1]", "position[2]",
                            "velocity[0]", "velocity[1]", "velocity[2]", "acceleration[0]",
                            "acceleration[1]", "acceleration[2]", "yaw", "yawspeed"),
    "vehicle_status": ("timestamp", "arming_state", "nav_state", "vehicle_type", "system_type",
                       "system_id", "component_id", "failsafe", "pre_flight_checks_pass"),
    "actuator_motors": ("timestamp", "timestamp_sample", "control[0]", "control[1]", "control[2]",
                        "control[3]"),
    "arm_state": ("timestamp", "alpha_rad", "alpha_rate_rad_s", "alpha_setpoint_rad", "gripper",
                  "torque_nm", "servo_pulse_us[0]", "servo_pulse_us[1]", "servo_pulse_us[2]",
                  "servo_setpoint_us[0]", "servo_setpoint_us[1]", "servo_setpoint_us[2]"),
}


class Recorder:
    """Buffers per-tick rows and raw packets; writes them to an MCAP file.

    Topics use the shared schema of :mod:`flatuav.logs.px4_topics` through :class:`flatuav.logs.mcap_writer.LogWriter`
    (``/fmu/out/vehicle_attitude`` ...; timestamps in µs of simulated time since boot). Raw MAVLink
    packets go to ``/mavlink/<link>/<rx|tx>`` (encoding ``mavlink``, one datagram per message, log time
    = simulated time). Rows are buffered and written in batches; the file is flushed every
    ``flush_interval_s`` of wall time so a killed run still leaves a readable log.
    """

    def __init__(self, path: str | Path, metadata: dict[str, str] | None = None,
                 flush_interval_s: float = 1.0,
                 parameters: dict[str, float | int] | None = None) -> None:
        from flatuav.logs import conventions as cv
        from flatuav.logs.mcap_writer import LogWriter
        from flatuav.logs.px4_topics import PX4_FORMATS, SCHEMA_OVERRIDES

        self.path = Path(path)
        meta: dict[str, dict[str, str]] = {"flatuav": dict(metadata or {})}
        if parameters:  # the vehicle's parameters at start, as a converted ULog stores them
            meta[cv.META_PARAMETERS] = {k: repr(v) for k, v in parameters.items()}
            meta[cv.META_PARAMETER_TYPES] = {
                k: "int32_t" if isinstance(v, int) else "float" for k, v in parameters.items()}
        meta[cv.META_INFO] = {"sys_name": "flatuav", "ver_sw_release": "flatuav sim",
                              "sys_autostart": "builtin"}
        self.writer = LogWriter(self.path, metadata=meta, recording="flatuav sim")
        self.stop_reason = "end of run"  # written at close (a killed run leaves "incomplete")
        self.handles = {
            name: self.writer.topic(name, PX4_FORMATS[name],
                                    schema_name=SCHEMA_OVERRIDES.get(name))
            for name in TOPICS
        }
        self.rows: dict[str, dict[str, list]] = {n: defaultdict(list) for n in TOPICS}
        self.tick_rows: dict[str, list[tuple]] = {n: [] for n in TICK_COLUMNS}  # add_row's
        self.raw: dict[str, tuple[list[bytes], list[int]]] = {}
        self.texts: list[tuple[int, int, str]] = []  # (timestamp us, MAV_SEVERITY, text)
        self.flush_interval_s = flush_interval_s
        self._last_flush = time.monotonic()
        self.closed = False
        self.sink = None  # e.g. flatuav.logs.replay_live.LiveReplay: gets each flushed batch
        self.messages_written = 0

    def add(self, topic: str, values: dict[str, float]) -> None:
        cols = self.rows[topic]
        for key, value in values.items():
            cols[key].append(value)

    def add_row(self, topic: str, values: tuple) -> None:
        """One message of ``topic`` with the fields of :data:`TICK_COLUMNS` in that order."""
        self.tick_rows[topic].append(values)

    def add_raw(self, link: str, direction: str, data: bytes, t_s: float) -> None:
        key = f"/mavlink/{link}/{direction}"
        payloads, times = self.raw.setdefault(key, ([], []))
        payloads.append(bytes(data))
        times.append(int(t_s * 1e9))

    def add_text(self, t_s: float, severity: int, text: str) -> None:
        """A STATUSTEXT, logged like PX4's logged messages (``FlightLog.messages``)."""
        self.texts.append((int(round(t_s * 1e6)), int(severity), text))

    def _write_texts(self) -> None:
        from flatuav.hil.sim_log import write_logged_messages

        self.messages_written += write_logged_messages(self.writer, self.texts)
        self.texts = []

    def maybe_flush(self) -> None:
        if time.monotonic() - self._last_flush >= self.flush_interval_s:
            self.flush()

    def flush(self) -> None:
        if self.closed:
            return
        batches = {}
        for name, rows in self.tick_rows.items():  # rows of numbers -> one column per field
            if rows:
                table = np.array(rows, dtype=float)
                cols = self.rows[name]
                for k, field in enumerate(TICK_COLUMNS[name]):
                    cols[field].extend(table[:, k])
                self.tick_rows[name] = []
        for name, cols in self.rows.items():
            if cols and cols.get("timestamp"):
                batches[name] = {k: np.asarray(v) for k, v in cols.items()}
                self.messages_written += self.writer.write_batch(self.handles[name],
                                                                 batches[name])
            self.rows[name] = defaultdict(list)
        if self.sink is not None and batches:
            self.sink.send(batches)
        for topic, (payloads, times) in self.raw.items():
            if payloads:
                handle = self.writer.raw_topic(topic, "mavlink")
                self.messages_written += self.writer.write_encoded(
                    handle, payloads, np.asarray(times, dtype=np.uint64))
        self.raw = {}
        if self.texts:
            self._write_texts()
        self.writer.flush()
        self._last_flush = time.monotonic()

    def close(self) -> None:
        """Flush and close the log, marking the recording complete with :attr:`stop_reason`."""
        if self.closed:
            return
        try:
            if self.writer.failed is None:  # a log that stopped taking bytes is closed as it is
                self.flush()
        finally:
            self.closed = True
            self.writer.close(self.stop_reason)


def record_tick(rec: Recorder, vehicle) -> None:
    """Append one control tick of a :class:`~flatuav.hil.vehicle.core.BuiltinVehicle` to ``rec``.

    Reads the vehicle's ``t_s``, ``state`` (and its ``position_yaw``), ``status``, ``target``,
    ``plant`` and ``home``; the rows follow :data:`TICK_COLUMNS` (local NED, body FRD, µs of
    simulated time).
    """
    from flatuav.frames import euler_to_quaternion

    s, st, tgt = vehicle.state, vehicle.status, vehicle.target
    t_us = int(round(vehicle.t_s * 1e6))
    q = s.quaternion_wxyz.tolist()
    add = rec.add_row
    add("vehicle_attitude", (t_us, t_us, *q))
    fmax = vehicle.plant.vehicle.max_rotor_force_n
    flying = st.flying
    if flying:  # the attitude loop's setpoint (SM-PID/PID), as PX4's position controller publishes it
        info = vehicle.plant.info
        roll_d, pitch_d, yaw_d, u1 = (float(info[k]) for k in _INFO_ATTITUDE)
        add("vehicle_attitude_setpoint", (t_us, roll_d, pitch_d, yaw_d,
                                          *euler_to_quaternion(roll_d, pitch_d, yaw_d).tolist(),
                                          -u1 / (4 * fmax)))
    p, v, a = s.position_ned_m.tolist(), s.velocity_ned_m_s.tolist(), s.acceleration_ned_m_s2.tolist()
    yaw = vehicle.position_yaw()[1]  # converted once per state
    home = vehicle.home
    add("vehicle_local_position", (t_us, t_us, home.lat_deg, home.lon_deg, home.alt_m, *p, *v, *a,
                                   yaw, 1, 1, 1, 1, 1, 1))
    add("vehicle_angular_velocity", (t_us, t_us, *s.angular_velocity_frd_rad_s.tolist()))
    add("trajectory_setpoint", (t_us, *tgt.position_ned_m.tolist(), *tgt.velocity_ned_m_s.tolist(),
                                *tgt.acceleration_ned_m_s2.tolist(), tgt.yaw_rad, float("nan")))
    add("vehicle_status", (t_us, 2 if st.armed else 1, NAV_STATE.get(st.mode, 4), 1, 2, 1, 1,
                           bool(st.failsafe), 1))
    add("actuator_motors", (t_us, t_us, *(s.rotor_forces_n / fmax).tolist()))
    pulses = [int(u) for u in st.servo_pulse_us]
    add("arm_state", (t_us, s.arm_angle_rad, s.arm_rate_rad_s, tgt.arm_angle_rad, tgt.gripper,
                      float(vehicle.plant.hold[4]) if flying else 0.0, *pulses, *pulses))
