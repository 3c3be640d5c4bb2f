"""The MAVSDK side of an upload: connection, health, limits, the mission transfer, errors, report."""

from __future__ import annotations

import collections
import contextlib
import math
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from flatuav.errors import InputError, Interrupted, UploadFailed, called_from_c, mark_handled
from flatuav.geodesy import Home

from .flight_clock import FlightClock, ObservedClock, flight_clock
from .mission import MissionItem, check_mission_items, items_match
from .mission_fence import Fence, fence_from_items
from .offboard import JitterStats

#: progress(stage, completed, total): stages "connect", "health", "upload", "verify", "takeoff",
#: "mission", "offboard", "land".
ProgressFn = Callable[[str, float, float], None]
LINK_GRACE_S = 2.0
POLL_S = 0.05  # slice of every wait on MAVSDK's thread: a signal is handled within it
COMMAND_WAIT_S = 3.0  # MAVSDK retries a COMMAND_LONG 3 times 1 s apart before TIMEOUT
SAID_KEPT = 32  # the vehicle's most recent warning STATUSTEXTs kept for error messages ...
SAID_CHARS = 160  # ... each on one line (control characters as spaces) and at most this long
AUTOPILOT_LIMIT_PARAMS = ("MPC_XY_VEL_MAX", "MPC_Z_VEL_MAX_UP", "MPC_Z_VEL_MAX_DN", "MPC_TILTMAX_AIR")


@contextlib.contextmanager
def mavsdk_log(path: Path | None = None,
               on_problem: Callable[[str], None] | None = None) -> Iterator[None]:
    """Route MAVSDK's own log lines while the block runs (they would go to stderr, coloured).

    Parameters
    ----------
    path:
        Every line goes to this file (level, text, MAVSDK source file:line), or nowhere if None.
    on_problem:
        Called with the text of each warning and error (e.g. to print ``warning: MAVSDK: ...``);
        debug and info lines are not shown.
    """
    from mavsdk.logging import LogLevel, log_subscribe, log_unsubscribe

    failed: list[OSError] = []  # a write error inside the C callback would be dropped there
    with contextlib.ExitStack() as stack:
        fh = stack.enter_context(path.open("w")) if path is not None else None

        @called_from_c  # MAVSDK logs from calls on the main thread too (Mavsdk(), destroy())
        def handler(level: LogLevel, message: str, file: str | None, line: int) -> bool:
            if fh is not None and not failed:
                try:
                    fh.write(f"{level.name} {message} ({file}:{line})\n")
                except OSError as exc:  # a full disk: raised, naming the file, as the block ends
                    failed.append(exc)
            if on_problem is not None and level >= LogLevel.WARN:
                on_problem(message)
            return True  # handled: MAVSDK prints nothing itself

        log_subscribe(handler)
        stack.callback(log_unsubscribe)
        yield
    if failed:
        raise OSError(failed[0].errno, failed[0].strerror, str(path))


class PlanRefused(InputError):
    """The plan breaks a vehicle limit or a geofence; nothing was sent (exit code 2)."""


__all__ = ["PlanRefused", "UploadFailed", "UploadReport", "VehicleLink"]  # UploadFailed: flatuav.errors (exit 3)


@dataclass
class UploadReport:
    """What :func:`fly_plan` did and measured (times in s: wall clock, ``flight_vehicle_s`` on the
    vehicle's clock; ``clock`` is the kind of clock the flight's waits used,
    :mod:`flatuav.firmware_bridge.flight_clock`)."""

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
    flight_vehicle_s: float = math.nan
    clock: str = ""
    first_point_s: float = math.nan
    anchor: str = "plan"
    plan_origin: Home | None = None  # the WGS-84 point the plan's NED origin was put at (anchor vehicle)
    flown: bool = False
    landed: bool = False
    notes: list[str] = field(default_factory=list)

    def lines(self) -> list[str]:
        """Human-readable summary lines."""
        out = [f"mode {self.mode}, vehicle at {self.connect_url}, anchor {self.anchor}"]
        if self.mode == "mission":
            out.append(f"uploaded {self.items} items in {self.upload_s:.2f} s; read back "
                       + ("identical item by item" if self.readback_matches else f"DIFFERENT ({len(self.readback_differences)})"))  # fmt: skip
            out.append(f"waypoint cross-track bound {self.max_deviation_m * 100:.1f} cm (measured)")
        if self.jitter is not None:
            out.append("offboard " + self.jitter.summary())
        if self.flown:
            rate = self.flight_vehicle_s / self.flight_s if self.flight_s > 0 else math.nan
            out.append(f"flight {self.flight_vehicle_s:.1f} s on the vehicle's clock ({self.clock}) in "
                       f"{self.flight_s:.1f} s wall clock ({rate:.1f}x real time), landed: "
                       f"{'yes' if self.landed else 'no'}")
        return out + self.notes


