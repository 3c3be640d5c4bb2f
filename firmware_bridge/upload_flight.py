"""Flying an uploaded plan: mission (``start_mission`` to landed) or offboard stream.
Frames: offboard setpoints are local NED about the vehicle's home (shifted from the plan's home).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from flatuav.errors import InputError
from flatuav.geodesy import Home, geodetic_to_ned, ned_to_geodetic
from flatuav.planning.plan_io import Plan

from .mission import MAV_CMD_NAV_WAYPOINT, MissionBuild, gripper_events
from .offboard import OFFBOARD_RATE_HZ, OffboardStream, run_stream
from .upload_link import (
    ProgressFn,
    UploadFailed,
    UploadReport,
    VehicleLink,
    report_progress,
)

HOLD_REACHED_M = 0.3
POINT_REACHED_M = 0.5  # the plan's first point: settled within this (m) ...
SETTLED_M_S = 0.5  # ... and slower than this (m/s): SIH holds only to ~0.3 m, 0.3 m/s ...
SETTLE_S = 1.0  # ... for this long (s simulated) before the plan's clock starts
MISSION_PROGRESS_M = 1.0  # a mission flight is progressing while it moves this much (m) or changes item
DISARMED_FOR_S = 1.0  # a vehicle disarmed this long while it should fly has ended the flight

# Every wait below is on the vehicle's clock (vehicle.clock, flight_clock.py): its timeouts and
# polling periods (clock.poll_s) are seconds of the vehicle's time, which a simulator may run faster or slower
# than this computer's clock, and which a lockstep built-in vehicle only advances while we wait.


def plan_home(plan: Plan) -> Home:
    """The plan's ``task.home``.

    Raises
    ------
    flatuav.errors.InputError
        The plan has no ``task.home``.
    """
    if plan.task.home is None:
        raise InputError("plan: task.home missing (need lat_deg, lon_deg, alt_m of the NED origin)")
    return plan.task.home


def _action_failed(what: str, exc, started: bool = True) -> UploadFailed:
    """An Action/Offboard error as UploadFailed: a timeout means the vehicle stopped answering."""
    name = getattr(exc.result, "name", str(exc.result))
    tail = "" if started else "; nothing started"
    if name in ("TIMEOUT", "NO_SYSTEM", "CONNECTION_ERROR"):
        return UploadFailed(f"link to the vehicle lost: no answer to {what} ({name}){tail}")
    return UploadFailed(f"vehicle refused to {what} ({name}){tail}")


def _arm(vehicle: VehicleLink, timeout_s: float) -> None:
    """Arm once the vehicle's own pre-arm checks pass (:meth:`VehicleLink.wait_armable`)."""
    from mavsdk.plugins.action.action import ActionError

    vehicle.wait_armable(timeout_s)
    try:
        vehicle.action.arm()
    except ActionError as exc:
        raise _action_failed("arm", exc, started=False) from None


def _where(vehicle: VehicleLink) -> str:
    """What PX4 reports now: height above home, flight mode, landed state (for timeout errors)."""
    pos = vehicle.telemetry.position()
    mode = getattr(vehicle.telemetry.flight_mode(), "name", "?")
    landed = getattr(vehicle.telemetry.landed_state(), "name", "?")
    armed = "armed" if vehicle.telemetry.armed() else "disarmed"
    return f"at {float(pos.relative_altitude_m):.1f} m above home, flight mode {mode}, landed state {landed}, {armed}"


