"""uORB-named topics from an ArduPilot DataFlash log's messages (a ``.bin``/``.log``, or its MCAP),
in PX4's frames and SI units: ArduPilot's degrees, deg/s, centi-units and cm converted.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from flatuav.frames import euler_to_quaternion
from flatuav.geodesy import Home, geodetic_to_ned

from .derived import Columns, Derivation, Getter
from .flight_modes import (
    MAV_AUTOPILOT_ARDUPILOTMEGA,
    ardupilot_firmware,
    ardupilot_mode_names,
    decode_modes,
    nav_state_of_ardupilot_mode,
)

#: ArduPilot ``LogEvent`` ids (libraries/AP_Logger/AP_Logger.h) flatuav names.
EVENTS = {
    10: "ARMED", 11: "DISARMED", 15: "AUTO_ARMED", 17: "LAND_COMPLETE_MAYBE", 18: "LAND_COMPLETE",
    19: "LOST_GPS", 21: "FLIP_START", 22: "FLIP_END", 25: "SET_HOME", 28: "NOT_LANDED",
    41: "FENCE_ENABLE", 42: "FENCE_DISABLE", 46: "GRIPPER_GRAB", 47: "GRIPPER_RELEASE",
    49: "PARACHUTE_DISABLED", 50: "PARACHUTE_ENABLED", 51: "PARACHUTE_RELEASED",
    54: "MOTORS_EMERGENCY_STOPPED", 55: "MOTORS_EMERGENCY_STOP_CLEARED",
    56: "MOTORS_INTERLOCK_DISABLED", 57: "MOTORS_INTERLOCK_ENABLED", 60: "EKF_ALT_RESET",
    61: "LAND_CANCELLED_BY_PILOT", 62: "EKF_YAW_RESET", 67: "GPS_PRIMARY_CHANGED",
    163: "SURFACED", 164: "NOT_SURFACED", 165: "BOTTOMED", 166: "NOT_BOTTOMED",
}  # fmt: skip
EVENT_ARMED, EVENT_DISARMED, EVENT_LANDED, EVENT_NOT_LANDED = 10, 11, 18, 28
#: ArduPilot ``LogErrorSubsystem`` ids (libraries/AP_Logger/AP_Logger.h).
ERROR_SUBSYSTEMS = {
    1: "MAIN", 2: "RADIO", 3: "COMPASS", 4: "OPTFLOW", 5: "FAILSAFE_RADIO", 6: "FAILSAFE_BATT",
    7: "FAILSAFE_GPS", 8: "FAILSAFE_GCS", 9: "FAILSAFE_FENCE", 10: "FLIGHT_MODE", 11: "GPS",
    12: "CRASH_CHECK", 13: "FLIP", 14: "AUTOTUNE", 15: "PARACHUTES", 16: "EKFCHECK",
    17: "FAILSAFE_EKFINAV", 18: "BARO", 19: "CPU", 20: "FAILSAFE_ADSB", 21: "TERRAIN",
    22: "NAVIGATION", 23: "FAILSAFE_TERRAIN", 24: "EKF_PRIMARY", 25: "THRUST_LOSS_CHECK",
    26: "FAILSAFE_SENSORS", 27: "FAILSAFE_LEAK", 28: "PILOT_INPUT", 29: "FAILSAFE_VIBE",
}  # fmt: skip
#: Length units a log states (FMTU) -> metres per unit.
LENGTH_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
#: Old logs' numbered copies of a multi-instance message: name -> (message, instance).
NUMBERED = {"IMU2": ("IMU", 1), "IMU3": ("IMU", 2), "GPS2": ("GPS", 1), "BAR2": ("BARO", 1),
            "BAR3": ("BARO", 2), "MAG2": ("MAG", 1), "MAG3": ("MAG", 2)}
#: Copter FRAME_CLASS -> MAV_TYPE (ArduCopter's own frame -> HEARTBEAT type mapping).
COPTER_FRAME_TYPES = {1: 2, 2: 13, 3: 14, 4: 14, 5: 13, 7: 15, 11: 4, 13: 4}


@dataclass(frozen=True)
class DataflashContext:
    """What the rules need to know about the log besides its messages.

    ``firmware``: ``Copter``, ``Plane``, ``Rover``, ``Sub`` (or ``""``: not stated);
    ``mav_type``: the MAVLink type the vehicle reports (mode tables); ``formats``: each message's
    format chars and columns; ``units``: each field's unit as the log states it (FMTU).
    """

    firmware: str
    mav_type: int
    formats: dict[str, tuple[str, tuple[str, ...]]] = field(default_factory=dict)
    units: dict[str, dict[str, str]] = field(default_factory=dict)

    def unit(self, message: str, column: str) -> str:
        """A field's unit as the log states it (``""`` when the log has no FMTU)."""
        return self.units.get(message, {}).get(column, "")

    def char(self, message: str, column: str) -> str:
        """A field's DataFlash format char (``""`` when unknown)."""
        chars, columns = self.formats.get(message, ("", ()))
        i = columns.index(column) if column in columns else -1
        return chars[i] if 0 <= i < len(chars) else ""