def report_progress(progress: ProgressFn | None, stage: str, done: float, total: float) -> None:
    if progress is not None:
        progress(stage, done, total)


class VehicleLink:
    """A MAVSDK connection and the plugins we use.

    Notes
    -----
    Used by :mod:`flatuav.firmware_bridge.upload` (see there for the sequence). MAVSDK-Python 4.x (the
    ctypes binding of the C++ library); all calls are the blocking ones except the upload, which
    uses ``upload_mission_with_progress_async`` to drive the progress bar. Every wait of a flight
    is on :attr:`clock`, the vehicle's clock (``time_scale``: the vehicle's expected speed-up, for
    a vehicle that sends no attitude stamps).
    """

    def __init__(self, url: str, timeout_s: float, progress: ProgressFn | None,
                 time_scale: float = 1.0) -> None:
        from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk

        self.url = url
        self.time_scale = time_scale
        self._clock: FlightClock | None = None
        self._down_since: float | None = None
        self._params: dict[str, float] | None = None
        self.sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        result = self.sdk.add_any_connection(url)
        if result != ConnectionResult.SUCCESS:
            self.sdk.destroy()
            raise InputError(f"--connect {url}: MAVSDK cannot open this connection ({ConnectionResult(result).name})")
        report_progress(progress, "connect", 0, 1)
        try:
            self.system = self._first_autopilot(timeout_s)
        except BaseException:  # an interrupt during the wait: release MAVSDK, then re-raise
            self.sdk.destroy()
            raise
        if self.system is None:
            self.sdk.destroy()
            raise UploadFailed(f"no autopilot heard on {url} within {timeout_s:g} s (--timeout)")
        report_progress(progress, "connect", 1, 1)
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
        self._said: collections.deque[tuple[float, str]] = collections.deque(maxlen=SAID_KEPT)
        self._listen_to_status_text()

    def _listen_to_status_text(self) -> None:
        """Keep the vehicle's STATUSTEXT of WARNING severity or worse (PX4's ``mavlink_log_warning``
        and above: failsafes, "Preflight Fail: ...") with the wall time they arrived."""
        from mavsdk.plugins.telemetry.telemetry import StatusTextType

        @called_from_c
        def on_status_text(status, _user_data) -> None:
            text = " ".join("".join(c if c.isprintable() else " " for c in status.text).split())[:SAID_CHARS]
            if int(status.type) >= int(StatusTextType.WARNING) and text:
                self._said.append((time.monotonic(), text))

        self.telemetry.subscribe_status_text(on_status_text)

    def quote_what_it_said(self, exc: BaseException, since: float, speaker: str = "the vehicle") -> None:
        """End ``exc``'s one-line message with the vehicle's last warnings since ``since``
        (:meth:`said_since`): ``...; the vehicle said: 'Failsafe activated'``. The why behind a
        failed flight; nothing is added when the vehicle said nothing."""
        said = self.said_since(since)
        if said and exc.args:
            exc.args = (f"{exc.args[0]}; {speaker} said: " + "; ".join(f"'{text}'" for text in said), *exc.args[1:])

    def said_since(self, t_monotonic: float, most: int = 3) -> list[str]:
        """The vehicle's last ``most`` distinct warnings (or worse) since ``t_monotonic``, oldest first."""
        texts: list[str] = []
        for t, text in reversed(list(self._said)):
            if t < t_monotonic or len(texts) == most:
                break
            if text not in texts:
                texts.append(text)
        return texts[::-1]

    def _first_autopilot(self, timeout_s: float):
        """Wait for the first autopilot in short slices, so SIGINT/SIGTERM end the wait at once.

        MAVSDK's blocking ``first_autopilot`` waits inside one C call, and Python runs a signal
        handler only between bytecodes of the main thread, i.e. after that call returns (up to
        the whole connect timeout). ``first_autopilot_async`` waits on MAVSDK's thread instead.
        """
        found: dict[str, object] = {}
        done = threading.Event()

        @called_from_c
        def on_autopilot(system) -> None:
            found["system"] = system
            done.set()

        handle = self.sdk.first_autopilot_async(timeout_s, on_autopilot)
        try:
            deadline = time.monotonic() + timeout_s + 1.0  # MAVSDK calls back with None at its timeout
            while not done.wait(POLL_S) and time.monotonic() < deadline:
                pass
        finally:
            self.sdk.cancel_first_autopilot(handle)
        return found.get("system")

    def command(self, start_async: Callable[..., None], *args: object, timeout_s: float = COMMAND_WAIT_S):
        """Run a MAVSDK ``*_async`` command, waiting for its result in short, interruptible slices.

        Returns the plugin's result enum, or ``None`` when no answer came within ``timeout_s``.
        """
        box: dict[str, object] = {}
        done = threading.Event()

        @called_from_c
        def on_result(result, *_user_data) -> None:
            box["result"] = result
            done.set()

        start_async(*args, on_result)
        deadline = time.monotonic() + timeout_s
        while not done.wait(POLL_S) and time.monotonic() < deadline:
            pass
        return box.get("result")

    def stop_after_interrupt(self) -> str:
        """After SIGINT/SIGTERM mid-flight: Hold in the air, disarm on the ground; say which.

        Hold (PX4's AUTO_LOITER: the vehicle stays where it is) is what PX4 itself falls back to
        when its offboard commander goes silent with no RC: COM_OBL_RC_ACT's default "Position
        mode" degrades to Hold without manual control (src/modules/commander/failsafe/
        failsafe.cpp ``fromOffboardLossActParam``, framework.cpp's fallback chain). Without it a
        mission would fly on unattended after the uploader exits. A landing is not commanded: a
        descent straight down from mid-manoeuvre is not checked against the plan's obstacles; the
        pilot (or PX4's own failsafes, e.g. battery) ends the flight from Hold.
        """
        from mavsdk.plugins.action.action import ActionResult
        from mavsdk.plugins.telemetry.telemetry import LandedState

        try:
            if not self.telemetry.armed():
                return "vehicle not armed: nothing commanded"
            if self.telemetry.landed_state() == LandedState.ON_GROUND:
                result = self.command(self.action.disarm_async)
                if result == ActionResult.SUCCESS:
                    return "vehicle on the ground: disarmed"
            height = float(self.telemetry.position().relative_altitude_m)
            result = self.command(self.action.hold_async)
            if result == ActionResult.SUCCESS:
                return f"vehicle commanded to Hold (PX4 Hold mode) at {height:.1f} m above home"
            answer = "no answer" if result is None else getattr(result, "name", str(result))
            return f"Hold command sent to the vehicle at {height:.1f} m above home ({answer})"
        except (KeyboardInterrupt, Interrupted) as second:
            mark_handled(second)  # ends the Hold wait; the first interrupt goes on
            return "Hold command not confirmed (second interrupt)"

    @property
    def clock(self) -> FlightClock:
        """The vehicle's clock (:func:`flatuav.firmware_bridge.flight_clock.flight_clock`, chosen on
        first use: a lockstep built-in vehicle is driven from then on)."""
        if self._clock is None:
            self._clock = flight_clock(self.system, self.telemetry, self.boot_time_s, self.link_lost,
                                      self.time_scale)
        elif self._clock.kind == "wall":  # chosen while the vehicle was still booting (PX4 streams
            # its attitude once EKF2 runs): the next wait follows its stamps once they advance
            observed = ObservedClock(self.boot_time_s, self.link_lost, self.time_scale)
            if observed.advances(0.05):
                self._clock = observed
        return self._clock

    def close(self) -> None:
        try:
            if self._clock is not None:
                self._clock.close()
        finally:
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

    def failing_health_checks(self) -> list[str]:
        """The names of MAVSDK's ``Health`` flags that are false now (``is_armable``, ...)."""
        health = self.telemetry.health()
        return [name for name, ok in vars(health).items() if name.startswith("is_") and not ok]

    def wait_health(self, timeout_s: float, progress: ProgressFn | None) -> None:
        """Until MAVSDK's ``health_all_ok``, at most ``timeout_s`` of the vehicle's clock."""
        clock = self.clock
        deadline = clock.now_s() + timeout_s
        while not self.telemetry.health_all_ok():
            self.require_link("waiting for health")
            if clock.now_s() > deadline:
                bad = self.failing_health_checks()
                raise UploadFailed(f"vehicle not healthy after {timeout_s:.0f} s: {', '.join(bad) or 'unknown'} false")
            report_progress(progress, "health", 0, 1)
            clock.sleep(0.1)
        report_progress(progress, "health", 1, 1)

    def wait_armable(self, timeout_s: float) -> None:
        """Until the vehicle says it would arm in its current mode, at most ``timeout_s`` (s of
        the vehicle's clock).

        MAVSDK's ``health_all_ok`` does not cover arming: PX4 v1.14 sets SYS_STATUS's
        MAV_SYS_STATUS_PREARM_CHECK (MAVSDK's ``Health.is_armable``) when its health report allows
        arming in the current navigation state (``can_arm_mode_flags & (1 << nav_state)``,
        src/modules/mavlink/streams/SYS_STATUS.hpp), and its position checks hold a newly valid
        estimate on probation for 1 s (src/modules/commander/HealthAndArmingChecks/checks/
        estimatorCheck.cpp, ``checkPosVelValidity``). An ARM sent inside that second is DENIED.
        Raises UploadFailed naming the checks still false.
        """
        clock = self.clock
        deadline = clock.now_s() + timeout_s
        while not self.telemetry.health().is_armable:
            self.require_link("waiting for the vehicle's pre-arm checks")
            if clock.now_s() > deadline:
                bad = self.failing_health_checks()
                raise UploadFailed(f"vehicle not ready to arm after {timeout_s:.0f} s (its pre-arm checks fail: "
                                   f"{', '.join(bad)} false); nothing started")  # fmt: skip
            clock.sleep(clock.poll_s)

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

    def set_float_param(self, name: str, value: float) -> None:
        """PARAM_SET a REAL32 parameter (MAVSDK waits for the vehicle's PARAM_VALUE echo)."""
        from mavsdk.plugins.param.param import ParamError

        try:
            self.param.set_param_float(name, float(value))
        except ParamError as exc:
            raise UploadFailed(f"vehicle refused parameter {name} = {value:g} ({exc}); nothing sent") from None
        self._params = None  # re-read on the next check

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

    def boot_time_s(self) -> float:
        """The vehicle's own clock (s since its boot) as of its newest attitude message.

        PX4 stamps ATTITUDE_QUATERNION with ``time_boot_ms`` from ``hrt_absolute_time()``
        (src/modules/mavlink/streams/ATTITUDE_QUATERNION.hpp), which in SITL is the lockstep clock
        that the simulator sets (src/modules/simulation/simulator_sih/sih.cpp ``lockstep_loop``):
        on a loaded machine it runs slower than the wall clock. MAVSDK keeps the newest one.
        """
        return float(self.telemetry.attitude_quaternion().timestamp_us) * 1e-6

    def local_origin(self) -> tuple[Home, str]:
        """The WGS-84 point of the vehicle's local NED origin and where it came from.

        PX4's local frame (LOCAL_POSITION_NED, offboard setpoints) is about its EKF origin, which
        EKF2 (src/modules/ekf2) sets at its first good GPS fix and the MAVLink stream
        src/modules/mavlink/streams/GPS_GLOBAL_ORIGIN.hpp reports; the home position is set by
        commander when arming
        (src/modules/commander/HomePosition.cpp) and can sit away from it. MAVSDK asks for
        GPS_GLOBAL_ORIGIN with MAV_CMD_REQUEST_MESSAGE; a vehicle that does not answer (the
        built-in vehicle, whose local origin is its home) gives its home instead.
        """
        from mavsdk.plugins.telemetry.telemetry import TelemetryError

        try:
            o = self.telemetry.get_gps_global_origin()
            origin = Home(float(o.latitude_deg), float(o.longitude_deg), float(o.altitude_m))
            if all(math.isfinite(v) for v in (origin.lat_deg, origin.lon_deg, origin.alt_m)):
                return origin, "EKF origin (GPS_GLOBAL_ORIGIN)"
        except TelemetryError:
            pass
        return self.home(), "home (the vehicle sent no GPS_GLOBAL_ORIGIN)"


