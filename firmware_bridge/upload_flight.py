"""Flying an uploaded plan: mission (``start_mission`` to landed) or offboard stream.

Frames: offboard setpoints are local NED about the vehicle's home (the stream is shifted from the
plan's home); see :mod:`flatuav.firmware_bridge.upload` for the sequence.
"""

from __future__ import annotations

import math
import time

import numpy as np
from flatuav.planning.plan_io import Plan

from flatuav.geodesy import Home, geodetic_to_ned, home_from_task

from .mission import MissionBuild, gripper_events
from .offboard import OffboardStream, run_stream
from .upload_link import (
    ProgressFn,
    UploadFailed,
    UploadReport,
    VehicleLink,
    report_progress,
)

HOLD_REACHED_M = 0.3


def plan_home(plan: Plan) -> Home:
    """The plan's ``task.home``."""
    return home_from_task(plan.task, "plan")


def _action_failed(what: str, exc, started: bool = True) -> UploadFailed:
    """An Action/Offboard error as UploadFailed: a timeout means the vehicle stopped answering."""
    name = getattr(exc.result, "name", str(exc.result))
    tail = "" if started else "; nothing started"
    if name in ("TIMEOUT", "NO_SYSTEM", "CONNECTION_ERROR"):
        return UploadFailed(f"link to the vehicle lost: no answer to {what} ({name}){tail}")
    return UploadFailed(f"vehicle refused to {what} ({name}){tail}")


def _arm(vehicle: VehicleLink) -> None:
    from mavsdk.plugins.action.action import ActionError

    try:
        vehicle.action.arm()
    except ActionError as exc:
        raise _action_failed("arm", exc, started=False) from None


def _wait_landed(vehicle: VehicleLink, deadline: float, progress: ProgressFn | None) -> bool:
    while time.monotonic() < deadline:
        vehicle.require_link("landing")
        if not vehicle.telemetry.in_air() and not vehicle.telemetry.armed():
            report_progress(progress, "land", 1, 1)
            return True
        time.sleep(0.05)
    return False


def fly_mission(vehicle: VehicleLink, plan: Plan, build: MissionBuild, report: UploadReport,
                 progress: ProgressFn | None, timeout_s: float, time_scale: float) -> None:  # fmt: skip
    from mavsdk.plugins.mission_raw.mission_raw import MissionRawError

    _arm(vehicle)
    start = time.monotonic()
    try:
        vehicle.mission.start_mission()
    except MissionRawError as exc:
        raise _action_failed("start the mission", exc, started=False) from None
    report.flown = True
    deadline = start + (plan.duration_s * 3.0 + 30.0) / time_scale + timeout_s
    total = len(build.items)
    while True:
        vehicle.require_link("flying the mission")
        prog = vehicle.mission.mission_progress()
        report_progress(progress, "mission", min(max(prog.current, 0), total), total)
        if vehicle.mission.is_mission_finished() and not vehicle.telemetry.in_air():
            break
        if time.monotonic() > deadline:
            raise UploadFailed(f"mission not finished within {deadline - start:.0f} s (at item {prog.current} of {total})")
        time.sleep(0.05)
    report.landed = _wait_landed(vehicle, deadline, progress)
    report.flight_s = time.monotonic() - start


