"""MCAP recording of a built-in vehicle run: uORB-shaped telemetry plus the raw MAVLink traffic.

Frames: local NED, body FRD; timestamps in µs of simulated time since boot.
"""

from __future__ import annotations

import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from .px4_modes import FlightMode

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
        self.flush()
        self.writer.close(self.stop_reason)
        self.closed = True


def record_tick(rec: Recorder, vehicle) -> None:
    """Append one control tick of a :class:`~flatuav.hil.vehicle.core.BuiltinVehicle` to ``rec``.

    Reads the vehicle's ``t_s``, ``state``, ``status``, ``target``, ``plant`` and ``home``.
    """
    from flatuav.frames import euler_to_quaternion, quaternion_to_euler

    s, st, tgt = vehicle.state, vehicle.status, vehicle.target
    t_us = int(round(vehicle.t_s * 1e6))
    q = s.quaternion_wxyz
    rec.add("vehicle_attitude", {"timestamp": t_us, "timestamp_sample": t_us,
                                 **{f"q[{i}]": float(q[i]) for i in range(4)}})
    fmax = vehicle.plant.vehicle.max_rotor_force_n
    out = vehicle.plant.output.values if st.flying else {}
    if out:  # the attitude loop's setpoint (SM-PID/PID), as PX4's position controller publishes it
        roll_d, pitch_d, yaw_d = out["roll_d"], out["pitch_d"], out["yaw_d"]
        q_d = euler_to_quaternion(roll_d, pitch_d, yaw_d)
        rec.add("vehicle_attitude_setpoint", {
            "timestamp": t_us, "roll_body": roll_d, "pitch_body": pitch_d, "yaw_body": yaw_d,
            **{f"q_d[{i}]": float(q_d[i]) for i in range(4)},
            "thrust_body[2]": -out["U1"] / (4 * fmax)})
    p, v, a = s.position_ned_m, s.velocity_ned_m_s, s.acceleration_ned_m_s2
    yaw = float(quaternion_to_euler(q)[2])
    rec.add("vehicle_local_position", {
        "timestamp": t_us, "timestamp_sample": t_us, "ref_lat": vehicle.home.lat_deg,
        "ref_lon": vehicle.home.lon_deg, "ref_alt": vehicle.home.alt_m,
        "x": p[0], "y": p[1], "z": p[2], "vx": v[0], "vy": v[1], "vz": v[2],
        "ax": a[0], "ay": a[1], "az": a[2], "heading": yaw, "xy_valid": True,
        "z_valid": True, "v_xy_valid": True, "v_z_valid": True, "xy_global": True,
        "z_global": True})
    w = s.angular_velocity_frd_rad_s
    rec.add("vehicle_angular_velocity", {"timestamp": t_us, "timestamp_sample": t_us,
                                         "xyz[0]": w[0], "xyz[1]": w[1], "xyz[2]": w[2]})
    rec.add("trajectory_setpoint", {
        "timestamp": t_us, **{f"position[{i}]": tgt.position_ned_m[i] for i in range(3)},
        **{f"velocity[{i}]": tgt.velocity_ned_m_s[i] for i in range(3)},
        **{f"acceleration[{i}]": tgt.acceleration_ned_m_s2[i] for i in range(3)},
        "yaw": tgt.yaw_rad, "yawspeed": float("nan")})
    rec.add("vehicle_status", {
        "timestamp": t_us, "arming_state": 2 if st.armed else 1,
        "nav_state": NAV_STATE.get(st.mode, 4), "vehicle_type": 1, "system_type": 2,
        "system_id": 1, "component_id": 1, "failsafe": bool(st.failsafe),
        "pre_flight_checks_pass": True})
    rec.add("actuator_motors", {"timestamp": t_us, "timestamp_sample": t_us,
                                **{f"control[{i}]": float(s.rotor_forces_n[i]) / fmax
                                   for i in range(4)}})
    rec.add("arm_state", {
        "timestamp": t_us, "alpha_rad": s.arm_angle_rad, "alpha_rate_rad_s": s.arm_rate_rad_s,
        "alpha_setpoint_rad": tgt.arm_angle_rad, "gripper": tgt.gripper,
        "torque_nm": float(vehicle.plant.hold[4]) if st.flying else 0.0,
        **{f"servo_pulse_us[{i}]": int(st.servo_pulse_us[i]) for i in range(3)},
        **{f"servo_setpoint_us[{i}]": int(st.servo_pulse_us[i]) for i in range(3)}})
