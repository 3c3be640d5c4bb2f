"""PX4 SITL bridge (``flatuav hil``): the simulator side of PX4's ``simulator_mavlink`` module
flying our plant model (frames: local NED, body FRD)."""

from typing import TYPE_CHECKING

from flatuav.lazy import attach

__all__ = ["BridgeConfig", "HilBridge", "run_bridge"]
__getattr__, __dir__ = attach(__name__, __file__)

if TYPE_CHECKING:
    from .server import BridgeConfig, HilBridge, run_bridge
