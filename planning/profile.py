"""The full flat-output curve y = (x, y, z, yaw, arm_angle) of equation 14 on one knot vector.
Frame: x, y, z PX4 local NED (m); yaw rad from north, clockwise from above; arm_angle alpha rad.
"""

from __future__ import annotations

import numpy as np

from flatuav.errors import InputError

from .bspline import BSplineCurve, bending_energy_matrix
from .endpoint import Condition, solve_endpoints
from .spec import ProfileSpec

FLAT_OUTPUT_COLUMNS = ("x", "y", "z", "yaw", "arm_angle")


def greville_abscissae(knots: np.ndarray, degree: int) -> np.ndarray:
    """``xi_i = (u_{i+1} + ... + u_{i+p}) / p``: control points ``a + b xi_i`` give ``a + b u``."""
    n_ctrl = len(knots) - degree - 1
    if degree == 0:
        return 0.5 * (knots[:-1] + knots[1:])
    return np.array([knots[i + 1 : i + degree + 1].mean() for i in range(n_ctrl)])


def arm_angle_control_points(
    knots: np.ndarray, degree: int, profile: ProfileSpec, u_grip: float
) -> np.ndarray:
    """Control points of the arm-angle column (rad), see :func:`flat_output_curve`.

    Conditions that the basis cannot meet together (the grip too close to an end for few control
    points) are dropped from the least important on: rest at the grip first, then the grip angle.
    """
    stowed, grip = profile.arm_stowed_rad, profile.arm_grip_rad
    ends = [
        Condition("t0", 0, (stowed,)),
        Condition("t0", 1, (0.0,)),
        Condition("tf", 0, (stowed,)),
        Condition("tf", 1, (0.0,)),
    ]
    at_grip = [Condition("grip", 0, (grip,), u=u_grip), Condition("grip", 1, (0.0,), u=u_grip)]
    q = bending_energy_matrix(knots, degree)
    for extra in (at_grip, at_grip[:1], []):
        try:
            sol = solve_endpoints(knots, degree, ends + extra, source="arm profile")
        except InputError:
            continue
        alpha_p = sol.particular[:, 0]
        n = sol.null_space
        if n.shape[1] == 0:
            return alpha_p
        z, *_ = np.linalg.lstsq(n.T @ q @ n, -(n.T @ q @ alpha_p), rcond=None)
        return alpha_p + n @ z
    return np.full(len(knots) - degree - 1, stowed)


def flat_output_curve(position: BSplineCurve, profile: ProfileSpec, u_grip: float) -> BSplineCurve:
    """5-column curve (x, y, z, yaw, arm_angle) sharing the position curve's knots.

    Parameters
    ----------
    position:
        B-spline of the position (NED, m), 3 columns.
    profile:
        Yaw and arm settings of the task.
    u_grip:
        Curve parameter where the vehicle is at the grip point.

    Notes
    -----
    Frame: x, y, z PX4 local NED (m); yaw (rad) from north, positive clockwise seen from above;
    arm_angle alpha (rad), tilt of the arm from body z about body y.

    The position columns come from the geometry (mode paper or optimize). Yaw goes linearly in ``u``
    from the start to the end heading (control points on the Greville abscissae give an exactly linear
    B-spline). The arm angle is the smoothest B-spline (least ``integral alpha''(u)^2 du``) that is
    stowed and at rest at both ends and reaches the grip angle, at rest, at the grip parameter — these
    conditions go through the same Lambda machinery as the endpoint conditions (eqs. 15–17). The
    gripper command (open/closed) is a step at the grip time, made by the planner.
    """
    knots, degree = position.knots, position.degree
    xi = greville_abscissae(knots, degree)
    u0, u1 = position.domain
    s = (xi - u0) / (u1 - u0)
    yaw = profile.yaw_start_rad + (profile.yaw_end_rad - profile.yaw_start_rad) * s
    arm = arm_angle_control_points(knots, degree, profile, u_grip)
    cps = np.column_stack([position.control_points[:, :3], yaw, arm])
    return BSplineCurve(degree, knots, cps)
