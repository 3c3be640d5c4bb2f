"""Which MAVLink sender of a log is the vehicle (its HEARTBEAT names an autopilot and a vehicle
type), ``--system N``, and the one sentence that says which and why.
"""

from __future__ import annotations

from collections.abc import Iterable

from flatuav.errors import InputError

from .flight_log import FlightLog, MavlinkSource

#: Parameters holding a single-vehicle log's own MAVLink system id (PX4, ArduPilot).
SYSTEM_ID_PARAMETERS = ("MAV_SYS_ID", "SYSID_THISMAV")


def _listing(sources: Iterable[MavlinkSource]) -> str:
    return ", ".join(f"{s.label} {s.what}" for s in sources)


def choose_vehicle(sources: list[MavlinkSource], system: int | None,
                   where: str) -> tuple[MavlinkSource | None, str]:
    """The vehicle among a log's MAVLink senders, and the sentence saying which and why.

    A tlog holds every system on the link: the vehicle, the ground station that recorded it, a
    telemetry radio, a companion computer, a gimbal, sometimes a second vehicle. The vehicle is a
    sender whose HEARTBEAT names a real autopilot (:attr:`MavlinkSource.is_vehicle`); without
    ``system``, the lowest system id that is one.

    Parameters
    ----------
    sources:
        Every (system, component) that sent a message.
    system:
        ``--system N``, or None for the lowest system id that is a vehicle.
    where:
        The log's name, for errors.

    Raises
    ------
    InputError
        ``system`` is not in the log, or is not a vehicle (the error lists the vehicles).
    """
    vehicles = sorted((s for s in sources if s.is_vehicle), key=lambda s: (s.system, s.component))
    others = sorted((s for s in sources if not s.is_vehicle), key=lambda s: (s.system, s.component))
    systems = sorted({v.system for v in vehicles})
    have = f"vehicles in this log: {_listing(vehicles)}" if vehicles else "no vehicle in this log"
    if system is not None:
        chosen = [v for v in vehicles if v.system == system]
        if not chosen:
            same = [s for s in sources if s.system == system]
            if same:
                raise InputError(f"{where}: --system {system} is not a vehicle ({_listing(same)}); "
                                 f"{have}")
            raise InputError(f"{where}: --system {system}: no MAVLink system {system} in this log; "
                             f"{have}")
        vehicle = chosen[0]
        why = f"chosen with --system {system}"
        if len(systems) > 1:
            why += f" (vehicles: systems {', '.join(map(str, systems))})"
    elif vehicles:
        vehicle = vehicles[0]
        why = ("the only vehicle" if len(systems) == 1 else
               f"the lowest of {len(systems)} vehicles (systems {', '.join(map(str, systems))}); "
               "--system N reads another")
    else:
        silent = [s for s in others if s.mav_type is None]
        if not silent:
            return None, (f"no vehicle: no HEARTBEAT names an autopilot ({_listing(others)})"
                          if others else "no vehicle: the log has no MAVLink message")
        vehicle = max(silent, key=lambda s: (s.messages, -s.system))
        why = "no HEARTBEAT names an autopilot: the sender without HEARTBEAT with the most messages"
    rest = [s for s in sources if s != vehicle]
    also = f"; also in the log: {_listing(rest)}" if rest else ""
    return vehicle, f"vehicle: system {vehicle.system} ({vehicle.what}, component " \
                    f"{vehicle.component}), {why}{also}"


def check_own_system(log: FlightLog, system: int | None) -> None:
    """``--system`` on a log one vehicle wrote itself (ULog, DataFlash, their MCAP): accepted when it
    is that vehicle's system id (``MAV_SYS_ID`` / ``SYSID_THISMAV``, default 1).

    Raises
    ------
    InputError
        ``system`` names another system.
    """
    if system is None:
        return
    own = next((log.parameters[p] for p in SYSTEM_ID_PARAMETERS if p in log.parameters), None)
    if log.vehicle is not None:
        own = log.vehicle.system
    own = int(own) if own is not None else 1
    if system != own:
        raise InputError(f"{log.path}: --system {system}: this {log.format} log was written by one "
                         f"vehicle, MAVLink system {own}")
