"""The demo's PX4 flight: :mod:`flatuav.campaign.px4_flight` (one plan on real PX4 SITL through
``flatuav hil``, the pilot, PX4_TUNING), re-exported here, and the check of a ``--px4`` build.
"""

from __future__ import annotations

from pathlib import Path

from .campaign.px4_flight import (
    PX4_TUNING,
    Px4Flight,
    Px4FlightFailed,
    autopilot_limits,
    fly_on_px4,
    free_px4_instance,
    run_px4_flight,
)
from .errors import InputError


def check_build(px4_dir: Path) -> Path:
    """``px4_dir`` as an existing PX4 build (InputError naming what is missing)."""
    from flatuav.hil.bridge.px4_process import px4_binary

    if not Path(px4_dir).exists():
        raise InputError(f"--px4 {px4_dir}: no such folder (give a px4_sitl_default build folder "
                         f"or a PX4-Autopilot tree)")
    px4_binary(Path(px4_dir))
    return Path(px4_dir)


__all__ = ["PX4_TUNING", "Px4Flight", "Px4FlightFailed", "autopilot_limits", "check_build",
           "fly_on_px4", "free_px4_instance", "run_px4_flight"]
