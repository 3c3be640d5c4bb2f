"""The PX4 pilot's take-off timing, from the plan alone (``flatuav.campaign.px4_flight``): the
climb's length in whole setpoint steps and its peak speed. The flights themselves, and that the
same flight starts its plan on the same step, are in test_backend_px4.py (real PX4)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flatuav.campaign.px4_flight import CLIMB_SPEED_M_S, climb_duration_s


@pytest.mark.parametrize("first_point_ned_m", [(0.0, 0.0, -10.0), (3.0, -4.0, -2.5), (0.0, 0.0, -1.0),
                                               (0.0, 0.0, 0.0), (12.3456, 0.001, -7.77)])
def test_the_climb_takes_whole_steps_and_peaks_at_the_climb_speed(first_point_ned_m):
    duration_s = climb_duration_s(np.asarray(first_point_ned_m))
    steps = duration_s / 0.02
    assert abs(steps - round(steps)) < 1e-9
    assert duration_s >= 3.0
    distance_m = math.dist(first_point_ned_m, (0.0, 0.0, 0.0))
    peak_m_s = 1.875 * distance_m / duration_s  # a minimum-jerk ramp peaks at 1.875 x its mean speed
    assert peak_m_s <= CLIMB_SPEED_M_S + 1e-9
    if duration_s > 3.0:  # not stretched past the climb speed by more than a step
        assert 1.875 * distance_m / (duration_s - 0.02) > CLIMB_SPEED_M_S


def test_the_paper_grasps_ten_metre_climb_takes_twelve_and_a_half_seconds():
    assert climb_duration_s(np.array([0.0, 0.0, -10.0])) == pytest.approx(12.5)  # 1.875 x 10 m / 1.5 m/s
