"""PLAN.json -> MAVLink mission items (MISSION_ITEM_INT semantics, for MAVSDK ``mission_raw``).
Frames: the plan is local NED about ``task.home``; navigation items ``MAV_FRAME_GLOBAL_RELATIVE_ALT``
(degE7, m above home), DO_* items ``MAV_FRAME_MISSION``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flatuav.errors import InputError
from flatuav.geodesy import (
    PROJECTIONS,
    Home,
    geodetic_to_ned,
    ned_to_geodetic,
    projection_difference_m,
)
from flatuav.planning.plan_io import Plan

from .decimate import max_deviation_m, rdp_indices
from .mission_fence import obstacle_distance_m, polyline_points

MAV_FRAME_GLOBAL = 0
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_FRAME_GLOBAL_INT = 5
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_CMD_DO_SET_SERVO = 183
MAV_CMD_DO_SET_ACTUATOR = 187
MAV_CMD_DO_GRIPPER = 211
NAV_COMMANDS = frozenset({MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF})
COMMAND_NAMES = {
    16: "NAV_WAYPOINT", 20: "NAV_RETURN_TO_LAUNCH", 21: "NAV_LAND", 22: "NAV_TAKEOFF",
    178: "DO_CHANGE_SPEED", 183: "DO_SET_SERVO", 187: "DO_SET_ACTUATOR", 211: "DO_GRIPPER",
}  # fmt: skip
#: Frames that mean the same thing in MISSION_ITEM (float) and MISSION_ITEM_INT form.
EQUIVALENT_FRAMES = {MAV_FRAME_GLOBAL_INT: MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: 3}


@dataclass
class MissionItem:
    """One MISSION_ITEM_INT: ``x``/``y`` latitude/longitude in degE7 (0 without a position),
    ``z`` altitude in metres (relative to home for frame 3), params as MAVLink defines them per
    command (NaN = unset)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = 0

    @property
    def lat_deg(self) -> float:
        """Latitude, degrees (``x`` / 1e7)."""
        return self.x / 1e7

    @property
    def lon_deg(self) -> float:
        """Longitude, degrees (``y`` / 1e7)."""
        return self.y / 1e7

    @property
    def has_position(self) -> bool:
        """True for the navigation items (takeoff, waypoint, land)."""
        return self.command in NAV_COMMANDS

    @property
    def params(self) -> tuple[float, float, float, float]:
        """(param1, param2, param3, param4)."""
        return (self.param1, self.param2, self.param3, self.param4)

    def describe(self) -> str:
        """One line: seq, command name, frame and the meaningful fields."""
        name = COMMAND_NAMES.get(self.command, str(self.command))
        pos = f" lat {self.lat_deg:.7f} lon {self.lon_deg:.7f} alt {self.z:.3f}" if self.has_position else ""
        return f"{self.seq:3d} {name:<20} frame {self.frame} p {list(self.params)}{pos}"


MAX_SERVO_NUMBER = 16  # DO_SET_SERVO instances a mission may name (SERVO_OUTPUT_RAW's servo1..16)


