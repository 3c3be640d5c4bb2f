"""The replay's time series (``plots/*``): what a drone engineer checks against the 3D scene.
Frames: positions and velocities NED, body rates FRD, angles ZYX Euler of PX4's q (w, x, y, z).
"""

from __future__ import annotations

import numpy as np
import rerun as rr

from flatuav.frames import quaternion_to_euler

TIMELINE = "time"

#: PX4 v1.14 ``vehicle_status.nav_state`` names (msg/VehicleStatus.msg NAVIGATION_STATE_*).
NAV_STATES = {0: "MANUAL", 1: "ALTCTL", 2: "POSCTL", 3: "MISSION", 4: "LOITER", 5: "RTL",
              6: "POSITION_SLOW", 10: "ACRO", 12: "DESCEND", 13: "TERMINATION", 14: "OFFBOARD",
              15: "STAB", 17: "TAKEOFF", 18: "LAND", 19: "FOLLOW", 20: "PRECLAND", 21: "ORBIT",
              22: "VTOL_TAKEOFF"}
FLOWN, SETPOINT, PLAN = [60, 200, 255], [255, 200, 60], [255, 70, 70]
AXIS_COLORS = [[255, 90, 90], [90, 220, 90], [90, 140, 255]]

#: entity -> (legend name, colour) for every series a replay may write.
SERIES_STYLE: dict[str, tuple[str, list[int]]] = {
    **{f"plots/attitude/{a}": (a, c) for a, c in zip(("roll", "pitch"), AXIS_COLORS[:2], strict=True)},
    **{f"plots/attitude/{a}_sp": (f"{a} sp", [v // 2 + 100 for v in c])
       for a, c in zip(("roll", "pitch"), AXIS_COLORS[:2], strict=True)},
    "plots/yaw/yaw": ("yaw", FLOWN), "plots/yaw/yaw_sp": ("yaw sp", SETPOINT),
    **{f"plots/rates/{a}": (a, c) for a, c in zip(("p", "q", "r"), AXIS_COLORS, strict=True)},
    **{f"plots/rates/{a}_sp": (f"{a} sp", [v // 2 + 100 for v in c])
       for a, c in zip(("p", "q", "r"), AXIS_COLORS, strict=True)},
    **{f"plots/{kind}/{axis}/{what}": (what, color) for kind in ("position", "velocity")
       for axis in ("x", "y", "z")
       for what, color in (("flown", FLOWN), ("setpoint", SETPOINT), ("plan", PLAN))},
    **{f"plots/tracking/e{a}": (f"e{a}", c) for a, c in zip("xyz", AXIS_COLORS, strict=True)},
    "plots/tracking/norm": ("|e|", [230, 230, 230]),
    "plots/grip/miss": ("tip to object", [255, 0, 220]),
    **{f"plots/motors/m{i}": (f"m{i}", None) for i in range(1, 9)},
    "plots/motors/thrust_sp": ("thrust sp", [255, 255, 255]),
    "plots/battery/voltage": ("V", [120, 220, 120]),
    "plots/battery/remaining": ("%", [220, 220, 120]),
    **{f"plots/estimator/{k}": (k, None) for k in ("pos", "vel", "hgt", "mag")},
    "plots/arm/angle/alpha": ("alpha", FLOWN), "plots/arm/angle/alpha_sp": ("alpha sp", SETPOINT),
    "plots/arm/angle/plan": ("plan", PLAN),
    "plots/arm/gripper/gripper": ("gripper", FLOWN), "plots/arm/gripper/plan": ("plan", PLAN),
    "plots/arm/torque/torque": ("torque", FLOWN),
    **{f"plots/arm/servo/s{i}": (f"s{i}", c) for i, c in zip((1, 2, 3), AXIS_COLORS, strict=True)},
    **{f"plots/arm/servo/s{i}_sp": (f"s{i} sp", [v // 2 + 100 for v in c])
       for i, c in zip((1, 2, 3), AXIS_COLORS, strict=True)},
}


def scalars(rec: rr.RecordingStream, path: str, times: np.ndarray, values: np.ndarray,
            entities: dict[str, int]) -> None:
    """One series, finite samples only; counts what was sent in ``entities``."""
    values = np.asarray(values, dtype=np.float64)
    good = np.isfinite(values)
    if not good.any():
        return
    rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=times[good])],
                     columns=rr.Scalars.columns(scalars=values[good]))
    entities[path] = entities.get(path, 0) + int(good.sum())


def log_series_styles(rec: rr.RecordingStream, entities: dict[str, int],
                      done: set[str] | None = None) -> None:
    """Legend names and colours (static SeriesLines) of the series that have data."""
    for path, (name, color) in SERIES_STYLE.items():
        if path in entities and (done is None or path not in done):
            rec.log(path, rr.SeriesLines(names=[name], colors=None if color is None else [color],
                                         widths=[1.5]), static=True)
            if done is not None:
                done.add(path)


def _first(log, *topics: str) -> str | None:
    return next((t for t in topics if log.has(t)), None)


def _field(columns, name: str) -> np.ndarray | None:
    return np.asarray(columns[name], dtype=np.float64) if name in columns else None


def _euler_deg(q: np.ndarray) -> np.ndarray:
    return np.rad2deg(quaternion_to_euler(q))


def mode_names(status) -> list[str] | None:
    """Flight-mode name per ``vehicle_status`` row (``status``: its columns, a
    :class:`~flatuav.logs.flight_log.TopicColumns` or a DataFrame): the autopilot's own
    (``flight_mode``, which the tlog and DataFlash readers decode: ``AUTO``, ``Mission``), else
    PX4's nav_state."""
    if "flight_mode" in status:
        return [str(m) for m in status["flight_mode"]]
    nav = _field(status, "nav_state")
    if nav is None:
        return None
    return [NAV_STATES.get(int(v), f"nav_state {int(v)}") for v in nav]


def _state_changes(rec, path: str, times: np.ndarray, states: list[str],
                   entities: dict[str, int]) -> None:
    keep = [0] + [i for i in range(1, len(states)) if states[i] != states[i - 1]]
    rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=times[keep])],
                     columns=rr.StateChange.columns(state=[states[i] for i in keep]))
    entities[path] = entities.get(path, 0) + len(keep)