def upload_mission(vehicle: VehicleLink, items: list[MissionItem], progress: ProgressFn | None,
                   timeout_s: float) -> tuple[float, list[str]]:  # fmt: skip
    """Upload, download and compare; returns (upload seconds, differences). Raises UploadFailed."""
    from mavsdk.plugins.mission_raw.mission_raw import (
        MissionPlan,
        MissionRawError,
        MissionRawResult,
    )

    from .qgc_mavsdk import from_mavsdk_item, to_mavsdk_items

    check_mission_items(items)
    done = threading.Event()
    outcome: dict[str, MissionRawResult] = {}

    @called_from_c
    def on_progress(result, data, _ud) -> None:
        if result == MissionRawResult.NEXT:
            report_progress(progress, "upload", float(data.progress) * len(items), len(items))
            return
        outcome["result"] = result
        done.set()

    def cancel() -> None:
        """Cancel the transfer and wait for MAVSDK's last callback of it: the caller then closes
        the link, and ``Mavsdk.destroy()`` with that callback still to come crashed the process
        (SIGSEGV in mission_raw's ctypes callback, seen in a test run)."""
        vehicle.mission.cancel_mission_upload()
        if done.wait(2.0):
            time.sleep(0.05)  # let the callback that set it return into MAVSDK

    start = time.monotonic()
    deadline = start + timeout_s
    try:  # from the call on: MAVSDK's thread may report progress before the call returns
        vehicle.mission.upload_mission_with_progress_async(MissionPlan(to_mavsdk_items(items)), on_progress)
        while not done.wait(0.1):
            if vehicle.link_lost():
                cancel()
                raise UploadFailed(f"link to the vehicle at {vehicle.url} lost during the mission upload (no HEARTBEAT); "
                                   f"nothing started")  # fmt: skip
            if time.monotonic() > deadline:
                cancel()
                raise UploadFailed(f"mission upload did not finish within {timeout_s:.0f} s; nothing started")
    except (KeyboardInterrupt, Interrupted) as exc:  # MISSION_ACK CANCELLED: PX4 keeps its previous mission
        try:
            cancel()
        except MissionRawError:  # nothing to cancel (the transfer ended as the interrupt came)
            done.wait(2.0)
        if outcome.get("result") == MissionRawResult.SUCCESS:
            exc.action = "mission uploaded to the vehicle, not started (the interrupt came as it ended)"
        else:
            exc.action = "mission upload cancelled, nothing started (the vehicle keeps its previous mission)"
        raise
    upload_s = time.monotonic() - start
    result = outcome["result"]
    if result != MissionRawResult.SUCCESS:
        raise UploadFailed(_refusal_message(result, len(items)))
    report_progress(progress, "upload", len(items), len(items))
    try:
        back = [from_mavsdk_item(i) for i in vehicle.mission.download_mission()]
    except MissionRawError as exc:
        raise UploadFailed(f"mission uploaded but reading it back failed ({exc.result.name}); mission not started") from None
    report_progress(progress, "verify", 1, 1)
    return upload_s, items_match(items, back)