#: FIRMWARE names in version texts (``ArduCopter V4.1.1``, ``APM:Copter V3.3``) and VER.BU build
#: types (AP_Vehicle: 1 rover, 2 copter, 3 plane, 7 sub, 13 heli) -> (firmware, MAV_TYPE).
_FIRMWARE_TEXT = re.compile(r"\b(?:Ardu|APM:)(Copter|Plane|Rover|Sub)\b")
_BUILD_TYPES = {1: ("Rover", 10), 2: ("Copter", 2), 3: ("Plane", 1), 7: ("Sub", 12),
                13: ("Copter", 4)}
_DEFAULT_TYPES = {"Copter": 2, "Plane": 1, "Rover": 10, "Sub": 12}


def detect_firmware(texts: list[str], build: int | None,
                    parameters: dict[str, float]) -> tuple[str, int]:
    """(firmware, MAV_TYPE) of the vehicle that wrote the log: VER.BU, else its version text
    (MSG), as pymavlink's DFReader decides; the Copter frame from FRAME_CLASS."""
    firmware, mav_type = _BUILD_TYPES.get(int(build), ("", 0)) if build is not None else ("", 0)
    if not firmware:
        match = next((m for m in (_FIRMWARE_TEXT.search(t) for t in texts) if m), None)
        if match:
            firmware = match.group(1)
            mav_type = _DEFAULT_TYPES[firmware]
    if firmware == "Copter" and mav_type != 4:
        mav_type = COPTER_FRAME_TYPES.get(int(parameters.get("FRAME_CLASS", 1) or 1), 2)
    if firmware == "Rover" and int(parameters.get("FRAME_CLASS", 1) or 1) == 2:
        mav_type = 11  # boat
    return firmware, mav_type


#: LOG_BITMASK bits that switch ATT (and RATE) logging on: ATTITUDE_FAST (bit 0) and
#: ATTITUDE_MED (bit 1), the same bits in Copter, Plane, Rover and Sub (their defines.h MASK_LOG_*).
ATTITUDE_BITS = 0b11


def attitude_not_logged(parameters: dict) -> str:
    """Why an ArduPilot log has no attitude: ``""``, or the LOG_BITMASK sentence."""
    mask = parameters.get("LOG_BITMASK")
    if mask is None or int(mask) & ATTITUDE_BITS:
        return ""
    return (f"ArduPilot did not log ATT: LOG_BITMASK {int(mask)} has the attitude bits "
            "(0 ATTITUDE_FAST, 1 ATTITUDE_MED) off")


# -- helpers ------------------------------------------------------------------------------------
def _f32(values) -> np.ndarray:
    return np.asarray(values, dtype=np.float32)


def _rad(values) -> np.ndarray:
    return np.radians(np.asarray(values, dtype=np.float64)).astype(np.float32)


