"""The one grasp rule (flatuav.analysis.grasp_verdict): the gripper tip's closest approach to the
object against task.grip_tolerance_m, unrounded, on the ground truth where there is one; the same
verdict from a log (analyse) and from states in memory (grasp_verdict_of_states)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from flatuav.analysis.analyse import analyse, summary_json
from flatuav.analysis.flight_data import FlightData, GroundTruth
from flatuav.analysis.grasp_verdict import ESTIMATE, TRUTH, grasp_verdict
from flatuav.analysis.metrics_grasp import grasp_verdict_of_states
from flatuav.analysis.phases import phases_from_status
from flatuav.planning.plan_io import REQUIRED_COLUMNS, Plan

TOLERANCE_M = 0.05
ARM_M = 0.3


def test_the_rule_compares_the_unrounded_distance() -> None:
    assert grasp_verdict(0.05, 0.05, TRUTH).passed is True  # on the tolerance: a grasp
    above = math.nextafter(0.05, 1.0)  # one float above: not, though every page shows 5.00 cm
    v = grasp_verdict(above, 0.05, TRUTH)
    assert v.passed is False and v.label == "FAIL" and v.margin_m < 0
    assert "5.00 cm from the object" in v.sentence() and "missed by 0.00 cm" in v.sentence()
    near = grasp_verdict(0.0312, 0.05, ESTIMATE)
    assert near.passed and near.margin_m == pytest.approx(0.0188, abs=1e-15)
    assert near.sentence() == ("PASS on the estimate: gripper tip 3.12 cm from the object, "
                               "tolerance 5 cm (1.88 cm to spare)")
    doc = near.to_json()
    assert doc["verdict"] == "PASS" and doc["source"] == "estimate" and "unrounded" in doc["rule"]


@pytest.mark.parametrize(("tip", "tolerance", "reason"), [
    (None, 0.05, "closest approach not computed"),
    (float("nan"), 0.05, "closest approach not computed"),
    (0.01, None, "no task.grip_tolerance_m"),
])
def test_no_verdict_without_both_numbers(tip, tolerance, reason) -> None:
    v = grasp_verdict(tip, tolerance, TRUTH, "somewhere")
    assert v.passed is None and v.label == "n/a" and v.margin_m is None and reason in v.reason


def test_the_source_is_truth_or_estimate() -> None:
    with pytest.raises(ValueError, match="source must be one of"):
        grasp_verdict(0.01, 0.05, "truth")


def _dive_plan() -> Plan:
    """A level plan diving to the grip point (7, 0, -0.5) and back, the arm going from 75 deg to
    straight down at the grip: the object hangs 0.3 m below the grip point."""
    t = np.arange(0.0, 6.0 + 1e-9, 0.02)
    s = t / 6.0
    x = 14.0 * s
    z = -0.5 - 9.5 * (2.0 * s - 1.0) ** 2
    samples = {c: np.zeros(len(t)) for c in REQUIRED_COLUMNS}
    samples.update(t=t, x=x, z=z, vx=np.gradient(x, t), vz=np.gradient(z, t),
                   arm_angle=np.radians(75.0) * np.abs(2.0 * s - 1.0), gripper=(t >= 3.0) * 1.0)
    return Plan(samples=samples, vehicle=None,
                task={"grip_point": [7.0, 0.0, -0.5], "grip_time_s": 3.0,
                      "grip_tolerance_m": TOLERANCE_M})


def _flight(plan: Plan, t0: float, east_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, position NED m, arm angle rad) of a flight of ``plan`` from log time ``t0``, level,
    ``east_m`` east of the plan, sampled at 250 Hz (not on the plan's samples)."""
    t = np.arange(0.0, t0 + 9.0, 0.004)
    tp = np.clip(t - t0, 0.0, plan.samples["t"][-1])
    xyz = np.column_stack([np.interp(tp, plan.samples["t"], plan.samples[c]) for c in "xyz"])
    xyz[:, 1] += east_m
    return t, xyz, np.interp(tp, plan.samples["t"], plan.samples["arm_angle"])