def log_modes(rec, log, entities: dict[str, int]) -> None:
    """``plots/mode/flight_mode`` and ``plots/mode/arming`` state lanes from vehicle_status."""
    if not log.has("vehicle_status"):
        return
    status = log.columns("vehicle_status")
    if not len(status):
        return
    times = status.time_s
    names = mode_names(status)
    if names is not None:
        _state_changes(rec, "plots/mode/flight_mode", times, names, entities)
    arming = _field(status, "arming_state")
    if arming is not None:
        _state_changes(rec, "plots/mode/arming", times,
                       ["ARMED" if v == 2 else "DISARMED" for v in arming], entities)


def log_attitude_and_rates(rec, log, entities: dict[str, int]) -> None:
    """Roll/pitch and yaw (deg) vs the setpoint q_d; body rates p, q, r (deg/s) vs setpoint."""
    q_names = [f"q[{i}]" for i in range(4)]
    topic = _first(log, "vehicle_attitude", "vehicle_attitude_groundtruth")
    if topic is not None:
        att = log.columns(topic, fields=q_names)
        euler = _euler_deg(att.stack(q_names))
        t = att.time_s
        for k, name in enumerate(("roll", "pitch")):
            scalars(rec, f"plots/attitude/{name}", t, euler[:, k], entities)
        scalars(rec, "plots/yaw/yaw", t, euler[:, 2], entities)
    if log.has("vehicle_attitude_setpoint"):
        sp = log.columns("vehicle_attitude_setpoint")
        names = [f"q_d[{i}]" for i in range(4)]
        if all(n in sp for n in names):
            q = sp.stack(names)
            ok = np.linalg.norm(q, axis=1) > 0.5
            euler = np.full((len(q), 3), np.nan)
            euler[ok] = _euler_deg(q[ok])
            t = sp.time_s
            for k, name in enumerate(("roll", "pitch")):
                scalars(rec, f"plots/attitude/{name}_sp", t, euler[:, k], entities)
            scalars(rec, "plots/yaw/yaw_sp", t, euler[:, 2], entities)
    topic = _first(log, "vehicle_angular_velocity", "vehicle_angular_velocity_groundtruth")
    if topic is not None:
        rates = log.columns(topic)
        t = rates.time_s
        for k, name in enumerate(("p", "q", "r")):
            values = _field(rates, f"xyz[{k}]")
            if values is not None:
                scalars(rec, f"plots/rates/{name}", t, np.rad2deg(values), entities)
    if log.has("vehicle_rates_setpoint"):
        sp = log.columns("vehicle_rates_setpoint")
        t = sp.time_s
        for axis, name in zip(("roll", "pitch", "yaw"), ("p", "q", "r"), strict=True):
            values = _field(sp, axis)
            if values is not None:
                scalars(rec, f"plots/rates/{name}_sp", t, np.rad2deg(values), entities)


