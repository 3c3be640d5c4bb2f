"""One plan flown on real PX4 SITL (none_iris) through ``flatuav hil`` in lockstep, simulated clock.
Frames: PX4 local NED about its EKF origin (the plan shifted into it from ``task.home``), body FRD;
PX4's lockstep clock (s).
"""

from __future__ import annotations

import collections
import itertools
import math
import shutil
import threading
import time
from collections.abc import Callable, Collection
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flatuav.errors import FlatuavError, InputError, Interrupted, VehicleError

from .builtin_flight import autopilot_limits  # one home for the plan -> MPC_* bounds

#: PX4 parameters set for the grasp on top of the plan's MPC_* limits (see the README, "With real
#: PX4": each was measured; PX4 v1.14 src/modules/mc_pos_control/mc_pos_control_params.c).
PX4_TUNING: dict[str, float] = {
    "THR_MDL_FAC": 1.0,  # our motors give T = T_max u^2 (hil/bridge/motors.py); PX4 assumed linear
    "EKF2_GPS_DELAY": 0.0,  # our HIL_GPS has no latency; PX4's default 110 ms skews its estimate
    "MPC_XY_VEL_MAX": 8.0,  # the cap is on feed-forward + position correction (PositionControl)
    "MPC_XY_P": 1.8, "MPC_XY_VEL_P_ACC": 4.0, "MPC_Z_P": 1.5, "MPC_Z_VEL_P_ACC": 8.0,
    "MC_ROLL_P": 9.0, "MC_PITCH_P": 9.0,
}
CLIMB_SPEED_M_S = 1.5  # take-off ramp to the plan's first point, m/s
#: Simulated s the pilot holds the first point after the climb; the plan's clock starts there,
#: always (a fixed step of PX4's clock: the same flight at any speed and any load). A rule that
#: waited until PX4's estimate had settled, checked on MAVSDK's telemetry, started the same gale
#: 11 s apart in two flights (43.6 s and 54.6 s simulated): that telemetry trails PX4's clock by a
#: varying number of steps, so a check near its threshold passed or failed by chance.
SETTLE_HOLD_S = 2.5
SETTLE_WINDOW_S = 1.0  # the settle error: PX4's estimate averaged over the hold's last second ...
SETTLE_M = 0.05  # ... beyond this from the first point (or faster than SETTLE_SPEED_M_S), a note
SETTLE_SPEED_M_S = 0.1
SETTLE_GIVE_UP_M = 0.5  # ... beyond this, the take-off failed (the plan is not flown)
#: Simulated s after lockstep began (PX4's outputs running) before which the pilot does not start
#: the take-off; it starts on the next whole second of PX4's clock after that (lockstep begins a
#: few steps later or earlier from one PX4 boot to the next): a fixed step, however long PX4's
#: boot, health checks and parameters took in wall time. It must come after them: EKF2 is
#: healthy on our sensors about 6 s after lockstep begins (noticed on the wall clock while the
#: clock runs freely, so a little later the faster it runs), then the EKF origin and each
#: parameter take REQUEST_ALLOW_S: the grasp's 13 parameters ended at 12.7 s, past the 12 s first
#: chosen, which made the take-off's step depend on speed.
TAKE_OFF_AFTER_LOCKSTEP_S = 20.0
#: Simulated s PX4 gets to answer a command or a parameter set (it answers within a few of its
#: 4 ms steps; MAVSDK retries after 1 s of wall time, which PX4's frozen clock would not see).
REQUEST_ALLOW_S = 0.5
#: A DENIED arm is asked again ARM_RETRY_S simulated later, until ARM_GIVE_UP_S after the first:
#: PX4 decides on its own clock, so the arm's step is PX4's answer, never how soon MAVSDK's
#: telemetry said "armable" (with 1.5 m of GPS noise, 1.2 s after OFFBOARD began).
ARM_RETRY_S = 0.5
ARM_GIVE_UP_S = 10.0


class Px4FlightFailed(VehicleError):
    """What PX4 did in flight ended it: a failsafe (PX4 left OFFBOARD or disarmed in the air), a
    take-off that did not reach the plan's first point, a refusal to land after the plan. A flight
    result, not an infrastructure failure (exit code 3 like every vehicle failure)."""


class Px4SimBudgetExceeded(VehicleError):
    """The run used up its simulated-time budget (every stage has a tighter limit of its own)."""


@dataclass
class Px4Flight:
    """What a PX4 flight gave: PX4's ULog, the plant's MCAP and the timing (simulated s).

    ``failure`` is the exception that ended the run early (None: the plan was flown; see
    :func:`run_px4_flight`), ``stage`` how far it got, ``said`` PX4's own last warnings
    (STATUSTEXT of WARNING severity or worse), ``console`` PX4's console output.
    """

    ulog: Path | None
    mcap: Path
    plan_start_s: float  # bridge time at which the plan's t = 0 setpoint was sent
    plan_end_s: float
    sim_s: float  # simulated time of the whole run
    wall_s: float
    landed: bool
    settle_error_m: float  # PX4's estimate's distance to the first point when the plan started (m)
    params: dict[str, float] = field(default_factory=dict)
    #: Where the plan's home sits in PX4's local frame (its EKF origin, GPS_GLOBAL_ORIGIN), NED m:
    #: every setpoint was shifted by it. EKF2 takes its origin's altitude from its height estimate
    #: when GPS first passes its checks, so it lands a few cm off the home (-1.5 to +6.0 cm seen).
    plan_offset_ned_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    notes: list[str] = field(default_factory=list)
    instance: int = -1
    console: Path | None = None
    said: list[str] = field(default_factory=list)
    stage: str = "starting"
    failure: BaseException | None = None
    #: For each offboard setpoint that moved (take-off ramp, plan): how much later than meant it
    #: reached PX4, on PX4's lockstep clock (s; 0 = read before the step it was sent for). From
    #: the bridge's relay, which sees PX4 read it (:mod:`flatuav.hil.bridge.relay`).
    setpoint_lateness_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    hold_clock: bool = True
    #: Whether the plan's acceleration setpoints carried the drag feed-forward (see
    #: :func:`run_px4_flight`'s ``drag_feedforward``).
    drag_feedforward: bool = False
    #: The MAVLink links PX4 ran (:func:`run_px4_flight`'s ``mavlink_links``) and, when one of them
    #: was the GCS link, (the UDP port PX4 listened on, the UDP port it sent to) for QGroundControl.
    mavlink_links: tuple[str, ...] = ()
    gcs_link_ports: tuple[int, int] | None = None

    @property
    def rate(self) -> float:
        """Lockstep rate: simulated seconds per wall second."""
        return self.sim_s / self.wall_s if self.wall_s > 0 else float("nan")