def _flight_data(t: np.ndarray, xyz: np.ndarray, alpha: np.ndarray, t0: float) -> FlightData:
    index = pd.Index(t)
    position = pd.DataFrame(xyz, index=index, columns=["x", "y", "z"])
    zeros = np.zeros(len(t))
    attitude = pd.DataFrame({"roll": zeros, "pitch": zeros, "yaw": zeros, "tilt": zeros},
                            index=index)
    status = pd.DataFrame({"nav_state": np.where(t >= t0 - 1.0, 14, 4),
                           "arming_state": np.full(len(t), 2)}, index=index)
    return FlightData("synthetic.mcap", 0.0, float(t[-1]), position=position, attitude=attitude,
                      status=status, arm_angle=pd.Series(alpha, index=index),
                      phases=phases_from_status(status, float(t[-1])))


@pytest.mark.parametrize("east_m", [0.02, 0.049, 0.051])
def test_a_log_and_states_in_memory_get_the_same_verdict(east_m: float) -> None:
    """Flown 2 / 4.9 / 5.1 cm east of the plan, level, the arm as planned: the tip passes the
    object exactly that far, at the grip time; the built-in vehicle's log (its plant's state is
    the truth) and the campaign's in-memory states give the same number and verdict."""
    plan, t0 = _dive_plan(), 2.0
    t, xyz, alpha = _flight(plan, t0, east_m)
    fd = _flight_data(t, xyz, alpha, t0)
    fd.truth = GroundTruth(fd.position, fd.attitude, "vehicle_attitude", fd.arm_angle, None,
                           "the plant's state")
    an = analyse(fd, plan, offset_s=t0)
    g = an.grasp
    assert g.source == TRUTH and len(g.measures) == 1  # no separate estimate to show
    assert g.tip.distance_m == pytest.approx(east_m, abs=1e-6)
    assert g.tip.t_s == pytest.approx(t0 + 3.0, abs=0.01)
    assert np.allclose(g.object_ned_m, [7.0, 0.0, -0.5 + ARM_M])  # default arm length 0.3 m
    memory = grasp_verdict_of_states(t, xyz, np.zeros((len(t), 3)), alpha, plan, plan_t0_s=t0)
    assert memory.tip_closest_approach_m == pytest.approx(g.tip.distance_m, abs=1e-12)
    assert memory.passed is g.passed is (east_m <= TOLERANCE_M)
    doc = summary_json(an)
    rows = [v for v in doc["verdicts"] if v["name"].startswith("grasp")]
    assert [r["verdict"] for r in rows] == [doc["grasp"]["verdict"]] == [memory.label]


def test_the_ground_truth_decides_over_the_estimate() -> None:
    """A log with both: the estimate passes 4 cm off (inside 5 cm on its own), the plant truly
    6 cm off: the grasp FAILs on the truth, and the estimate's numbers are shown beside it."""
    plan, t0 = _dive_plan(), 2.0
    t, xyz, alpha = _flight(plan, t0, 0.04)
    fd = _flight_data(t, xyz, alpha, t0)
    _, truth_xyz, _ = _flight(plan, t0, 0.06)
    truth = pd.DataFrame(truth_xyz, index=pd.Index(t), columns=["x", "y", "z"])
    fd.truth = GroundTruth(truth, fd.attitude, "vehicle_attitude_groundtruth", fd.arm_angle,
                           None, "vehicle_local_position_groundtruth in synthetic.mcap")
    g = analyse(fd, plan, offset_s=t0).grasp
    assert g.source == TRUTH and g.passed is False
    assert g.tip.distance_m == pytest.approx(0.06, abs=1e-6)
    est = g.measure(ESTIMATE)
    assert est.tip.distance_m == pytest.approx(0.04, abs=1e-6) and est.tip.distance_m < TOLERANCE_M
    assert [v.name for v in g.verdicts] == ["grasp: gripper tip to object (ground truth)"]
    fd.truth = None  # the same log without its truth: judged on the estimate, and says so
    g = analyse(fd, plan, offset_s=t0).grasp
    assert g.source == ESTIMATE and g.passed is True and g.measure(TRUTH) is None
