"""The built-in MAVLink vehicle (``flatuav sim``): our plant and controllers as a PX4 quadrotor.

Frames: local NED about a :class:`flatuav.geodesy.Home`, body FRD.
"""

from .config import VehicleConfig
from .core import BuiltinVehicle, run_vehicle
from .px4_modes import FlightMode

__all__ = ["BuiltinVehicle", "VehicleConfig", "run_vehicle", "FlightMode"]
