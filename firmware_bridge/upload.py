"""Upload a plan to a vehicle with MAVSDK-Python 4.x and optionally fly it.

:func:`fly_plan` is the one entry point (``flatuav upload`` and ``make demo`` call it):

1. **Checks before anything is sent** — the plan against the airframe and its own limits
   (:mod:`firmware_bridge.mission_limits`) and, once connected (reading only), the geofence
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
   :func:`firmware_bridge.mission.build_mission`, ``download_mission``, item-by-item comparison
   (:func:`firmware_bridge.mission.items_match`). A refusal (e.g. ``TOO_MANY_MISSION_ITEMS`` when
   the vehicle's capacity is exceeded), a timeout (link lost mid-way) or a mismatch raises
   :class:`UploadFailed`; the mission is never started then (PX4 keeps its previous mission on a
   failed transfer; after a mismatch the mission is cleared).
   With ``fly``: arm, ``start_mission``, follow ``mission_progress`` until the last item and the
   vehicle has landed.
4. **Offboard mode**: the 50 Hz stream of :mod:`firmware_bridge.offboard`, shifted from the plan's
   home to the vehicle's home (both WGS-84, :func:`firmware_bridge.geodesy.geodetic_to_ned`; the
   vehicle's local origin is taken to be its home). With ``fly``: set the takeoff altitude to the
   stream's first height, arm, take off, send the first setpoint for 0.5 s, ``Offboard.start``,
   stream with ``set_position_velocity_acceleration_ned`` on schedule (jitter measured; at each
   gripper change of the plan a ``Gripper.grab/release`` command, MAV_CMD_DO_GRIPPER, is sent
   without waiting for its ACK; the arm angle has no MAVLink offboard setpoint), then
   ``Offboard.stop`` (MAVSDK switches to HOLD) and ``Action.land``. Without ``fly`` nothing is sent in offboard mode (a stream has no upload).

The link is watched throughout (``System.is_connected``): losing it raises :class:`UploadFailed`.
``time_scale`` is the vehicle's speed-up (``flatuav sim --speed N``): setpoints are streamed N×
faster in wall-clock time and flight timeouts shrink by N.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from firmware_bridge.geodesy import Home, geodetic_to_ned
from firmware_bridge.mission import (
    MissionBuild,
    MissionItem,
    MissionOptions,
    build_mission,
    check_mission_items,
    gripper_events,
    items_match,
)
from firmware_bridge.mission_fence import Fence, fence_from_items, fence_violation
from firmware_bridge.mission_limits import check_plan_limits
from firmware_bridge.offboard import JitterStats, OffboardStream, offboard_stream, run_stream
from flatuav.errors import InputError
from planning.plan_io import Plan
from planning.vehicle import VehicleParams, load_vehicle

#: progress(stage, completed, total): stages "connect", "health", "upload", "verify", "takeoff",
#: "mission", "offboard", "land".
ProgressFn = Callable[[str, float, float], None]
LINK_GRACE_S = 2.0
AUTOPILOT_LIMIT_PARAMS = ("MPC_XY_VEL_MAX", "MPC_Z_VEL_MAX_UP", "MPC_Z_VEL_MAX_DN", "MPC_TILTMAX_AIR")


class PlanRefused(InputError):
    """The plan breaks a vehicle limit or a geofence; nothing was sent (exit code 2)."""


class UploadFailed(InputError):
    """The vehicle refused, the link failed or the read-back differs; nothing started (exit 3)."""

    exit_code = 3


@dataclass
class UploadReport:
    """What :func:`fly_plan` did and measured (times in s, wall clock)."""

    mode: str
    connect_url: str
    items: int = 0
    upload_s: float = math.nan
    readback_matches: bool = False
    readback_differences: list[str] = field(default_factory=list)
    max_deviation_m: float = math.nan
    setpoints: int = 0
    jitter: JitterStats | None = None
    flight_s: float = math.nan
    flown: bool = False
    landed: bool = False
    notes: list[str] = field(default_factory=list)

    def lines(self) -> list[str]:
        """Human-readable summary lines."""
        out = [f"mode {self.mode}, vehicle at {self.connect_url}"]
        if self.mode == "mission":
            out.append(f"uploaded {self.items} items in {self.upload_s:.2f} s; read back "
                       + ("identical item by item" if self.readback_matches else f"DIFFERENT ({len(self.readback_differences)})"))  # fmt: skip
            out.append(f"waypoint cross-track bound {self.max_deviation_m * 100:.1f} cm (measured)")
        if self.jitter is not None:
            out.append("offboard " + self.jitter.summary())
        if self.flown:
            out.append(f"flight {self.flight_s:.1f} s wall clock, landed: {'yes' if self.landed else 'no'}")
        return out + self.notes


def _progress(progress: ProgressFn | None, stage: str, done: float, total: float) -> None:
    if progress is not None:
        progress(stage, done, total)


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


class _Vehicle:
    """A MAVSDK connection and the plugins we use."""

    def __init__(self, url: str, timeout_s: float, progress: ProgressFn | None) -> None:
        from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk

        self.url = url
        self._down_since: float | None = None
        self._params: dict[str, float] | None = None
        self.sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        result = self.sdk.add_any_connection(url)
        if result != ConnectionResult.SUCCESS:
            self.sdk.destroy()
            raise InputError(f"--connect {url}: MAVSDK cannot open this connection ({ConnectionResult(result).name})")
        _progress(progress, "connect", 0, 1)
        self.system = self.sdk.first_autopilot(timeout_s)
        if self.system is None:
            self.sdk.destroy()
            raise UploadFailed(f"no autopilot heard on {url} within {timeout_s:.0f} s")
        _progress(progress, "connect", 1, 1)
        from mavsdk.plugins.action.action import Action
        from mavsdk.plugins.mission_raw.mission_raw import MissionRaw
        from mavsdk.plugins.offboard.offboard import Offboard
        from mavsdk.plugins.param.param import Param
        from mavsdk.plugins.telemetry.telemetry import Telemetry

        self.telemetry = Telemetry(self.system)
        self.mission = MissionRaw(self.system)
        self.action = Action(self.system)
        self.offboard = Offboard(self.system)
        self.param = Param(self.system)

    def close(self) -> None:
        self.sdk.destroy()

    def link_lost(self) -> bool:
        """True once MAVSDK has reported the system disconnected (no HEARTBEAT for 3 s) for
        longer than ``LINK_GRACE_S`` more: a loaded machine can stall a heartbeat past MAVSDK's
        3 s without the link being gone."""
        if self.system.is_connected():
            self._down_since = None
            return False
        now = time.monotonic()
        self._down_since = self._down_since or now
        return now - self._down_since > LINK_GRACE_S

    def require_link(self, doing: str) -> None:
        if self.link_lost():
            raise UploadFailed(f"link to the vehicle at {self.url} lost while {doing}")

    def wait_health(self, timeout_s: float, progress: ProgressFn | None) -> None:
        deadline = time.monotonic() + timeout_s
        while not self.telemetry.health_all_ok():
            self.require_link("waiting for health")
            if time.monotonic() > deadline:
                health = self.telemetry.health()
                bad = [k for k, v in vars(health).items() if k.startswith("is_") and not v]
                raise UploadFailed(f"vehicle not healthy after {timeout_s:.0f} s: {', '.join(bad) or 'unknown'} false")
            _progress(progress, "health", 0, 1)
            time.sleep(0.1)
        _progress(progress, "health", 1, 1)

    def float_params(self) -> dict[str, float]:
        """Every REAL32 parameter of the vehicle (one PARAM_REQUEST_LIST; {} when it fails)."""
        from mavsdk.plugins.param.param import ParamError

        if self._params is None:
            try:
                every = self.param.get_all_params()
                self._params = {p.name: float(p.value) for p in every.float_params}
            except ParamError:
                self._params = {}
        return self._params

    def autopilot_limits(self) -> dict[str, float]:
        """The PX4 limit parameters the vehicle has (missing ones skipped)."""
        values = self.float_params()
        return {name: values[name] for name in AUTOPILOT_LIMIT_PARAMS if name in values}

    def vehicle_fence(self) -> Fence | None:
        from mavsdk.plugins.mission_raw.mission_raw import MissionRawError

        try:
            items = self.mission.download_geofence()
        except MissionRawError:
            return None
        fence = fence_from_items(list(items))
        return None if fence.empty else fence

    def home(self) -> Home:
        h = self.telemetry.home()
        return Home(float(h.latitude_deg), float(h.longitude_deg), float(h.absolute_altitude_m))


def upload_mission(vehicle: _Vehicle, items: list[MissionItem], progress: ProgressFn | None,
                   timeout_s: float) -> tuple[float, list[str]]:  # fmt: skip
    """Upload, download and compare; returns (upload seconds, differences). Raises UploadFailed."""
    from mavsdk.plugins.mission_raw.mission_raw import (
        MissionPlan,
        MissionRawError,
        MissionRawResult,
    )

    from firmware_bridge.qgc_mavsdk import from_mavsdk_item, to_mavsdk_items

    check_mission_items(items)
    done = threading.Event()
    outcome: dict[str, MissionRawResult] = {}

    def on_progress(result, data, _ud) -> None:
        if result == MissionRawResult.NEXT:
            _progress(progress, "upload", float(data.progress) * len(items), len(items))
            return
        outcome["result"] = result
        done.set()

    start = time.monotonic()
    vehicle.mission.upload_mission_with_progress_async(MissionPlan(to_mavsdk_items(items)), on_progress)
    if not done.wait(timeout_s):
        vehicle.mission.cancel_mission_upload()
        raise UploadFailed(f"mission upload did not finish within {timeout_s:.0f} s; mission not started")
    upload_s = time.monotonic() - start
    result = outcome["result"]
    if result != MissionRawResult.SUCCESS:
        raise UploadFailed(_refusal_message(result, len(items)))
    _progress(progress, "upload", len(items), len(items))
    try:
        back = [from_mavsdk_item(i) for i in vehicle.mission.download_mission()]
    except MissionRawError as exc:
        raise UploadFailed(f"mission uploaded but reading it back failed ({exc.result.name}); mission not started") from None
    _progress(progress, "verify", 1, 1)
    return upload_s, items_match(items, back)


def _refusal_message(result, count: int) -> str:
    name = getattr(result, "name", str(result))
    if name == "TOO_MANY_MISSION_ITEMS":
        return f"vehicle refused the mission: {count} items exceed its mission capacity (TOO_MANY_MISSION_ITEMS); nothing started"
    if name in ("TIMEOUT", "TRANSFER_CANCELLED", "NO_SYSTEM"):
        return f"link to the vehicle lost during the mission upload ({name}); nothing started, the vehicle keeps its previous mission"
    return f"vehicle refused the mission upload ({name}); nothing started"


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
) -> UploadReport:
    """Check, upload and optionally fly a plan (see the module docstring).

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
        Wall-clock limit for the upload, and for the flight beyond the plan's duration.
    fence:
        Geofence to respect; ``None`` with ``use_vehicle_fence`` downloads the vehicle's.
    vehicle_params:
        Airframe limits (default :func:`planning.vehicle.load_vehicle`).
    options:
        Mission building options.
    time_scale:
        The vehicle simulation's speed-up factor.
    connect_timeout_s:
        How long to wait for an autopilot heartbeat.
    strict_autopilot_limits:
        Refuse (instead of warn about) a plan faster than the autopilot's own speed/tilt
        parameters; the autopilot caps such a plan itself, so by default it is flown, late.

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
    """
    if mode not in ("mission", "offboard"):
        raise InputError(f"--mode must be mission or offboard, got {mode!r}")
    if not time_scale > 0:
        raise InputError(f"time scale must be > 0, got {time_scale}")
    opts = options or MissionOptions()
    airframe = vehicle_params if vehicle_params is not None else load_vehicle(None)
    build: MissionBuild | None = build_mission(plan, opts) if mode == "mission" else None
    home = build.home if build is not None else _plan_home(plan)
    refuse_if_unsafe(plan, airframe, fence, home, opts.projection)
    report = UploadReport(mode=mode, connect_url=connect_url)
    if build is not None and math.isfinite(build.legs_obstacle_distance_m):
        margin = float(plan.task.get("clearance_margin_m", 0.0) or 0.0)
        legs = build.legs_obstacle_distance_m
        if legs < airframe.arm_length_m:
            raise PlanRefused(
                f"plan refused, nothing sent: the straight mission legs pass {legs:.2f} m from an obstacle, "
                f"less than the arm length {airframe.arm_length_m:.2f} m (eq. 18); lower --tolerance "
                f"(now {opts.tolerance_m} m) or fly --mode offboard")  # fmt: skip
        if legs < airframe.arm_length_m + margin:
            report.notes.append(f"warning: mission legs pass {legs:.2f} m from an obstacle, inside the "
                                f"plan's clearance margin ({airframe.arm_length_m + margin:.2f} m)")  # fmt: skip
    vehicle = _Vehicle(connect_url, connect_timeout_s, progress)
    try:
        vehicle.wait_health(timeout_s, progress)
        vehicle_fence = fence if fence is not None else (vehicle.vehicle_fence() if use_vehicle_fence else None)
        if vehicle_fence is not None and fence is None:
            report.notes.append("checked against the vehicle's geofence")
        refuse_if_unsafe(plan, airframe, vehicle_fence, home, opts.projection)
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
            report.upload_s, report.readback_differences = upload_mission(vehicle, build.items, progress, timeout_s)
            report.readback_matches = not report.readback_differences
            if not report.readback_matches:
                _clear_quietly(vehicle)
                raise UploadFailed("mission read back from the vehicle differs, cleared and not started: "
                                   + "; ".join(report.readback_differences[:5]))  # fmt: skip
            alt_rad = vehicle.float_params().get("NAV_MC_ALT_RAD")
            if alt_rad is not None and alt_rad > opts.acceptance_radius_m:
                report.notes.append(
                    f"note: the vehicle accepts a waypoint within NAV_MC_ALT_RAD = {alt_rad:.2f} m vertically "
                    f"(PX4's altitude acceptance), so the grip height can be missed by that much; lower "
                    f"NAV_MC_ALT_RAD or fly --mode offboard for the plan's own accuracy")  # fmt: skip
            if fly:
                _fly_mission(vehicle, plan, build, report, progress, timeout_s, time_scale)
        elif fly:
            stream = offboard_stream(plan)
            _fly_offboard(vehicle, plan, stream, report, progress, timeout_s, time_scale)
        else:
            report.setpoints = len(offboard_stream(plan))
            report.notes.append("offboard mode without --fly: checks passed, nothing sent")
    finally:
        vehicle.close()
    return report


def _plan_home(plan: Plan) -> Home:
    from firmware_bridge.geodesy import home_from_task

    return home_from_task(plan.task, "plan")


def _clear_quietly(vehicle: _Vehicle) -> None:
    from mavsdk.plugins.mission_raw.mission_raw import MissionRawError

    try:
        vehicle.mission.clear_mission()
    except MissionRawError:
        pass


def _action_failed(what: str, exc, started: bool = True) -> UploadFailed:
    """An Action/Offboard error as UploadFailed: a timeout means the vehicle stopped answering."""
    name = getattr(exc.result, "name", str(exc.result))
    tail = "" if started else "; nothing started"
    if name in ("TIMEOUT", "NO_SYSTEM", "CONNECTION_ERROR"):
        return UploadFailed(f"link to the vehicle lost: no answer to {what} ({name}){tail}")
    return UploadFailed(f"vehicle refused to {what} ({name}){tail}")


def _arm(vehicle: _Vehicle) -> None:
    from mavsdk.plugins.action.action import ActionError

    try:
        vehicle.action.arm()
    except ActionError as exc:
        raise _action_failed("arm", exc, started=False) from None


def _wait_landed(vehicle: _Vehicle, deadline: float, progress: ProgressFn | None) -> bool:
    while time.monotonic() < deadline:
        vehicle.require_link("landing")
        if not vehicle.telemetry.in_air() and not vehicle.telemetry.armed():
            _progress(progress, "land", 1, 1)
            return True
        time.sleep(0.05)
    return False


def _fly_mission(vehicle: _Vehicle, plan: Plan, build: MissionBuild, report: UploadReport,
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
        _progress(progress, "mission", min(max(prog.current, 0), total), total)
        if vehicle.mission.is_mission_finished() and not vehicle.telemetry.in_air():
            break
        if time.monotonic() > deadline:
            raise UploadFailed(f"mission not finished within {deadline - start:.0f} s (at item {prog.current} of {total})")
        time.sleep(0.05)
    report.landed = _wait_landed(vehicle, deadline, progress)
    report.flight_s = time.monotonic() - start


def _fly_offboard(vehicle: _Vehicle, plan: Plan, stream: OffboardStream, report: UploadReport,
                  progress: ProgressFn | None, timeout_s: float, time_scale: float) -> None:  # fmt: skip
    from mavsdk.plugins.action.action import ActionError
    from mavsdk.plugins.offboard.offboard import (
        AccelerationNed,
        OffboardError,
        PositionNedYaw,
        VelocityNedYaw,
    )

    plan_home = _plan_home(plan)
    offset = geodetic_to_ned(plan_home.lat_deg, plan_home.lon_deg, plan_home.alt_m, vehicle.home(), "px4")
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
        _progress(progress, "takeoff", max(-down, 0.0), first_alt)
        if abs(down - stream.position_ned_m[0, 2]) < 0.3 and vehicle.telemetry.in_air():
            _progress(progress, "takeoff", first_alt, first_alt)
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
                               progress=lambda k, n: _progress(progress, "offboard", k, n),
                               should_stop=should_stop)  # fmt: skip
    report.setpoints = report.jitter.count
    if lost["link"]:
        raise UploadFailed(f"link to the vehicle lost during the offboard stream after {report.setpoints} of {len(stream)} setpoints")
    hold_until = time.monotonic() + 0.5 / time_scale
    while time.monotonic() < hold_until:
        send(len(stream) - 1)
        time.sleep(0.02 / time_scale)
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
