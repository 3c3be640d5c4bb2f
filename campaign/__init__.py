"""Campaigns: many flights of one task with sampled uncertainty, run in parallel on Dask, one verdict.

Frames: the task's (PX4 local NED, m); parameter units as in :mod:`flatuav.campaign.params`.
"""

from typing import TYPE_CHECKING

from flatuav.lazy import attach

__all__ = ["BACKENDS", "RunOutcome", "RunRequest", "load_spec", "run_campaign"]
__getattr__, __dir__ = attach(__name__, __file__)

if TYPE_CHECKING:
    from .backend import BACKENDS, RunOutcome, RunRequest
    from .runner import run_campaign
    from .spec import load_spec
