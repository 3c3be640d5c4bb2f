"""Campaigns: many flights of one task with sampled uncertainty, run in parallel on Dask, one verdict.

Frames: the task's (PX4 local NED, m); parameter units as in the campaign's parameter table.
"""