def _refusal_message(result, count: int) -> str:
    name = getattr(result, "name", str(result))
    if name == "TOO_MANY_MISSION_ITEMS":
        return f"vehicle refused the mission: {count} items exceed its mission capacity (TOO_MANY_MISSION_ITEMS); nothing started"
    if name == "TIMEOUT":  # PX4 v1.14 sends its final MISSION_ACK once: when only that is lost it
        # holds the new mission (50 seeds at 20 % loss: docs/reference/builtin-vehicle.md)
        return (f"link to the vehicle lost during the mission upload ({name}); nothing started; the "
                "vehicle holds its previous mission, or the new one if only its final MISSION_ACK was "
                "lost: read it back (QGroundControl, or upload again) before flying")
    if name in ("TRANSFER_CANCELLED", "NO_SYSTEM"):
        return f"link to the vehicle lost during the mission upload ({name}); nothing started, the vehicle keeps its previous mission"
    return f"vehicle refused the mission upload ({name}); nothing started"




def clear_quietly(vehicle: VehicleLink) -> None:
    """Clear the vehicle's mission, ignoring a failure (used after a read-back mismatch)."""
    from mavsdk.plugins.mission_raw.mission_raw import MissionRawError

    try:
        vehicle.mission.clear_mission()
    except MissionRawError:
        pass
