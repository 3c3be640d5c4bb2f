"""Flying a plan on real PX4 SITL (none_iris) through ``flatuav hil``, paced on the simulated clock.
Frames: PX4 local NED (EKF origin = the plan's ``task.home``), body FRD; PX4's lockstep clock (s).
"""

from __future__ import annotations

import itertools
import math
import shutil
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import FlatuavError, InputError, VehicleError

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
SETTLE_M = 0.05  # the first point is reached when within this (and slower than SETTLE_SPEED)
SETTLE_SPEED_M_S = 0.1
#: Simulated s the pilot holds the first point after the climb before it checks SETTLE_M: a fixed
#: time on PX4's clock, so the plan starts on the same step at any speed (a check every 20 ms
#: against MAVSDK's telemetry, which trails PX4's clock by more steps the faster it runs, did not).
SETTLE_HOLD_S = 2.5
#: Simulated s after lockstep began (PX4's outputs running) before which the pilot does not start
#: the take-off: a fixed step, however long PX4's boot, health checks and parameters took in wall
#: time; EKF2 is healthy on our sensors about 6 s after lockstep begins.
TAKE_OFF_AFTER_LOCKSTEP_S = 12.0
#: Simulated s PX4 gets to answer a command or a parameter set (it answers within a few of its
#: 4 ms steps; MAVSDK retries after 1 s of wall time, which PX4's frozen clock would not see).
REQUEST_ALLOW_S = 0.5
ARM_ATTEMPTS = 3  # ARM commands before giving up, ARM_RETRY_S simulated apart
ARM_RETRY_S = 0.5


@dataclass
class Px4Flight:
    """What a PX4 flight gave: PX4's ULog, the plant's MCAP and the timing (simulated s)."""

    ulog: Path | None
    mcap: Path
    plan_start_s: float  # bridge time at which the plan's t = 0 setpoint was sent
    plan_end_s: float
    sim_s: float  # simulated time of the whole run
    wall_s: float
    landed: bool
    settle_error_m: float  # distance to the first point when the plan's clock started
    params: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    #: For each offboard setpoint that moved (take-off ramp, plan): how much later than meant it
    #: reached PX4, on PX4's lockstep clock (s; 0 = read before the step it was sent for). From
    #: the bridge's relay, which sees PX4 read it (:mod:`flatuav.hil.bridge.relay`).
    setpoint_lateness_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    hold_clock: bool = True

    @property
    def rate(self) -> float:
        """Lockstep rate: simulated seconds per wall second."""
        return self.sim_s / self.wall_s if self.wall_s > 0 else float("nan")


def free_px4_instance() -> int:
    """An instance 1..9 with free ports (PX4's px4-rc.mavlink sends every instance above 9 to the
    same UDP 14549, so those cannot be told apart)."""
    from flatuav.hil.bridge.px4_process import free_instance

    return free_instance(1, 9)