def log_position_velocity(rec, log, reference, entities: dict[str, int]) -> None:
    """Per axis: flown (vehicle_local_position), setpoint (trajectory_setpoint, else
    vehicle_local_position_setpoint) and plan, for position (m) and velocity (m/s), NED; and the
    tracking error flown minus plan (else minus setpoint)."""
    axes = ("x", "y", "z")
    flown = None
    topic = _first(log, "vehicle_local_position", "vehicle_local_position_groundtruth")
    if topic is not None:
        lpos = log.columns(topic)
        t = lpos.time_s
        for a in axes:
            for kind, name in (("position", a), ("velocity", f"v{a}")):
                values = _field(lpos, name)
                if values is not None:
                    scalars(rec, f"plots/{kind}/{a}/flown", t, values, entities)
        if all(a in lpos for a in axes):
            flown = (t, lpos.stack(list(axes)))
    setpoint = None
    if log.has("trajectory_setpoint"):
        sp = log.columns("trajectory_setpoint")
        t = sp.time_s
        for i, a in enumerate(axes):
            for kind, name in (("position", f"position[{i}]"), ("velocity", f"velocity[{i}]")):
                values = _field(sp, name)
                if values is not None:
                    scalars(rec, f"plots/{kind}/{a}/setpoint", t, values, entities)
        names = [f"position[{i}]" for i in range(3)]
        if all(n in sp for n in names):
            setpoint = (t, sp.stack(names))
    elif log.has("vehicle_local_position_setpoint"):
        sp = log.columns("vehicle_local_position_setpoint")
        t = sp.time_s
        for a in axes:
            for kind, name in (("position", a), ("velocity", f"v{a}")):
                values = _field(sp, name)
                if values is not None:
                    scalars(rec, f"plots/{kind}/{a}/setpoint", t, values, entities)
    wanted = None
    if reference is not None:
        t_ref, plan = reference
        for a in axes:
            scalars(rec, f"plots/position/{a}/plan", t_ref, plan.samples[a], entities)
            scalars(rec, f"plots/velocity/{a}/plan", t_ref, plan.samples[f"v{a}"], entities)
        scalars(rec, "plots/arm/angle/plan", t_ref, np.rad2deg(plan.samples["arm_angle"]),
                entities)
        scalars(rec, "plots/arm/gripper/plan", t_ref, plan.samples["gripper"], entities)
        wanted = (t_ref, plan.position_ned_m.astype(float))
    elif setpoint is not None:
        good = np.all(np.isfinite(setpoint[1]), axis=1)
        if good.sum() >= 2:
            wanted = (setpoint[0][good], setpoint[1][good])
    if wanted is not None and flown is not None:
        t, xyz = flown
        inside = (t >= wanted[0][0]) & (t <= wanted[0][-1])
        target = np.column_stack([np.interp(t[inside], wanted[0], wanted[1][:, k])
                                  for k in range(3)])
        error = xyz[inside] - target
        for k, a in enumerate(axes):
            scalars(rec, f"plots/tracking/e{a}", t[inside], error[:, k], entities)
        scalars(rec, "plots/tracking/norm", t[inside], np.linalg.norm(error, axis=1), entities)