@dataclass
class MissionOptions:
    """How a plan becomes a mission (units in the names; see :func:`build_mission`)."""

    tolerance_m: float = 0.10
    acceptance_radius_m: float = 0.30
    speed_step_m_s: float = 0.20
    min_speed_m_s: float = 0.20
    gripper_action: str = "gripper"  # "gripper" (DO_GRIPPER), "servo" (DO_SET_SERVO), "actuator" (DO_SET_ACTUATOR) or "none"
    gripper_instance: int = 1
    servo_number: int = 3  # the built-in vehicle's FLAT_GRIP_SERVO
    arm_servo_number: int = 1  # FLAT_ARM_SERVO: with gripper_action "servo", also set the arm angle
    servo_closed_us: int = 1900
    servo_open_us: int = 1100
    end: str = "land"  # "land" or "rtl"
    min_takeoff_alt_m: float = 1.0
    grip_hold_s: float = 0.0
    projection: str = "pymap3d"

    def validate(self) -> None:
        """Raise InputError naming the first bad option (checks of :mod:`flatuav.validate`)."""
        from flatuav import validate as v

        # 0.01 m: the 1e-7 deg grid of MISSION_ITEM_INT is ~1 cm
        v.in_range(self.tolerance_m, "mission option tolerance_m", 0.01, 1000.0, "m")
        v.positive(self.acceptance_radius_m, "mission option acceptance_radius_m", "m", 1000.0)
        v.positive(self.min_speed_m_s, "mission option min_speed_m_s", "m/s", 100.0)
        v.in_range(self.speed_step_m_s, "mission option speed_step_m_s", 0.0, 100.0, "m/s")
        if self.gripper_action not in ("gripper", "servo", "actuator", "none"):
            raise InputError(f"gripper action must be gripper, servo, actuator or none, got {self.gripper_action!r}")
        if self.end not in ("land", "rtl"):
            raise InputError(f"mission end must be land or rtl, got {self.end!r}")
        # DO_SET_SERVO p1 (common.xml: instance, min 0): servo outputs 1..16, the ones MAVLink's
        # SERVO_OUTPUT_RAW reports and the built-in vehicle takes; 0 disables the arm servo only
        v.integer(self.servo_number, "--servo-number (DO_SET_SERVO servo instance)", 1, MAX_SERVO_NUMBER)
        v.integer(self.arm_servo_number, "mission option arm_servo_number (0: none)", 0, MAX_SERVO_NUMBER)
        v.integer(self.gripper_instance, "mission option gripper_instance", 1, 255)
        for name in ("servo_closed_us", "servo_open_us"):
            v.in_range(getattr(self, name), f"mission option {name}", 500, 2500, "µs")
        if self.projection not in PROJECTIONS:
            raise InputError(f"projection must be one of {', '.join(PROJECTIONS)}, got {self.projection!r}")
        v.in_range(self.grip_hold_s, "mission option grip_hold_s", 0.0, 3600.0, "s")
        v.in_range(self.min_takeoff_alt_m, "mission option min_takeoff_alt_m", 0.0, 1000.0, "m")


@dataclass
class MissionBuild:
    """A built mission with the figures that describe how faithful it is.

    ``waypoint_indices`` are the dense-sample indices of the polyline's vertices (the first is the
    takeoff point); ``max_deviation_m`` is the measured bound (every dense sample lies within it of
    the flown polyline, waypoints as written); ``projection_difference_m`` how far PX4's own
    projection would move the written waypoints horizontally (0 with ``projection = "px4"``).
    """

    items: list[MissionItem]
    home: Home
    options: MissionOptions
    waypoint_indices: np.ndarray
    max_deviation_m: float
    projection_difference_m: float
    leg_speeds_m_s: np.ndarray
    cruise_speed_m_s: float
    gripper_events: list[tuple[int, int]] = field(default_factory=list)  # (sample index, state)
    plan_obstacle_distance_m: float = math.inf  # closest approach of the dense plan to an obstacle surface
    legs_obstacle_distance_m: float = math.inf  # the same for the straight legs between the waypoints

    @property
    def n_waypoints(self) -> int:
        """Number of NAV_WAYPOINT items."""
        return sum(1 for it in self.items if it.command == MAV_CMD_NAV_WAYPOINT)


def gripper_events(plan: Plan) -> list[tuple[int, int]]:
    """Samples where the plan's gripper changes: (index of the first sample in the new state, state).

    Without any change in the ``gripper`` column but with ``task.grip_time_s``, one grab (state 1)
    at the sample nearest that time.
    """
    state = (np.asarray(plan.samples["gripper"]) > 0.5).astype(int)
    changes = np.flatnonzero(np.diff(state)) + 1
    events = [(int(i), int(state[i])) for i in changes]
    grip_time = plan.task.grip_time_s
    if not events and grip_time is not None:
        idx = int(np.argmin(np.abs(plan.samples["t"] - float(grip_time))))
        events = [(idx, 1)]
    return events