def fly_on_px4(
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
    hold_clock: bool = True,
) -> Px4Flight:
    """Start PX4 SITL + the bridge, fly ``plan`` offboard, land, and collect both logs.

    Parameters
    ----------
    plan:
        :class:`flatuav.planning.plan_io.Plan` (local NED about ``task.home``).
    px4_dir:
        A ``px4_sitl_default`` build folder or a PX4-Autopilot tree.
    out:
        Folder for ``px4_offboard.ulg`` (PX4's own log) and ``flight_px4.mcap`` (the plant).
    arm_trajectory:
        :class:`flatuav.hil.vehicle.arm_driver.ArmTrajectory` the arm follows from the plan's t = 0.
    params:
        PX4 parameters (REAL32) set before arming.
    instance:
        PX4 instance (default: a free one in 1..9).
    speed:
        Bridge pacing, simulated s per wall s (0: as fast as PX4 answers).
    progress:
        ``progress(stage, done, total)`` in simulated seconds.
    timeout_s:
        Wall-clock limit of the whole flight.
    accel_lead_s:
        Send each setpoint's acceleration feed-forward this much ahead of its position and
        velocity (s): PX4 turns acceleration into tilt through its attitude loop, which lags.
    hold_clock:
        The bridge holds PX4's lockstep clock at each setpoint's time until PX4 has read that
        setpoint (see Notes). ``False``: the pilot chases the clock as it runs (for measuring
        what the hold prevents).

    Raises
    ------
    VehicleError
        PX4 did not connect, stopped, refused a command, or a stage timed out (the message says
        which and what was reached).

    Notes
    -----
    Frames: setpoints are PX4 local NED (its EKF origin, which is where the plant starts: the bridge's
    home = the plan's ``task.home``); body FRD. Times are PX4's lockstep clock (the bridge's ``t_s``).

    The client cannot fall behind PX4's clock: MAVSDK talks to PX4 through the bridge's relay
    (:mod:`flatuav.hil.bridge.relay`), and with ``hold_clock`` the pilot asks the bridge to stop
    before the HIL_SENSOR of each setpoint's time (:meth:`HilBridge.run_until`) and to start again
    only once PX4 has read the setpoint. At 10x real time a step is 0.4 ms of wall time, less than
    a Python thread, MAVSDK and PX4's MAVLink receiver take to pass a setpoint on, so without the
    hold the setpoints land steps late by an amount that depends on the machine's load
    (:attr:`Px4Flight.setpoint_lateness_s` measures it). Blocking MAVSDK calls (commands,
    parameters) release the hold: PX4 answers them on its own clock.
    """
    from flatuav.firmware_bridge.offboard import offboard_stream
    from flatuav.firmware_bridge.upload_link import VehicleLink
    from flatuav.geodesy import PX4_SITL_HOME
    from flatuav.hil.bridge import BridgeConfig, HilBridge

    out.mkdir(parents=True, exist_ok=True)
    mcap = out / "flight_px4.mcap"
    mcap.unlink(missing_ok=True)
    geo = plan.task.home if plan.task.home is not None else PX4_SITL_HOME
    instance = free_px4_instance() if instance is None else instance
    bridge = HilBridge(BridgeConfig(px4_dir=Path(px4_dir), instance=instance, speed=speed,
                                    home=geo, record=mcap, connect_timeout_s=90.0,
                                    offboard_relay=True))
    errors: list[BaseException] = []

    def serve() -> None:
        try:
            bridge.run()
        except BaseException as exc:  # re-raised in the flying thread below
            errors.append(exc)

    thread = threading.Thread(target=serve, name="flatuav-hil", daemon=True)
    wall0 = time.monotonic()
    thread.start()
    stream = offboard_stream(plan)
    flight = Px4Flight(None, mcap, math.nan, math.nan, 0.0, 0.0, False, math.nan,
                       hold_clock=hold_clock)
    pilot = None
    deadline = wall0 + timeout_s
    link = None
    try:
        while bridge.stats.lockstep_started_s is None:  # PX4 started and in lockstep, or why not
            if errors or not thread.is_alive():
                raise VehicleError(f"flatuav hil: {str(errors[0]) if errors else 'stopped'}"
                                   .splitlines()[0])
            if time.monotonic() > deadline:
                raise VehicleError("PX4 did not start lockstep with flatuav hil in time")
            time.sleep(0.1)
        link = VehicleLink(bridge.relay.client_url, 90.0, None)
        pilot = _Pilot(bridge, link, errors, deadline, progress, hold_clock)
        pilot.wait_health(180.0)
        for name, value in (params or {}).items():
            pilot.request(lambda name=name, value=value: link.set_float_param(name, value),
                          f"setting {name}")
        flight.params = dict(params or {})
        # the flight starts at the same step of PX4's clock however fast the bridge ran until
        # here (health and parameters took wall time): same estimator state, same flight
        pilot.wait_sim_until(bridge.stats.lockstep_started_s + TAKE_OFF_AFTER_LOCKSTEP_S,
                             "waiting for the take-off time")
        pilot.take_off_to(stream.position_ned_m[0], float(stream.yaw_rad[0]))
        flight.settle_error_m = pilot.distance_to(stream.position_ned_m[0])
        if arm_trajectory is not None:
            bridge.follow_arm(arm_trajectory)
        flight.plan_start_s = bridge.t_s
        pilot.stream(stream, accel_lead_s)
        flight.plan_end_s = bridge.t_s
        pilot.hold(stream.position_ned_m[-1], float(stream.yaw_rad[-1]), 2.0)
        flight.landed = pilot.land()
    except FlatuavError as exc:
        if link is not None:  # PX4's own last warnings (STATUSTEXT), e.g. a failsafe: the why
            link.quote_what_it_said(exc, wall0, "PX4")
        raise
    except Exception as exc:  # MAVSDK's own errors: one line naming the stage
        raise VehicleError(f"PX4 flight failed: {type(exc).__name__}: {exc}") from None
    finally:
        bridge.release()
        if link is not None:
            link.close()
        if pilot is not None and bridge.relay is not None:
            flight.setpoint_lateness_s = pilot.lateness_s(bridge.relay.stats.setpoints_read)
        flight.sim_s = bridge.t_s
        flight.wall_s = time.monotonic() - wall0
        bridge.stop()
        thread.join(30.0)
        px4 = bridge.px4
        if px4 is not None:
            px4.stop()
            logs = px4.ulogs()
            if logs:
                flight.ulog = out / "px4_offboard.ulg"
                shutil.copyfile(logs[-1], flight.ulog)
            shutil.copyfile(px4.log_path, out / "px4_console.log")
            shutil.rmtree(px4.workdir, ignore_errors=True)
    if errors and not isinstance(errors[0], SystemExit):
        raise VehicleError(f"flatuav hil: {errors[0]}".splitlines()[0])
    return flight


