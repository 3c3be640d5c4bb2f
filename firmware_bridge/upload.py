"""Upload a plan to a vehicle with MAVSDK-Python 4.x and optionally fly it.
Frames: the plan's local NED about ``task.home``, shifted into the vehicle's local NED (EKF origin).
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable

import numpy as np

from flatuav import validate
from flatuav.errors import InputError, Interrupted
from flatuav.geodesy import Home, geodetic_to_ned
from flatuav.planning.plan_io import Plan
from flatuav.planning.vehicle import VehicleParams, load_vehicle

from .mission import MissionBuild, MissionOptions, build_mission
from .mission_fence import Fence, fence_violation
from .mission_limits import check_plan_limits
from .offboard import offboard_stream
from .upload_flight import fly_mission, fly_offboard, plan_home
from .upload_link import (
    PlanRefused,
    ProgressFn,
    UploadFailed,
    UploadReport,
    VehicleLink,
    clear_quietly,
    upload_mission,
)

MAX_HOME_DISTANCE_M = 900.0
ANCHORS = ("plan", "vehicle")

__all__ = ["fly_plan", "refuse_if_unsafe", "PlanRefused", "UploadFailed", "UploadReport"]


def refuse_if_unsafe(plan: Plan, vehicle: VehicleParams | None, fence: Fence | None, home: Home,
                     projection: str, autopilot_params: dict[str, float] | None = None) -> None:  # fmt: skip
    """Raise :class:`PlanRefused` listing every broken limit and the first fence breach."""
    problems = [str(v) for v in check_plan_limits(plan, vehicle, autopilot_params)]
    if fence is not None:
        why = fence_violation(plan.samples["t"], plan.position_ned_m, fence, home, projection)
        if why:
            problems.append(why)
    if problems:
        raise PlanRefused("plan refused, nothing sent: " + "; ".join(problems))


def fly_plan(
    plan: Plan,
    connect_url: str = "udpin://0.0.0.0:14540",
    mode: str = "mission",
    fly: bool = False,
    progress: ProgressFn | None = None,
    timeout_s: float = 60.0,
    fence: Fence | None = None,
    use_vehicle_fence: bool = True,
    vehicle_params: VehicleParams | None = None,
    options: MissionOptions | None = None,
    time_scale: float = 1.0,
    connect_timeout_s: float = 10.0,
    strict_autopilot_limits: bool = False,
    max_home_distance_m: float = MAX_HOME_DISTANCE_M,
    autopilot_params: dict[str, float] | None = None,
    anchor: str = "plan",
    say: Callable[[str], None] | None = None,
    hover_s: float = 0.0,
) -> UploadReport:
    """Check, upload and optionally fly a plan (the sequence is in Notes).

    Parameters
    ----------
    plan:
        The plan (local NED about ``task.home``).
    connect_url:
        MAVSDK connection URL (``udpin://0.0.0.0:14540`` listens where PX4 and ``flatuav sim``
        send their API link).
    mode:
        ``"mission"`` (mission_raw upload, read back, ``start_mission``) or ``"offboard"`` (50 Hz
        position/velocity/acceleration setpoints).
    fly:
        Arm, take off, fly and land; otherwise only check and upload.
    progress:
        ``progress(stage, completed, total)`` callback (the CLI drives a rich progress bar).
    timeout_s:
        Limit of the upload (wall clock: a link protocol) and of the vehicle's health wait, and
        slack of each flight wait beyond what the flight needs (s of the vehicle's clock).
    fence:
        Geofence to respect; ``None`` with ``use_vehicle_fence`` downloads the vehicle's.
    vehicle_params:
        Airframe limits (default :func:`flatuav.planning.vehicle.load_vehicle`).
    options:
        Mission building options.
    time_scale:
        The vehicle simulation's expected speed-up: only used when the vehicle's own clock
        cannot be read (no attitude timestamps), to pace the waits on this computer's clock.
    connect_timeout_s:
        How long to wait for an autopilot heartbeat.
    max_home_distance_m:
        Refuse a plan any point of which is farther than this from the vehicle's home (horizontal,
        m): a plan made for another place (like PX4's former ``MIS_DIST_1WP``, 900 m).
    strict_autopilot_limits:
        Refuse (instead of warn about) a plan faster than the autopilot's own speed/tilt
        parameters; the autopilot caps such a plan itself, so by default it is flown, late.
    anchor:
        ``"plan"``: the plan's NED origin is its ``task.home`` (a plan made for another place is
        refused). ``"vehicle"``: it is the vehicle's home position (read once connected); the
        shift is said (``say``) and every check (limits, fence, obstacles, distance) runs on the
        plan so anchored.
    say:
        Called at once with lines the user should see before the flight (the anchor shift).
    autopilot_params:
        REAL32 parameters to set on the vehicle (MAVSDK ``set_param_float``, PARAM_SET) once it
        is healthy and before any check, e.g. ``{"MPC_Z_VEL_MAX_DN": 4.0}`` to give the autopilot
        the plan's descent limit.
    hover_s:
        Offboard: how long the vehicle hovers at the plan's first point before the stream starts,
        s of its clock: it must stay settled there (within 0.5 m, slower than 0.5 m/s) this long,
        and at least 1 s (a pilot's wait for the controller to find the wind before the
        manoeuvre).

    Returns
    -------
    UploadReport
        Items, upload time, read-back comparison, jitter, flight time.

    Raises
    ------
    PlanRefused
        A limit or geofence is broken (nothing sent).
    UploadFailed
        No vehicle, unhealthy, refused, link lost, read-back differs, flight timeout.

    Notes
    -----
    The one entry point (``flatuav upload`` and ``make demo`` call it), step by step:

    1. **Checks before anything is sent** — the plan against the airframe and its own limits
       (:mod:`flatuav.firmware_bridge.mission_limits`) and, once connected (reading only), the geofence
       (``fence`` argument, else the vehicle's own fence downloaded with
       ``MissionRaw.download_geofence``); in mission mode also the straight legs between the waypoints
       against the plan's obstacles (closer than the arm length: refused; inside the plan's clearance
       margin: a warning). Any failure raises :class:`PlanRefused` and nothing is uploaded. The autopilot's own limit parameters (``MPC_XY_VEL_MAX``, ``MPC_Z_VEL_MAX_UP``/``_DN``,
       ``MPC_TILTMAX_AIR``, when it has them) are checked too: PX4 caps a faster plan itself, so by
       default that is a warning in the report (the flight lags the plan's timing) and a refusal only
       with ``strict_autopilot_limits``.
    2. **Connect** (``Mavsdk.add_any_connection``, ``first_autopilot``) and wait for
       ``Telemetry.health_all_ok``.
    3. **Mission mode**: ``MissionRaw.upload_mission_with_progress_async`` with the items of
       :func:`flatuav.firmware_bridge.mission.build_mission`, ``download_mission``, item-by-item comparison
       (:func:`flatuav.firmware_bridge.mission.items_match`). A refusal (e.g. ``TOO_MANY_MISSION_ITEMS`` when
       the vehicle's capacity is exceeded), a timeout (link lost mid-way) or a mismatch raises
       :class:`UploadFailed`; the mission is never started then (PX4 keeps its previous mission on a
       failed transfer; after a mismatch the mission is cleared).
       With ``fly``: arm, ``start_mission``, follow ``mission_progress`` until the last item and the
       vehicle has landed.
    4. **Offboard mode**: the 50 Hz stream of :mod:`flatuav.firmware_bridge.offboard`, shifted from the
       plan's NED origin (``task.home``, or the vehicle's home with ``anchor="vehicle"``) into the
       vehicle's local frame, whose origin is PX4's EKF origin (GPS_GLOBAL_ORIGIN; both WGS-84,
       :func:`flatuav.geodesy.geodetic_to_ned`). With ``fly``: set the takeoff altitude
       to the first point's height above home, arm, take off and wait for PX4 to end its takeoff (its
       NAV_MC_ALT_RAD acceptance, Hold, in air), go to the first point in Hold (DO_REPOSITION) and
       wait until settled there, send the first setpoint for 0.5 s, ``Offboard.start`` (plan t = 0),
       stream with ``set_position_velocity_acceleration_ned`` on schedule (jitter measured; at each
       gripper change of the plan a ``Gripper.grab/release`` command, MAV_CMD_DO_GRIPPER, is sent
       without waiting for its ACK; the arm angle has no MAVLink offboard setpoint), then
       ``Offboard.stop`` (MAVSDK switches to HOLD), ``Action.land`` and wait for PX4's land detector
       and disarm. Without ``fly`` nothing is sent in offboard mode (a stream has no upload).

    **Anchor**: ``"plan"`` flies the plan where its ``task.home`` is (refused when that is farther than
    ``max_home_distance_m`` from the vehicle); ``"vehicle"`` takes the vehicle's home as the plan's NED
    origin and runs every check on the plan so placed. Every wait has a timeout whose
    :class:`UploadFailed` (exit 3) says what was reached.

    **Interrupts**: SIGINT and SIGTERM (:class:`flatuav.errors.Interrupted`) end every wait within
    0.05 s, the connect wait included (:meth:`VehicleLink._first_autopilot`). Mid-flight the vehicle
    is put in Hold (disarmed instead while still on the ground; :meth:`VehicleLink.stop_after_interrupt`
    says why Hold and not a landing) and the interrupt line says which; exit 130 / 143.

    The link is watched throughout (``System.is_connected``): losing it raises :class:`UploadFailed`.

    **Clock**: every wait of the flight (health, pre-arm, take-off, first point, the stream, the
    mission's progress, landing) is on the vehicle's clock (:attr:`VehicleLink.clock`,
    :mod:`flatuav.firmware_bridge.flight_clock`): PX4's ``time_boot_ms``, which in SITL is its
    lockstep clock, or, for flatuav's built-in vehicle in lockstep, a clock this client drives,
    so the flight is the same however busy this computer is. ``report.clock`` says which.
    """
    if mode not in ("mission", "offboard"):
        raise InputError(f"--mode must be mission or offboard, got {mode!r}")
    if anchor not in ANCHORS:
        raise InputError(f"--anchor must be plan or vehicle, got {anchor!r}")
    validate.positive(time_scale, "time scale (--speed)", "x real time")
    validate.positive(timeout_s, "--timeout", "s")
    validate.positive(connect_timeout_s, "connect timeout", "s")
    validate.in_range(hover_s, "hover time", 0.0, 3600.0, "s")
    opts = options or MissionOptions()
    opts.validate()
    airframe = vehicle_params if vehicle_params is not None else load_vehicle(None)
    task_home = plan_home(plan) if anchor == "plan" or _has_home(plan) else None
    # With --anchor plan everything is known before connecting; with --anchor vehicle the checks
    # that depend on where the plan is (fence, distance, mission legs) wait for the vehicle's home.
    build: MissionBuild | None = build_mission(plan, opts) if mode == "mission" and anchor == "plan" else None
    if anchor == "plan":
        refuse_if_unsafe(plan, airframe, fence, task_home, opts.projection)
        _check_legs(build, plan, airframe, opts, None)
    else:
        refuse_if_unsafe(plan, airframe, None, Home(0.0, 0.0, 0.0), opts.projection)
    report = UploadReport(mode=mode, connect_url=connect_url, anchor=anchor)
    vehicle = VehicleLink(connect_url, connect_timeout_s, progress, time_scale)
    try:
        vehicle.wait_health(timeout_s, progress)
        report.clock = vehicle.clock.kind  # once healthy: a booting PX4 streams no attitude yet
        for name, value in (autopilot_params or {}).items():
            vehicle.set_float_param(name, value)
            report.notes.append(f"set autopilot parameter {name} = {value:g}")
        vehicle_home = vehicle.home()
        home = task_home
        if anchor == "vehicle":
            home = _anchor_at_vehicle(task_home, vehicle_home, report, say)
            if mode == "mission":
                build = build_mission(plan, opts, home=home)
        assert home is not None
        _check_home_distance(plan, home, vehicle_home, report, max_home_distance_m)
        vehicle_fence = fence if fence is not None else (vehicle.vehicle_fence() if use_vehicle_fence else None)
        if vehicle_fence is not None and fence is None:
            report.notes.append("checked against the vehicle's geofence")
        refuse_if_unsafe(plan, airframe, vehicle_fence, home, opts.projection)
        _check_legs(build, plan, airframe, opts, report)
        autopilot = vehicle.autopilot_limits()
        capped = [str(v) for v in check_plan_limits(plan, None, autopilot) if "autopilot" in v.what]
        if capped and strict_autopilot_limits:
            raise PlanRefused("plan refused, nothing sent: " + "; ".join(capped))
        if capped:
            report.notes.append("warning: the autopilot will cap the plan here, so the flight will lag "
                                "the plan's timing: " + "; ".join(capped))  # fmt: skip
        if build is not None:
            report.items = len(build.items)
            report.max_deviation_m = build.max_deviation_m
            with _action_on_interrupt("mission uploaded to the vehicle, not started"):
                report.upload_s, report.readback_differences = upload_mission(vehicle, build.items, progress,
                                                                              timeout_s)  # fmt: skip
                report.readback_matches = not report.readback_differences
                if not report.readback_matches:
                    clear_quietly(vehicle)
                    raise UploadFailed("mission read back from the vehicle differs, cleared and not started: "
                                       + "; ".join(report.readback_differences[:5]))  # fmt: skip
                alt_rad = vehicle.float_params().get("NAV_MC_ALT_RAD")
            if alt_rad is not None and alt_rad > opts.acceptance_radius_m:
                report.notes.append(
                    f"note: the vehicle accepts a waypoint within NAV_MC_ALT_RAD = {alt_rad:.2f} m vertically "
                    f"(PX4's altitude acceptance), so the grip height can be missed by that much; lower "
                    f"NAV_MC_ALT_RAD or fly --mode offboard for the plan's own accuracy")  # fmt: skip
            if fly:
                with _hold_on_interrupt(vehicle), _quoting_the_vehicle(vehicle):
                    fly_mission(vehicle, plan, build, report, progress, timeout_s, time_scale)
        elif fly:
            stream = offboard_stream(plan)
            with _hold_on_interrupt(vehicle), _quoting_the_vehicle(vehicle):
                fly_offboard(vehicle, plan, stream, report, progress, timeout_s, time_scale, plan_origin=home,
                             hover_s=hover_s)
        else:
            report.setpoints = len(offboard_stream(plan))
            report.notes.append("offboard mode without --fly: checks passed, nothing sent")
    finally:
        vehicle.close()
    return report


def _has_home(plan: Plan) -> bool:
    try:
        plan_home(plan)
    except InputError:
        return False
    return True


def _anchor_at_vehicle(task_home: Home | None, vehicle_home: Home, report: UploadReport,
                       say: Callable[[str], None] | None) -> Home:  # fmt: skip
    """``--anchor vehicle``: the plan's NED origin becomes the vehicle's home; say the shift."""
    if not (math.isfinite(vehicle_home.lat_deg) and math.isfinite(vehicle_home.lon_deg)
            and math.isfinite(vehicle_home.alt_m)):
        raise UploadFailed("--anchor vehicle: the vehicle reports no home position (no GPS fix yet?); nothing sent")
    where = f"vehicle's home {vehicle_home.lat_deg:.7f}, {vehicle_home.lon_deg:.7f}, {vehicle_home.alt_m:.2f} m"
    if task_home is None:
        line = f"anchor vehicle: the plan's NED origin is the {where} (the plan has no task.home)"
    else:
        # PX4's azimuthal projection (north/east along the ground) and the altitude difference:
        # meaningful however far apart the two homes are, unlike a tangent-plane NED
        shift = geodetic_to_ned(vehicle_home.lat_deg, vehicle_home.lon_deg, vehicle_home.alt_m, task_home, "px4")
        line = (f"anchor vehicle: plan shifted N {shift[0]:.1f} m, E {shift[1]:.1f} m, up {-shift[2]:.1f} m, "
                f"from task.home {task_home.lat_deg:.7f}, {task_home.lon_deg:.7f}, {task_home.alt_m:.2f} m to the {where}")  # fmt: skip
    report.notes.append(line)
    report.plan_origin = vehicle_home
    if say is not None:
        say(line)
    return vehicle_home


def _check_legs(build: MissionBuild | None, plan: Plan, airframe: VehicleParams, opts: MissionOptions,
                report: UploadReport | None) -> None:  # fmt: skip
    """Mission legs against the plan's obstacles: refused inside the arm length; warned inside
    the clearance margin (only once a report exists, i.e. on the final check)."""
    if build is None or not math.isfinite(build.legs_obstacle_distance_m):
        return
    margin = plan.task.clearance_margin_m or 0.0
    legs = build.legs_obstacle_distance_m
    if legs < airframe.arm_length_m:
        raise PlanRefused(
            f"plan refused, nothing sent: the straight mission legs pass {legs:.2f} m from an obstacle, "
            f"less than the arm length {airframe.arm_length_m:.2f} m (eq. 18); lower --tolerance "
            f"(now {opts.tolerance_m} m) or fly --mode offboard")  # fmt: skip
    if report is not None and legs < airframe.arm_length_m + margin:
        report.notes.append(f"warning: mission legs pass {legs:.2f} m from an obstacle, inside the "
                            f"plan's clearance margin ({airframe.arm_length_m + margin:.2f} m)")  # fmt: skip


def _check_home_distance(plan: Plan, home: Home, vehicle_home: Home, report: UploadReport,
                         max_distance_m: float) -> None:  # fmt: skip
    """Refuse a plan far from the vehicle; note when the plan's home is not the vehicle's."""
    if not (math.isfinite(vehicle_home.lat_deg) and math.isfinite(vehicle_home.lon_deg)):
        report.notes.append("the vehicle reports no home position: plan home not compared")
        return
    offset = geodetic_to_ned(home.lat_deg, home.lon_deg, home.alt_m, vehicle_home, "px4")
    farthest = float(np.max(np.hypot(plan.samples["x"] + offset[0], plan.samples["y"] + offset[1])))
    if farthest > max_distance_m:
        raise PlanRefused(f"plan refused, nothing sent: it reaches {farthest:.0f} m from the vehicle's home "
                          f"(limit {max_distance_m:.0f} m); task.home is {np.hypot(*offset[:2]):.0f} m away "
                          f"(--anchor vehicle flies the plan about the vehicle's home)")  # fmt: skip
    if np.hypot(*offset[:2]) > 1.0 or abs(offset[2]) > 1.0:
        report.notes.append(f"note: task.home is {np.round(offset, 2).tolist()} m (NED) from the vehicle's home")


@contextlib.contextmanager
def _action_on_interrupt(action: str):
    """SIGINT/SIGTERM inside the block: ``action`` says what state it left, unless a step inside
    said it more precisely (an upload cancelled mid-transfer)."""
    try:
        yield
    except (KeyboardInterrupt, Interrupted) as exc:
        if not getattr(exc, "action", ""):
            exc.action = action
        raise


@contextlib.contextmanager
def _quoting_the_vehicle(vehicle: VehicleLink):
    """A flight that fails (UploadFailed) ends its line with the vehicle's own last warnings since
    the flight began (:meth:`VehicleLink.said_since`), e.g. PX4's ``Failsafe activated`` or
    ``Preflight Fail: No valid data from Baro 0``: the why behind "takeoff not completed"."""
    start = time.monotonic()
    try:
        yield
    except UploadFailed as exc:
        vehicle.quote_what_it_said(exc, start)
        raise


@contextlib.contextmanager
def _hold_on_interrupt(vehicle: VehicleLink):
    """SIGINT/SIGTERM (or Ctrl-C in Python) during a flight: Hold the vehicle, say so, re-raise.

    What was done (:meth:`VehicleLink.stop_after_interrupt`: Hold in the air, disarm on the ground)
    goes into the interrupt's ``action``, which the ``flatuav`` command prints on its one line.
    """
    try:
        yield
    except (KeyboardInterrupt, Interrupted) as exc:
        exc.action = vehicle.stop_after_interrupt()
        raise