def _quaternion_from_euler_deg(c: Columns, roll: str, pitch: str, yaw: str) -> dict:
    q = euler_to_quaternion(np.radians(c[roll]), np.radians(c[pitch]),
                            np.radians(c[yaw])).astype(np.float32)
    return {f"q[{i}]": q[:, i] for i in range(4)}


def _channels(c: Columns) -> list[tuple[int, str]]:
    """(0-based output, column) of RCOU/RCIN channel columns: C1.., Ch1.., Chan1.."""
    out = []
    for name in c:
        match = re.fullmatch(r"(?:C|Ch|Chan)(\d+)", name)
        if match:
            out.append((int(match.group(1)) - 1, name))
    return sorted(out)


# -- rules --------------------------------------------------------------------------------------
def _attitude_att(get: Getter, ctx: DataflashContext) -> Columns:
    c = get("ATT", 0)
    return {"timestamp": c["timestamp"], **_quaternion_from_euler_deg(c, "Roll", "Pitch", "Yaw")}


def _attitude_quaternion(source: str, instance: int):
    def build(get: Getter, ctx: DataflashContext) -> Columns:
        c = get(source, instance)
        return {"timestamp": c["timestamp"], **{f"q[{i}]": _f32(c[f"Q{i + 1}"]) for i in range(4)}}
    return build


def _attitude_ekf(source: str, instance: int):
    def build(get: Getter, ctx: DataflashContext) -> Columns:
        c = get(source, instance)
        return {"timestamp": c["timestamp"], **_quaternion_from_euler_deg(c, "Roll", "Pitch", "Yaw")}
    return build


def _attitude_setpoint(get: Getter, ctx: DataflashContext) -> Columns:
    """ATT DesRoll, DesPitch, DesYaw (deg): the attitude controller's target."""
    c = get("ATT", 0)
    q = euler_to_quaternion(np.radians(c["DesRoll"]), np.radians(c["DesPitch"]),
                            np.radians(c["DesYaw"])).astype(np.float32)
    return {"timestamp": c["timestamp"], "roll_body": _rad(c["DesRoll"]),
            "pitch_body": _rad(c["DesPitch"]), "yaw_body": _rad(c["DesYaw"]),
            **{f"q_d[{i}]": q[:, i] for i in range(4)}}


def _rates(get: Getter, ctx: DataflashContext) -> Columns:
    """RATE R, P, Y (deg/s, body FRD) -> rad/s."""
    c = get("RATE", 0)
    return {"timestamp": c["timestamp"], "xyz[0]": _rad(c["R"]), "xyz[1]": _rad(c["P"]),
            "xyz[2]": _rad(c["Y"])}


def _rates_setpoint(get: Getter, ctx: DataflashContext) -> Columns:
    c = get("RATE", 0)
    return {"timestamp": c["timestamp"], "roll": _rad(c["RDes"]), "pitch": _rad(c["PDes"]),
            "yaw": _rad(c["YDes"])}


def _origin(get: Getter) -> Home | None:
    """The EKF origin: ORGN Type 0 (Lat, Lng deg, Alt m AMSL), None when not logged."""
    c = get("ORGN", 0)
    if c is None:
        return None
    rows = np.flatnonzero(c["Type"] == 0) if "Type" in c else np.arange(len(c["timestamp"]))
    if not len(rows):
        return None
    i = int(rows[-1])
    return Home(float(c["Lat"][i]), float(c["Lng"][i]), float(c["Alt"][i]))


def _with_origin(out: Columns, home: Home | None) -> Columns:
    if home is not None:
        n = len(out["timestamp"])
        out.update(ref_lat=np.full(n, home.lat_deg), ref_lon=np.full(n, home.lon_deg),
                   ref_alt=np.full(n, home.alt_m, dtype=np.float32))
    return out


def _local_ekf(source: str, instance: int):
    """XKF1 (EKF3) / NKF1 (EKF2) / EKF1: PN, PE, PD (m), VN, VE, VD (m/s), NED about the EKF origin."""
    def build(get: Getter, ctx: DataflashContext) -> Columns:
        c = get(source, instance)
        out = {"timestamp": c["timestamp"], "x": _f32(c["PN"]), "y": _f32(c["PE"]),
               "z": _f32(c["PD"]), "vx": _f32(c["VN"]), "vy": _f32(c["VE"]), "vz": _f32(c["VD"])}
        return _with_origin(out, _origin(get))
    return build


