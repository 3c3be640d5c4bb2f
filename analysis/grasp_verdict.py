"""The one rule that decides a grasp: the gripper tip's closest approach to the object against
``task.grip_tolerance_m``, unrounded, on the ground truth where the log has it, else the estimate.
Frames: PX4 local NED (m), the plan's own frame; body FRD; time s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

#: The two sources a grasp can be judged on.
TRUTH = "ground truth"
ESTIMATE = "estimate"
SOURCES = (TRUTH, ESTIMATE)


@dataclass(frozen=True)
class GraspVerdict:
    """A grasp judged by the one rule (:func:`grasp_verdict`).

    Attributes
    ----------
    passed:
        True when ``tip_closest_approach_m <= tolerance_m`` (exact float comparison, nothing
        rounded), False when not, None when either number is missing (see ``reason``).
    tip_closest_approach_m:
        Closest approach of the gripper tip to the object over the flight's grasp window, m
        (local NED, between samples).
    tolerance_m:
        The task's ``grip_tolerance_m``, m.
    source:
        :data:`TRUTH` (the plant's ground truth, from a simulator's log) or :data:`ESTIMATE` (the
        autopilot's own state estimate, e.g. PX4's EKF2 ``vehicle_local_position``).
    source_detail:
        Where the states came from (topics and file), e.g.
        ``"vehicle_local_position_groundtruth in flight_px4.mcap"``.
    reason:
        Why ``passed`` is None; empty otherwise.
    """

    passed: bool | None
    tip_closest_approach_m: float | None
    tolerance_m: float | None
    source: str
    source_detail: str = ""
    reason: str = ""

    @property
    def label(self) -> str:
        """"PASS", "FAIL" or "n/a"."""
        return "n/a" if self.passed is None else ("PASS" if self.passed else "FAIL")

    @property
    def margin_m(self) -> float | None:
        """Tolerance minus the tip's closest approach, m: what was to spare (negative: the miss)."""
        if self.passed is None:
            return None
        return float(self.tolerance_m - self.tip_closest_approach_m)

    def sentence(self) -> str:
        """One line: "PASS on the ground truth: gripper tip 1.23 cm from the object, tolerance 5 cm
        (3.77 cm to spare)"; for display only (the verdict itself is never taken from it)."""
        if self.passed is None:
            return f"n/a ({self.reason})"
        tip, tol, margin = (self.tip_closest_approach_m * 100, self.tolerance_m * 100,
                            self.margin_m * 100)
        spare = f"{margin:.2f} cm to spare" if self.passed else f"missed by {-margin:.2f} cm"
        return (f"{self.label} on the {self.source}: gripper tip {tip:.2f} cm from the object, "
                f"tolerance {tol:g} cm ({spare})")

    def to_json(self) -> dict[str, Any]:
        """SUMMARY.json form: ``verdict``, ``passed``, the two numbers (m), ``margin_m``,
        ``source``, ``source_detail``, ``reason``, ``rule``."""
        return {"verdict": self.label, "passed": self.passed,
                "tip_closest_approach_m": self.tip_closest_approach_m,
                "tolerance_m": self.tolerance_m, "margin_m": self.margin_m,
                "source": self.source, "source_detail": self.source_detail,
                "reason": self.reason, "rule": RULE}


#: The rule in words, as SUMMARY.json and the pages state it.
RULE = ("gripper tip's closest approach to the object <= task.grip_tolerance_m, compared "
        "unrounded, on the plant's ground truth where the log has it, else on the autopilot's "
        "estimate")


def grasp_verdict(tip_closest_approach_m: float | None, grip_tolerance_m: float | None,
                  source: str, source_detail: str = "") -> GraspVerdict:
    """Decide a grasp: the one rule every verdict display uses.

    Parameters
    ----------
    tip_closest_approach_m:
        Closest approach of the gripper tip to the object, m (local NED; the object is the plan's
        gripper tip at the grip). None or not finite: no verdict.
    grip_tolerance_m:
        The task's ``grip_tolerance_m`` (PLAN.json ``task.grip_tolerance_m``), m. None: no verdict.
    source:
        Which states the distance was measured on: :data:`TRUTH` (the plant's ground truth: the
        built-in vehicle's log, ``flatuav hil``'s MCAP, PX4 SITL's ``*_groundtruth`` topics, an
        in-process simulation) or :data:`ESTIMATE` (the autopilot's estimate).
    source_detail:
        Topics and file the states came from, for the reader.

    Returns
    -------
    GraspVerdict
        ``passed`` is ``tip_closest_approach_m <= grip_tolerance_m`` exactly: no rounding and no
        slack, so what the pages print to a few digits never decides.

    Raises
    ------
    ValueError
        ``source`` is not one of :data:`SOURCES`.
    """
    if source not in SOURCES:
        raise ValueError(f"grasp verdict source must be one of {SOURCES}, got {source!r}")
    tip = None if tip_closest_approach_m is None else float(tip_closest_approach_m)
    tol = None if grip_tolerance_m is None else float(grip_tolerance_m)
    if tip is None or not math.isfinite(tip):
        return GraspVerdict(None, None, tol, source, source_detail,
                            "gripper tip's closest approach not computed")
    if tol is None or not math.isfinite(tol):
        return GraspVerdict(None, tip, None, source, source_detail,
                            "the plan has no task.grip_tolerance_m")
    return GraspVerdict(bool(tip <= tol), tip, tol, source, source_detail)


__all__ = ["ESTIMATE", "RULE", "SOURCES", "TRUTH", "GraspVerdict", "grasp_verdict"]