@dataclass
class _StillArmed:
    """A flight wait that ends at once when the vehicle, once seen armed, is disarmed for
    ``DISARMED_FOR_S``, not at its timeout: PX4 disarms on its own after a failsafe landing
    ("Disarmed by landing"), 10 s after arming without a takeoff (COM_DISARM_PRFLT), or on a kill
    switch; nothing then flies on. MAVSDK's ``armed`` follows HEARTBEAT (1 Hz of the vehicle's
    clock, slower on a loaded SITL), so just after the ARM it can still say disarmed: only a
    change from armed counts. Times are the vehicle's (s)."""

    doing: str
    seen_armed: bool = False
    disarmed_since: float | None = None

    def check(self, vehicle: VehicleLink, detail: str = "") -> None:
        if vehicle.telemetry.armed():
            self.seen_armed, self.disarmed_since = True, None
            return
        if not self.seen_armed:
            return
        now = vehicle.clock.now_s()
        self.disarmed_since = self.disarmed_since if self.disarmed_since is not None else now
        if now - self.disarmed_since >= DISARMED_FOR_S:
            raise UploadFailed(f"the vehicle was disarmed while {self.doing}{detail}: {_where(vehicle)}")


def _local_ned(vehicle: VehicleLink) -> np.ndarray:
    """The vehicle's local position (LOCAL_POSITION_NED: m, NED about PX4's EKF origin)."""
    p = vehicle.telemetry.position_velocity_ned().position
    return np.array([p.north_m, p.east_m, p.down_m], dtype=float)


def _wait_landed(vehicle: VehicleLink, timeout_s: float, progress: ProgressFn | None) -> float:
    """Wait for PX4's land detector (EXTENDED_SYS_STATE landed state ON_GROUND, i.e.
    src/modules/land_detector's ``landed``) and the disarm that follows it (COM_DISARM_LAND);
    returns the seconds it took (vehicle's clock). UploadFailed naming where the vehicle is on
    timeout."""
    from mavsdk.plugins.telemetry.telemetry import LandedState

    clock = vehicle.clock
    start = clock.now_s()
    while clock.now_s() - start < timeout_s:
        vehicle.require_link("landing")
        if vehicle.telemetry.landed_state() == LandedState.ON_GROUND and not vehicle.telemetry.armed():
            report_progress(progress, "land", 1, 1)
            return clock.now_s() - start
        clock.sleep(clock.poll_s)
    raise UploadFailed(f"landing not detected by the vehicle within {timeout_s:.0f} s: {_where(vehicle)}")


def _wait_takeoff(vehicle: VehicleLink, target_m: float, timeout_s: float, progress: ProgressFn | None) -> float:
    """Wait until PX4 itself ends the takeoff; returns the height above home reached (m).

    PX4 v1.14 ends a multicopter takeoff once the altitude is within its altitude acceptance of
    the target, ``alt > target - NAV_MC_ALT_RAD`` (halved for targets below it;
    src/modules/navigator/mission_block.cpp ``is_mission_item_reached``), then holds where it is
    (src/modules/navigator/takeoff.cpp ``on_active``: a loiter setpoint from the current one,
    ``mode_completed`` -> commander switches to Hold). So the vehicle may stay up to
    NAV_MC_ALT_RAD (0.8 m by default) below the target: the takeoff is done when PX4 has left
    TAKEOFF for HOLD in the air (its land detector says IN_AIR), not when the height is exact.
    """
    from mavsdk.plugins.telemetry.telemetry import FlightMode, LandedState

    acc = vehicle.float_params().get("NAV_MC_ALT_RAD", 0.8)
    if 0 < target_m < acc:
        acc = target_m / 2.0
    clock = vehicle.clock
    start = clock.now_s()
    seen_takeoff = False
    height = math.nan
    armed = _StillArmed(f"taking off to {target_m:.1f} m")
    while True:
        vehicle.require_link("taking off")
        armed.check(vehicle)
        height = float(vehicle.telemetry.position().relative_altitude_m)
        mode = vehicle.telemetry.flight_mode()
        seen_takeoff = seen_takeoff or mode == FlightMode.TAKEOFF
        report_progress(progress, "takeoff", min(max(height, 0.0), target_m), target_m)
        in_air = vehicle.telemetry.landed_state() == LandedState.IN_AIR
        # PX4 left TAKEOFF for Hold in the air: its takeoff is over, at whatever height it chose
        # (navigator takes MIS_TAKEOFF_ALT as it last read it: on a starved machine that can be
        # the old value; the approach to the first point climbs the rest). A vehicle seen only
        # in Hold (a takeoff too quick to see) must be within the acceptance.
        if in_air and mode == FlightMode.HOLD and (seen_takeoff or height > target_m - acc - 0.2):
            report_progress(progress, "takeoff", target_m, target_m)
            return height
        if clock.now_s() - start > timeout_s:
            raise UploadFailed(f"takeoff to {target_m:.1f} m not completed by the vehicle within {timeout_s:.0f} s: "
                               f"reached {height:.1f} m of {target_m:.1f} m (PX4 accepts within NAV_MC_ALT_RAD "
                               f"= {acc:.2f} m); {_where(vehicle)}")  # fmt: skip
        clock.sleep(clock.poll_s)