def build_mission(plan: Plan, options: MissionOptions | None = None, source: str = "PLAN.json",
                  home: Home | None = None) -> MissionBuild:  # fmt: skip
    """Turn a plan into mission items (see Notes for the layout).

    Parameters
    ----------
    plan:
        The plan (local NED about ``task.home``).
    options:
        Decimation tolerance, acceptance radius, speeds, gripper action, end item, projection.
    source:
        Name used in error messages.
    home:
        The WGS-84 point of the plan's NED origin; default ``task.home`` (``flatuav upload
        --anchor vehicle`` passes the vehicle's home).

    Raises
    ------
    flatuav.errors.InputError
        No ``task.home``, or a bad option.

    Notes
    -----
    Frames: the plan is local NED about ``task.home``; the navigation items are written in
    ``MAV_FRAME_GLOBAL_RELATIVE_ALT`` (3: latitude/longitude WGS-84 in degE7, altitude in metres above
    home, up positive), the DO_* items in ``MAV_FRAME_MISSION`` (2, no position) as QGroundControl and
    PX4 write them (PX4 ``src/modules/mavlink/mavlink_mission.cpp`` parses frame 2 for DO commands).

    The mission, in order:

    1. ``MAV_CMD_NAV_TAKEOFF`` (22) at the first sample's position, altitude = the first sample's
       height (at least ``min_takeoff_alt_m``), yaw = its yaw (deg), the only item with current = 1;
    2. for each kept waypoint: ``MAV_CMD_DO_CHANGE_SPEED`` (178, ground speed) when the plan's mean
       speed on the leg into it differs from the speed in force by more than ``speed_step_m_s`` (always
       before the first leg), then ``MAV_CMD_NAV_WAYPOINT`` (16: p1 hold s, p2 acceptance radius m,
       p3 0 = fly through, p4 yaw deg); a gripper change of the plan (or ``task.grip_time_s``) forces a
       waypoint at that sample, followed by ``MAV_CMD_DO_GRIPPER`` (211: p1 instance, p2 0 release /
       1 grab) or, with ``gripper_action = "servo"``, ``MAV_CMD_DO_SET_SERVO`` (183: p1 servo number,
       p2 pulse µs) for the arm angle at that sample (servo ``arm_servo_number``, the built-in
       vehicle's mapping of :func:`arm_angle_to_pulse_us`) and then the gripper servo, or with
       ``"actuator"`` one ``MAV_CMD_DO_SET_ACTUATOR`` (187: p1 arm angle / (pi/2), p3 gripper ±1).
       Which one a vehicle takes: the built-in vehicle and ArduPilot take DO_SET_SERVO; PX4 v1.14
       refuses DO_SET_SERVO in a mission (its ``mavlink_mission.cpp`` accepts DO_GRIPPER, DO_WINCH
       and DO_SET_ACTUATOR among the frame-2 commands) and wants DO_GRIPPER or DO_SET_ACTUATOR;
    3. ``MAV_CMD_NAV_LAND`` (21) at the last sample, or ``MAV_CMD_NAV_RETURN_TO_LAUNCH`` (20).

    Waypoints come from :func:`flatuav.firmware_bridge.decimate.rdp_indices`; the bound actually achieved
    (largest distance of any dense sample to the flown polyline, measured after rounding the waypoints
    to 1e-7 deg and float32 altitude) is reported in :class:`MissionBuild`.
    """
    opts = options or MissionOptions()
    opts.validate()
    if home is None and plan.task.home is None:
        raise InputError(f"{source}: task.home missing (need lat_deg, lon_deg, alt_m of the NED origin)")
    home = home if home is not None else plan.task.home
    pos = plan.position_ned_m
    t = np.asarray(plan.samples["t"], dtype=float)
    yaw_deg = np.degrees(np.arctan2(np.sin(plan.samples["yaw"]), np.cos(plan.samples["yaw"])))
    events = gripper_events(plan)
    # Decimate, then measure with the waypoints as the vehicle will receive them (1e-7 deg,
    # float32 altitude); if rounding pushed the measured bound past the tolerance, tighten RDP's
    # tolerance by the excess and decimate again (up to 5 times; near the 1 cm floor of the degE7
    # grid it can stay a fraction of a millimetre above). The measured figure is reported.
    rdp_tol = opts.tolerance_m
    for _ in range(5):
        kept = rdp_indices(pos, rdp_tol, keep=[i for i, _ in events])
        x_e7, y_e7, rel_alt, rel_alt32, takeoff_alt, written = _quantised_vertices(pos[kept], home, opts)
        deviation = max_deviation_m(pos, kept, written)
        if deviation <= opts.tolerance_m:
            break
        rdp_tol = max(rdp_tol - (deviation - opts.tolerance_m) - 1e-4, 1e-4)
    # A takeoff raised to min_takeoff_alt_m above a plan that starts lower is not on the plan's
    # path at all: that part of the flight is reported in the bound, not decimated away.
    takeoff_ned = written[0].copy()
    takeoff_ned[2] = -takeoff_alt
    with_takeoff = written.copy()
    with_takeoff[0] = takeoff_ned
    deviation = max(deviation, max_deviation_m(pos, kept, with_takeoff))
    obstacles = [o.to_dict() for o in plan.task.obstacles]

    step_len = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    cum_len = np.concatenate([[0.0], np.cumsum(step_len)])
    leg_len = np.diff(cum_len[kept])
    leg_dt = np.diff(t[kept])
    leg_speed = np.maximum(leg_len / leg_dt, opts.min_speed_m_s)
    total_speed = max(float(cum_len[-1] / (t[-1] - t[0])), opts.min_speed_m_s)

    items: list[MissionItem] = []

    def add(frame: int, command: int, p: tuple[float, float, float, float], x: int = 0, y: int = 0, z: float = 0.0) -> None:
        items.append(MissionItem(len(items), frame, command, 0, 1, *map(float, p), int(x), int(y), float(z)))

    add(MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_CMD_NAV_TAKEOFF, (0.0, 0.0, 0.0, round(float(yaw_deg[kept[0]]), 3)),
        x_e7[0], y_e7[0], takeoff_alt)  # fmt: skip
    items[0].current = 1
    event_at = dict(events)
    if 0 in event_at:  # a change at the very first sample acts right after takeoff
        _add_gripper(add, opts, event_at[0], float(plan.samples["arm_angle"][0]))
    speed_now = math.nan
    for k in range(1, len(kept)):
        idx = int(kept[k])
        speed = round(float(leg_speed[k - 1]), 2)
        if not math.isfinite(speed_now) or abs(speed - speed_now) > opts.speed_step_m_s:
            add(MAV_FRAME_MISSION, MAV_CMD_DO_CHANGE_SPEED, (1.0, speed, -1.0, 0.0))
            speed_now = speed
        hold = opts.grip_hold_s if idx in event_at else 0.0
        add(MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_CMD_NAV_WAYPOINT,
            (hold, opts.acceptance_radius_m, 0.0, round(float(yaw_deg[idx]), 3)),
            x_e7[k], y_e7[k], rel_alt32[k])  # fmt: skip
        if idx in event_at:
            _add_gripper(add, opts, event_at[idx], float(plan.samples["arm_angle"][idx]))
    if opts.end == "land":
        add(MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_CMD_NAV_LAND, (0.0, 0.0, 0.0, math.nan), x_e7[-1], y_e7[-1], 0.0)
    else:
        add(MAV_FRAME_MISSION, MAV_CMD_NAV_RETURN_TO_LAUNCH, (0.0, 0.0, 0.0, 0.0))
    for seq, item in enumerate(items):
        item.seq = seq

    return MissionBuild(
        items=items,
        home=home,
        options=opts,
        waypoint_indices=kept,
        max_deviation_m=deviation,
        projection_difference_m=0.0 if opts.projection == "px4" else projection_difference_m(pos[kept], home),
        leg_speeds_m_s=leg_speed,
        cruise_speed_m_s=total_speed,
        gripper_events=events,
        plan_obstacle_distance_m=obstacle_distance_m(pos, obstacles),
        legs_obstacle_distance_m=obstacle_distance_m(polyline_points(with_takeoff), obstacles),
    )


