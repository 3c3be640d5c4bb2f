"""Hardware/software in the loop (frames: PX4 local NED, body FRD): the quadrotor + arm plant, the
SM-PID controllers, the built-in MAVLink vehicle and the PX4 SITL bridge."""

from typing import TYPE_CHECKING

from flatuav.lazy import attach

__all__ = [
    "BridgeConfig", "BuiltinVehicle", "ClosedLoop", "HilBridge", "Plant", "Setpoint",
    "VehicleConfig", "VehicleState",
]
__getattr__, __dir__ = attach(__name__, __file__)

if TYPE_CHECKING:
    from .bridge import BridgeConfig, HilBridge
    from .closed_loop import ClosedLoop, Setpoint
    from .plant import Plant, VehicleState
    from .vehicle import BuiltinVehicle, VehicleConfig
