"""Flight rules of the built-in vehicle as functions of (status, state, t) returning events: the
failsafes, PX4-like landing detection, and the battery model. Frame: local NED, home at the origin."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..closed_loop import VehicleState
from .navigator import GROUND_Z_M
from .px4_modes import FlightMode
from .status import ON_GROUND, TAKEOFF, Status

BATTERY_CAPACITY_MAH = 5000.0
BATTERY_CELLS = 4
#: COM_DISARM_PRFLT: disarm when armed this long without taking off, s.
PREFLIGHT_DISARM_S = 10.0


@dataclass(frozen=True)
class Failsafe:
    """Switch to ``mode`` because a rule broke; ``reason`` goes to ``Status.failsafe``."""

    mode: FlightMode
    reason: str
    text: str


@dataclass(frozen=True)
class Disarm:
    """Disarm now, announcing ``reason``."""

    reason: str


@dataclass(frozen=True)
class Landed:
    """The vehicle touched down at ``t_s`` (s): hold it on the ground from then on."""

    t_s: float


FlightEvent = Failsafe | Disarm | Landed


def failsafe_events(status: Status, t_s: float, offboard_ok: bool,
                    disarm_land_s: float) -> list[FlightEvent]:
    """The failsafes PX4's commander checks each cycle, in its order.

    Parameters
    ----------
    status:
        The vehicle's status before this tick.
    t_s:
        Simulated time, s.
    offboard_ok:
        An offboard setpoint younger than ``COM_OF_LOSS_T`` has arrived.
    disarm_land_s:
        ``COM_DISARM_LAND``, s after landing before an automatic disarm.

    Returns
    -------
    list
        Offboard signal lost while in OFFBOARD -> :class:`Failsafe` to AUTO_LOITER (hold); armed
        on the ground for ``disarm_land_s`` after landing, or :data:`PREFLIGHT_DISARM_S` after
        arming without a takeoff in a mode that would take off -> :class:`Disarm`.
    """
    events: list[FlightEvent] = []
    mode = status.mode
    if mode == FlightMode.OFFBOARD and not offboard_ok:
        events.append(Failsafe(FlightMode.AUTO_LOITER, "offboard_lost",
                               "Failsafe activated: offboard signal lost, holding"))
        mode = FlightMode.AUTO_LOITER
    if status.armed and status.landed_state == ON_GROUND:
        if status.landed_since_s > status.armed_since_s:
            if t_s - status.landed_since_s > disarm_land_s:
                events.append(Disarm("Disarmed: landed"))
        elif t_s - status.armed_since_s > PREFLIGHT_DISARM_S and mode not in (
                FlightMode.AUTO_TAKEOFF, FlightMode.AUTO_MISSION, FlightMode.OFFBOARD):
            events.append(Disarm("Disarmed: no takeoff (COM_DISARM_PRFLT)"))
    return events


def landing_events(status: Status, state: VehicleState, target_down_m: float,
                   t_s: float) -> list[FlightEvent]:
    """Landing detection after a plant step: at ground height, descending or asked to be there.

    Parameters
    ----------
    status, state:
        The vehicle's status and plant state (NED) after the step.
    target_down_m:
        The navigator's position setpoint z (NED, m; down positive).
    t_s:
        Simulated time, s.
    """
    z = float(state.position_ned_m[2])
    vz = float(state.velocity_ned_m_s[2])
    descending_to_ground = target_down_m >= GROUND_Z_M - 0.05
    if z >= GROUND_Z_M - 0.05 and (descending_to_ground or vz > 0.5) \
            and status.landed_state != ON_GROUND and not (status.landed_state == TAKEOFF and vz < 0):
        return [Landed(t_s)]
    return []


@dataclass(frozen=True)
class Battery:
    """A 4S LiPo of :data:`BATTERY_CAPACITY_MAH`: current drawn (A) and charge used (mAh)."""

    current_a: float = 0.0
    consumed_mah: float = 0.0

    @property
    def fraction(self) -> float:
        """Remaining charge, 0..1."""
        return max(0.0, 1.0 - self.consumed_mah / BATTERY_CAPACITY_MAH)

    @property
    def voltage_v(self) -> float:
        """Pack voltage, V: 3.5 V per cell empty .. 4.2 V full, linear in the charge."""
        return (3.5 + 0.7 * self.fraction) * BATTERY_CELLS


def drain(battery: Battery, rotor_forces_n: np.ndarray, dt_s: float) -> Battery:
    """The battery after ``dt_s`` s at the current the rotor forces (N) draw (~20 A in hover)."""
    current = 0.4 + 1.1 * float(np.asarray(rotor_forces_n).sum())
    return Battery(current, battery.consumed_mah + current * dt_s / 3.6)