def free_px4_instance() -> int:
    """An instance 1..9 with free ports (PX4's px4-rc.mavlink sends every instance above 9 to the
    same UDP 14549, so those cannot be told apart without a port map of their own)."""
    from flatuav.hil.bridge.px4_process import free_instance

    return free_instance(1, 9)


#: Instances tried for a run with its own port map (``own_ports``): above PX4's 0..9 so that
#: runs with PX4's own ports (tests, ``flatuav hil``) keep theirs.
OWN_PORTS_INSTANCES = (10, 250)


def fly_on_px4(plan: Any, px4_dir: Path, out: Path, arm_trajectory: Any | None = None,
               params: dict[str, float] | None = None, instance: int | None = None,
               speed: float = 0.0, progress: Callable[[str, float, float], None] | None = None,
               timeout_s: float = 600.0, accel_lead_s: float = 0.0, drag_feedforward: bool | None = None,
               **options: Any) -> Px4Flight:
    """Start PX4 SITL + the bridge, fly ``plan`` offboard, land, and collect both logs.

    :func:`run_px4_flight` (same parameters), raising the run's failure after the logs are
    collected.

    Raises
    ------
    VehicleError
        PX4 did not connect, stopped, refused a command, or a stage timed out (the message says
        which and what was reached, and ends with what PX4 said); :class:`Px4FlightFailed` when
        PX4 itself ended the flight.
    """
    flight = run_px4_flight(plan, px4_dir, out, arm_trajectory, params, instance, speed, progress,
                            timeout_s, accel_lead_s, drag_feedforward=drag_feedforward, **options)
    if flight.failure is not None:
        raise flight.failure
    return flight