def _local_from_gps(source: str, instance: int):
    """No EKF output logged: POS or GPS (Lat, Lng deg, Alt m AMSL) projected about the EKF origin
    (ORGN), else the first fix, with PX4's map projection. z: -POS.RelOriginAlt (m above the EKF
    origin, ArduPilot 4.0+), else -CTUN.Alt (the altitude controller's, m above the origin, when
    the log states it in m) at these times, else -(Alt - origin Alt)."""
    def build(get: Getter, ctx: DataflashContext) -> Columns:
        c = get(source, instance)
        lat, lon, alt = (np.asarray(c[k], dtype=np.float64) for k in ("Lat", "Lng", "Alt"))
        fixed = np.flatnonzero((lat != 0) | (lon != 0))
        home = _origin(get)
        if home is None:
            first = int(fixed[0]) if len(fixed) else 0
            home = Home(float(lat[first]), float(lon[first]), float(alt[first]))
        ned = geodetic_to_ned(lat, lon, alt, home, projection="px4").astype(np.float32)
        ctun = get("CTUN", 0)
        if "RelOriginAlt" in c:
            ned[:, 2] = -np.asarray(c["RelOriginAlt"], dtype=np.float32)
        elif ctun is not None and "Alt" in ctun and ctx.unit("CTUN", "Alt") == "m":
            ned[:, 2] = -np.interp(c["timestamp"], ctun["timestamp"], ctun["Alt"])
        ned[(lat == 0) & (lon == 0)] = np.nan
        out = {"timestamp": c["timestamp"], "x": ned[:, 0], "y": ned[:, 1], "z": ned[:, 2]}
        if source == "GPS" and "Spd" in c and "GCrs" in c:
            course = np.radians(np.asarray(c["GCrs"], dtype=np.float64))
            speed = np.asarray(c["Spd"], dtype=np.float64)
            out.update(vx=_f32(speed * np.cos(course)), vy=_f32(speed * np.sin(course)))
            if "VZ" in c:
                out["vz"] = _f32(c["VZ"])
        return _with_origin(out, home)
    return build


def _position_setpoint(get: Getter, ctx: DataflashContext) -> Columns:
    """PSCN/PSCE/PSCD TPN, TPE, TPD (m, ArduPilot 4.2+), else PSC TPX, TPY (north, east; cm or m as
    its FMTU says) with z = -CTUN.DAlt (target altitude above the EKF origin, m) at PSC's times."""
    n = get("PSCN", 0)
    if n is not None:
        e, d = get("PSCE", 0), get("PSCD", 0)
        t = n["timestamp"]
        out = {"timestamp": t, "x": _f32(n["TPN"]), "vx": _f32(n["TVN"])}
        for axis, part, name in (("y", e, "E"), ("z", d, "D")):
            if part is not None:
                out[axis] = _f32(np.interp(t, part["timestamp"], part[f"TP{name}"]))
                out[f"v{axis}"] = _f32(np.interp(t, part["timestamp"], part[f"TV{name}"]))
        return out
    c = get("PSC", 0)
    metres = LENGTH_UNITS[ctx.unit("PSC", "TPX")]
    speed = LENGTH_UNITS.get(ctx.unit("PSC", "TVX").split("/")[0], metres)
    out = {"timestamp": c["timestamp"], "x": _f32(c["TPX"] * metres), "y": _f32(c["TPY"] * metres),
           "vx": _f32(c["TVX"] * speed), "vy": _f32(c["TVY"] * speed)}
    ctun = get("CTUN", 0)
    if ctun is not None and "DAlt" in ctun and ctx.unit("CTUN", "DAlt") == "m":
        out["z"] = _f32(-np.interp(c["timestamp"], ctun["timestamp"], ctun["DAlt"]))
    return out