class _Pilot:
    """Offboard setpoints sent on the bridge's simulated clock (one MAVSDK link)."""

    def __init__(self, bridge: Any, link: Any, errors: list, deadline: float,
                 progress: Callable[[str, float, float], None] | None,
                 hold_clock: bool = True) -> None:
        self.bridge, self.link, self.errors, self.deadline = bridge, link, errors, deadline
        self.progress = progress
        self.hold_clock = hold_clock
        self._meant_s: float | None = None  # simulated time the next setpoint is meant for
        self._unread: tuple[float, float, float] | None = None  # sent, not yet waited for
        self.sent: list[tuple[float | None, tuple[float, float, float]]] = []  # (meant s, NED m)

    def _check(self, doing: str) -> None:
        if self.errors:
            raise VehicleError(f"flatuav hil stopped while {doing}: "
                               f"{str(self.errors[0]).splitlines()[0]}")
        if time.monotonic() > self.deadline:
            raise VehicleError(f"PX4 flight timed out while {doing} (t = {self.bridge.t_s:.1f} s "
                               f"simulated)")
        # No MAVSDK heartbeat check: PX4 sends HEARTBEAT at 1 Hz of *simulated* time, so on a
        # loaded machine MAVSDK's 3 s wall-clock timeout fires while the link is fine; the bridge
        # (lockstep) is the judge of PX4 being alive.

    def wait_health(self, timeout_s: float) -> None:
        """Until PX4 reports every health check ok (EKF2 converged on our HIL sensors)."""
        limit = time.monotonic() + timeout_s
        self.bridge.release()
        while not self.link.telemetry.health_all_ok():
            self._check("waiting for PX4's health (EKF2, sensors)")
            if time.monotonic() > limit:
                bad = self.link.failing_health_checks()
                raise VehicleError(f"PX4 not healthy after {timeout_s:.0f} s: "
                                   f"{', '.join(bad) or 'unknown'} false")
            time.sleep(0.1)
        self.wait_armable("Hold", 30.0)

    def wait_armable(self, mode: str, timeout_sim_s: float,
                     hold_at: tuple[np.ndarray, float] | None = None) -> None:
        """Until PX4 says it would arm in its current mode (SYS_STATUS MAV_SYS_STATUS_PREARM_CHECK,
        MAVSDK ``Health.is_armable``; see :meth:`VehicleLink.wait_armable` for PX4's rule and its
        1 s probation of a new position estimate), sending ``hold_at`` (position NED m, yaw rad)
        as the setpoint meanwhile in OFFBOARD."""
        limit = self.bridge.t_s + timeout_sim_s
        while not self.link.telemetry.health().is_armable:
            self._wait_sim(self.bridge.t_s + 0.02, f"waiting for PX4's pre-arm checks in {mode}")
            if self.bridge.t_s > limit:
                raise VehicleError(f"PX4 would not arm in {mode} after {timeout_sim_s:.0f} s simulated "
                                   f"(its pre-arm checks fail; px4_console.log and the ULog's events say which)")
            if hold_at is not None:
                self.send(hold_at[0], np.zeros(3), np.zeros(3), hold_at[1])

    def _wait_sim(self, t_s: float, doing: str) -> None:
        """Until the bridge's clock reaches ``t_s``; with the hold, the bridge stops there (and
        first waits for PX4 to read the setpoint sent since the last wait)."""
        if self.hold_clock:
            self.bridge.run_until(t_s, self._unread)
        self._unread = None
        while not self.bridge.wait_until(t_s, 0.05):
            self._check(doing)
        dt = self.bridge.dt_s  # meant for the step at or after t_s (where the hold stops)
        self._meant_s = math.ceil(t_s / dt - 1e-6) * dt

    def wait_sim_until(self, t_s: float, doing: str) -> None:
        """Until PX4's clock reaches ``t_s`` (held there with the hold); at once if it has."""
        self._wait_sim(max(t_s, self.bridge.t_s + 1e-6), doing)

    def _free(self) -> None:
        """Before a blocking MAVSDK call: PX4 answers on its own clock, so it must run."""
        self.bridge.release()
        self._meant_s = None  # a setpoint sent now is meant for no step in particular

    def request(self, call: Callable[[], Any], doing: str) -> Any:
        """Run a blocking MAVSDK request (a command, a parameter set) so that PX4 reads it on this
        step and its answer comes within REQUEST_ALLOW_S simulated: with the hold, PX4's clock
        waits here until PX4 has read the request, runs on to REQUEST_ALLOW_S later (PX4 answers
        on its own clock meanwhile) and stops there, so what follows starts on a known step."""
        relay = self.bridge.relay
        if not self.hold_clock or relay is None:
            self._free()
            return call()
        if self._unread is not None:  # PX4 reads the last setpoint first
            self._wait_sim(self.bridge.t_s + 1e-6, doing)
        until = self.bridge.t_s + REQUEST_ALLOW_S
        self.bridge.run_until(until, after_request=relay.stats.requests_read)
        try:
            result = call()
        finally:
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

    def distance_to(self, point: np.ndarray) -> float:
        return float(np.linalg.norm(self.position()[:3] - point))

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
            if self.progress is not None and k % 10 == 0:
                self.progress(stage, float(t[k]), float(t[-1]))

    def take_off_to(self, point: np.ndarray, yaw_rad: float) -> None:
        """Offboard from the ground: a smooth climb (minimum jerk, velocity/acceleration
        feed-forward) to ``point``, then hold it SETTLE_HOLD_S (simulated) and on until within
        SETTLE_M and slower than SETTLE_SPEED_M_S."""
        from mavsdk.plugins.action.action import ActionError
        from mavsdk.plugins.offboard.offboard import OffboardError

        start = self.position()[:3]
        here = np.array([start[0], start[1], 0.0])
        for _ in range(25):  # PX4 wants setpoints before it accepts OFFBOARD (COM_OF_LOSS_T)
            self.send(here, np.zeros(3), np.zeros(3), yaw_rad)
            self._wait_sim(self.bridge.t_s + 0.02, "priming offboard")
        try:
            self.request(self.link.offboard.start, "starting OFFBOARD")
        except OffboardError as exc:
            raise VehicleError(f"PX4 refused OFFBOARD mode: {exc}") from None
        for attempt in range(ARM_ATTEMPTS):
            # SYS_STATUS follows the mode change only on PX4's next vehicle_status, so a Hold-mode
            # "armable" can still be in flight: a DENIED is retried after ARM_RETRY_S simulated.
            self.wait_armable("OFFBOARD", 10.0, hold_at=(here, yaw_rad))
            try:
                self.request(self.link.action.arm, "arming")
                break
            except ActionError as exc:
                if attempt == ARM_ATTEMPTS - 1:
                    raise VehicleError(f"PX4 refused to arm {ARM_ATTEMPTS} times: {exc}".split("; origin")[0]
                                       + " (px4_console.log and the ULog's events say why)") from None
                self.hold(here, yaw_rad, ARM_RETRY_S, "waiting to arm again")
        span = np.asarray(point, float) - here
        duration = max(3.0, 1.875 * float(np.linalg.norm(span)) / CLIMB_SPEED_M_S)
        t = np.arange(0.0, duration + 1e-9, 0.02)
        s = t / duration  # minimum-jerk blend 10s^3 - 15s^4 + 6s^5 and its derivatives
        blend = 10 * s**3 - 15 * s**4 + 6 * s**5
        rate = (30 * s**2 - 60 * s**3 + 30 * s**4) / duration
        accel = (60 * s - 180 * s**2 + 120 * s**3) / duration**2
        self._play(t, here + np.outer(blend, span), np.outer(rate, span), np.outer(accel, span),
                   np.full(len(t), yaw_rad), "take-off")
        start = self.bridge.t_s
        limit = start + 30.0
        for k in itertools.count(1):
            self.send(point, np.zeros(3), np.zeros(3), yaw_rad)
            self._wait_sim(start + 0.02 * k, "settling on the plan's first point")
            if self.bridge.t_s < start + SETTLE_HOLD_S - 1e-9:
                continue
            state = self.position()
            near = np.linalg.norm(state[:3] - point) < SETTLE_M
            slow = np.linalg.norm(state[3:]) < SETTLE_SPEED_M_S
            if near and slow:
                return
            if self.bridge.t_s > limit:
                raise VehicleError(f"PX4 did not settle within {SETTLE_M} m of the plan's first "
                                   f"point in 30 s: {np.linalg.norm(state[:3] - point):.2f} m away, "
                                   f"{np.linalg.norm(state[3:]):.2f} m/s")

    def stream(self, stream: Any, accel_lead_s: float = 0.0) -> None:
        acc = stream.acceleration_ned_m_s2
        if accel_lead_s > 0:
            acc = np.column_stack([np.interp(stream.t_s + accel_lead_s, stream.t_s, acc[:, k])
                                   for k in range(3)])
        self._play(stream.t_s, stream.position_ned_m, stream.velocity_ned_m_s, acc,
                   stream.yaw_rad, "plan")

    def hold(self, point: np.ndarray, yaw_rad: float, seconds: float, doing: str = "holding the last point") -> None:
        """Send ``point`` (NED m) and ``yaw_rad`` as the setpoint every 0.02 s for ``seconds`` simulated."""
        end = self.bridge.t_s + seconds
        while self.bridge.t_s < end:
            self.send(point, np.zeros(3), np.zeros(3), yaw_rad)
            self._wait_sim(self.bridge.t_s + 0.02, doing)

    def land(self) -> bool:
        """AUTO.LAND, then wait (60 s simulated) for PX4's land detector to disarm."""
        from mavsdk.plugins.action.action import ActionError

        try:
            self.request(self.link.action.land, "landing")
        except ActionError as exc:
            raise VehicleError(f"PX4 refused to land: {exc}") from None
        limit = self.bridge.t_s + 60.0
        while self.link.telemetry.armed():
            self._wait_sim(self.bridge.t_s + 0.1, "landing")
            if self.bridge.t_s > limit:
                return False
        return True


def check_build(px4_dir: Path) -> Path:
    """``px4_dir`` as an existing PX4 build (InputError naming what is missing)."""
    from flatuav.hil.bridge.px4_process import px4_binary

    if not Path(px4_dir).exists():
        raise InputError(f"--px4 {px4_dir}: no such folder (give a px4_sitl_default build folder "
                         f"or a PX4-Autopilot tree)")
    px4_binary(Path(px4_dir))
    return Path(px4_dir)


__all__ = ["PX4_TUNING", "Px4Flight", "check_build", "fly_on_px4", "free_px4_instance"]
