"""Mission items as stored by the vehicle, and PX4's checks on an uploaded item.
Frames: MISSION_ITEM_INT form (x/y in degE7 for global frames).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from pymavlink.dialects.v20 import common as mavlink2

M = mavlink2

MISSION_TYPES = (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY)

#: Frames a position item may use (PX4 accepts these; MAVSDK 4.1 sends 3, its gRPC server 6).
GLOBAL_FRAMES = frozenset(
    {
        M.MAV_FRAME_GLOBAL,  # 0
        M.MAV_FRAME_GLOBAL_RELATIVE_ALT,  # 3
        M.MAV_FRAME_GLOBAL_INT,  # 5
        M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,  # 6
        M.MAV_FRAME_GLOBAL_TERRAIN_ALT,  # 10
        M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,  # 11
    }
)
RELATIVE_ALT_FRAMES = frozenset(
    {M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
     M.MAV_FRAME_GLOBAL_TERRAIN_ALT, M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT}
)

NAV_POSITION_COMMANDS = frozenset(
    {
        M.MAV_CMD_NAV_WAYPOINT,
        M.MAV_CMD_NAV_LOITER_UNLIM,
        M.MAV_CMD_NAV_LOITER_TIME,
        M.MAV_CMD_NAV_LAND,
        M.MAV_CMD_NAV_TAKEOFF,
    }
)
MISSION_COMMANDS = NAV_POSITION_COMMANDS | frozenset(
    {
        M.MAV_CMD_NAV_RETURN_TO_LAUNCH,
        M.MAV_CMD_NAV_DELAY,
        M.MAV_CMD_DO_CHANGE_SPEED,
        M.MAV_CMD_DO_SET_SERVO,
        M.MAV_CMD_DO_GRIPPER,
        M.MAV_CMD_DO_MOUNT_CONTROL,
        M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW,
        M.MAV_CMD_NAV_LOITER_TO_ALT,
    }
)
FENCE_COMMANDS = frozenset(
    {
        M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
        M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
        M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
        M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
    }
)
RALLY_COMMANDS = frozenset({M.MAV_CMD_NAV_RALLY_POINT})

MAX_ITEMS = {M.MAV_MISSION_TYPE_MISSION: 2000, M.MAV_MISSION_TYPE_FENCE: 256,
             M.MAV_MISSION_TYPE_RALLY: 32}


@dataclass(frozen=True)
class StoredItem:
    """One mission/fence/rally item (MISSION_ITEM_INT fields)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int  # degE7 for global frames, else as sent
    y: int
    z: float
    mission_type: int = 0

    @property
    def has_position(self) -> bool:
        return self.frame in GLOBAL_FRAMES and self.command in (
            NAV_POSITION_COMMANDS | FENCE_COMMANDS | RALLY_COMMANDS
        )

    @property
    def lat_deg(self) -> float:
        return self.x * 1e-7

    @property
    def lon_deg(self) -> float:
        return self.y * 1e-7

    def with_seq(self, seq: int, current: int) -> StoredItem:
        return replace(self, seq=seq, current=current)


def from_message(msg: mavlink2.MAVLink_message) -> tuple[StoredItem | None, int]:
    """Convert MISSION_ITEM_INT or MISSION_ITEM (float degrees) to a StoredItem.

    Returns ``(item, MAV_MISSION_ACCEPTED)`` or ``(None, error code)`` when x/y cannot be
    represented (non-finite or out of range).
    """
    if msg.get_type() == "MISSION_ITEM_INT":
        x, y = int(msg.x), int(msg.y)
    else:  # float MISSION_ITEM: degrees for global frames
        if msg.frame in GLOBAL_FRAMES:
            if not math.isfinite(msg.x) or abs(msg.x) > 90.0:
                return None, M.MAV_MISSION_INVALID_PARAM5_X
            if not math.isfinite(msg.y) or abs(msg.y) > 180.0:
                return None, M.MAV_MISSION_INVALID_PARAM6_Y
            x, y = round(msg.x * 1e7), round(msg.y * 1e7)
        else:
            x = int(msg.x) if math.isfinite(msg.x) else 0
            y = int(msg.y) if math.isfinite(msg.y) else 0
    item = StoredItem(
        seq=int(msg.seq), frame=int(msg.frame), command=int(msg.command),
        current=int(msg.current), autocontinue=int(msg.autocontinue),
        param1=float(msg.param1), param2=float(msg.param2), param3=float(msg.param3),
        param4=float(msg.param4), x=x, y=y, z=float(msg.z),
        mission_type=int(getattr(msg, "mission_type", 0)),
    )
    return item, M.MAV_MISSION_ACCEPTED


