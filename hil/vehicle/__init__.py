"""The built-in MAVLink vehicle (``flatuav sim``): our plant and controllers as a PX4 quadrotor.

Public API: :class:`BuiltinVehicle`, :class:`VehicleConfig`, :func:`run_vehicle`,
:class:`FlightMode` (the home point is :class:`flatuav.geodesy.Home`).
"""

from .config import VehicleConfig
from .core import BuiltinVehicle, run_vehicle
from .px4_modes import FlightMode

__all__ = ["BuiltinVehicle", "VehicleConfig", "run_vehicle", "FlightMode"]