def _wait_at(vehicle: VehicleLink, target_ned_m: np.ndarray, timeout_s: float, settle_s: float,
             progress: ProgressFn | None, stage: str) -> float:  # fmt: skip
    """Wait until the vehicle's local position is within ``POINT_REACHED_M`` of ``target_ned_m``
    (local NED, m) and slower than ``SETTLED_M_S`` for ``settle_s`` on end; returns the seconds it
    took (vehicle's clock). UploadFailed naming the distance reached on timeout."""
    clock = vehicle.clock
    start = clock.now_s()
    inside_since: float | None = None
    best = math.inf
    dist = math.inf
    armed = _StillArmed(f"flying to {stage}")
    while True:
        vehicle.require_link(f"waiting at {stage}")
        armed.check(vehicle)
        pv = vehicle.telemetry.position_velocity_ned()
        pos = _local_ned(vehicle)
        vel = np.array([pv.velocity.north_m_s, pv.velocity.east_m_s, pv.velocity.down_m_s], dtype=float)
        dist = float(np.linalg.norm(pos - target_ned_m))
        best = min(best, dist)
        report_progress(progress, stage, 1.0 if dist < POINT_REACHED_M else 0.0, 1.0)
        now = clock.now_s()
        if dist < POINT_REACHED_M and float(np.linalg.norm(vel)) < SETTLED_M_S:
            inside_since = inside_since if inside_since is not None else now
            if now - inside_since >= settle_s:
                return now - start
        else:
            inside_since = None
        if now - start > timeout_s:
            raise UploadFailed(f"{stage} not reached within {timeout_s:.0f} s: {dist:.2f} m away "
                               f"(closest {best:.2f} m; need < {POINT_REACHED_M} m and < {SETTLED_M_S} m/s "
                               f"for {settle_s:.1f} s); {_where(vehicle)}")  # fmt: skip
        clock.sleep(clock.poll_s)


