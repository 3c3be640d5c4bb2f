"""uORB-named topics from the vehicle's MAVLink messages (a tlog, or its MCAP). Frames PX4's, which
are MAVLink's: local NED, body FRD, quaternions w, x, y, z; SI units (table: the docs page).
"""

from __future__ import annotations

import numpy as np

from flatuav.frames import euler_to_quaternion
from flatuav.geodesy import Home, geodetic_to_ned

from .derived import Columns, Derivation, Getter, first_present
from .flight_modes import decode_modes


def _attitude_quaternion(get: Getter) -> Columns:
    c = get("ATTITUDE_QUATERNION", 0)
    return {"timestamp": c["timestamp"], **{f"q[{i}]": c[f"q{i + 1}"] for i in range(4)}}


def _attitude_euler(get: Getter) -> Columns:
    c = get("ATTITUDE", 0)
    q = euler_to_quaternion(c["roll"], c["pitch"], c["yaw"]).astype(np.float32)
    return {"timestamp": c["timestamp"], **{f"q[{i}]": q[:, i] for i in range(4)}}


def _origin(get: Getter) -> Home | None:
    """The local frame's geodetic origin: GPS_GLOBAL_ORIGIN, else HOME_POSITION (1e7 deg, mm)."""
    for kind, lat, lon, alt in (("GPS_GLOBAL_ORIGIN", "latitude", "longitude", "altitude"),
                                ("HOME_POSITION", "latitude", "longitude", "altitude")):
        c = get(kind, 0)
        if c is not None and len(c["timestamp"]) and (c[lat][-1] or c[lon][-1]):
            return Home(float(c[lat][-1]) / 1e7, float(c[lon][-1]) / 1e7, float(c[alt][-1]) / 1e3)
    return None


def _local_position(get: Getter) -> Columns:
    c = get("LOCAL_POSITION_NED", 0)
    out = {"timestamp": c["timestamp"], **{k: c[k] for k in ("x", "y", "z", "vx", "vy", "vz")}}
    home = _origin(get)
    if home is not None:
        n = len(c["timestamp"])
        out.update(ref_lat=np.full(n, home.lat_deg), ref_lon=np.full(n, home.lon_deg),
                   ref_alt=np.full(n, home.alt_m, dtype=np.float32))
    return out


def _local_from_global(get: Getter) -> Columns:
    """LOCAL_POSITION_NED's stand-in for a vehicle that sends none: GLOBAL_POSITION_INT projected
    about the local origin (GPS_GLOBAL_ORIGIN / HOME_POSITION, else the first fix) with PX4's
    map projection; z = -(alt AMSL - origin alt); velocities cm/s NED -> m/s."""
    c = get("GLOBAL_POSITION_INT", 0)
    lat, lon, alt = c["lat"] / 1e7, c["lon"] / 1e7, c["alt"] / 1e3
    fixed = np.flatnonzero((c["lat"] != 0) | (c["lon"] != 0))
    home = _origin(get)
    if home is None:
        first = int(fixed[0]) if len(fixed) else 0
        home = Home(float(lat[first]), float(lon[first]), float(alt[first]))
    ned = geodetic_to_ned(lat, lon, alt, home, projection="px4").astype(np.float32)
    ned[(c["lat"] == 0) & (c["lon"] == 0)] = np.nan  # no fix yet
    n = len(lat)
    return {"timestamp": c["timestamp"], "x": ned[:, 0], "y": ned[:, 1], "z": ned[:, 2],
            "vx": c["vx"] / np.float32(100), "vy": c["vy"] / np.float32(100),
            "vz": c["vz"] / np.float32(100), "ref_lat": np.full(n, home.lat_deg),
            "ref_lon": np.full(n, home.lon_deg), "ref_alt": np.full(n, home.alt_m, np.float32)}


def _attitude_setpoint(get: Getter) -> Columns:
    c = get("ATTITUDE_TARGET", 0)
    out = {"timestamp": c["timestamp"], **{f"q_d[{i}]": c[f"q[{i}]"] for i in range(4)}}
    out["thrust_body[2]"] = -c["thrust"]  # MAVLink thrust = |thrust_body|, up is -z in FRD
    return out


def _attitude_setpoint_euler(get: Getter) -> Columns:
    """NAV_CONTROLLER_OUTPUT (ArduPilot sends no ATTITUDE_TARGET): nav_roll, nav_pitch, nav_bearing
    = "current desired roll / pitch / heading" (deg, MAVLink common.xml) -> rad and q_d (ZYX)."""
    c = get("NAV_CONTROLLER_OUTPUT", 0)
    roll, pitch = np.radians(c["nav_roll"]), np.radians(c["nav_pitch"])
    yaw = np.radians(c["nav_bearing"].astype(np.float64))
    q = euler_to_quaternion(roll, pitch, yaw).astype(np.float32)
    return {"timestamp": c["timestamp"], "roll_body": roll.astype(np.float32),
            "pitch_body": pitch.astype(np.float32), "yaw_body": yaw.astype(np.float32),
            **{f"q_d[{i}]": q[:, i] for i in range(4)}}


def _trajectory_setpoint(get: Getter) -> Columns:
    c = get("POSITION_TARGET_LOCAL_NED", 0)
    out = {"timestamp": c["timestamp"]}
    for target, source in (("position", ("x", "y", "z")), ("velocity", ("vx", "vy", "vz")),
                           ("acceleration", ("afx", "afy", "afz"))):
        for i, name in enumerate(source):
            out[f"{target}[{i}]"] = c[name]
    out["yaw"], out["yawspeed"] = c["yaw"], c["yaw_rate"]
    return out