def run_px4_flight(
    plan: Any,
    px4_dir: Path,
    out: Path,
    arm_trajectory: Any | None = None,
    params: dict[str, float] | None = None,
    instance: int | None = None,
    speed: float = 0.0,
    progress: Callable[[str, float, float], None] | None = None,
    timeout_s: float = 600.0,
    accel_lead_s: float = 0.0,
    conditions: Any | None = None,
    own_ports: bool = False,
    sim_timeout_s: float | None = None,
    cancel: threading.Event | None = None,
    vehicle: Any | None = None,
    hold_clock: bool = True,
    drag_feedforward: bool | None = None,
    mavlink_links: Collection[str] | None = None,
) -> Px4Flight:
    """One flight of ``plan`` on real PX4 SITL (none_iris) flying our plant through ``flatuav hil``
    in lockstep; what happened is returned, not raised (``failure``).

    Parameters
    ----------
    plan:
        :class:`flatuav.planning.plan_io.Plan` (local NED about ``task.home``).
    px4_dir:
        A ``px4_sitl_default`` build folder or a PX4-Autopilot tree.
    out:
        The run's folder: ``px4_offboard.ulg`` (PX4's own log), ``flight_px4.mcap`` (the plant,
        with ground truth), ``px4_console.log``; PX4 works in ``out/px4`` (removed at the end).
    arm_trajectory:
        :class:`flatuav.hil.vehicle.arm_driver.ArmTrajectory` the arm follows from the plan's t = 0.
    params:
        PX4 parameters set before arming: a Python ``int`` is set as INT32, anything else as REAL32.
    instance:
        PX4 instance (default: a free one, 1..9 with PX4's ports, from 10 up with ``own_ports``).
    speed:
        Bridge pacing, simulated s per wall s (0: as fast as PX4 answers).
    progress:
        ``progress(stage, done, total)`` in simulated seconds.
    timeout_s:
        Wall-clock watchdog of the whole run, s (behind the simulated-time limits).
    accel_lead_s:
        Send each setpoint's acceleration feed-forward this much ahead of its position and
        velocity (s): PX4 turns acceleration into tilt through its attitude loop, which lags.
    drag_feedforward:
        Ask PX4 for the plan's acceleration minus the drag acceleration the vehicle model predicts
        at the plan's velocity through still air (:func:`flatuav.hil.aero.expected_drag_acceleration_ned`,
        the plan's own vehicle), so that PX4's thrust carries the drag (see Notes). ``None``
        (default): on when the plant applies drag (``conditions.drag_on``: the simulated vehicle
        has drag whenever the air moves, or with ``aero_drag = True``), off for the drag-free
        nominal plant. The wind itself is never known to the pilot.
    conditions:
        :class:`flatuav.hil.conditions.FlightConditions` of the plant and sensors (None: nominal).
    own_ports:
        Give PX4 UDP ports of its own (:func:`flatuav.hil.bridge.px4_process.mavlink_port_map`),
        so that any number of instances (also above 9) run at once without crossing.
    sim_timeout_s:
        Simulated-time budget of the whole run (default: the plan's duration + 400 s); each stage
        has its own tighter limit in simulated time (health 180 s, arming 10 s per attempt,
        settling 30 s, landing 60 s).
    cancel:
        Set it to end the run at its next check (cooperative cancellation).
    vehicle:
        The plant's vehicle (:class:`flatuav.planning.vehicle.VehicleParams` or a TOML path;
        default: the plan's own vehicle block, else the default vehicle).
    hold_clock:
        The bridge holds PX4's lockstep clock at each setpoint's time until PX4 has read that
        setpoint (see Notes). ``False``: the pilot chases the clock as it runs (for measuring
        what the hold prevents).
    mavlink_links:
        The MAVLink links PX4 starts (:data:`flatuav.hil.bridge.px4_process.MAVLINK_LINKS`);
        default :data:`~flatuav.hil.bridge.px4_process.FLIGHT_LINKS`, the API link alone, which
        the pilot uses: PX4's GCS, payload and gimbal links encode their streams on every step
        whether or not anyone listens. Add ``"gcs"`` to watch the flight in QGroundControl
        (``Px4Flight.gcs_link_ports`` says where).

    Returns
    -------
    Px4Flight
        With ``failure`` None when the plan was flown (``landed`` says whether PX4 landed and
        disarmed after it), else the exception that ended the run: :class:`Px4FlightFailed`
        (PX4's failsafe, take-off not completed), :class:`Px4SimBudgetExceeded`, or a
        :class:`VehicleError` for everything else (PX4 or the bridge stopped, a refusal, the
        watchdog). ``KeyboardInterrupt`` and :class:`flatuav.errors.Interrupted` are re-raised
        after the cleanup; :class:`InputError` (a bad build, unknown links or none for the
        pilot) is raised before anything starts.

    Notes
    -----
    Frames: setpoints are PX4 local NED about its EKF origin (GPS_GLOBAL_ORIGIN): the plan is shifted
    from its ``task.home`` (= the bridge's home, where the plant starts) into it, which moves it by
    a few cm vertically (``Px4Flight.plan_offset_ned_m``); body FRD. Times are PX4's lockstep clock
    (the bridge's ``t_s``).
    PX4 is started from the calling thread with PR_SET_PDEATHSIG and dies with it; its process
    group is stopped at the end whatever happened.

    The client cannot fall behind PX4's clock: MAVSDK talks to PX4 through the bridge's relay
    (:mod:`flatuav.hil.bridge.relay`, on the run's own API-link ports with ``own_ports``), and with
    ``hold_clock`` the pilot asks the bridge to stop before the HIL_SENSOR of each setpoint's time
    (:meth:`HilBridge.run_until`) and to start again only once PX4 has read the setpoint. At 10x
    real time a step is 0.4 ms of wall time, less than a Python thread, MAVSDK and PX4's MAVLink
    receiver take to pass a setpoint on, so without the hold the setpoints land steps late by an
    amount that depends on the machine's load (:attr:`Px4Flight.setpoint_lateness_s` measures it).
    Blocking MAVSDK calls (commands, parameters, the EKF origin) are read by PX4 on a known step
    and answered within REQUEST_ALLOW_S simulated; the take-off starts on the whole second of
    PX4's clock after TAKE_OFF_AFTER_LOCKSTEP_S from when lockstep began, the arm on PX4's answer
    and the plan SETTLE_HOLD_S after the climb (:meth:`_Pilot.take_off_to`): no step of the flight
    follows MAVSDK's telemetry, which trails PX4's clock by a varying number of steps, so the same
    flight is flown at any speed and any load.

    Drag feed-forward: PX4 v1.14 adds the offboard acceleration to its velocity PID's output
    (``src/modules/mc_pos_control/PositionControl/PositionControl.cpp``, ``_velocityControl``:
    ``acc_sp = acc_ff + K_v (v_sp - v) + integral - K_d dv/dt`` with ``v_sp = v_ff + K_p (p_sp - p)``)
    and turns it into thrust with no drag term (``_accelerationControl``: tilt from
    ``(-a_x, -a_y, g)``, collective thrust ``(a_z - g) T_hover / g``), so drag is corrected only
    once it has made a velocity and position error (the integral catches up over seconds). The
    setpoint reaches it unchanged: ``mavlink_receiver.cpp`` (``handle_message_set_position_target_local_ned``)
    copies SET_POSITION_TARGET_LOCAL_NED's afx/afy/afz into ``trajectory_setpoint.acceleration``,
    which ``MulticopterPositionControl`` passes to ``PositionControl::setInputSetpoint``; in
    OFFBOARD no flight task publishes one over it (``src/modules/flight_mode_manager/
    FlightModeManager.cpp``, ``start_flight_task``: no task matches, ``switchTask(None)``).
    PX4's own log shows it: its ``trajectory_setpoint.acceleration`` is what the pilot sent
    (``tests/campaign/test_campaign_px4.py``). Asking for ``a - d`` makes the thrust carry the drag
    ``d`` before any error builds up; the feed-forward is the plan's only, the take-off ramp and
    the holds are sent without it.
    """
    from flatuav.firmware_bridge.offboard import offboard_stream
    from flatuav.geodesy import PX4_SITL_HOME, geodetic_to_ned
    from flatuav.hil.bridge.px4_process import FLIGHT_LINKS, Px4Process, check_links, px4_binary
    from flatuav.hil.bridge.relay import PILOT_UNREAD_STREAMS

    px4_binary(Path(px4_dir))  # InputError before anything starts
    links = check_links(FLIGHT_LINKS if mavlink_links is None else mavlink_links)
    if "api" not in links:
        raise InputError(f"mavlink_links {', '.join(links) or '(none)'}: a flight needs PX4's API link "
                         f"(\"api\"): the pilot's MAVSDK talks to PX4 through it")
    out.mkdir(parents=True, exist_ok=True)
    mcap = out / "flight_px4.mcap"
    mcap.unlink(missing_ok=True)
    geo = plan.task.home if plan.task.home is not None else PX4_SITL_HOME
    if vehicle is None:
        vehicle = getattr(plan, "vehicle", None)
    bridge = _reserve_bridge(instance, Path(px4_dir) if own_ports else None, speed, geo, mcap,
                             conditions, vehicle, links)
    # the pilot's MAVSDK is not sent the streams it never reads (PX4 still sends them all)
    bridge.relay.not_for_client = PILOT_UNREAD_STREAMS
    flight = Px4Flight(None, mcap, math.nan, math.nan, 0.0, 0.0, False, math.nan,
                       instance=bridge.cfg.instance, hold_clock=hold_clock)
    wall0 = time.monotonic()
    errors: list[BaseException] = []
    thread = None
    link = None
    pilot = None
    stream = offboard_stream(plan)
    sim_limit = (float(plan.duration_s) + 400.0) if sim_timeout_s is None else float(sim_timeout_s)
    interrupt: BaseException | None = None
    try:
        shutil.rmtree(out / "px4", ignore_errors=True)
        bridge.px4 = Px4Process(Path(px4_dir), bridge.cfg.instance, bridge.port, 10016,
                                workdir=out / "px4", mavlink_ports=bridge.cfg.mavlink_ports,
                                die_with_thread=True, mavlink_links=links)
        flight.mavlink_links = links
        flight.gcs_link_ports = bridge.px4.gcs_link_ports

        def serve() -> None:
            try:
                bridge.run()
            except BaseException as exc:  # re-raised in the flying thread below
                errors.append(exc)

        thread = threading.Thread(target=serve, name="flatuav-hil", daemon=True)
        thread.start()
        deadline = wall0 + timeout_s
        while bridge.stats.lockstep_started_s is None:  # PX4 started and in lockstep, or why not
            if errors or not thread.is_alive():
                raise VehicleError(f"flatuav hil: {str(errors[0]) if errors else 'stopped'}"
                                   .splitlines()[0])
            if time.monotonic() > deadline:
                raise VehicleError("PX4 did not start lockstep with flatuav hil in time")
            if cancel is not None and cancel.is_set():
                raise VehicleError("run cancelled")
            time.sleep(0.1)
        from flatuav.firmware_bridge.upload_link import VehicleLink

        flight.stage = "connecting"
        link = VehicleLink(bridge.relay.client_url, 90.0, None)  # through the bridge's relay
        pilot = _Pilot(bridge, link, errors, deadline, progress, sim_limit, cancel, hold_clock)
        flight.stage = "health"
        pilot.wait_health(180.0)
        # PX4's local frame is about its EKF origin, not the plan's home: shift the plan into it,
        # as `flatuav upload` does (firmware_bridge/upload_flight.py fly_offboard)
        origin, _ = pilot.request(link.local_origin, "asking PX4 for its EKF origin")
        flight.plan_offset_ned_m = geodetic_to_ned(geo.lat_deg, geo.lon_deg, geo.alt_m, origin, "px4")
        climb_s = climb_duration_s(stream.position_ned_m[0])  # from the plan's home, not PX4's origin
        stream = stream.shifted(flight.plan_offset_ned_m)
        flight.stage = "parameters"
        for name, value in (params or {}).items():
            pilot.request(lambda name=name, value=value: _set_param(link, name, value),
                          f"setting {name}")
        flight.params = dict(params or {})
        flight.stage = "take-off"
        # the flight starts at the same step of PX4's clock however fast the bridge ran until
        # here (health and parameters took wall time): same estimator state, same flight
        take_off_s = math.ceil(bridge.stats.lockstep_started_s + TAKE_OFF_AFTER_LOCKSTEP_S)
        if bridge.t_s > take_off_s:  # the flight then starts on another step than its others
            flight.notes.append(f"PX4's health checks and parameters took until {bridge.t_s:.2f} s "
                                f"simulated, past the take-off time ({take_off_s:g} s): the take-off "
                                f"started late, and flights of the same run may differ")
        pilot.wait_sim_until(take_off_s, "waiting for the take-off time")
        flight.settle_error_m = pilot.take_off_to(stream.position_ned_m[0], float(stream.yaw_rad[0]), climb_s)
        flight.notes.extend(pilot.notes)
        if arm_trajectory is not None:
            bridge.follow_arm(arm_trajectory)
        flight.plan_start_s = bridge.t_s
        flight.stage = "plan"
        if drag_feedforward is None:
            drag_feedforward = conditions is not None and conditions.drag_on
        flight.drag_feedforward = bool(drag_feedforward)
        pilot.stream(stream, accel_lead_s, plan_drag_acceleration(plan, stream) if drag_feedforward else None)
        flight.plan_end_s = bridge.t_s
        flight.stage = "hold"
        pilot.hold(stream.position_ned_m[-1], float(stream.yaw_rad[-1]), 2.0, watch=True)
        flight.stage = "landing"
        flight.landed = pilot.land()
        flight.stage = "done"
    except (KeyboardInterrupt, Interrupted) as exc:
        interrupt = exc
    except FlatuavError as exc:
        if not isinstance(exc, InputError | VehicleError):
            exc = VehicleError(str(exc))
        flight.failure = exc
    except Exception as exc:  # MAVSDK's own errors: one line naming the stage
        flight.failure = VehicleError(f"PX4 flight failed while {flight.stage}: "
                                      f"{type(exc).__name__}: {exc}".splitlines()[0])
    finally:
        bridge.release()  # PX4 runs freely again: nothing waits for the pilot any more
        if link is not None:  # PX4's own last warnings (STATUSTEXT), e.g. a failsafe: the why
            flight.said = link.said_since(wall0, most=8)
            if flight.failure is not None:
                link.quote_what_it_said(flight.failure, wall0, "PX4")
            link.close()
        if pilot is not None and bridge.relay is not None:
            flight.setpoint_lateness_s = pilot.lateness_s(bridge.relay.stats.setpoints_read)
        if bridge.stats.nudges_s:
            times = ", ".join(f"{t:.2f}" for t in bridge.stats.nudges_s[:5])
            flight.notes.append(f"PX4 fell silent {len(bridge.stats.nudges_s)} time(s) while its clock was "
                                f"held for it (t = {times}{' ...' if len(bridge.stats.nudges_s) > 5 else ''} s "
                                f"simulated): the bridge let the clock on one step each time, so a setpoint "
                                f"acted one step later than meant each time")
        flight.sim_s = bridge.t_s
        bridge.stop()
        if thread is not None:
            thread.join(30.0)
        else:
            bridge.close()
        px4 = bridge.px4
        if px4 is not None:
            px4.stop()
            logs = px4.ulogs()
            if logs:
                flight.ulog = out / "px4_offboard.ulg"
                shutil.copyfile(logs[-1], flight.ulog)
            flight.console = out / "px4_console.log"
            shutil.copyfile(px4.log_path, flight.console)
            shutil.rmtree(px4.workdir, ignore_errors=True)
        flight.wall_s = time.monotonic() - wall0
    if interrupt is not None:
        raise interrupt
    if flight.failure is None and errors and not isinstance(errors[0], SystemExit):
        flight.failure = VehicleError(f"flatuav hil: {errors[0]}".splitlines()[0])
    return flight


