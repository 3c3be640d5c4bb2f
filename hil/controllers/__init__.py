"""The paper's SM-PID and a matched PID attitude/position controller (body FRD, local NED)."""

from typing import TYPE_CHECKING

from flatuav.lazy import attach

__all__ = ["Gains", "load_gains"]
__getattr__, __dir__ = attach(__name__, __file__)

if TYPE_CHECKING:
    from .gains import Gains, load_gains