def _global(source: str, instance: int):
    def build(get: Getter, ctx: DataflashContext) -> Columns:
        c = get(source, instance)
        return {"timestamp": c["timestamp"], "lat": np.asarray(c["Lat"], dtype=np.float64),
                "lon": np.asarray(c["Lng"], dtype=np.float64), "alt": _f32(c["Alt"])}
    return build


def _gps(source: str, instance: int):
    """GPS: Lat, Lng (deg), Alt (m AMSL), Spd (m/s), GCrs (deg), VZ (m/s down), NSats, HDop;
    Status as PX4's fix_type (both: 0-1 no fix, 2 2D, 3 3D, 4 DGPS, 5 RTK float, 6 RTK fixed)."""
    def build(get: Getter, ctx: DataflashContext) -> Columns:
        c = get(source, instance)
        out = {"timestamp": c["timestamp"], "latitude_deg": np.asarray(c["Lat"], np.float64),
               "longitude_deg": np.asarray(c["Lng"], np.float64),
               "altitude_msl_m": np.asarray(c["Alt"], np.float64), "vel_m_s": _f32(c["Spd"]),
               "cog_rad": _rad(c["GCrs"]), "fix_type": np.asarray(c["Status"], np.uint8),
               "satellites_used": np.asarray(c["NSats"], np.uint8), "hdop": _f32(c["HDop"])}
        if "VZ" in c:
            out["vel_d_m_s"] = _f32(c["VZ"])
        return out
    return build


def _imu(source: str, instance: int, topic: str):
    """IMU GyrX..Z (rad/s), AccX..Z (m/s², FRD: -9.8 on z at rest, as PX4's)."""
    def build(get: Getter, ctx: DataflashContext) -> Columns:
        c = get(source, instance)
        gyro = [_f32(c[f"Gyr{a}"]) for a in "XYZ"]
        accel = [_f32(c[f"Acc{a}"]) for a in "XYZ"]
        if topic == "sensor_combined":
            return {"timestamp": c["timestamp"],
                    **{f"gyro_rad[{i}]": g for i, g in enumerate(gyro)},
                    **{f"accelerometer_m_s2[{i}]": a for i, a in enumerate(accel)}}
        values = gyro if topic == "sensor_gyro" else accel
        return {"timestamp": c["timestamp"], **dict(zip("xyz", values, strict=True))}
    return build


def _baro(source: str, instance: int):
    """BARO Alt (m above the baro's ground calibration, not AMSL as PX4's), Press (Pa), Temp (°C)."""
    def build(get: Getter, ctx: DataflashContext) -> Columns:
        c = get(source, instance)
        return {"timestamp": c["timestamp"], "baro_alt_meter": _f32(c["Alt"]),
                "baro_pressure_pa": _f32(c["Press"]), "baro_temp_celcius": _f32(c["Temp"])}
    return build


def _channel_values(source: str, prefix: str):
    """RCOU / RCIN channels (PWM µs) -> actuator_outputs.output[i] / input_rc.values[i]."""
    def build(get: Getter, ctx: DataflashContext) -> Columns:
        c = get(source, 0)
        return {"timestamp": c["timestamp"], **{f"{prefix}[{i}]": _f32(c[name]) for i, name in
                                                _channels(c) if i < 18}}
    return build


def _battery(source: str, instance: int):
    """BAT: Volt (V), Curr (A), CurrTot (mAh), RemPct (%); CURR: the same, except that ArduPilot
    3.1-3.3 stored Volt and Curr as integers x 100 (format char h: centivolts, centiamps)."""
    def build(get: Getter, ctx: DataflashContext) -> Columns:
        c = get(source, instance)
        scale = {name: 0.01 if ctx.char(source, name) in tuple("hHiI") else 1.0
                 for name in ("Volt", "Curr")}
        out = {"timestamp": c["timestamp"], "voltage_v": _f32(c["Volt"] * scale["Volt"])}
        if "Curr" in c:
            out["current_a"] = _f32(c["Curr"] * scale["Curr"])
        if "CurrTot" in c:
            out["discharged_mah"] = _f32(c["CurrTot"])
        if "RemPct" in c:
            out["remaining"] = _f32(c["RemPct"] / 100.0)
        return out
    return build


