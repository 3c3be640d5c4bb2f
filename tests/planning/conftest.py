"""Shared planning test fixtures (NED frame: z = -height)."""

from __future__ import annotations

import numpy as np
import pytest

from flatuav.planning.bspline import BSplineCurve

#: The paper's control polygon (section 3.2) as (x, height) with the grip point (7, 0.5) included.
PAPER_XH = [(0, 10), (2, 5.3), (4, 2), (6, 0.6), (7, 0.5), (8, 0.6), (10, 2), (12, 5.3), (14, 10)]


@pytest.fixture
def paper_path() -> BSplineCurve:
    """Clamped cubic through the paper's control polygon (section 3.2), NED: z = -height."""
    p = np.array(PAPER_XH, dtype=float)
    n = len(p)
    cp = np.column_stack([p[:, 0], np.zeros(n), -p[:, 1], np.zeros(n), np.zeros(n)])
    return BSplineCurve.clamped(3, cp)