def _global_position(get: Getter) -> Columns:
    c = get("GLOBAL_POSITION_INT", 0)
    return {"timestamp": c["timestamp"], "lat": c["lat"] / 1e7, "lon": c["lon"] / 1e7,
            "alt": (c["alt"] / 1000.0).astype(np.float32)}


def _gps(get: Getter) -> Columns:
    c = get("GPS_RAW_INT", 0)
    return {"timestamp": c["timestamp"], "latitude_deg": c["lat"] / 1e7,
            "longitude_deg": c["lon"] / 1e7, "altitude_msl_m": c["alt"] / 1e3,
            "vel_m_s": (c["vel"] / 100.0).astype(np.float32),
            "cog_rad": np.radians(c["cog"] / 100.0).astype(np.float32),
            "fix_type": c["fix_type"], "satellites_used": c["satellites_visible"],
            "hdop": (c["eph"] / 100.0).astype(np.float32),  # eph, epv: DOP x 100
            "vdop": (c["epv"] / 100.0).astype(np.float32)}


def _outputs(get: Getter) -> Columns:
    c = get("SERVO_OUTPUT_RAW", 0)
    out = {"timestamp": c["timestamp"]}
    for i in range(16):
        name = f"servo{i + 1}_raw"
        if name in c:
            out[f"output[{i}]"] = c[name].astype(np.float32)
    return out


def _angular_velocity(get: Getter) -> Columns:
    c = get("ATTITUDE", 0)
    return {"timestamp": c["timestamp"], "xyz[0]": c["rollspeed"], "xyz[1]": c["pitchspeed"],
            "xyz[2]": c["yawspeed"]}


def _battery(get: Getter) -> Columns:
    """SYS_STATUS: voltage_battery mV, current_battery cA (-1: unknown), battery_remaining %
    (-1: unknown) -> V, A, 0..1 (NaN where unknown)."""
    c = get("SYS_STATUS", 0)
    current = np.where(c["current_battery"] < 0, np.nan, c["current_battery"] / 100.0)
    remaining = np.where(c["battery_remaining"] < 0, np.nan, c["battery_remaining"] / 100.0)
    return {"timestamp": c["timestamp"], "voltage_v": (c["voltage_battery"] / 1000.0).astype(
        np.float32), "current_a": current.astype(np.float32),
        "remaining": remaining.astype(np.float32)}


def _status(get: Getter) -> Columns:
    """HEARTBEAT of the vehicle: armed = base_mode bit 7 (MAV_MODE_FLAG_SAFETY_ARMED); the flight
    mode decoded for the autopilot and vehicle type that sent it (:func:`decode_modes`)."""
    c = get("HEARTBEAT", 0)
    armed = (c["base_mode"].astype(np.int64) & 128) != 0
    names, nav = [], np.zeros(0, dtype=np.int64)
    if len(c["timestamp"]):
        pairs = np.stack([c["autopilot"].astype(np.int64), c["type"].astype(np.int64)], axis=1)
        nav = np.full(len(pairs), -1, dtype=np.int64)
        names = [""] * len(pairs)
        for autopilot, mav_type in np.unique(pairs, axis=0):
            rows = np.flatnonzero((pairs[:, 0] == autopilot) & (pairs[:, 1] == mav_type))
            part_names, part_nav = decode_modes(int(autopilot), int(mav_type),
                                                c["custom_mode"][rows])
            nav[rows] = part_nav
            for row, name in zip(rows, part_names, strict=True):
                names[row] = name
    return {"timestamp": c["timestamp"], "arming_state": np.where(armed, 2, 1).astype(np.uint8),
            "nav_state": nav.astype(np.int16), "flight_mode": np.array(names, dtype=object),
            "base_mode": c["base_mode"], "custom_mode": c["custom_mode"],
            "system_status": c["system_status"]}


#: uORB topic -> alternatives (MAVLink message, builder), the first the log has is used.
RULES: dict[str, list[tuple[str, object]]] = {
    "vehicle_attitude": [("ATTITUDE_QUATERNION", _attitude_quaternion),
                         ("ATTITUDE", _attitude_euler)],
    "vehicle_local_position": [("LOCAL_POSITION_NED", _local_position),
                               ("GLOBAL_POSITION_INT", _local_from_global)],
    "vehicle_attitude_setpoint": [("ATTITUDE_TARGET", _attitude_setpoint),
                                  ("NAV_CONTROLLER_OUTPUT", _attitude_setpoint_euler)],
    "trajectory_setpoint": [("POSITION_TARGET_LOCAL_NED", _trajectory_setpoint)],
    "vehicle_global_position": [("GLOBAL_POSITION_INT", _global_position)],
    "vehicle_gps_position": [("GPS_RAW_INT", _gps)],
    "actuator_outputs": [("SERVO_OUTPUT_RAW", _outputs)],
    "vehicle_angular_velocity": [("ATTITUDE", _angular_velocity)],
    "battery_status": [("SYS_STATUS", _battery)],
    "vehicle_status": [("HEARTBEAT", _status)],
}


def mavlink_derivations(have: set[tuple[str, int]]) -> list[Derivation]:
    """The uORB topics the vehicle's MAVLink messages in ``have`` give (see :data:`RULES`)."""
    out = []
    for topic, alternatives in RULES.items():
        source = first_present(have, *(kind for kind, _build in alternatives))
        if source is not None:
            build = dict(alternatives)[source]
            out.append(Derivation(topic, source, build))
    return out
