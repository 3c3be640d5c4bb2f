"""Flight modes of PX4 and ArduPilot named as each autopilot names them, and their documented
relation to PX4's ``vehicle_status.nav_state`` (see docs/reference/mavlink-and-ardupilot-logs.md).
"""

from __future__ import annotations

import functools

import numpy as np

#: PX4 ``vehicle_status.nav_state`` values (msg/VehicleStatus.msg, v1.14) and their names.
NAV_STATE_NAMES: dict[int, str] = {
    0: "Manual", 1: "Altitude", 2: "Position", 3: "Mission", 4: "Hold", 5: "Return",
    6: "Position slow", 10: "Acro", 12: "Descend", 13: "Termination", 14: "Offboard",
    15: "Stabilized", 17: "Takeoff", 18: "Land", 19: "Follow target", 20: "Precision land",
    21: "Orbit", 22: "VTOL takeoff",
}  # fmt: skip
NO_NAV_STATE = -1

#: MAV_AUTOPILOT values (MAVLink common.xml) flatuav names.
MAV_AUTOPILOT_GENERIC = 0
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_INVALID = 8
MAV_AUTOPILOT_PX4 = 12

#: PX4 main mode -> nav_state (px4_custom_mode.h PX4_CUSTOM_MAIN_MODE_*: MANUAL 1, ALTCTL 2,
#: POSCTL 3, AUTO 4, ACRO 5, OFFBOARD 6, STABILIZED 7).
_PX4_MAIN_NAV = {1: 0, 2: 1, 3: 2, 5: 10, 6: 14, 7: 15}
#: PX4 AUTO sub mode -> nav_state (PX4_CUSTOM_SUB_MODE_AUTO_*: TAKEOFF 2, LOITER 3, MISSION 4, RTL 5,
#: LAND 6, FOLLOW_TARGET 8, PRECLAND 9, VTOL_TAKEOFF 10).
_PX4_AUTO_SUB_NAV = {2: 17, 3: 4, 4: 3, 5: 5, 6: 18, 8: 19, 9: 20, 10: 22}

#: ArduPilot firmware (pymavlink's mode table) -> {mode name: PX4 nav_state}. Related only where
#: both modes do the same job; the basis of each line is in the docs page's mode table.
ARDUPILOT_NAV_STATE: dict[str, dict[str, int]] = {
    "Copter": {
        "STABILIZE": 15, "ACRO": 10, "ALT_HOLD": 1, "LOITER": 2, "POSHOLD": 2, "AUTO": 3,
        "GUIDED": 14, "GUIDED_NOGPS": 14, "RTL": 5, "SMART_RTL": 5, "AUTO_RTL": 5, "LAND": 18,
        "BRAKE": 4, "CIRCLE": 21, "FOLLOW": 19,
    },
    "Plane": {
        "MANUAL": 0, "ACRO": 10, "FBWA": 15, "FBWB": 1, "CRUISE": 2, "AUTO": 3, "GUIDED": 14,
        "RTL": 5, "LOITER": 4, "TAKEOFF": 17, "AUTOLAND": 18, "QSTABILIZE": 15, "QACRO": 10,
        "QHOVER": 1, "QLOITER": 2, "QLAND": 18, "QRTL": 5,
    },
    "Rover": {
        "MANUAL": 0, "ACRO": 10, "HOLD": 4, "LOITER": 4, "AUTO": 3, "GUIDED": 14, "RTL": 5,
        "SMART_RTL": 5, "FOLLOW": 19, "CIRCLE": 21,
    },
    "Sub": {
        "MANUAL": 0, "STABILIZE": 15, "ACRO": 10, "ALT_HOLD": 1, "POSHOLD": 2, "AUTO": 3,
        "GUIDED": 14, "CIRCLE": 21,
    },
}  # fmt: skip


def px4_nav_state(custom_mode: np.ndarray) -> np.ndarray:
    """PX4 nav_state from MAVLink HEARTBEAT ``custom_mode`` (-1 where PX4 has no such mode).

    Parameters
    ----------
    custom_mode:
        HEARTBEAT.custom_mode values of a PX4 vehicle (uint32).
    """
    cm = np.asarray(custom_mode, dtype=np.int64)
    main, sub = (cm >> 16) & 0xFF, (cm >> 24) & 0xFF
    out = np.full(cm.shape, NO_NAV_STATE, dtype=np.int64)
    for m, nav in _PX4_MAIN_NAV.items():
        out[main == m] = nav
    out[(main == 3) & (sub == 1)] = 21  # POSCTL sub mode ORBIT
    for sm, nav in _PX4_AUTO_SUB_NAV.items():
        out[(main == 4) & (sub == sm)] = nav
    return out


@functools.cache
def _mavlink_enums() -> dict:
    from pymavlink import mavutil  # its dialect's enums: MAV_TYPE, MAV_AUTOPILOT are common.xml's

    return mavutil.mavlink.enums