def climb_duration_s(first_point_ned_m: np.ndarray) -> float:
    """Simulated s of the take-off's minimum-jerk climb from the ground at home to the plan's
    first point (NED m about home): its peak speed is CLIMB_SPEED_M_S (a minimum-jerk ramp peaks
    at 1.875 times its mean speed), at least 3 s, in whole 20 ms setpoint steps.

    From the plan, not from PX4's estimate of where the vehicle stands: the climb then takes the
    same steps in every flight of the plan (under GPS noise the estimate on the ground is off by
    up to metres, and a millimetre's change of it added or removed a setpoint step)."""
    distance_m = float(np.linalg.norm(np.asarray(first_point_ned_m, dtype=float)))
    return max(3.0, math.ceil(1.875 * distance_m / CLIMB_SPEED_M_S / 0.02 - 1e-9) * 0.02)


def plan_drag_acceleration(plan: Any, stream: Any) -> np.ndarray:
    """The drag acceleration (NED m/s^2, per setpoint of ``stream``) the plan's vehicle (else the
    default vehicle) feels flying the stream's velocity and acceleration through still air: the
    pilot knows its vehicle, not the wind (:func:`flatuav.hil.aero.expected_drag_acceleration_ned`)."""
    from flatuav.hil.aero import expected_drag_acceleration_ned
    from flatuav.planning.vehicle import load_vehicle

    vehicle = getattr(plan, "vehicle", None) or load_vehicle()
    return expected_drag_acceleration_ned(stream.velocity_ned_m_s, stream.acceleration_ned_m_s2, vehicle,
                                          stream.yaw_rad)