def _arming(get: Getter) -> tuple[np.ndarray, np.ndarray]:
    """(time µs, armed) of every arming change: ARM.ArmState and EV ARMED/DISARMED."""
    times, states = [], []
    arm = get("ARM", 0)
    if arm is not None and "ArmState" in arm:
        times.append(arm["timestamp"].astype(np.int64))
        states.append(arm["ArmState"].astype(np.int64) != 0)
    ev = get("EV", 0)
    if ev is not None:
        ids = ev["Id"].astype(np.int64)
        pick = (ids == EVENT_ARMED) | (ids == EVENT_DISARMED)
        times.append(ev["timestamp"][pick].astype(np.int64))
        states.append(ids[pick] == EVENT_ARMED)
    if not times:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=bool)
    t, s = np.concatenate(times), np.concatenate(states)
    order = np.argsort(t, kind="stable")
    return t[order], s[order]


def mode_names(c: Columns, ctx: DataflashContext) -> tuple[list[str], np.ndarray, np.ndarray]:
    """(name, PX4 nav_state, mode number) of each MODE record: ModeNum (or Mode, a number since
    ArduPilot 3.2, a name before) named by pymavlink's table for the vehicle's type."""
    if "Mode" in c and c["Mode"].dtype.kind in "OUS":  # ArduCopter 3.1 text logs: the name itself
        names = [str(m).upper() for m in c["Mode"]]
        by_name = {v: k for k, v in ardupilot_mode_names(ctx.mav_type).items()}
        numbers = np.array([by_name.get(n, -1) for n in names], dtype=np.int64)
        nav = np.array([nav_state_of_ardupilot_mode(ctx.firmware, n) for n in names], np.int64)
        return names, nav, numbers
    numbers = np.asarray(c["ModeNum"] if "ModeNum" in c else c["Mode"], dtype=np.int64)
    names, nav = decode_modes(MAV_AUTOPILOT_ARDUPILOTMEGA, ctx.mav_type, numbers)
    if not ardupilot_firmware(ctx.mav_type):
        names = [f"mode {n}" for n in numbers]
    return names, nav, numbers


def _status(get: Getter, ctx: DataflashContext) -> Columns:
    """One row per MODE record and per arming change: the mode then (the first MODE record holds
    from the log's start: ArduPilot writes the current mode when a log starts), armed then (a log
    whose first arming change is a disarm was armed from its start)."""
    modes = get("MODE", 0)
    arm_t, arm_s = _arming(get)
    mode_t = (modes["timestamp"].astype(np.int64) if modes is not None
              else np.zeros(0, dtype=np.int64))
    names, nav, numbers = (mode_names(modes, ctx) if modes is not None
                           else ([], np.zeros(0, np.int64), np.zeros(0, np.int64)))
    t = np.unique(np.concatenate([mode_t, arm_t]))
    m = np.maximum(np.searchsorted(mode_t, t, side="right") - 1, 0)
    a = np.searchsorted(arm_t, t, side="right") - 1
    initially = bool(len(arm_s) and not arm_s[0])
    armed = np.where(a >= 0, arm_s[np.maximum(a, 0)] if len(arm_s) else False, initially)
    out = {"timestamp": t.astype(np.uint64), "arming_state": np.where(armed, 2, 1).astype(np.uint8)}
    if len(mode_t):
        out.update(nav_state=nav[m].astype(np.int16),
                   flight_mode=np.array([names[i] for i in m], dtype=object),
                   custom_mode=numbers[m].astype(np.uint32))
    return out


def _land_detected(get: Getter, ctx: DataflashContext) -> Columns:
    """EV LAND_COMPLETE / NOT_LANDED -> landed true / false (on the ground before the first)."""
    ev = get("EV", 0)
    ids = ev["Id"].astype(np.int64)
    pick = (ids == EVENT_LANDED) | (ids == EVENT_NOT_LANDED)
    t = ev["timestamp"][pick]
    landed = ids[pick] == EVENT_LANDED
    return {"timestamp": t, "landed": landed.astype(bool)}