def fly_offboard(vehicle: VehicleLink, plan: Plan, stream: OffboardStream, report: UploadReport,
                  progress: ProgressFn | None, timeout_s: float, time_scale: float) -> None:  # fmt: skip
    from mavsdk.plugins.action.action import ActionError
    from mavsdk.plugins.offboard.offboard import (
        AccelerationNed,
        OffboardError,
        PositionNedYaw,
        VelocityNedYaw,
    )

    origin = plan_home(plan)
    offset = geodetic_to_ned(origin.lat_deg, origin.lon_deg, origin.alt_m, vehicle.home(), "px4")
    stream = stream.shifted(offset)
    first_alt = float(-stream.position_ned_m[0, 2])
    try:
        vehicle.action.set_takeoff_altitude(max(first_alt, 1.0))
    except ActionError as exc:
        raise _action_failed("set the takeoff altitude", exc, started=False) from None
    _arm(vehicle)
    start = time.monotonic()
    report.flown = True
    try:
        vehicle.action.takeoff()
    except ActionError as exc:
        raise _action_failed("take off", exc) from None
    climb_deadline = start + (30.0 + 3.0 * first_alt) / time_scale + timeout_s
    while True:
        vehicle.require_link("taking off")
        pv = vehicle.telemetry.position_velocity_ned()
        down = float(pv.position.down_m)
        report_progress(progress, "takeoff", max(-down, 0.0), first_alt)
        if abs(down - stream.position_ned_m[0, 2]) < 0.3 and vehicle.telemetry.in_air():
            report_progress(progress, "takeoff", first_alt, first_alt)
            break
        if time.monotonic() > climb_deadline:
            raise UploadFailed(f"takeoff to {first_alt:.1f} m not reached within {climb_deadline - start:.0f} s")
        time.sleep(0.05)

    from mavsdk.plugins.gripper.gripper import Gripper

    gripper = Gripper(vehicle.system)
    t0 = float(plan.samples["t"][0])
    actions = {int(np.searchsorted(stream.t_s, float(plan.samples["t"][idx]) - t0 - 1e-9)): state
               for idx, state in gripper_events(plan)}  # fmt: skip

    def gripper_done(what: str):
        return lambda result, _ud: report.notes.append(f"gripper {what} (MAV_CMD_DO_GRIPPER): {result.name}")

    def send(i: int) -> None:
        if i in actions:  # asynchronous: the stream must not wait for the COMMAND_ACK
            if actions.pop(i):
                gripper.grab_async(1, gripper_done(f"grab at t = {stream.t_s[i]:.2f} s"))
            else:
                gripper.release_async(1, gripper_done(f"release at t = {stream.t_s[i]:.2f} s"))
        n, e, d = (float(v) for v in stream.position_ned_m[i])
        yaw_deg = math.degrees(float(stream.yaw_rad[i]))
        vn, ve, vd = (float(v) for v in stream.velocity_ned_m_s[i])
        an, ae, ad = (float(v) for v in stream.acceleration_ned_m_s2[i])
        vehicle.offboard.set_position_velocity_acceleration_ned(
            PositionNedYaw(n, e, d, yaw_deg), VelocityNedYaw(vn, ve, vd, yaw_deg), AccelerationNed(an, ae, ad)
        )

    prime_until = time.monotonic() + 0.5 / time_scale
    while time.monotonic() < prime_until:  # PX4 wants setpoints before OFFBOARD is accepted
        send(0)
        time.sleep(0.02 / time_scale)
    try:
        vehicle.offboard.start()
    except OffboardError as exc:
        raise _action_failed("switch to offboard", exc) from None
    lost = {"link": False}

    def should_stop() -> bool:
        lost["link"] = vehicle.link_lost()
        return lost["link"]

    report.jitter = run_stream(stream, send, time_scale,
                               progress=lambda k, n: report_progress(progress, "offboard", k, n),
                               should_stop=should_stop)  # fmt: skip
    report.setpoints = report.jitter.count
    if lost["link"]:
        raise UploadFailed(f"link to the vehicle lost during the offboard stream after {report.setpoints} of {len(stream)} setpoints")
    # Hold the last setpoint until the vehicle is there (within HOLD_REACHED_M) or 3 s simulated.
    last = stream.position_ned_m[-1]
    hold_until = time.monotonic() + 3.0 / time_scale
    settled = False
    while time.monotonic() < hold_until and not settled:
        send(len(stream) - 1)
        pv = vehicle.telemetry.position_velocity_ned().position
        settled = math.dist((pv.north_m, pv.east_m, pv.down_m), last) < HOLD_REACHED_M
        time.sleep(0.02 / time_scale)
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
    report.landed = _wait_landed(vehicle, time.monotonic() + (30.0 + 3.0 * first_alt) / time_scale + timeout_s, progress)
    report.flight_s = time.monotonic() - start
    final = np.asarray(stream.position_ned_m[-1])
    report.notes.append(f"offboard origin shift plan home -> vehicle home: {np.round(offset, 3).tolist()} m NED; last setpoint {np.round(final, 2).tolist()}")
