"""The built-in MAVLink vehicle (``flatuav sim``): our plant and controllers as a PX4 quadrotor.

Frames: local NED about a :class:`flatuav.geodesy.Home`, body FRD.
"""

from typing import TYPE_CHECKING

from flatuav.lazy import attach

__all__ = ["BuiltinVehicle", "FlightMode", "VehicleConfig", "run_vehicle"]
__getattr__, __dir__ = attach(__name__, __file__)

if TYPE_CHECKING:
    from .config import VehicleConfig
    from .core import BuiltinVehicle, run_vehicle
    from .px4_modes import FlightMode