def _has_events(get: Getter, *ids: int) -> bool:
    ev = get("EV", 0)
    return ev is not None and bool(np.isin(ev["Id"], ids).any())


# -- the table ----------------------------------------------------------------------------------
Builder = Callable[[Getter, DataflashContext], Columns]
#: (uORB topic, message without its number) -> the fields the rule reads.
NEEDS: dict[tuple[str, str], tuple[str, ...]] = {
    ("vehicle_attitude", "ATT"): ("Roll", "Pitch", "Yaw"),
    ("vehicle_attitude_setpoint", "ATT"): ("DesRoll", "DesPitch", "DesYaw"),
    ("vehicle_attitude", "XKQ"): ("Q1", "Q2", "Q3", "Q4"),
    ("vehicle_attitude", "NKQ"): ("Q1", "Q2", "Q3", "Q4"),
    ("vehicle_angular_velocity", "RATE"): ("R", "P", "Y"),
    ("vehicle_rates_setpoint", "RATE"): ("RDes", "PDes", "YDes"),
    ("vehicle_local_position", "XKF"): ("PN", "PE", "PD", "VN", "VE", "VD"),
    ("vehicle_local_position", "NKF"): ("PN", "PE", "PD", "VN", "VE", "VD"),
    ("vehicle_local_position", "EKF"): ("PN", "PE", "PD", "VN", "VE", "VD"),
    ("vehicle_local_position", "POS"): ("Lat", "Lng", "Alt"),
    ("vehicle_local_position", "GPS"): ("Lat", "Lng", "Alt"),
    ("vehicle_local_position_setpoint", "PSC"): ("TPX", "TPY", "TVX", "TVY"),
    ("vehicle_local_position_setpoint", "PSCN"): ("TPN", "TVN"),
    ("vehicle_global_position", "POS"): ("Lat", "Lng", "Alt"),
    ("vehicle_global_position", "GPS"): ("Lat", "Lng", "Alt"),
    ("vehicle_gps_position", "GPS"): ("Lat", "Lng", "Alt", "Spd", "GCrs", "Status", "NSats",
                                      "HDop"),
    ("sensor_combined", "IMU"): ("GyrX", "GyrY", "GyrZ", "AccX", "AccY", "AccZ"),
    ("sensor_gyro", "IMU"): ("GyrX", "GyrY", "GyrZ"),
    ("sensor_accel", "IMU"): ("AccX", "AccY", "AccZ"),
    ("vehicle_air_data", "BARO"): ("Alt", "Press", "Temp"),
    ("vehicle_air_data", "BAR"): ("Alt", "Press", "Temp"),
    ("battery_status", "BAT"): ("Volt",),
    ("battery_status", "CURR"): ("Volt",),
    ("vehicle_land_detected", "EV"): ("Id",),
}  # fmt: skip


def _instances(have: set[tuple[str, int]], name: str) -> list[tuple[str, int, int]]:
    """(message, its instance, uORB instance) of every instance of a message, numbered copies
    (IMU2 = IMU instance 1) included."""
    out = [(n, i, i) for n, i in sorted(have) if n == name]
    out += [(n, 0, i) for n, (base, i) in NUMBERED.items() if base == name and (n, 0) in have]
    return sorted(out, key=lambda r: r[2])