def _quantised_vertices(
    vertices_ned_m: np.ndarray, home: Home, opts: MissionOptions
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, np.ndarray]:
    """Waypoints as written: degE7 lat/lon, relative altitude (float64 and float32), takeoff
    altitude, and the written positions converted back to local NED (vertex 0 at the first
    sample's own height, not the takeoff altitude)."""
    lat, lon, alt = ned_to_geodetic(vertices_ned_m, home, opts.projection)
    x_e7 = np.round(np.asarray(lat) * 1e7).astype(np.int64)
    y_e7 = np.round(np.asarray(lon) * 1e7).astype(np.int64)
    rel_alt = np.asarray(alt, dtype=float) - home.alt_m
    rel_alt32 = rel_alt.astype(np.float32).astype(float)
    takeoff_alt = float(np.float32(max(rel_alt[0], opts.min_takeoff_alt_m)))
    written = geodetic_to_ned(x_e7 / 1e7, y_e7 / 1e7, rel_alt32 + home.alt_m, home, opts.projection)
    return x_e7, y_e7, rel_alt, rel_alt32, takeoff_alt, written


def arm_angle_to_pulse_us(angle_rad: float) -> float:
    """Arm angle -> DO_SET_SERVO pulse, the built-in vehicle's mapping (hil/vehicle/navigator.py):
    1500 µs + angle / (pi/2) * 500 µs, i.e. 1000..2000 µs = -90..+90 deg, clipped to [1000, 2000]."""
    return float(np.clip(1500.0 + angle_rad / (math.pi / 2) * 500.0, 1000.0, 2000.0))


