"""The built-in MAVLink vehicle (``flatuav sim``): our plant and controllers as a PX4 quadrotor.

Public API: :class:`BuiltinVehicle`, :class:`VehicleConfig`, :func:`run_vehicle`,
:class:`GeoReference`, :class:`FlightMode`.
"""

from .config import VehicleConfig
from .core import BuiltinVehicle, run_vehicle
from .geo import GeoReference
from .px4_modes import FlightMode

__all__ = ["BuiltinVehicle", "VehicleConfig", "run_vehicle", "GeoReference", "FlightMode"]