def _reserve_bridge(instance: int | None, own_ports_of: Path | None, speed: float, home: Any, mcap: Path,
                    conditions: Any, vehicle: Any, links: Collection[str] | None = None):
    """A bridge listening on TCP 4560 + N for a free PX4 instance N (the bound port is the
    reservation: a second run on this machine cannot get the same N), relaying PX4's API link
    (on the ports of its own map, from the build ``own_ports_of``, when given)."""
    from flatuav.hil.bridge import BridgeConfig, HilBridge
    from flatuav.hil.bridge.px4_process import free_instance, instance_in_use, mavlink_port_map
    from flatuav.hil.bridge.server import BridgeError
    from flatuav.hil.conditions import FlightConditions

    own_ports = own_ports_of is not None

    def make(n: int):
        ports = mavlink_port_map(own_ports_of, links) if own_ports_of is not None else None
        return HilBridge(BridgeConfig(instance=n, speed=speed, home=home, record=mcap, connect_timeout_s=90.0,
                                      vehicle=vehicle, offboard_relay=True, mavlink_ports=ports,
                                      conditions=conditions if conditions is not None else FlightConditions()))

    if instance is not None:
        return make(instance)
    first, last = OWN_PORTS_INSTANCES if own_ports else (1, 9)
    for n in range(first, last + 1):
        if instance_in_use(n):
            continue
        if not own_ports:

            try:
                if free_instance(n, n) != n:
                    continue
            except VehicleError:
                continue
        try:
            return make(n)
        except BridgeError:  # its TCP port is taken: another run has it
            continue
    raise VehicleError(f"no free PX4 instance in {first}..{last} (TCP 4560 + N taken or a PX4 runs as N)")


def _set_param(link: Any, name: str, value: float | int) -> None:
    """PARAM_SET through MAVSDK: a Python int as INT32, anything else as REAL32."""
    if isinstance(value, int) and not isinstance(value, bool):
        from mavsdk.plugins.param.param import ParamError

        try:
            link.param.set_param_int(name, int(value))
        except ParamError as exc:
            raise VehicleError(f"PX4 refused parameter {name} = {value} ({exc})") from None
    else:
        link.set_float_param(name, float(value))


