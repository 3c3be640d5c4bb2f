"""PX4 flight modes and their MAVLink ``custom_mode`` encoding."""

from __future__ import annotations

from enum import Enum

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_STABILIZE_ENABLED = 16
MAV_MODE_FLAG_GUIDED_ENABLED = 8
MAV_MODE_FLAG_AUTO_ENABLED = 4
MAV_MODE_FLAG_MANUAL_INPUT_ENABLED = 64
MAV_MODE_FLAG_SAFETY_ARMED = 128


class FlightMode(Enum):
    """PX4 flight modes as (main, sub) pairs of ``px4_custom_mode.h``.

    Notes
    -----
    PX4 packs its commander main/sub mode into HEARTBEAT.custom_mode as ``(main << 16) | (sub << 24)``
    (PX4 ``src/modules/commander/px4_custom_mode.h``; MAVSDK decodes it the same way in
    ``src/mavsdk/core/px4_custom_mode.h``). HEARTBEAT.base_mode must carry
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED (1) for a client to read the mode, and MAV_MODE_FLAG_SAFETY_ARMED
    (128) while armed.
    """

    MANUAL = (1, 0)
    ALTCTL = (2, 0)
    POSCTL = (3, 0)
    AUTO_READY = (4, 1)
    AUTO_TAKEOFF = (4, 2)
    AUTO_LOITER = (4, 3)
    AUTO_MISSION = (4, 4)
    AUTO_RTL = (4, 5)
    AUTO_LAND = (4, 6)
    OFFBOARD = (6, 0)
    STABILIZED = (7, 0)

    @property
    def main(self) -> int:
        return self.value[0]

    @property
    def sub(self) -> int:
        return self.value[1]

    @property
    def custom_mode(self) -> int:
        """The HEARTBEAT.custom_mode word."""
        return (self.main << 16) | (self.sub << 24)

    @property
    def px4_name(self) -> str:
        """The name PX4's ``commander status`` prints, e.g. ``AUTO.MISSION``."""
        return self.name.replace("AUTO_", "AUTO.")

    @classmethod
    def from_main_sub(cls, main: int, sub: int) -> FlightMode | None:
        """The mode for a DO_SET_MODE (main, sub) pair; AUTO with sub 0 means LOITER as in PX4."""
        if main == 4 and sub == 0:
            return cls.AUTO_LOITER
        for mode in cls:
            if mode.value == (main, sub):
                return mode
        if main in (1, 2, 3, 6, 7):
            for mode in cls:
                if mode.main == main:
                    return mode
        return None

    @classmethod
    def from_custom_mode(cls, custom_mode: int) -> FlightMode | None:
        """Decode a HEARTBEAT.custom_mode word."""
        return cls.from_main_sub((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)


def base_mode(mode: FlightMode, armed: bool) -> int:
    """HEARTBEAT.base_mode for a PX4 vehicle in ``mode`` (PX4 ``Commander::get_base_mode``-like)."""
    flags = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MAV_MODE_FLAG_STABILIZE_ENABLED
    if mode in (FlightMode.MANUAL, FlightMode.ALTCTL, FlightMode.POSCTL, FlightMode.STABILIZED):
        flags |= MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    if mode.main in (4, 6):
        flags |= MAV_MODE_FLAG_AUTO_ENABLED | MAV_MODE_FLAG_GUIDED_ENABLED
    if armed:
        flags |= MAV_MODE_FLAG_SAFETY_ARMED
    return flags
