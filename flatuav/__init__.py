"""flatuav: plan, fly and analyse UAV aerial-manipulation experiments (frames: PX4 local NED).
Subpackages: :mod:`flatuav.planning`, :mod:`flatuav.hil`, :mod:`flatuav.firmware_bridge`,
:mod:`flatuav.logs`, :mod:`flatuav.analysis`; the ``flatuav`` command is :mod:`flatuav.cli`.
"""

from .errors import FlatuavError, InputError, UploadFailed, VehicleError

__all__ = ["FlatuavError", "InputError", "UploadFailed", "VehicleError"]
__version__ = "0.1.0"