class _Pilot:
    """Offboard setpoints sent on the bridge's simulated clock (one MAVSDK link)."""

    def __init__(self, bridge: Any, link: Any, errors: list, deadline: float,
                 progress: Callable[[str, float, float], None] | None,
                 sim_limit_s: float = math.inf, cancel: threading.Event | None = None,
                 hold_clock: bool = True) -> None:
        self.bridge, self.link, self.errors, self.deadline = bridge, link, errors, deadline
        self.progress = progress
        self.sim_limit_s, self.cancel = sim_limit_s, cancel
        self.hold_clock = hold_clock and bridge.relay is not None
        self.seen_armed = self.seen_offboard = False
        self.notes: list[str] = []
        self._meant_s: float | None = None  # simulated time the next setpoint is meant for
        self._unread: tuple[float, float, float] | None = None  # sent, not yet waited for
        self.sent: list[tuple[float | None, tuple[float, float, float]]] = []  # (meant s, NED m)

    def _check(self, doing: str) -> None:
        if self.errors:
            raise VehicleError(f"flatuav hil stopped while {doing}: "
                               f"{str(self.errors[0]).splitlines()[0]}")
        if time.monotonic() > self.deadline:
            raise VehicleError(f"PX4 flight timed out while {doing} (t = {self.bridge.t_s:.1f} s "
                               f"simulated; wall-clock watchdog)")
        if self.bridge.t_s > self.sim_limit_s:
            raise Px4SimBudgetExceeded(f"PX4 flight used up its {self.sim_limit_s:.0f} s of simulated "
                                       f"time while {doing}")
        if self.cancel is not None and self.cancel.is_set():
            raise VehicleError(f"run cancelled while {doing}")
        # No MAVSDK heartbeat check: PX4 sends HEARTBEAT at 1 Hz of *simulated* time, so on a
        # loaded machine MAVSDK's 3 s wall-clock timeout fires while the link is fine; the bridge
        # (lockstep) is the judge of PX4 being alive.

    def wait_health(self, timeout_sim_s: float) -> None:
        """Until PX4 reports every health check ok (EKF2 converged on our HIL sensors), at most
        ``timeout_sim_s`` of simulated time (EKF2 converges on PX4's lockstep clock)."""
        limit = self.bridge.t_s + timeout_sim_s
        self._free()  # EKF2 converges on PX4's clock: let it run
        while not self.link.telemetry.health_all_ok():
            self._check("waiting for PX4's health (EKF2, sensors)")
            if self.bridge.t_s > limit:
                bad = self.link.failing_health_checks()
                raise VehicleError(f"PX4 not healthy after {timeout_sim_s:.0f} s simulated: "
                                   f"{', '.join(bad) or 'unknown'} false")
            time.sleep(0.1)
        self.wait_armable("Hold", 30.0)

    def check_flying(self, doing: str) -> None:
        """Px4FlightFailed when PX4 has disarmed or left OFFBOARD (its failsafe took over).

        Only a change counts: MAVSDK's armed state and flight mode follow PX4's HEARTBEAT (1 Hz
        of simulated time), so just after ARM and OFFBOARD they can still read the old ones."""
        from mavsdk.plugins.telemetry.telemetry import FlightMode

        armed = self.link.telemetry.armed()
        if armed:
            self.seen_armed = True
        elif self.seen_armed:
            raise Px4FlightFailed(f"PX4 disarmed while {doing} (t = {self.bridge.t_s:.1f} s simulated)")
        mode = self.link.telemetry.flight_mode()
        if mode == FlightMode.OFFBOARD:
            self.seen_offboard = True
        elif self.seen_offboard:
            raise Px4FlightFailed(f"PX4 left OFFBOARD for {FlightMode(mode).name} while {doing} "
                                  f"(t = {self.bridge.t_s:.1f} s simulated; a failsafe)")

    def wait_armable(self, mode: str, timeout_sim_s: float) -> None:
        """Until PX4 says it would arm in its current mode (SYS_STATUS MAV_SYS_STATUS_PREARM_CHECK,
        MAVSDK ``Health.is_armable``; see :meth:`VehicleLink.wait_armable` for PX4's rule and its
        1 s probation of a new position estimate), at most ``timeout_sim_s`` simulated. Before the
        take-off time only: its step follows MAVSDK's telemetry."""
        limit = self.bridge.t_s + timeout_sim_s
        while not self.link.telemetry.health().is_armable:
            self._wait_sim(self.bridge.t_s + 0.02, f"waiting for PX4's pre-arm checks in {mode}")
            if self.bridge.t_s > limit:
                raise VehicleError(f"PX4 would not arm in {mode} after {timeout_sim_s:.0f} s simulated "
                                   f"(its pre-arm checks fail; px4_console.log and the ULog's events say which)")

    def _wait_sim(self, t_s: float, doing: str) -> None:
        """Until the bridge's clock reaches ``t_s``; with the hold, the bridge stops there (and
        first waits for PX4 to read the setpoint sent since the last wait)."""
        if self.hold_clock:
            self.bridge.run_until(t_s, self._unread)
        self._unread = None
        while not self.bridge.wait_until(t_s, 0.05):
            self._check(doing)
        # with the hold the clock is already there: the budgets and the cancel flag are still
        # looked at on every wait (else a held flight never saw them until it landed)
        self._check(doing)
        dt = self.bridge.dt_s  # meant for the step at or after t_s (where the hold stops)
        self._meant_s = math.ceil(t_s / dt - 1e-6) * dt

    def wait_sim_until(self, t_s: float, doing: str) -> None:
        """Until PX4's clock reaches ``t_s`` (held there with the hold); at once if it has."""
        self._wait_sim(max(t_s, self.bridge.t_s + 1e-6), doing)

    def _free(self) -> None:
        """Before a wait on the wall clock or a blocking MAVSDK call: PX4 answers on its own
        clock, so it must run."""
        self.bridge.release()
        self._meant_s = None  # a setpoint sent now is meant for no step in particular

    def request(self, call: Callable[[], Any], doing: str) -> Any:
        """Run a blocking MAVSDK request (a command, a parameter set, a message request) so that
        PX4 reads it on this step and its answer comes within REQUEST_ALLOW_S simulated: with the
        hold, PX4's clock waits here until PX4 has read the request, runs on to REQUEST_ALLOW_S
        later (PX4 answers on its own clock meanwhile) and stops there, so what follows starts on
        a known step."""
        relay = self.bridge.relay
        if not self.hold_clock:
            self._free()
            return call()
        if self._unread is not None:  # PX4 reads the last setpoint first
            self._wait_sim(self.bridge.t_s + 1e-6, doing)
        until = self.bridge.t_s + REQUEST_ALLOW_S
        read_before = relay.stats.requests_read
        self.bridge.run_until(until, after_request=read_before)
        try:
            result = call()
        finally:
            if relay.stats.requests_read <= read_before:
                # answered without PX4 reading a request (MAVSDK had it, or failed before
                # sending): nothing to wait for, or the clock would stand still
                self.bridge.run_until(until, after_request=-1)
            self._unread = None
            self._wait_sim(until, doing)
        return result

    def lateness_s(self, read: list[tuple[float, float, float, float, float]]) -> np.ndarray:
        """How much later than meant each moving setpoint reached PX4 (s of PX4's clock), from the
        relay's record ``read`` of what PX4 read when (:class:`~flatuav.hil.bridge.relay.RelayStats`)."""
        import struct

        f32 = struct.Struct("<3f")
        late, j, previous = [], 0, None
        for meant_s, xyz in self.sent:
            want = f32.unpack(f32.pack(*xyz))
            moved = want != previous
            previous = want
            while j < len(read) and read[j][:3] != want:
                j += 1
            if j == len(read):
                break
            # a repeat of the same point could match MAVSDK's own resend of it; one sent while
            # the bridge ran freely (before a wait) was meant for no step
            if moved and meant_s is not None:
                late.append(read[j][4] - (meant_s - self.bridge.dt_s))
        return np.round(np.asarray(late, dtype=float), 6)

    def position(self) -> np.ndarray:
        p = self.link.telemetry.position_velocity_ned()
        return np.array([p.position.north_m, p.position.east_m, p.position.down_m,
                         p.velocity.north_m_s, p.velocity.east_m_s, p.velocity.down_m_s])

    def send(self, p: np.ndarray, v: np.ndarray, a: np.ndarray, yaw_rad: float) -> None:
        from mavsdk.plugins.offboard.offboard import AccelerationNed, PositionNedYaw, VelocityNedYaw

        yaw = math.degrees(yaw_rad)
        self.link.offboard.set_position_velocity_acceleration_ned(
            PositionNedYaw(*(float(c) for c in p), yaw), VelocityNedYaw(*(float(c) for c in v), yaw),
            AccelerationNed(*(float(c) for c in a)))
        self._unread = (float(p[0]), float(p[1]), float(p[2]))
        self.sent.append((self._meant_s, self._unread))

    def _play(self, t: np.ndarray, p: np.ndarray, v: np.ndarray, a: np.ndarray, yaw: np.ndarray,
              stage: str) -> None:
        """Send sample k once the simulated clock reaches its time (from now: with the hold, from
        the next step, where the bridge stops first)."""
        if self.hold_clock:
            self._wait_sim(self.bridge.t_s + 1e-6, stage)
        t0 = self.bridge.t_s
        for k in range(len(t)):
            self._wait_sim(t0 + t[k], stage)
            self.send(p[k], v[k], a[k], float(yaw[k]))
            if k % 10 == 0:
                self.check_flying(stage)
                if self.progress is not None:
                    self.progress(stage, float(t[k]), float(t[-1]))

    def take_off_to(self, point: np.ndarray, yaw_rad: float, climb_s: float) -> float:
        """Offboard from the ground: a smooth climb (minimum jerk, velocity/acceleration
        feed-forward) to ``point`` (PX4 local NED m) in ``climb_s`` (:func:`climb_duration_s`),
        then hold it SETTLE_HOLD_S (simulated time throughout); returns the settle error (m).

        Every step is fixed on PX4's clock: OFFBOARD after 0.5 s of ground setpoints, ARM at once
        (a DENIED asked again every ARM_RETRY_S for ARM_GIVE_UP_S), the climb as soon as PX4 has
        armed, the plan's clock SETTLE_HOLD_S after the climb. The settle error is PX4's estimate's
        distance from ``point``, averaged over the hold's last SETTLE_WINDOW_S (an average: under
        GPS noise the estimate jumps): beyond SETTLE_GIVE_UP_M the take-off failed
        (:class:`Px4FlightFailed`); beyond SETTLE_M, or faster than SETTLE_SPEED_M_S, a note says
        where the plan started. Nothing waits for a check on MAVSDK's telemetry to pass, as a rule
        "until settled" did: that telemetry trails PX4's clock by a varying number of steps, so in
        gusts such a check passed or failed by chance and the plan started whole seconds apart."""
        from mavsdk.plugins.action.action import ActionError
        from mavsdk.plugins.offboard.offboard import OffboardError

        ground: list[np.ndarray] = []
        for _ in range(25):  # PX4 wants setpoints before it accepts OFFBOARD (COM_OF_LOSS_T)
            ground.append(self.position()[:2])
            here = np.array([*np.mean(ground, axis=0), 0.0])  # averaged: GPS noise moves the estimate
            self.send(here, np.zeros(3), np.zeros(3), yaw_rad)
            self._wait_sim(self.bridge.t_s + 0.02, "priming offboard")
        try:
            self.request(self.link.offboard.start, "starting OFFBOARD")
        except OffboardError as exc:
            raise VehicleError(f"PX4 refused OFFBOARD mode: {exc}") from None
        give_up_s = self.bridge.t_s + ARM_GIVE_UP_S
        while True:
            # SYS_STATUS follows the mode change only on PX4's next vehicle_status and PX4 keeps a
            # newly valid position estimate on probation: PX4 may deny the first ARM
            try:
                self.request(self.link.action.arm, "arming")
                break
            except ActionError as exc:
                if self.bridge.t_s + ARM_RETRY_S > give_up_s:
                    raise VehicleError(f"PX4 refused to arm for {ARM_GIVE_UP_S:g} s simulated: {exc}"
                                       .split("; origin")[0]
                                       + " (px4_console.log and the ULog's events say why)") from None
                self.hold(here, yaw_rad, ARM_RETRY_S, "waiting to arm again")
        span = np.asarray(point, float) - here
        duration = float(climb_s)
        t = np.arange(0.0, duration + 1e-9, 0.02)
        s = t / duration  # minimum-jerk blend 10s^3 - 15s^4 + 6s^5 and its derivatives
        blend = 10 * s**3 - 15 * s**4 + 6 * s**5
        rate = (30 * s**2 - 60 * s**3 + 30 * s**4) / duration
        accel = (60 * s - 180 * s**2 + 120 * s**3) / duration**2
        self._play(t, here + np.outer(blend, span), np.outer(rate, span), np.outer(accel, span),
                   np.full(len(t), yaw_rad), "take-off")
        poll_s = 0.02
        hold_polls = int(round(SETTLE_HOLD_S / poll_s))
        window: collections.deque = collections.deque(maxlen=int(round(SETTLE_WINDOW_S / poll_s)))
        start = self.bridge.t_s
        for polls in range(1, hold_polls + 1):
            self.send(point, np.zeros(3), np.zeros(3), yaw_rad)
            self._wait_sim(start + poll_s * polls, "holding the plan's first point")
            state = self.position()
            window.append(np.concatenate([state[:3] - point, state[3:]]))
            if polls % 25 == 0:  # every 0.5 s simulated
                self.check_flying("holding the plan's first point")
        recent = np.array(window)
        error = float(np.linalg.norm(recent[:, :3].mean(axis=0)))
        speed = float(np.linalg.norm(recent[:, 3:].mean(axis=0)))
        said = f"{error:.2f} m away and {speed:.2f} m/s on average over its last {SETTLE_WINDOW_S:g} s"
        if error > SETTLE_GIVE_UP_M:
            raise Px4FlightFailed(f"take-off not completed: {SETTLE_HOLD_S:g} s simulated after the climb "
                                  f"PX4 was {said} (more than {SETTLE_GIVE_UP_M:g} m from the plan's "
                                  f"first point)")
        if error > SETTLE_M or speed > SETTLE_SPEED_M_S:
            self.notes.append(f"the plan started before PX4 had settled on its first point: "
                              f"{SETTLE_HOLD_S:g} s simulated after the climb PX4 was {said}")
        return error

    def stream(self, stream: Any, accel_lead_s: float = 0.0, drag_ned_m_s2: np.ndarray | None = None) -> None:
        """Send the plan's setpoints; the acceleration minus ``drag_ned_m_s2`` (the predicted drag
        acceleration per sample, NED m/s^2) when given, ``accel_lead_s`` ahead when > 0."""
        acc = stream.acceleration_ned_m_s2
        if drag_ned_m_s2 is not None:
            acc = acc - drag_ned_m_s2
        if accel_lead_s > 0:
            acc = np.column_stack([np.interp(stream.t_s + accel_lead_s, stream.t_s, acc[:, k])
                                   for k in range(3)])
        self._play(stream.t_s, stream.position_ned_m, stream.velocity_ned_m_s, acc,
                   stream.yaw_rad, "plan")

    def hold(self, point: np.ndarray, yaw_rad: float, seconds: float, doing: str = "holding the last point",
             watch: bool = False) -> None:
        """Send ``point`` (NED m) and ``yaw_rad`` as the setpoint every 0.02 s for ``seconds``
        simulated; ``watch``: in flight, PX4 leaving OFFBOARD or disarming ends it
        (:meth:`check_flying`)."""
        end = self.bridge.t_s + seconds
        for k in itertools.count():
            if self.bridge.t_s >= end:
                break
            self.send(point, np.zeros(3), np.zeros(3), yaw_rad)
            self._wait_sim(self.bridge.t_s + 0.02, doing)
            if watch and k % 10 == 0:
                self.check_flying(doing)

    def land(self) -> bool:
        """AUTO.LAND, then wait (60 s simulated) for PX4's land detector to disarm.

        Px4FlightFailed when PX4's failsafe had taken over already or PX4 refuses to land: the
        flight did not finish (the plan was flown)."""
        from mavsdk.plugins.action.action import ActionError

        self.check_flying("holding the last point")
        try:
            self.request(self.link.action.land, "landing")
        except ActionError as exc:
            raise Px4FlightFailed(f"PX4 refused to land after the plan: {exc}".split("; origin")[0]) from None
        limit = self.bridge.t_s + 60.0
        while self.link.telemetry.armed():
            self._wait_sim(self.bridge.t_s + 0.1, "landing")
            if self.bridge.t_s > limit:
                return False
        return True


__all__ = ["PX4_TUNING", "Px4Flight", "Px4FlightFailed", "Px4SimBudgetExceeded", "autopilot_limits",
           "climb_duration_s", "fly_on_px4", "free_px4_instance", "plan_drag_acceleration", "run_px4_flight"]
