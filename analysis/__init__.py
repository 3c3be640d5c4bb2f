"""Post-flight metrics, the paper's Figures 16–19 and self-contained reports.

Frames: PX4 local NED (m, m/s), quaternions w-first body FRD → NED, time in s since boot.
"""

from typing import TYPE_CHECKING

from flatuav.lazy import attach

__all__ = ["GraspVerdict", "grasp_verdict", "grasp_verdict_of_states", "load_flight", "make_report",
           "summary_json"]
__getattr__, __dir__ = attach(__name__, __file__)

if TYPE_CHECKING:
    from .analyse import summary_json
    from .grasp_verdict import GraspVerdict, grasp_verdict
    from .metrics_grasp import grasp_verdict_of_states
    from .report import load_flight, make_report