def _add_gripper(add: Any, opts: MissionOptions, state: int, arm_angle_rad: float) -> None:
    if opts.gripper_action == "gripper":
        add(MAV_FRAME_MISSION, MAV_CMD_DO_GRIPPER, (float(opts.gripper_instance), float(state), 0.0, 0.0))
    elif opts.gripper_action == "servo":
        if opts.arm_servo_number > 0:
            pulse_arm = round(arm_angle_to_pulse_us(arm_angle_rad), 1)
            add(MAV_FRAME_MISSION, MAV_CMD_DO_SET_SERVO, (float(opts.arm_servo_number), pulse_arm, 0.0, 0.0))
        pulse = opts.servo_closed_us if state else opts.servo_open_us
        add(MAV_FRAME_MISSION, MAV_CMD_DO_SET_SERVO, (float(opts.servo_number), float(pulse), 0.0, 0.0))
    elif opts.gripper_action == "actuator":
        # p1 actuator 1 = arm angle / (pi/2) in [-1, 1], p2 NaN (unchanged), p3 actuator 3 =
        # gripper +1 closed / -1 open, p4 NaN; p7 (z) = 0: actuators 1-6 (MAVLink DO_SET_ACTUATOR).
        arm = round(float(np.clip(arm_angle_rad / (math.pi / 2), -1.0, 1.0)), 4)
        add(MAV_FRAME_MISSION, MAV_CMD_DO_SET_ACTUATOR, (arm, math.nan, 1.0 if state else -1.0, math.nan))


def check_mission_items(items: list[MissionItem]) -> None:
    """MAVSDK's mission_raw rules: contiguous seq from 0, exactly one item with current = 1.

    Raises
    ------
    flatuav.errors.InputError
        A rule is broken (names the item).
    """
    for i, item in enumerate(items):
        if item.seq != i:
            raise InputError(f"mission item {i}: seq is {item.seq}, must be {i} (contiguous from 0)")
    current = [it.seq for it in items if it.current == 1]
    if len(current) != 1:
        raise InputError(f"mission must have exactly one item with current = 1, has {len(current)}")


def items_match(
    ours: list[MissionItem], theirs: list[MissionItem], alt_tol_m: float = 1e-3, param_tol: float = 1e-5
) -> list[str]:
    """Compare two item lists field by field; returns one line per difference (empty = equal).

    Frames 5/6 (INT) equal 0/3; lat/lon must match exactly in degE7; altitude within
    ``alt_tol_m``; params within ``param_tol`` relative (NaN equals NaN); ``current`` is not
    compared (vehicles report the item they are on).
    """
    diffs: list[str] = []
    if len(ours) != len(theirs):
        diffs.append(f"item count {len(ours)} written, {len(theirs)} read back")
    for a, b in zip(ours, theirs, strict=False):
        where = f"item {a.seq}"
        if a.seq != b.seq:
            diffs.append(f"{where}: seq {a.seq} != {b.seq}")
        if a.command != b.command:
            diffs.append(f"{where}: command {a.command} != {b.command}")
        if EQUIVALENT_FRAMES.get(a.frame, a.frame) != EQUIVALENT_FRAMES.get(b.frame, b.frame):
            diffs.append(f"{where}: frame {a.frame} != {b.frame}")
        if int(a.autocontinue) != int(b.autocontinue):
            diffs.append(f"{where}: autocontinue {a.autocontinue} != {b.autocontinue}")
        for k, (pa, pb) in enumerate(zip(a.params, b.params, strict=True), start=1):
            if not (math.isnan(pa) and math.isnan(pb)) and not math.isclose(pa, pb, rel_tol=param_tol, abs_tol=param_tol):
                diffs.append(f"{where}: param{k} {pa} != {pb}")
        if a.has_position and (a.x != b.x or a.y != b.y):
            diffs.append(f"{where}: lat/lon {a.x},{a.y} != {b.x},{b.y} (degE7)")
        if a.has_position and not abs(a.z - b.z) <= alt_tol_m:
            diffs.append(f"{where}: altitude {a.z} != {b.z}")
    return diffs
