"""PX4 SITL bridge (``flatuav hil``): the simulator side of PX4's ``simulator_mavlink`` module
flying our plant model. Public API: :class:`HilBridge`, :class:`BridgeConfig`, :func:`run_bridge`.
"""

from .server import BridgeConfig, HilBridge, run_bridge

__all__ = ["BridgeConfig", "HilBridge", "run_bridge"]
