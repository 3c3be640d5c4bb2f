"""MISSION.json: the MAVSDK ``mission_raw`` items of an exported mission, as JSON.
Frames: exactly MAVLink MISSION_ITEM_INT (degE7; ``z`` m relative to home for frame 3).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict
from pathlib import Path

from flatuav.errors import InputError

from .mission import MissionBuild, MissionItem

MISSION_FORMAT = "flatuav-mission"


def mission_json_dict(build: MissionBuild) -> dict:
    """The MISSION.json document."""
    items = []
    for it in build.items:
        row = asdict(it)
        items.append({k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in row.items()})
    return {
        "format": MISSION_FORMAT,
        "version": 1,
        "home": asdict(build.home),
        "frames": "nav items MAV_FRAME_GLOBAL_RELATIVE_ALT (3, x/y degE7, z m above home); DO items MAV_FRAME_MISSION (2)",
        "projection": build.options.projection,
        "decimation_tolerance_m": build.options.tolerance_m,
        "max_deviation_m": build.max_deviation_m,
        "items": items,
    }


def write_mission_json(build: MissionBuild, path: str | Path) -> Path:
    """Write MISSION.json (layout in Notes).

    Notes
    -----
    Layout: ``{"format": "flatuav-mission", "version": 1, "home": {lat_deg, lon_deg, alt_m},
    "frames": ..., "max_deviation_m": ..., "items": [{seq, frame, command, current, autocontinue,
    param1..param4, x, y, z, mission_type}]}`` with ``x``/``y`` latitude/longitude in degE7 and ``z``
    in metres relative to home for frame 3 (exactly MAVLink MISSION_ITEM_INT); NaN params as null.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(mission_json_dict(build), indent=1, allow_nan=False) + "\n")
    return path


def read_mission_json(path: str | Path) -> list[MissionItem]:
    """Items of a MISSION.json.

    Raises
    ------
    flatuav.errors.InputError
        Not JSON, wrong format, or an item lacking a field.
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not a readable MISSION.json ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != MISSION_FORMAT:
        raise InputError(f"{path}: not a flatuav mission (format must be {MISSION_FORMAT!r})")
    items = []
    for k, row in enumerate(doc.get("items", [])):
        try:
            vals = {key: (math.nan if row[key] is None else row[key]) for key in MissionItem.__dataclass_fields__}
        except (KeyError, TypeError):
            raise InputError(f"{path}: items[{k}] lacks a MISSION_ITEM_INT field") from None
        items.append(MissionItem(**vals))
    return items