def fly_mission(vehicle: VehicleLink, plan: Plan, build: MissionBuild, report: UploadReport,
                 progress: ProgressFn | None, timeout_s: float, time_scale: float) -> None:  # fmt: skip
    """Arm, start the mission and wait until PX4 has finished it and landed.

    There is no deadline on the whole flight: PX4 flies a mission far slower than the plan's
    timing (7.5x the plan on SIH). The flight fails when it *stalls*: no new mission item and less
    than ``MISSION_PROGRESS_M`` of movement for ``timeout_s`` plus the mission's longest hold and 30
    s, all on the vehicle's clock (``time_scale`` is not used: the waits follow the vehicle).
    """
    from mavsdk.plugins.mission_raw.mission_raw import MissionRawError

    clock = vehicle.clock
    _arm(vehicle, timeout_s)
    start = time.monotonic()
    start_s = clock.now_s()
    try:
        vehicle.mission.start_mission()
    except MissionRawError as exc:
        raise _action_failed("start the mission", exc, started=False) from None
    report.flown = True
    longest_hold_s = max((i.param1 for i in build.items if i.command == MAV_CMD_NAV_WAYPOINT), default=0.0)
    stall_s = 30.0 + longest_hold_s + timeout_s
    total = len(build.items)
    mark_item, mark_ned, mark_t = -1, np.full(3, np.nan), start_s
    armed = _StillArmed("flying the mission")
    while True:
        vehicle.require_link("flying the mission")
        prog = vehicle.mission.mission_progress()
        report_progress(progress, "mission", min(max(prog.current, 0), total), total)
        if vehicle.mission.is_mission_finished() and not vehicle.telemetry.in_air():
            break
        armed.check(vehicle, f" (at item {prog.current} of {total}, after {clock.now_s() - start_s:.0f} s)")
        ned = _local_ned(vehicle)
        now = clock.now_s()
        if prog.current != mark_item or bool(np.linalg.norm(ned - mark_ned) >= MISSION_PROGRESS_M):
            mark_item, mark_ned, mark_t = prog.current, ned, now
        elif now - mark_t > stall_s:
            raise UploadFailed(f"mission stalled: no new item and under {MISSION_PROGRESS_M:g} m of movement for "
                               f"{stall_s:.0f} s, at item {prog.current} of {total} after {now - start_s:.0f} s; "
                               f"{_where(vehicle)}")  # fmt: skip
        clock.sleep(clock.poll_s)
    _wait_landed(vehicle, 30.0 + timeout_s, progress)
    report.landed = True
    report.flight_s = time.monotonic() - start
    report.flight_vehicle_s = clock.now_s() - start_s


