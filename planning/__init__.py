"""Constrained B-spline trajectory planning on the flat outputs (x, y, z, yaw, arm angle).

Public entry points: :func:`planning.vehicle.load_vehicle`, :class:`planning.plan_io.Plan`,
:func:`planning.plan_io.load_plan` / :func:`planning.plan_io.save_plan`.
"""
