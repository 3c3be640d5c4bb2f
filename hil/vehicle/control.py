"""What the commander and the MAVLink endpoint may ask of the built-in vehicle (local NED, metres)."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from flatuav.geodesy import Home

from .offboard import OffboardSetpoint
from .px4_modes import FlightMode
from .status import Status
from .telemetry import Snapshot


class VehicleControl(Protocol):
    """The vehicle's side of the commander and the MAVLink endpoint.

    Reads are for decisions and telemetry (the commander checks ``status`` before it asks for a
    change; the endpoint encodes :meth:`snapshot`); every change of the vehicle goes through one of
    the methods, which the vehicle applies to the state it owns.
    """

    @property
    def t_s(self) -> float:
        """Simulated time since boot, s."""
        ...

    @property
    def home(self) -> Home:
        """Origin of local NED."""
        ...

    @property
    def status(self) -> Status:
        """Arming, mode, landed state (read only: change it through the methods)."""
        ...

    def snapshot(self) -> Snapshot:
        """Everything telemetry sends, now."""
        ...

    def position_yaw(self) -> tuple[np.ndarray, float]:
        """(3,) position NED (m) and yaw (rad) of the vehicle now."""
        ...

    def statustext(self, text: str, severity: int = ...) -> None:
        """Tell every ground station (STATUSTEXT) and log it."""
        ...

    # -- arming and modes
    def arm(self) -> None:
        """Arm now (the commander has checked it may)."""
        ...

    def disarm(self, reason: str) -> None:
        """Disarm now; ``reason`` is announced."""
        ...

    def switch_mode(self, mode: FlightMode) -> None:
        """Enter ``mode`` now (clears a failsafe) and announce it with a heartbeat."""
        ...

    def set_takeoff_altitude(self, altitude_m: float) -> None:
        """MIS_TAKEOFF_ALT, m above home."""
        ...

    # -- setpoints
    def offboard_stream_ok(self) -> bool:
        """An offboard setpoint younger than COM_OF_LOSS_T has arrived."""
        ...

    def set_offboard_setpoint(self, setpoint: OffboardSetpoint) -> None:
        """The newest offboard setpoint."""
        ...

    def reposition(self, target_ned_m: np.ndarray, yaw_rad: float | None) -> None:
        """Hold (AUTO_LOITER) at ``target_ned_m``, facing ``yaw_rad`` if given."""
        ...

    def apply_do_command(self, command: int, params: tuple[float, float, float]) -> bool:
        """DO_CHANGE_SPEED / DO_SET_SERVO / DO_GRIPPER with params 1-3; False if refused."""
        ...

    # -- mission
    def mission_count(self) -> int:
        """Number of mission items stored."""
        ...

    def set_mission_current(self, seq: int) -> bool:
        """Make item ``seq`` current; False (unchanged) if out of range."""
        ...

    def jump_to_mission_item(self, seq: int) -> bool:
        """DO_SET_MISSION_CURRENT: as :meth:`set_mission_current`, restarts and announces it."""
        ...