def log_motors(rec, log, entities: dict[str, int]) -> None:
    """Motor commands 0..1 (actuator_motors control, else actuator_outputs) and the collective
    thrust setpoint (0..1: -vehicle_thrust_setpoint.xyz[2], else the attitude setpoint's)."""
    for topic, prefix in (("actuator_motors", "control"), ("actuator_outputs", "output")):
        if not log.has(topic):
            continue
        frame = log.columns(topic)
        columns = [c for c in frame.names if c.startswith(f"{prefix}[")][:8]
        values = frame.stack(columns)
        used = [i for i in range(len(columns)) if np.isfinite(values[:, i]).any()
                and np.nanmax(np.abs(values[:, i])) > 0]
        t = frame.time_s
        for i in used[:8]:
            scalars(rec, f"plots/motors/m{i + 1}", t, values[:, i], entities)
        if used:
            break
    for topic, name in (("vehicle_thrust_setpoint", "xyz[2]"),
                        ("vehicle_attitude_setpoint", "thrust_body[2]")):
        if log.has(topic):
            frame = log.columns(topic)
            values = _field(frame, name)
            if values is not None and np.nanmax(np.abs(values), initial=0.0) > 0:
                scalars(rec, "plots/motors/thrust_sp", frame.time_s, -values, entities)
                break


def log_power_estimator(rec, log, entities: dict[str, int]) -> None:
    """Battery voltage (V) and remaining (%); EKF2 innovation test ratios (< 1 passes)."""
    if log.has("battery_status"):
        bat = log.columns("battery_status")
        t = bat.time_s
        volts = _field(bat, "voltage_v")
        if volts is not None and np.nanmax(volts, initial=0.0) > 0:
            scalars(rec, "plots/battery/voltage", t, volts, entities)
        remaining = _field(bat, "remaining")
        if remaining is not None and np.nanmax(remaining, initial=0.0) > 0:
            scalars(rec, "plots/battery/remaining", t, 100.0 * remaining, entities)
    if log.has("estimator_status"):
        est = log.columns("estimator_status")
        t = est.time_s
        for k in ("pos", "vel", "hgt", "mag"):
            values = _field(est, f"{k}_test_ratio")
            if values is not None:
                scalars(rec, f"plots/estimator/{k}", t, values, entities)


def log_arm_state(rec, log, entities: dict[str, int]) -> None:
    """arm_state: angle and setpoint (deg), gripper (0 open .. 1 closed), joint torque (N m),
    servo pulses and their setpoints (µs)."""
    if not log.has("arm_state"):
        return
    arm = log.columns("arm_state")
    t = arm.time_s
    for name, path, scale in (("alpha_rad", "angle/alpha", 180 / np.pi),
                              ("alpha_setpoint_rad", "angle/alpha_sp", 180 / np.pi),
                              ("gripper", "gripper/gripper", 1.0),
                              ("torque_nm", "torque/torque", 1.0)):
        values = _field(arm, name)
        if values is not None:
            scalars(rec, f"plots/arm/{path}", t, values * scale, entities)
    for i in range(3):
        for name, suffix in (("servo_pulse_us", ""), ("servo_setpoint_us", "_sp")):
            values = _field(arm, f"{name}[{i}]")
            if values is not None and np.nanmax(values, initial=0.0) > 0:
                scalars(rec, f"plots/arm/servo/s{i + 1}{suffix}", t, values, entities)


def log_plots(rec: rr.RecordingStream, log, reference, entities: dict[str, int]) -> None:
    """Every time series of the replay; ``reference`` = (plan times s since boot, Plan) or None.

    Notes
    -----
    Units in every entity's panel title (see :mod:`.replay_layout`); positions and velocities NED,
    body rates FRD, angles ZYX Euler of PX4's q (w, x, y, z). Each panel's entities, the topics they
    come from and the fallbacks are listed in :data:`SERIES_STYLE` and the ``log_*`` functions of this module.
    """
    log_modes(rec, log, entities)
    log_attitude_and_rates(rec, log, entities)
    log_position_velocity(rec, log, reference, entities)
    log_motors(rec, log, entities)
    log_power_estimator(rec, log, entities)
    log_arm_state(rec, log, entities)