def enum_name(enum: str, value: int, prefix: str) -> str:
    """A MAVLink enum value's name without its prefix, lower case (``quadrotor``), or the number."""
    entry = _mavlink_enums().get(enum, {}).get(int(value))
    if entry is None or entry.name.endswith("ENUM_END"):
        return f"{enum} {int(value)}"
    return entry.name.removeprefix(prefix).lower().replace("_", " ")


def autopilot_name(mav_autopilot: int) -> str:
    """``PX4``, ``ArduPilot`` or pymavlink's name of a MAV_AUTOPILOT value."""
    if mav_autopilot == MAV_AUTOPILOT_PX4:
        return "PX4"
    if mav_autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return "ArduPilot"
    return enum_name("MAV_AUTOPILOT", mav_autopilot, "MAV_AUTOPILOT_")


#: Plainer names of the MAV_TYPEs that are not vehicles but often share the link.
_TYPE_NAMES = {6: "ground station", 18: "companion computer", 5: "antenna tracker"}


def vehicle_type_name(mav_type: int) -> str:
    """``quadrotor``, ``fixed wing``, ``ground station`` ... of a MAV_TYPE (pymavlink's enum)."""
    return _TYPE_NAMES.get(int(mav_type)) or enum_name("MAV_TYPE", mav_type, "MAV_TYPE_")


@functools.cache
def ardupilot_firmware(mav_type: int) -> str | None:
    """The ArduPilot firmware whose mode numbers a MAV_TYPE uses: ``Copter``, ``Plane``, ``Rover``,
    ``Sub`` (or ``Tracker``, ``Blimp``), from which of pymavlink's mode tables
    ``mode_mapping_bynumber(mav_type)`` returns; None for a type without one."""
    from pymavlink import mavutil

    table = mavutil.mode_mapping_bynumber(int(mav_type))
    for firmware, name in (("Copter", "acm"), ("Plane", "apm"), ("Rover", "rover"), ("Sub", "sub"),
                           ("Tracker", "tracker"), ("Blimp", "blimp")):
        if table is not None and table is getattr(mavutil, f"mode_mapping_{name}", None):
            return firmware
    return None


def ardupilot_mode_names(mav_type: int) -> dict[int, str]:
    """ArduPilot mode number -> name for a MAV_TYPE (pymavlink's ``mode_mapping_bynumber``)."""
    from pymavlink import mavutil

    return dict(mavutil.mode_mapping_bynumber(int(mav_type)) or {})


def decode_modes(mav_autopilot: int, mav_type: int,
                 custom_mode: np.ndarray) -> tuple[list[str], np.ndarray]:
    """Names and PX4 nav_state of the flight modes a vehicle reported.

    PX4: HEARTBEAT ``custom_mode`` = ``main_mode << 16 | sub_mode << 24`` (PX4 v1.14
    ``src/modules/commander/px4_custom_mode.h``), decoded to nav_state and named as a ULog names it.
    ArduPilot: HEARTBEAT ``custom_mode`` (tlog) or DataFlash ``MODE.ModeNum`` is the firmware's mode
    number, named by pymavlink's ``mode_mapping_bynumber(MAV_TYPE)`` (Copter, Plane, Rover, Sub);
    :data:`ARDUPILOT_NAV_STATE` relates a mode to a nav_state only where both modes do the same
    job, every other mode has nav_state -1 ("no PX4 equivalent") and keeps its own name.

    Parameters
    ----------
    mav_autopilot, mav_type:
        The vehicle's HEARTBEAT ``autopilot`` and ``type`` (for a DataFlash log: ArduPilot and the
        type its firmware reports).
    custom_mode:
        HEARTBEAT ``custom_mode`` (or DataFlash ``MODE.ModeNum``) per sample.

    Returns
    -------
    (names, nav_state)
        The autopilot's own name of each sample's mode (PX4: as a ULog names it, ``Mission``;
        ArduPilot: ``AUTO``; an unknown number: ``mode 42``) and the related PX4 nav_state
        (-1: none, see :data:`ARDUPILOT_NAV_STATE`).
    """
    modes = np.asarray(custom_mode, dtype=np.int64)
    if mav_autopilot == MAV_AUTOPILOT_PX4:
        nav = px4_nav_state(modes)
        names = [NAV_STATE_NAMES.get(int(n), f"PX4 mode 0x{int(m):08x}") for n, m in
                 zip(nav, modes, strict=True)]
        return names, nav
    if mav_autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        table = ardupilot_mode_names(mav_type)
        related = ARDUPILOT_NAV_STATE.get(ardupilot_firmware(mav_type) or "", {})
        names = [table.get(int(m), f"mode {int(m)}") for m in modes]
        nav = np.array([related.get(name, NO_NAV_STATE) for name in names], dtype=np.int64)
        return names, nav
    return [f"mode {int(m)}" for m in modes], np.full(modes.shape, NO_NAV_STATE, dtype=np.int64)


def nav_state_of_ardupilot_mode(firmware: str, name: str) -> int:
    """The PX4 nav_state related to an ArduPilot mode name (-1: none)."""
    return ARDUPILOT_NAV_STATE.get(firmware, {}).get(name.upper(), NO_NAV_STATE)
