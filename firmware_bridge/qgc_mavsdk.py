"""Read a QGroundControl ``.plan`` with MAVSDK's own importer (no vehicle needed)."""

from __future__ import annotations

import time
from pathlib import Path

from flatuav.errors import InputError

from .mission import MissionItem


def _offline_system():
    from mavsdk import ComponentType, Configuration, Mavsdk
    from pymavlink.dialects.v20 import common as mavlink2

    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    sdk.add_any_connection("raw://")
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    heartbeat = mavlink2.MAVLink_heartbeat_message(
        mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, 0, 0, mavlink2.MAV_STATE_STANDBY, 3
    )
    sdk.pass_received_raw_bytes(heartbeat.pack(mav))
    deadline = time.monotonic() + 2.0
    while not sdk.system_count() and time.monotonic() < deadline:
        time.sleep(0.005)
    systems = sdk.get_systems()
    if not systems:
        raise RuntimeError("MAVSDK did not create a system from the injected heartbeat")
    return sdk, systems[0]


def from_mavsdk_item(item) -> MissionItem:
    """A MAVSDK ``mission_raw.MissionItem`` as our :class:`~flatuav.firmware_bridge.mission.MissionItem`."""
    return MissionItem(
        int(item.seq), int(item.frame), int(item.command), int(item.current), int(item.autocontinue),
        float(item.param1), float(item.param2), float(item.param3), float(item.param4),
        int(item.x), int(item.y), float(item.z), int(item.mission_type),
    )  # fmt: skip


def to_mavsdk_items(items: list[MissionItem]) -> list:
    """Our items as MAVSDK ``mission_raw.MissionItem`` objects (same fields, degE7 x/y)."""
    from mavsdk.plugins.mission_raw.mission_raw import MissionItem as RawItem

    return [
        RawItem(it.seq, it.frame, it.command, it.current, it.autocontinue, it.param1, it.param2,
                it.param3, it.param4, it.x, it.y, it.z, it.mission_type)  # fmt: skip
        for it in items
    ]


def import_qgc_plan(path: str | Path) -> tuple[list[MissionItem], list[MissionItem]]:
    """Parse a ``.plan`` with MAVSDK: returns (mission items, geofence items).

    Raises
    ------
    flatuav.errors.InputError
        MAVSDK cannot open or parse the file (its result name in the message).

    Notes
    -----
    MAVSDK 4.x (``mavsdk`` on PyPI, a ctypes binding of the C++ library) exposes the importer as
    ``MissionRaw(system).import_qgroundcontrol_mission(path) -> MissionImportData`` (mission, geofence
    and rally items). The C++ side is parse-only (``MissionImport::parse_json`` in mavlink/MAVSDK
    ``src/mavsdk/plugins/mission_raw/mission_import.cpp``) but the Python plugin needs a ``System``
    handle. One is made here without any network: a ground-station ``Mavsdk`` with a ``raw://``
    connection is handed a single PX4 HEARTBEAT (sysid 1, compid 1) built by pymavlink, which makes
    MAVSDK discover an autopilot system; nothing is ever sent anywhere. (MAVSDK logs "Sending message
    failed" for the heartbeats it would send back on the raw link: harmless.)
    """
    from mavsdk.plugins.mission_raw.mission_raw import MissionRaw, MissionRawError

    sdk, system = _offline_system()
    try:
        plugin = MissionRaw(system)
        try:
            data = plugin.import_qgroundcontrol_mission(str(path))
        except MissionRawError as exc:
            raise InputError(f"{path}: MAVSDK cannot import this .plan ({exc.result.name})") from None
        return ([from_mavsdk_item(i) for i in data.mission_items],
                [from_mavsdk_item(i) for i in data.geofence_items])  # fmt: skip
    finally:
        sdk.destroy()
