"""The built-in MAVLink vehicle (``flatuav sim``): our plant and controllers as a PX4 quadrotor
(frames: local NED, body FRD)."""

from typing import TYPE_CHECKING

from flatuav.lazy import attach

__all__ = ["BuiltinVehicle", "FlightMode", "GeoReference", "VehicleConfig", "run_vehicle"]
__getattr__, __dir__ = attach(__name__, __file__)

if TYPE_CHECKING:
    from .config import VehicleConfig
    from .core import BuiltinVehicle, run_vehicle
    from .geo import GeoReference
    from .px4_modes import FlightMode
