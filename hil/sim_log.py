"""Write a batch simulation run as an MCAP log of PX4 uORB topics (``logs.px4_topics`` schemas).
Frames: NED world, body FRD, q w-first; timestamps µs since a virtual boot 1 s before the run.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from flatuav.frames import euler_to_quaternion
from flatuav.logs.mcap_writer import LogWriter
from flatuav.logs.px4_topics import PX4_FORMATS

from .controllers.core import SP_ACC, SP_ARM, SP_POS, SP_VEL, SP_YAW
from .model import rotation_body_to_ned

BOOT_OFFSET_US = 1_000_000


def write_run_mcap(path: str | Path, run, prm: np.ndarray, metadata: dict[str, str] | None = None,
                   nav_state: np.ndarray | None = None, gripper: np.ndarray | None = None,
                   texts: list[tuple[float, int, str]] = ()) -> Path:
    """Write ``run`` (:class:`flatuav.hil.paper_sim.SimRun`) to ``path``; ``prm`` the model parameters.

    ``nav_state`` (one PX4 ``vehicle_status.nav_state`` per control period, armed throughout)
    adds ``vehicle_status``, so a report finds the flight's phases; ``gripper`` (0 open, 1
    closed per period) fills ``arm_state.gripper``; ``texts`` are (s since the run's start,
    MAV_SEVERITY, text) messages logged as PX4's ``log_message`` (what the vehicle said).

    Notes
    -----
    Topics (all at the 50 Hz control rate): ``vehicle_attitude`` (q, body FRD -> NED, w first),
    ``vehicle_attitude_setpoint`` (roll/pitch/yaw_body, q_d, thrust_body[2] = -U1 / (4 F_max)),
    ``vehicle_local_position`` (NED x..az, heading), ``trajectory_setpoint``, ``vehicle_angular_velocity``
    (FRD rates), ``actuator_motors`` (control[i] = F_i,cmd / F_max, **in eq. 4's rotor order 1..4**,
    not PX4's quad-+ motor order) and flatuav's ``arm_state``. Timestamps are µs since a virtual
    boot 1 s before the run starts.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    n = run.setpoints.shape[0]
    x = run.states[:n]
    t_us = (BOOT_OFFSET_US + np.round(run.t_s[:n] * 1e6)).astype(np.uint64)
    quat = euler_to_quaternion(x[:, 0], x[:, 1], x[:, 2]).reshape(-1, 4)
    rot = [rotation_body_to_ned(*s[0:3]) for s in x]
    vel = np.array([r @ s[10:13] for r, s in zip(rot, x, strict=True)])
    acc = np.gradient(vel, run.t_s[:n], axis=0) if n > 1 else np.zeros_like(vel)
    info = {name: run.info_column(name) for name in ("roll_d", "pitch_d", "yaw_d", "U1")}
    q_d = euler_to_quaternion(info["roll_d"], info["pitch_d"], info["yaw_d"]).reshape(-1, 4)
    fmax = prm[8] * prm[12] ** 2
    meta = {"source": "flatuav paper-sim", "controller": run.controller,
            "actuator_motors_order": "eq. 4 rotors 1..4 (front, left, back, right)",
            "frames": "NED world, FRD body"}  # fmt: skip
    meta.update(metadata or {})
    with LogWriter(path, metadata={"flatuav": meta}) as log:
        def put(topic: str, cols: dict[str, np.ndarray]) -> None:
            handle = log.topic(topic, PX4_FORMATS[topic])
            log.write_batch(handle, {"timestamp": t_us, **cols})

        put("vehicle_attitude", {"timestamp_sample": t_us, **{f"q[{i}]": quat[:, i] for i in range(4)}})
        put("vehicle_attitude_setpoint", {
            "roll_body": info["roll_d"], "pitch_body": info["pitch_d"], "yaw_body": info["yaw_d"],
            **{f"q_d[{i}]": q_d[:, i] for i in range(4)}, "thrust_body[2]": -info["U1"] / (4 * fmax),
        })  # fmt: skip
        put("vehicle_local_position", {
            "timestamp_sample": t_us, "x": x[:, 3], "y": x[:, 4], "z": x[:, 5],
            "vx": vel[:, 0], "vy": vel[:, 1], "vz": vel[:, 2], "z_deriv": vel[:, 2],
            "ax": acc[:, 0], "ay": acc[:, 1], "az": acc[:, 2], "heading": x[:, 2],
            "xy_valid": np.ones(n), "z_valid": np.ones(n), "v_xy_valid": np.ones(n),
            "v_z_valid": np.ones(n), "heading_good_for_control": np.ones(n),
        })  # fmt: skip
        sp = run.setpoints
        put("trajectory_setpoint", {
            **{f"position[{i}]": sp[:, SP_POS + i] for i in range(3)},
            **{f"velocity[{i}]": sp[:, SP_VEL + i] for i in range(3)},
            **{f"acceleration[{i}]": sp[:, SP_ACC + i] for i in range(3)},
            "yaw": sp[:, SP_YAW],
        })  # fmt: skip
        put("vehicle_angular_velocity", {"timestamp_sample": t_us, **{f"xyz[{i}]": x[:, 7 + i] for i in range(3)}})
        put("actuator_motors", {"timestamp_sample": t_us, **{f"control[{i}]": run.force_cmd[:, i] / fmax for i in range(4)}})
        put("arm_state", {
            "alpha_rad": x[:, 6], "alpha_rate_rad_s": x[:, 13], "alpha_setpoint_rad": sp[:, SP_ARM],
            "torque_nm": run.arm_torque, **({} if gripper is None else {"gripper": gripper[:n]}),
        })  # fmt: skip
        if nav_state is not None:
            put("vehicle_status", {"arming_state": np.full(n, 2, np.uint8),
                                   "nav_state": np.asarray(nav_state[:n], np.uint8),
                                   "vehicle_type": np.ones(n, np.uint8),
                                   "pre_flight_checks_pass": np.ones(n, bool)})
        if texts:
            write_logged_messages(log, [(BOOT_OFFSET_US + round(t * 1e6), severity, text)
                                        for t, severity, text in texts])
    return path


@functools.cache
def _logged_message_encoder():
    from mcap_ros2._dynamic import serialize_dynamic

    from flatuav.logs import conventions as cv

    name = cv.LOGGED_MESSAGE_SCHEMA
    encoders = serialize_dynamic(name, cv.EXTRA_SCHEMAS[name])
    return encoders.get(name) or encoders[name.split("/")[-1]]


def write_logged_messages(writer: LogWriter, texts: list[tuple[int, int, str]]) -> int:
    """Log (timestamp µs since boot, MAV_SEVERITY, text) messages as PX4's logged messages
    (``FlightLog.messages``); returns how many were written."""
    from flatuav.logs import conventions as cv

    name = cv.LOGGED_MESSAGE_SCHEMA
    handle = writer.raw_topic(cv.LOGGED_MESSAGES_TOPIC, "cdr", name, "ros2msg",
                              cv.EXTRA_SCHEMAS[name].encode())
    encode = _logged_message_encoder()
    # ULog levels are ASCII digits '0' (emergency) .. '7' (debug), as MAV_SEVERITY 0..7
    payloads = [encode({"timestamp": t, "level": 48 + min(max(sev, 0), 7), "tagged": False,
                        "tag": 0, "text": text}) for t, sev, text in texts]
    times = np.array([t for t, _, _ in texts], dtype=np.uint64) * np.uint64(1000)
    return writer.write_encoded(handle, payloads, times)