def fly_offboard(vehicle: VehicleLink, plan: Plan, stream: OffboardStream, report: UploadReport,
                  progress: ProgressFn | None, timeout_s: float, time_scale: float,
                  plan_origin: Home | None = None, hover_s: float = 0.0) -> None:  # fmt: skip
    """Take off, go to the plan's first point and hover there, stream the plan in OFFBOARD, land.

    ``plan_origin`` is the WGS-84 point of the plan's NED origin (``task.home``, or the vehicle's
    home with ``--anchor vehicle``). The stream is shifted into the vehicle's local frame, whose
    origin is PX4's EKF origin (:meth:`VehicleLink.local_origin`), so every setpoint is where the
    plan puts it. Waits use what PX4 reports: its takeoff acceptance (:func:`_wait_takeoff`), its
    position and velocity at the first point, its land detector. The first point is reached in
    Hold with MAV_CMD_DO_REPOSITION (``Action.goto_location``; navigator's loiter reposition), so
    that OFFBOARD entry is the plan's t = 0 as ``flatuav report`` (its manoeuvre start) and the
    built-in vehicle's arm clock take it. The vehicle must stay settled there for ``hover_s`` (s of
    its clock, at least ``SETTLE_S``) before the stream starts.

    Notes
    -----
    Frames: offboard setpoints are local NED about the vehicle's home (the stream is shifted from the
    plan's home); see :mod:`flatuav.firmware_bridge.upload` for the sequence. Every wait and the
    stream are on the vehicle's clock (``vehicle.clock``); ``time_scale`` is not used.
    """
    from mavsdk.plugins.action.action import ActionError
    from mavsdk.plugins.offboard.offboard import (
        AccelerationNed,
        OffboardError,
        PositionNedYaw,
        VelocityNedYaw,
    )

    origin, origin_src = vehicle.local_origin()
    vehicle_home = vehicle.home()
    anchor_at = plan_origin if plan_origin is not None else plan_home(plan)
    offset = geodetic_to_ned(anchor_at.lat_deg, anchor_at.lon_deg, anchor_at.alt_m, origin, "px4")
    home_local = geodetic_to_ned(vehicle_home.lat_deg, vehicle_home.lon_deg, vehicle_home.alt_m, origin, "px4")
    stream = stream.shifted(offset)
    first = np.asarray(stream.position_ned_m[0], dtype=float)
    first_alt = float(home_local[2] - first[2])  # height above home (PX4's takeoff altitude)
    report.notes.append(f"offboard frame: local NED about the vehicle's {origin_src} "
                        f"{origin.lat_deg:.7f}, {origin.lon_deg:.7f}, {origin.alt_m:.2f} m; home is at "
                        f"{np.round(home_local, 2).tolist()} m in it; plan origin at {np.round(offset, 3).tolist()} m")  # fmt: skip
    takeoff_alt = max(first_alt, 1.0)
    try:
        vehicle.action.set_takeoff_altitude(takeoff_alt)
    except ActionError as exc:
        raise _action_failed("set the takeoff altitude", exc, started=False) from None
    try:  # what the vehicle will use: MIS_TAKEOFF_ALT read back (PX4 may clamp it)
        takeoff_alt = float(vehicle.action.get_takeoff_altitude())
    except ActionError:
        pass
    clock = vehicle.clock
    _arm(vehicle, timeout_s)
    start = time.monotonic()
    start_s = clock.now_s()
    report.flown = True
    try:
        vehicle.action.takeoff()
    except ActionError as exc:
        raise _action_failed("take off", exc) from None
    reached = _wait_takeoff(vehicle, takeoff_alt, 30.0 + 3.0 * takeoff_alt + timeout_s, progress)
    report.notes.append(f"takeoff: the vehicle ended it at {reached:.2f} m above home (target {takeoff_alt:.2f} m)")
    if reached < takeoff_alt - 1.0:
        report.notes.append("warning: the vehicle took off lower than asked (its navigator had not yet read the "
                            "new MIS_TAKEOFF_ALT); the approach to the first point climbs the rest")  # fmt: skip
    lat, lon, alt = ned_to_geodetic(first[None, :], origin, "px4")
    yaw0 = math.degrees(float(stream.yaw_rad[0]))
    try:
        vehicle.action.goto_location(float(lat[0]), float(lon[0]), float(alt[0]), yaw0)
    except ActionError as exc:
        raise _action_failed("go to the plan's first point", exc) from None
    pv = vehicle.telemetry.position_velocity_ned().position
    gap = math.dist((pv.north_m, pv.east_m, pv.down_m), first)
    settle_s = max(SETTLE_S, hover_s)
    report.first_point_s = _wait_at(vehicle, first, 20.0 + 2.0 * gap + settle_s + timeout_s, settle_s, progress,
                                    "first point")
    report.notes.append(f"first point {np.round(first, 2).tolist()} m (local NED) reached {gap:.2f} m away from the "
                        f"takeoff end, settled in {report.first_point_s:.1f} s")  # fmt: skip

    from mavsdk.plugins.gripper.gripper import Gripper

    gripper = Gripper(vehicle.system)
    t0 = float(plan.samples["t"][0])
    actions = {int(np.searchsorted(stream.t_s, float(plan.samples["t"][idx]) - t0 - 1e-9)): state
               for idx, state in gripper_events(plan)}  # fmt: skip

    def gripper_done(what: str):
        return lambda result, _ud: report.notes.append(f"gripper {what} (MAV_CMD_DO_GRIPPER): {result.name}")

    def send(i: int) -> None:
        if i in actions:
            grab = actions.pop(i)
            what = f"{'grab' if grab else 'release'} at t = {stream.t_s[i]:.2f} s"
            start_async = gripper.grab_async if grab else gripper.release_async
            if clock.kind == "lockstep":  # the vehicle's clock waits: wait for the ACK, so the
                # command is handled at this step (MAVSDK sends commands from its own thread)
                result = vehicle.command(start_async, 1)
                report.notes.append(f"gripper {what} (MAV_CMD_DO_GRIPPER): {getattr(result, 'name', 'no answer')}")
            else:  # asynchronous: the stream must not wait for the COMMAND_ACK
                start_async(1, gripper_done(what))
        n, e, d = (float(v) for v in stream.position_ned_m[i])
        yaw_deg = math.degrees(float(stream.yaw_rad[i]))
        vn, ve, vd = (float(v) for v in stream.velocity_ned_m_s[i])
        an, ae, ad = (float(v) for v in stream.acceleration_ned_m_s2[i])
        vehicle.offboard.set_position_velocity_acceleration_ned(
            PositionNedYaw(n, e, d, yaw_deg), VelocityNedYaw(vn, ve, vd, yaw_deg), AccelerationNed(an, ae, ad)
        )

    report.notes.append({
        "lockstep": "offboard stream on the vehicle's lockstep clock: it steps only once the setpoint for "
                    "each step has been sent, so the flight does not depend on how busy this computer is",
        "vehicle": "offboard stream paced on the vehicle's clock (ATTITUDE_QUATERNION time_boot_ms), "
                   "so a simulator slower than real time gets the plan on its own time",
    }.get(clock.kind, "warning: the vehicle's attitude timestamps did not advance: offboard stream "
                      "paced on this computer's clock"))  # fmt: skip
    # a held setpoint goes out at 50 Hz, as PX4 wants it; a lockstep vehicle gets it once per read
    # of the vehicle (clock.poll_s): it is the same setpoint at every step, and each read costs a
    # round trip the vehicle waits for
    hold_period_s = clock.poll_s if clock.kind == "lockstep" else 1.0 / OFFBOARD_RATE_HZ
    prime_until = clock.now_s() + 0.5
    while clock.now_s() < prime_until - 1e-9:  # PX4 wants setpoints before OFFBOARD is accepted
        send(0)
        clock.sleep(hold_period_s)
    try:
        vehicle.offboard.start()
    except OffboardError as exc:
        raise _action_failed("switch to offboard", exc) from None
    lost = {"link": False}

    def should_stop() -> bool:
        lost["link"] = vehicle.link_lost()
        return lost["link"]

    stream_wall_start = time.monotonic()
    report.jitter = run_stream(stream, send, time_scale,
                               progress=lambda k, n: report_progress(progress, "offboard", k, n),
                               should_stop=should_stop, clock=clock)  # fmt: skip
    report.setpoints = report.jitter.count
    stream_wall_s = time.monotonic() - stream_wall_start
    if clock.kind != "wall" and report.setpoints > 1 and stream_wall_s > 0:
        vehicle_s = float(stream.t_s[report.setpoints - 1] - stream.t_s[0])
        report.notes.append(f"offboard: the vehicle's clock ran at {vehicle_s / stream_wall_s:.2f}x this "
                            f"computer's during the stream ({vehicle_s:.1f} s in {stream_wall_s:.1f} s)")  # fmt: skip
    if lost["link"]:
        raise UploadFailed(f"link to the vehicle lost during the offboard stream after {report.setpoints} of {len(stream)} setpoints")
    # Hold the last setpoint until the vehicle is there (within HOLD_REACHED_M) or 3 s simulated.
    last = stream.position_ned_m[-1]
    hold_until = clock.now_s() + 3.0
    settled = False
    while clock.now_s() < hold_until and not settled:
        send(len(stream) - 1)
        clock.sleep(hold_period_s)
        pv = vehicle.telemetry.position_velocity_ned().position
        settled = math.dist((pv.north_m, pv.east_m, pv.down_m), last) < HOLD_REACHED_M
    if not settled:
        report.notes.append(f"offboard: the vehicle was not within {HOLD_REACHED_M} m of the last setpoint after 3 s")
    try:  # MAVSDK's Offboard.stop() switches to HOLD, so it must come before the landing
        vehicle.offboard.stop()
    except OffboardError as exc:
        report.notes.append(f"offboard stop: {exc.result.name}")
    try:
        vehicle.action.land()
    except ActionError as exc:
        raise _action_failed("land", exc) from None
    _wait_landed(vehicle, 30.0 + 3.0 * first_alt + timeout_s, progress)
    report.landed = True
    report.flight_s = time.monotonic() - start
    report.flight_vehicle_s = clock.now_s() - start_s
    final = np.asarray(stream.position_ned_m[-1])
    report.notes.append(f"last setpoint {np.round(final, 2).tolist()} m (local NED)")
