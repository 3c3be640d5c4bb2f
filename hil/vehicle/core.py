"""The built-in vehicle: our plant and controllers behind PX4's MAVLink interface.

Frames: local NED with home at the origin, body FRD.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from flatuav.frames import quaternion_to_euler
from flatuav.geodesy import Home

from ..closed_loop import ClosedLoop, Setpoint, VehicleState
from . import flight_rules as rules
from . import telemetry as tm
from .arm_driver import ArmDriver
from .clock import DRIVER_SILENT_S, ClockGate
from .commander import Commander
from .config import VehicleConfig
from .link import MavlinkLink
from .mavlink_io import MavlinkEndpoint, open_links
from .mission_protocol import MissionServer
from .navigator import GROUND_Z_M, NavEvents, Navigator, apply_do_command
from .offboard import OffboardSetpoint
from .params import ParamStore
from .px4_modes import FlightMode
from .recorder import Recorder, record_tick
from .status import ON_GROUND, Status, Target

M = mavlink2
BATCH_MESSAGES = 32  # lockstep: a grant's messages are held back at most this many at a time


class BuiltinVehicle:
    """A simulated PX4 quadrotor (system 1, autopilot component 1) on UDP.

    The vehicle owns the state (status, plant state, navigator, mission store, parameters,
    battery) and the loop. One loop (in the caller's thread or a background thread) reads both UDP
    links through its :class:`~flatuav.hil.vehicle.mavlink_io.MavlinkEndpoint`, which answers the
    protocols and hands commands to the :class:`~flatuav.hil.vehicle.commander.Commander`; both act
    on the vehicle only through :class:`~flatuav.hil.vehicle.control.VehicleControl`. Each tick
    applies the :mod:`~flatuav.hil.vehicle.flight_rules` events, runs the navigator, steps
    :class:`flatuav.hil.closed_loop.ClosedLoop` by one control period (``1 / control_rate_hz`` of
    simulated time), sends the telemetry that is due and records the run. Pacing: simulated time
    advances ``speed`` times faster than wall time, or, with ``lockstep``, on the vehicle's own
    clock, as fast as the CPU allows (at most ``max_speed``) and only as far as the client that
    drives it lets it (:class:`~flatuav.hil.vehicle.clock.ClockGate`; while held, the vehicle
    answers every message at once and sends a heartbeat each wall-clock second). While disarmed or
    landed the plant is held on the ground (z = 0, the home altitude); it is released when a
    takeoff climbs.

    Parameters
    ----------
    config:
        :class:`~flatuav.hil.vehicle.config.VehicleConfig` (ports, speed, home, recording ...).

    Examples
    --------
    >>> with BuiltinVehicle(VehicleConfig(api_local_port=0, gcs_local_port=None,
    ...                                   api_remote=("127.0.0.1", 14541), speed=5)) as v:
    ...     v.start()                      # background thread  # doctest: +SKIP
    ...     port = v.ports["api"]          # connect a client to udpout://127.0.0.1:<port>
    """

    def __init__(self, config: VehicleConfig | None = None) -> None:
        self.config = config or VehicleConfig()
        self.config.validate()
        cfg = self.config
        self.home: Home = cfg.home
        self.params = ParamStore()
        self.params.set("FLAT_LOCKSTEP", int(cfg.lockstep))
        self.clock = ClockGate(cfg.wait_for_client) if cfg.lockstep else None
        self.status = Status()
        self._yaw_of: VehicleState | None = None  # the state position_yaw last converted
        self._yaw = 0.0
        self.t_s = 0.0  # simulated s since boot: steps * dt_s (a product, so it does not drift)
        self.steps = 0
        self.stopped_at_s: float | None = None  # simulated time the run was ended by an exception
        self.dt_s = 1.0 / cfg.control_rate_hz
        self.plant = ClosedLoop(cfg.vehicle, cfg.gains, cfg.controller, cfg.physics_rate_hz,
                                cfg.control_rate_hz, cfg.conditions)
        # the plant's and the controller's numba kernels compiled (or loaded from numba's cache)
        # here, before the vehicle's clock and link start: compiled inside the first control step
        # (a fresh clone's first flight on a loaded machine: 20 s) they stopped the lockstep clock
        # and the client gave the link up ("its clock stopped at t = 0.10 s")
        warm = ClosedLoop(cfg.vehicle, cfg.gains, cfg.controller, cfg.physics_rate_hz,
                          cfg.control_rate_hz)
        warm.reset((0.0, 0.0, -1.0))
        warm.step(Setpoint((0.0, 0.0, -1.0)), self.dt_s)
        self.plant.reset((0.0, 0.0, GROUND_Z_M))
        self.state: VehicleState = self.plant.state
        self._hold_on_ground()
        vp = self.plant.vehicle
        self.battery = rules.Battery()
        self.events: list[tuple[float, str]] = []  # (sim time s, statustext)
        self.error: BaseException | None = None
        self.recorder = Recorder(cfg.record, metadata=self._metadata(),
                                 parameters=self.params.as_dict()) if cfg.record else None
        try:
            self.links: list[MavlinkLink] = open_links(
                cfg, self._on_traffic if self.recorder is not None else None)
        except OSError:  # a port is taken: keep the log valid
            if self.recorder is not None:
                self.recorder.close()
            raise
        self.missions = MissionServer(
            self._send, lambda link: link.mav, self._mission_changed,
            protocol_timeout_s=cfg.mission_protocol_timeout_s,
            retry_timeout_s=cfg.mission_retry_timeout_s, statustext=self.statustext,
        )
        self.missions.on_current_set = self._mission_current_set
        self.navigator = Navigator(self.params, self.home, NavEvents(
            item_reached=self._item_reached, current_changed=self._current_changed,
            statustext=self.statustext, mission_finished=self._mission_finished,
        ), (vp.arm_min_angle_rad, vp.arm_max_angle_rad))
        self.navigator.enter(self.status.mode, self.status, self.state.position_ned_m, 0.0)
        self.commander = Commander(self)
        self.endpoint = MavlinkEndpoint(self.links, self, self.commander, self.params,
                                        self.missions, self.clock)
        self.target = Target(np.zeros(3), np.zeros(3), np.zeros(3), 0.0, 0.0, 0.0)
        self.arm_driver = ArmDriver(cfg.arm_trajectory) if cfg.arm_trajectory is not None else None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._closed = False
        self._close_lock = threading.Lock()  # the loop's thread and the owner may both close

    # -- public API --------------------------------------------------------------------------
    @property
    def ports(self) -> dict[str, int]:
        """Bound local UDP ports by link name (``api``, ``gcs``)."""
        return {link.name: link.local_port for link in self.links}

    @property
    def handler_errors(self) -> list[str]:
        """Exceptions raised while handling a received message (``TYPE: repr``)."""
        return self.endpoint.handler_errors

    def start(self) -> BuiltinVehicle:
        """Run the loop in a daemon thread; returns self."""
        self._thread = threading.Thread(target=self._thread_main, name="flatuav-vehicle",
                                        daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 5.0, because: BaseException | None = None) -> None:
        """Stop the loop, close the sockets and the MCAP log.

        ``because``: the exception that ends the run from outside (an interrupt of the owner);
        the log's closing ``flatuav.recording`` record then says so instead of "end of run".
        """
        if because is not None and not self._stop.is_set():
            self._note_stop(because)
        self._stop.set()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                try:
                    thread.join(max(0.0, deadline - time.monotonic()))
                    break
                except RuntimeError:  # start() was interrupted before the thread said it runs
                    time.sleep(0.01)
        self.close()

    def __enter__(self) -> BuiltinVehicle:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def close(self) -> None:
        with self._close_lock:
            if self._closed:
                return
            self._closed = True
            self.endpoint.close()
            if self.recorder is not None:
                self.recorder.close()

    def run(self, progress=None) -> None:
        """Run in this thread until :meth:`stop` or ``duration_s``; ``progress(t_s)`` per tick."""
        try:
            self._loop(progress)
        except BaseException as exc:
            self._note_stop(exc)
            raise
        finally:
            self.close()

    def _thread_main(self) -> None:
        try:
            self._loop(None)
        except BaseException as exc:  # surfaced to the owner through .error
            self.error = exc
            self._note_stop(exc)
        finally:
            self.close()

    def _note_stop(self, exc: BaseException) -> None:
        """Why the loop ended, for the log's closing ``flatuav.recording`` record."""
        self.stopped_at_s = self.t_s
        if self.recorder is not None:
            from flatuav.outputs import stop_reason

            self.recorder.stop_reason = f"{stop_reason(exc)} at t={self.stopped_at_s:.1f} s simulated"

    # -- loop --------------------------------------------------------------------------------
    def _loop(self, progress) -> None:
        cfg = self.config
        wall0 = time.monotonic()
        sim0 = self.t_s
        next_wall = wall0  # lockstep with max_speed: the earliest wall time of the next step
        while not self._stop.is_set():
            if cfg.duration_s is not None and self.t_s >= cfg.duration_s - 1e-9:
                break
            if self.clock is not None:
                if not self._granted():  # granted steps to take: what arrives now is for later
                    self._poll(0.0)
                if not self.clock.may_step(self.t_s):
                    self._hold()
                    continue
                if cfg.max_speed is not None:  # sleep, not poll: what comes now is for later steps
                    time.sleep(max(0.0, next_wall - time.monotonic()))
                    next_wall = max(next_wall, time.monotonic()) + self.dt_s / cfg.max_speed
            else:
                target_wall = wall0 + (self.t_s + self.dt_s - sim0) / cfg.speed
                while not self._stop.is_set():
                    remaining = target_wall - time.monotonic()
                    if remaining <= 0:
                        break
                    self._poll(remaining)
                lag = time.monotonic() - target_wall
                if lag > 0.5:  # cannot keep up: re-anchor rather than rush
                    wall0 += lag
                self._poll(0.0)
            self.tick()
            if progress is not None:
                progress(self.t_s)

    def _poll(self, timeout_s: float) -> None:
        if not self.endpoint.poll(timeout_s):
            self._stop.set()

    def _hold(self) -> None:
        """The lockstep clock is held: answer the grant just reached, keep the link and the
        mission protocol alive (wall clock), wait for the next datagram (at most 50 ms)."""
        clock = self.clock
        assert clock is not None
        self.endpoint.begin_batch()
        if clock.answer_due:
            self.endpoint.answer_clock()
        self.endpoint.send_wall_heartbeat()
        self.missions.poll()
        self.endpoint.flush()
        if clock.driver is not None and not clock.wait_for_client and \
                time.monotonic() - self.endpoint.heard_wall_s[clock.driver] > DRIVER_SILENT_S:
            clock.release()
            self.statustext(f"Lockstep: the client driving the clock went silent at t={self.t_s:.2f} s, "
                            "running free", M.MAV_SEVERITY_WARNING)
            return
        self._poll(0.05)

    def _granted(self) -> bool:
        """A client drives the lockstep clock and has granted the next step."""
        clock = self.clock
        return clock is not None and clock.driver is not None and clock.may_step(self.t_s)

    def tick(self) -> None:
        """Advance one control period: failsafes, navigator, plant, telemetry, recording; then,
        in lockstep, answer the grant this step reached. What the step sends goes out together,
        and with the steps after it while a client's grant runs (the client reads nothing before
        the answer): fewer, fuller datagrams (:data:`BATCH_MESSAGES` messages at most)."""
        self.endpoint.begin_batch()
        try:
            self._step()
        finally:
            if not self._granted() or self.endpoint.batched() >= BATCH_MESSAGES:
                self.endpoint.flush()

    def _step(self) -> None:
        st = self.status
        dt = self.dt_s
        self.missions.poll()
        self._apply(rules.failsafe_events(st, self.t_s, self.offboard_stream_ok(),
                                          float(self.params.get("COM_DISARM_LAND"))))
        pos, yaw = self.position_yaw()
        self.target = self.navigator.update(self.t_s, dt, st, pos, self.state.velocity_ned_m_s,
                                            yaw)
        if self.arm_driver is not None:
            self.target = self.arm_driver.apply(self.t_s, self.target)
        if st.armed and st.landed_state != ON_GROUND:
            tgt = self.target
            sp = Setpoint(tuple(tgt.position_ned_m), tuple(tgt.velocity_ned_m_s),
                          tuple(tgt.acceleration_ned_m_s2), float(tgt.yaw_rad),
                          float(tgt.arm_angle_rad), float(tgt.gripper))
            self.state = self.plant.step(sp, dt)
            self._apply(rules.landing_events(st, self.state, float(tgt.position_ned_m[2]),
                                             self.t_s))
        else:
            self._hold_on_ground()
        self.steps += 1
        self.t_s = self.steps * dt
        self.battery = rules.drain(self.battery, self.state.rotor_forces_n, dt)
        self.endpoint.send_telemetry()
        clock = self.clock
        if clock is not None and clock.answer_due and not clock.may_step(self.t_s):
            self.endpoint.answer_clock()  # a grant reached: tell its client, after the step's telemetry
        if self.recorder is not None:
            record_tick(self.recorder, self)
            self.recorder.maybe_flush()

    def _apply(self, events: list[rules.FlightEvent]) -> None:
        for event in events:
            match event:
                case rules.Failsafe(mode=mode, reason=reason, text=text):
                    self.statustext(text, M.MAV_SEVERITY_CRITICAL)
                    self.switch_mode(mode)
                    self.status.failsafe = reason
                    self._announce()
                case rules.Disarm(reason=reason):
                    self.disarm(reason)
                case rules.Landed(t_s=t_s):
                    self.status.landed_state = ON_GROUND
                    self.status.landed_since_s = t_s
                    self._hold_on_ground()
                    self.statustext("Landing detected", M.MAV_SEVERITY_INFO)

    def _hold_on_ground(self) -> None:
        """Hold the vehicle at rest on the ground where it is (plant not stepped)."""
        s = self.state
        pos = np.array(s.position_ned_m, dtype=float)
        pos[2] = GROUND_Z_M
        yaw = float(quaternion_to_euler(s.quaternion_wxyz)[2])
        self.plant.reset(tuple(pos), yaw, float(self.status.arm_angle_setpoint_rad))
        st = self.plant.state
        self.state = VehicleState(self.t_s, st.position_ned_m, np.zeros(3), np.zeros(3),
                                  st.quaternion_wxyz, np.zeros(3), st.arm_angle_rad, 0.0,
                                  np.zeros(4))

    # -- VehicleControl: what the commander and the endpoint ask of the vehicle --------------
    def snapshot(self) -> tm.Snapshot:
        """Everything telemetry sends, now (SI units, local NED, body FRD)."""
        s, st = self.state, self.status
        vp = self.plant.vehicle
        thrust = float(np.sum(s.rotor_forces_n)) / (4.0 * vp.max_rotor_force_n)
        return tm.Snapshot(
            t_s=self.t_s, position_ned_m=s.position_ned_m, velocity_ned_m_s=s.velocity_ned_m_s,
            quaternion_wxyz=s.quaternion_wxyz,
            angular_velocity_frd_rad_s=s.angular_velocity_frd_rad_s, armed=st.armed,
            mode=st.mode, landed_state=st.landed_state, failsafe=bool(st.failsafe),
            battery_voltage_v=self.battery.voltage_v, battery_current_a=self.battery.current_a,
            battery_consumed_mah=self.battery.consumed_mah,
            battery_remaining_pct=100.0 * self.battery.fraction, thrust_fraction=thrust,
            mission_seq=self.missions.current_seq,
            mission_total=len(self.missions.lists[0]), mission_finished=st.mission_finished,
            servo_pulse_us=tuple(st.servo_pulse_us), home=self.home,
        )

    def position_yaw(self) -> tuple[np.ndarray, float]:
        """(3,) position NED (m) and yaw (rad, ZYX) now."""
        state = self.state
        if self._yaw_of is not state:  # asked several times a step: one conversion per state
            self._yaw_of, self._yaw = state, float(quaternion_to_euler(state.quaternion_wxyz)[2])
        return np.array(state.position_ned_m, dtype=float), self._yaw

    def statustext(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> None:
        """Record an event, log it and send it as STATUSTEXT on every link."""
        self.events.append((self.t_s, text))
        if self.recorder is not None and not self.recorder.closed:
            self.recorder.add_text(self.t_s, severity, text)
        self.endpoint.send_statustext(text, severity)

    def arm(self) -> None:
        st = self.status
        st.armed = True
        st.armed_since_s = self.t_s
        st.failsafe = ""
        pos, yaw = self.position_yaw()
        self.navigator.enter(st.mode, st, pos, yaw)
        self._announce()
        self.statustext("Armed by external command", M.MAV_SEVERITY_INFO)

    def disarm(self, reason: str) -> None:
        st = self.status
        st.armed = False
        if st.landed_state != ON_GROUND:
            self.statustext("Disarmed in air", M.MAV_SEVERITY_CRITICAL)
        st.landed_state = ON_GROUND
        self._hold_on_ground()
        self._announce()
        self.statustext(reason, M.MAV_SEVERITY_INFO)

    def switch_mode(self, mode: FlightMode) -> None:
        st = self.status
        pos, yaw = self.position_yaw()
        st.mode = mode
        st.failsafe = ""
        if self.arm_driver is not None and mode == FlightMode.OFFBOARD and st.flying:
            self.arm_driver.start(self.t_s)
        self.navigator.enter(mode, st, pos, yaw)
        self._announce()

    def _announce(self) -> None:
        """A HEARTBEAT on every link now: every change a heartbeat carries (mode, armed,
        failsafe) is sent when it happens, so what a client knows of it does not depend on when
        the wall-clock heartbeat went out."""
        self.endpoint.broadcast(tm.build(M.MAVLINK_MSG_ID_HEARTBEAT, self.links[0].mav,
                                         self.snapshot()))

    def set_takeoff_altitude(self, altitude_m: float) -> None:
        self.params.set("MIS_TAKEOFF_ALT", altitude_m)

    def offboard_stream_ok(self) -> bool:
        sp = self.navigator.offboard
        return sp is not None and self.t_s - sp.received_s <= float(
            self.params.get("COM_OF_LOSS_T"))

    def set_offboard_setpoint(self, setpoint: OffboardSetpoint) -> None:
        self.navigator.offboard = setpoint

    def reposition(self, target_ned_m: np.ndarray, yaw_rad: float | None) -> None:
        self.switch_mode(FlightMode.AUTO_LOITER)
        self.navigator.hold_target = target_ned_m
        if yaw_rad is not None:
            self.navigator.yaw_target = yaw_rad

    def apply_do_command(self, command: int, params: tuple[float, float, float]) -> bool:
        return apply_do_command(command, params, self.status, self.params,
                                self.navigator.arm_limits)

    def mission_count(self) -> int:
        return len(self.missions.lists[M.MAV_MISSION_TYPE_MISSION])

    def set_mission_current(self, seq: int) -> bool:
        if not self.missions.set_current(seq):
            return False
        self.navigator.set_current(seq)
        return True

    def jump_to_mission_item(self, seq: int) -> bool:
        if not self.set_mission_current(seq):
            return False
        self.status.mission_finished = False
        self.broadcast_mission_current()
        return True

    def broadcast_mission_current(self) -> None:
        """MISSION_CURRENT on every link now."""
        snap = self.snapshot()
        self.endpoint.broadcast_each(
            lambda link: tm.build(M.MAVLINK_MSG_ID_MISSION_CURRENT, link.mav, snap))

    # -- hooks of the links, the mission server and the navigator ----------------------------
    def _send(self, link: MavlinkLink, msg) -> None:
        self.endpoint.send(link, msg)

    def _on_traffic(self, link: str, direction: str, data: bytes) -> None:
        if self.recorder is not None and not self.recorder.closed:
            self.recorder.add_raw(link, direction, data, self.t_s)

    def _mission_changed(self, items) -> None:
        self.navigator.set_mission(items, self.missions.current_seq)
        self.status.mission_finished = False

    def _mission_current_set(self, seq: int) -> None:
        self.navigator.set_current(seq)
        self.status.mission_finished = False

    def _item_reached(self, seq: int) -> None:
        self.endpoint.broadcast_each(lambda link: link.mav.mission_item_reached_encode(seq))

    def _current_changed(self, seq: int) -> None:
        self.missions.current_seq = seq
        self.broadcast_mission_current()

    def _mission_finished(self) -> None:
        self.statustext("Mission finished", M.MAV_SEVERITY_INFO)
        self.broadcast_mission_current()

    def _metadata(self) -> dict[str, str]:
        cfg = self.config
        return {"source": "flatuav sim (built-in vehicle)", "controller": cfg.controller,
                "speed": "lockstep" if cfg.lockstep else str(cfg.speed),
                "home": f"{cfg.home.lat_deg},{cfg.home.lon_deg},{cfg.home.alt_m}",
                "vehicle": "default" if cfg.vehicle is None else str(cfg.vehicle)
                if isinstance(cfg.vehicle, str | Path) else "given in-process",
                "frame": "local NED, body FRD"}


def run_vehicle(config: VehicleConfig | None = None, progress=None) -> BuiltinVehicle:
    """Run a vehicle in this thread until its ``duration_s`` or Ctrl-C; returns it (closed)."""
    vehicle = BuiltinVehicle(config)
    try:
        vehicle.run(progress)
    except KeyboardInterrupt:
        vehicle.close()
    return vehicle


__all__ = ["BuiltinVehicle", "VehicleConfig", "run_vehicle"]
