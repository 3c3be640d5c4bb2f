"""Mission files: QGroundControl ``.plan`` (JSON) and QGC WPL 110 (text), plus readers.
Frames: navigation items ``MAV_FRAME_GLOBAL_RELATIVE_ALT`` (WGS-84 deg, m above home), DO_* items
``MAV_FRAME_MISSION``; ``plannedHomePosition`` altitude m AMSL.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from flatuav.errors import InputError

from .mission import MAV_FRAME_MISSION, MissionBuild, MissionItem
from .mission_fence import Fence

QGC_FIRMWARE_PX4 = 12
QGC_VEHICLE_QUADROTOR = 2
ALTITUDE_MODE_RELATIVE = 1


def _num(value: float) -> float | None:
    return None if isinstance(value, float) and math.isnan(value) else value


def qgc_plan_dict(build: MissionBuild, fence: Fence | None = None) -> dict[str, Any]:
    """The ``.plan`` document (a dict ready for ``json.dumps``).

    Notes
    -----
    Frames: both files hold the mission items of :mod:`flatuav.firmware_bridge.mission` unchanged: navigation
    items in ``MAV_FRAME_GLOBAL_RELATIVE_ALT`` (3; WGS-84 latitude/longitude in degrees, altitude in
    metres above the home position, up positive), DO_* items in ``MAV_FRAME_MISSION`` (2). The
    ``.plan`` file's ``plannedHomePosition`` is [lat deg, lon deg, alt m AMSL].

    ``.plan`` layout (QGroundControl ``MissionController``/``SimpleMissionItem`` JSON, the layout
    MAVSDK's ``MissionImport::parse_json`` reads, mavlink/MAVSDK
    ``src/mavsdk/plugins/mission_raw/mission_import.cpp``): top level ``fileType "Plan"``,
    ``version 1``, ``groundStation``, ``mission`` {``version 2``, ``firmwareType`` 12 (PX4),
    ``vehicleType`` 2 (quadrotor), ``cruiseSpeed``, ``hoverSpeed``, ``items``, ``plannedHomePosition``},
    ``geoFence`` {``version 2``, ``polygons``, ``circles``} and ``rallyPoints`` {``version 2``,
    ``points``}; MAVSDK refuses a file without the geoFence or rallyPoints objects. Each item is a
    ``SimpleItem`` with ``command``, ``frame``, ``params`` (7 numbers, NaN written as ``null``),
    ``autoContinue``, ``doJumpId`` and, for items with a position, ``AMSLAltAboveTerrain`` (null),
    ``Altitude`` and ``AltitudeMode`` (1 = relative to home).
    """
    items = []
    for it in build.items:
        pos = it.has_position
        params = [it.param1, it.param2, it.param3, it.param4]
        params += [it.lat_deg, it.lon_deg, float(it.z)] if pos else [it.x, it.y, float(it.z)]
        entry: dict[str, Any] = {
            "autoContinue": bool(it.autocontinue),
            "command": it.command,
            "doJumpId": it.seq + 1,
            "frame": it.frame,
            "params": [_num(float(p)) for p in params],
            "type": "SimpleItem",
        }
        if pos:
            entry |= {"AMSLAltAboveTerrain": None, "Altitude": float(it.z), "AltitudeMode": ALTITUDE_MODE_RELATIVE}
        items.append(entry)
    speed = round(build.cruise_speed_m_s, 3)
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "flatuav",
        "mission": {
            "version": 2,
            "firmwareType": QGC_FIRMWARE_PX4,
            "vehicleType": QGC_VEHICLE_QUADROTOR,
            "cruiseSpeed": speed,
            "hoverSpeed": speed,
            "items": items,
            "plannedHomePosition": [build.home.lat_deg, build.home.lon_deg, build.home.alt_m],
        },
        "geoFence": fence.to_qgc() if fence is not None else {"version": 2, "polygons": [], "circles": []},
        "rallyPoints": {"version": 2, "points": []},
    }


def write_qgc_plan(build: MissionBuild, path: str | Path, fence: Fence | None = None) -> Path:
    """Write the mission as a QGroundControl ``.plan`` file (layout: :func:`qgc_plan_dict`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(qgc_plan_dict(build, fence), indent=2, allow_nan=False) + "\n")
    return path


def write_wpl(items: list[MissionItem], path: str | Path) -> Path:
    """Write the items as a QGC WPL 110 text file (lat/lon to 1e-7 deg, params to 1e-6).

    Notes
    -----
    WPL 110 (QGroundControl's text format, read by pymavlink ``mavwp.MAVWPLoader``): first line
    ``QGC WPL 110``, then one tab-separated line per item: seq, current, frame, command, param1..4,
    latitude deg, longitude deg, altitude m, autocontinue. PX4 convention: no home line at seq 0 (an
    ArduPilot vehicle expects its home as item 0; add one when writing for ArduPilot).
    """
    lines = ["QGC WPL 110"]
    for it in items:
        lat = f"{it.lat_deg:.7f}" if it.has_position else f"{it.x}"
        lon = f"{it.lon_deg:.7f}" if it.has_position else f"{it.y}"
        params = "\t".join(_fmt(p) for p in it.params)
        lines.append(f"{it.seq}\t{it.current}\t{it.frame}\t{it.command}\t{params}\t{lat}\t{lon}\t{_fmt(it.z)}\t{it.autocontinue}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path


def _fmt(value: float) -> str:
    return "nan" if math.isnan(value) else f"{value:.6f}"


def read_wpl(path: str | Path) -> list[MissionItem]:
    """Read a QGC WPL 110 file with pymavlink's ``mavwp.MAVWPLoader`` into mission items.

    Raises
    ------
    flatuav.errors.InputError
        Not a WPL 110 file or a malformed line (pymavlink's message, with the file name).
    """
    from pymavlink import mavwp

    loader = mavwp.MAVWPLoader()
    try:
        loader.load(str(path))
    except (mavwp.MAVWPError, ValueError) as exc:
        raise InputError(f"{path}: not a readable waypoint file ({exc})") from None
    items = []
    for w in (loader.wp(i) for i in range(loader.count())):
        pos = w.frame != MAV_FRAME_MISSION
        x = round(w.x * 1e7) if pos else int(w.x)
        y = round(w.y * 1e7) if pos else int(w.y)
        items.append(MissionItem(w.seq, w.frame, w.command, w.current, w.autocontinue,
                                 w.param1, w.param2, w.param3, w.param4, x, y, w.z))  # fmt: skip
    return items
