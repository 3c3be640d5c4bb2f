"""The report's header numbers (what PX4 Flight Review shows first), from :class:`FlightData`.
Frames: local NED (m, m/s); times in s.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .flight_data import FlightData
from .phases import armed_intervals

#: MAV_TYPE names for SYS_AUTOSTART-less logs (MAVLink common.xml MAV_TYPE).
_MAV_TYPES = {1: "fixed wing", 2: "quadrotor", 13: "hexarotor", 14: "octorotor",
              22: "VTOL fixed-rotor", 19: "VTOL tailsitter"}  # fmt: skip


def firmware_version(info: dict) -> str:
    """PX4's ``ver_sw_release`` (0xAABBCCTT) as "v1.14.3", plus the git hash when logged; the
    version text an ArduPilot vehicle states (``firmware``: ``ArduCopter V4.1.1 (01d1aa1e)``)."""
    if info.get("firmware"):
        return str(info["firmware"])
    rel = info.get("ver_sw_release")
    text = ""
    if isinstance(rel, int | np.integer) and int(rel) > 0:
        r = int(rel)
        major, minor, patch, kind = (r >> 24) & 0xFF, (r >> 16) & 0xFF, (r >> 8) & 0xFF, r & 0xFF
        tag = ("dev" if kind < 64 else "alpha" if kind < 128 else "beta" if kind < 192
               else "rc" if kind < 255 else "")
        text = f"v{major}.{minor}.{patch}" + (f" {tag}" if tag else "")
    sw = info.get("ver_sw")
    if sw:
        text = f"{text} ({str(sw)[:8]})" if text else str(sw)[:12]
    return text or "unknown"


def vehicle_description(info: dict, params: dict) -> str:
    """"PX4_SITL, quadrotor, SYS_AUTOSTART 10040"-style line from info and parameters; a MAVLink or
    DataFlash log's vehicle as its HEARTBEAT (or firmware) names it: "ArduPilot quadrotor, system 1"."""
    if info.get("vehicle"):
        parts = [str(info["vehicle"])]
        if info.get("ver_hw"):
            parts.append(str(info["ver_hw"]))
        if info.get("mav_sys_id") is not None:
            parts.append(f"system {info['mav_sys_id']}")
        return ", ".join(parts)
    parts = [str(info[k]) for k in ("sys_name", "ver_hw") if info.get(k)]
    mav = params.get("MAV_TYPE")
    if mav is not None:
        try:
            parts.append(_MAV_TYPES.get(int(mav), f"MAV_TYPE {int(mav)}"))
        except (TypeError, ValueError):
            pass
    auto = params.get("SYS_AUTOSTART")
    if auto:
        parts.append(f"airframe {int(auto)}")
    return ", ".join(parts) or "unknown"


@dataclass
class FlightSummary:
    """Header table of the report."""

    vehicle: str
    firmware: str
    duration_s: float
    flight_time_s: float
    flight_time_source: str
    distance_m: float
    max_horizontal_speed_m_s: float
    max_speed_m_s: float
    max_tilt_deg: float
    max_height_m: float
    max_altitude_amsl_m: float

    def to_json(self) -> dict:
        """JSON-safe dict (NaN → None)."""
        return {k: (None if isinstance(v, float) and not np.isfinite(v) else v)
                for k, v in asdict(self).items()}


def in_air_intervals(fd: FlightData) -> tuple[list[tuple[float, float]], str]:
    """[start, end] intervals (s) in the air: ``vehicle_land_detected.landed`` false, else armed."""
    if fd.landed is not None and len(fd.landed) > 1:
        t = fd.landed.index.to_numpy(float)
        air = ~fd.landed.to_numpy(bool)
        out = []
        start = None
        for ti, a in zip(t, air, strict=True):
            if a and start is None:
                start = ti
            elif not a and start is not None:
                out.append((start, ti))
                start = None
        if start is not None:
            out.append((start, fd.end_s))
        return out, "not landed (vehicle_land_detected)"
    armed = armed_intervals(fd.phases)
    return armed, "armed (vehicle_status)" if armed else "no status"


def _mask(t: np.ndarray, intervals: list[tuple[float, float]]) -> np.ndarray:
    m = np.zeros(len(t), dtype=bool)
    for a, b in intervals:
        m |= (t >= a) & (t <= b)
    return m


def summarise(fd: FlightData) -> FlightSummary:
    """Header numbers of a flight (NaN where the log lacks the data).

    Notes
    -----
    Frames: local NED. Altitude is height above the take-off point (−z relative to the first armed
    sample), plus AMSL from ``vehicle_global_position`` when logged. Distance (3-D path length),
    max speeds and max tilt are taken in the air (``vehicle_land_detected``, else armed, else the whole
    log). Times in s.
    """
    nan = float("nan")
    air, air_source = in_air_intervals(fd)
    if air:
        flight_time = float(sum(b - a for a, b in air))
    else:  # no land detector and no arming: unknown (a simulator log), not zero
        flight_time = 0.0 if fd.status is not None else nan
    distance = hspeed = speed = height = nan
    if fd.position is not None:
        t = fd.position.index.to_numpy(float)
        xyz = fd.position[["x", "y", "z"]].to_numpy(float)
        sel = _mask(t, air) if air else np.ones(len(t), dtype=bool)
        if sel.sum() >= 2:
            steps = np.linalg.norm(np.diff(xyz[sel], axis=0), axis=1)
            gaps = np.diff(t[sel])
            distance = float(np.nansum(steps[gaps < 1.0]))
        armed = armed_intervals(fd.phases)
        ref_sel = _mask(t, armed) if armed else np.ones(len(t), dtype=bool)
        z0 = xyz[np.flatnonzero(ref_sel)[0], 2] if ref_sel.any() else xyz[0, 2]
        height = float(np.nanmax(z0 - xyz[:, 2]))
        if all(c in fd.position for c in ("vx", "vy", "vz")) and sel.any():
            v = fd.position[["vx", "vy", "vz"]].to_numpy(float)[sel]
            hspeed = float(np.nanmax(np.hypot(v[:, 0], v[:, 1])))
            speed = float(np.nanmax(np.linalg.norm(v, axis=1)))
    tilt = nan
    if fd.attitude is not None:
        ta = fd.attitude.index.to_numpy(float)
        sel_att = _mask(ta, air) if air else np.ones(len(ta), dtype=bool)
        if sel_att.any():
            tilt = float(np.degrees(np.nanmax(fd.attitude["tilt"].to_numpy(float)[sel_att])))
    amsl = float(np.nanmax(fd.altitude_amsl)) if fd.altitude_amsl is not None else nan
    return FlightSummary(
        vehicle=vehicle_description(fd.info, fd.parameters),
        firmware=firmware_version(fd.info),
        duration_s=fd.duration_s,
        flight_time_s=flight_time,
        flight_time_source=air_source,
        distance_m=distance,
        max_horizontal_speed_m_s=hspeed,
        max_speed_m_s=speed,
        max_tilt_deg=tilt,
        max_height_m=height,
        max_altitude_amsl_m=amsl,
    )