def validate(item: StoredItem, mission_type: int) -> int:
    """PX4's acceptance checks; return MAV_MISSION_ACCEPTED or the MAV_MISSION_* error.

    Notes
    -----
    An item is kept in MISSION_ITEM_INT form (x/y in degE7 for global frames). The checks and the
    MAV_MISSION_RESULT codes follow PX4's ``MavlinkMissionManager::parse_mavlink_mission_item``
    (``src/modules/mavlink/mavlink_mission.cpp``): an unsupported frame gives
    MAV_MISSION_UNSUPPORTED_FRAME, an unsupported command MAV_MISSION_UNSUPPORTED, a bad parameter
    MAV_MISSION_INVALID_PARAMn (latitude is param 5 = x, longitude param 6 = y, altitude param 7 = z).
    """
    if item.mission_type != mission_type:
        return M.MAV_MISSION_INVALID
    allowed = {
        M.MAV_MISSION_TYPE_MISSION: MISSION_COMMANDS,
        M.MAV_MISSION_TYPE_FENCE: FENCE_COMMANDS,
        M.MAV_MISSION_TYPE_RALLY: RALLY_COMMANDS,
    }[mission_type]
    if item.frame not in GLOBAL_FRAMES and item.frame != M.MAV_FRAME_MISSION:
        return M.MAV_MISSION_UNSUPPORTED_FRAME
    if item.command not in allowed:
        return M.MAV_MISSION_UNSUPPORTED
    positional = item.command in (NAV_POSITION_COMMANDS | FENCE_COMMANDS | RALLY_COMMANDS)
    if positional:
        if item.frame not in GLOBAL_FRAMES:
            return M.MAV_MISSION_UNSUPPORTED_FRAME
        if not -900_000_000 <= item.x <= 900_000_000:
            return M.MAV_MISSION_INVALID_PARAM5_X
        if not -1_800_000_000 <= item.y <= 1_800_000_000:
            return M.MAV_MISSION_INVALID_PARAM6_Y
        if not math.isfinite(item.z) or abs(item.z) > 100_000.0:
            return M.MAV_MISSION_INVALID_PARAM7
    cmd = item.command
    if cmd in (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME):
        if math.isfinite(item.param1) and item.param1 < 0:
            return M.MAV_MISSION_INVALID_PARAM1  # hold / loiter time
        if cmd == M.MAV_CMD_NAV_WAYPOINT and math.isfinite(item.param2) and item.param2 < 0:
            return M.MAV_MISSION_INVALID_PARAM2  # acceptance radius
    elif cmd == M.MAV_CMD_DO_CHANGE_SPEED:
        if not math.isfinite(item.param2) or item.param2 > 100.0 or (
            item.param2 < 0 and item.param2 != -1.0
        ):
            return M.MAV_MISSION_INVALID_PARAM2
    elif cmd == M.MAV_CMD_DO_SET_SERVO:
        if not math.isfinite(item.param1) or not 1 <= item.param1 <= 16:
            return M.MAV_MISSION_INVALID_PARAM1
        if not math.isfinite(item.param2) or not 0 <= item.param2 <= 3000:
            return M.MAV_MISSION_INVALID_PARAM2
    elif cmd == M.MAV_CMD_DO_GRIPPER:
        if item.param2 not in (M.GRIPPER_ACTION_RELEASE, M.GRIPPER_ACTION_GRAB):
            return M.MAV_MISSION_INVALID_PARAM2
    elif cmd == M.MAV_CMD_NAV_DELAY:
        if math.isfinite(item.param1) and item.param1 < -1:
            return M.MAV_MISSION_INVALID_PARAM1
    elif cmd in FENCE_COMMANDS and cmd in (
        M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
    ):
        if not math.isfinite(item.param1) or item.param1 <= 0:
            return M.MAV_MISSION_INVALID_PARAM1  # radius
    return M.MAV_MISSION_ACCEPTED


def to_int_message(mav: mavlink2.MAVLink, item: StoredItem, target: tuple[int, int]):
    """MISSION_ITEM_INT for a download."""
    return mav.mission_item_int_encode(
        target[0], target[1], item.seq, item.frame, item.command, item.current,
        item.autocontinue, item.param1, item.param2, item.param3, item.param4,
        item.x, item.y, item.z, item.mission_type,
    )


def to_float_message(mav: mavlink2.MAVLink, item: StoredItem, target: tuple[int, int]):
    """MISSION_ITEM (float, degrees) for a client asking with the old MISSION_REQUEST."""
    glob = item.frame in GLOBAL_FRAMES
    x = item.x * 1e-7 if glob else float(item.x)
    y = item.y * 1e-7 if glob else float(item.y)
    return mav.mission_item_encode(
        target[0], target[1], item.seq, item.frame, item.command, item.current,
        item.autocontinue, item.param1, item.param2, item.param3, item.param4,
        x, y, item.z, item.mission_type,
    )