def dataflash_derivations(have: set[tuple[str, int]], ctx: DataflashContext,
                          get: Getter) -> list[Derivation]:
    """The uORB topics a DataFlash log's messages ``have`` give.

    ArduPilot logs in NED / FRD like PX4, but in its own units: angles in degrees (ATT, XKF1),
    rates in deg/s (RATE), centi-units in older formats (CURR volts x 100), position-controller
    targets in cm or m depending on the version (PSC, whose FMTU units say which). Each rule
    converts to PX4's units. The message -> topic table, with each field's unit and conversion, is
    in ``docs/reference/mavlink-and-ardupilot-logs.md``; sources: ArduPilot's ``LogStructure.h``
    files (field meanings and units), ``libraries/AP_Logger/AP_Logger.h`` (event and error ids).
    """
    out: list[Derivation] = []

    def add(topic: str, source: str, build: Builder, instance: int = 0,
            source_instance: int = 0) -> None:
        columns = ctx.formats.get(source, ("", ()))[1]
        if any(c not in columns for c in NEEDS.get((topic, source.rstrip("0123456789")), ())):
            return  # an older format of the message without the fields the topic needs
        out.append(Derivation(topic, source, lambda g, b=build: b(g, ctx), instance,
                              source_instance))

    def first(*names: str) -> tuple[str, int] | None:
        for name in names:
            for key in ((name, 0), (f"{name}1", 0)):
                if key in have:
                    return key
        return None

    if ("ATT", 0) in have:
        add("vehicle_attitude", "ATT", _attitude_att)
        add("vehicle_attitude_setpoint", "ATT", _attitude_setpoint)
    if any(d.topic == "vehicle_attitude" for d in out):
        pass
    elif (key := first("XKQ", "NKQ")) is not None:
        add("vehicle_attitude", key[0], _attitude_quaternion(*key), source_instance=key[1])
    elif (key := next(((n, 0) for n in ("XKF1", "NKF1", "EKF1") if (n, 0) in have),
                       None)) is not None:
        add("vehicle_attitude", key[0], _attitude_ekf(*key), source_instance=key[1])
    if ("RATE", 0) in have:
        add("vehicle_angular_velocity", "RATE", _rates)
        add("vehicle_rates_setpoint", "RATE", _rates_setpoint)
    ekf = next(((n, 0) for n in ("XKF1", "NKF1", "EKF1") if (n, 0) in have), None)
    if ekf is not None:
        add("vehicle_local_position", ekf[0], _local_ekf(*ekf))
    elif ("POS", 0) in have:
        add("vehicle_local_position", "POS", _local_from_gps("POS", 0))
    elif ("GPS", 0) in have:
        add("vehicle_local_position", "GPS", _local_from_gps("GPS", 0))
    if ("PSCN", 0) in have:
        add("vehicle_local_position_setpoint", "PSCN", _position_setpoint)
    elif ("PSC", 0) in have and ctx.unit("PSC", "TPX") in LENGTH_UNITS:
        add("vehicle_local_position_setpoint", "PSC", _position_setpoint)
    for name in ("POS", "GPS"):
        if (name, 0) in have:
            add("vehicle_global_position", name, _global(name, 0))
            break
    for source, instance, uorb in _instances(have, "GPS"):
        add("vehicle_gps_position", source, _gps(source, instance), uorb, instance)
    for source, instance, uorb in _instances(have, "IMU"):
        if uorb == 0:
            add("sensor_combined", source, _imu(source, instance, "sensor_combined"), 0, instance)
        add("sensor_gyro", source, _imu(source, instance, "sensor_gyro"), uorb, instance)
        add("sensor_accel", source, _imu(source, instance, "sensor_accel"), uorb, instance)
    for source, instance, uorb in _instances(have, "BARO"):
        add("vehicle_air_data", source, _baro(source, instance), uorb, instance)
    if ("RCOU", 0) in have:
        add("actuator_outputs", "RCOU", _channel_values("RCOU", "output"))
    if ("RCIN", 0) in have:
        add("input_rc", "RCIN", _channel_values("RCIN", "values"))
    battery = next((k for k in (("BAT", 0), ("CURR", 0)) if k in have), None)
    if battery is not None:
        add("battery_status", battery[0], _battery(*battery))
    if ("MODE", 0) in have or ("ARM", 0) in have or _has_events(get, EVENT_ARMED, EVENT_DISARMED):
        source = "MODE" if ("MODE", 0) in have else ("ARM" if ("ARM", 0) in have else "EV")
        add("vehicle_status", source, _status)
    if ("EV", 0) in have and _has_events(get, EVENT_NOT_LANDED):
        add("vehicle_land_detected", "EV", _land_detected)
    return out
