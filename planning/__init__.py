"""Constrained B-spline trajectory planning on the flat outputs (x, y, z, yaw, arm angle).

Public entry points: :func:`flatuav.planning.vehicle.load_vehicle`, :class:`flatuav.planning.plan_io.Plan`,
:func:`flatuav.planning.plan_io.load_plan` / :func:`flatuav.planning.plan_io.save_plan`.
"""
