"""The built-in vehicle: our plant and controllers behind PX4's MAVLink interface.

One loop (in the caller's thread or a background thread) owns everything: it reads both UDP links,
answers the protocols (parameters, commands, missions, offboard setpoints, timesync), runs the
commander/navigator, steps :class:`flatuav.hil.closed_loop.ClosedLoop` by one control period
(``1 / control_rate_hz`` of simulated time), sends the telemetry that is due and records the run.
Pacing: simulated time advances ``speed`` times faster than wall time (``lockstep``: as fast as
the CPU allows). While disarmed or landed the plant is held on the ground (z = 0, the home
altitude); it is released when a takeoff climbs. Frames: local NED, home at the origin.

This module holds the construction, the public API, the loop and the tick; the vehicle's other
method groups are mixins sharing its state: :mod:`flatuav.hil.vehicle.mavlink_io` (dispatch, sending,
telemetry) and :mod:`flatuav.hil.vehicle.flight_rules` (ground hold, landing, failsafes, battery).
"""

from __future__ import annotations

import select
import threading
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from ..closed_loop import ClosedLoop, Setpoint, VehicleState
from . import telemetry as tm
from .arm_driver import ArmDriver
from .commander import Commander
from .config import VehicleConfig
from .flight_rules import BATTERY_CAPACITY_MAH, BATTERY_CELLS, FlightRules  # noqa: F401 - kept here
from .link import MavlinkLink
from .mavlink_io import MavlinkEndpoint
from .mission_protocol import MissionServer
from .navigator import GROUND_Z_M, NavEvents, Navigator
from .params import ParamStore
from .recorder import Recorder, record_tick
from .status import ON_GROUND, Status, Target

M = mavlink2


class BuiltinVehicle(MavlinkEndpoint, FlightRules):
    """A simulated PX4 quadrotor (system 1, autopilot component 1) on UDP.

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
        self.home = cfg.home
        self.params = ParamStore()
        self.status = Status()
        self.t_s = 0.0
        self.dt_s = 1.0 / cfg.control_rate_hz
        self.plant = ClosedLoop(cfg.vehicle, cfg.gains, cfg.controller, cfg.physics_rate_hz,
                                cfg.control_rate_hz)
        self.plant.reset((0.0, 0.0, GROUND_Z_M))
        self.state: VehicleState = self.plant.state
        self._ground_state()
        vp = self.plant.vehicle
        self.recorder = Recorder(cfg.record, metadata=self._metadata(),
                                 parameters=self.params.as_dict()) if cfg.record else None
        traffic = self._on_traffic if self.recorder is not None else None
        self.links: list[MavlinkLink] = []
        try:
            self.links.append(MavlinkLink(
                "api", cfg.api_local_port, cfg.api_remote, bind_host=cfg.bind_host,
                loss_fraction=cfg.loss_fraction, loss_model=cfg.loss_model, seed=cfg.seed,
                on_traffic=traffic))
            if cfg.gcs_local_port is not None:
                self.links.append(MavlinkLink(
                    "gcs", cfg.gcs_local_port, cfg.gcs_remote, bind_host=cfg.bind_host,
                    loss_fraction=cfg.loss_fraction, loss_model=cfg.loss_model,
                    seed=cfg.seed + 1, on_traffic=traffic))
        except OSError:  # a port is taken: release what was opened, keep the log valid
            for link in self.links:
                link.close()
            if self.recorder is not None:
                self.recorder.close()
            raise
        self.schedules = {
            link.name: tm.StreamSchedule(tm.ONBOARD_RATES_HZ if link.name == "api"
                                         else tm.NORMAL_RATES_HZ)
            for link in self.links
        }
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
        self.target = Target(np.zeros(3), np.zeros(3), np.zeros(3), 0.0, 0.0, 0.0)
        self.arm_driver = ArmDriver(cfg.arm_trajectory) if cfg.arm_trajectory is not None else None
        self.battery_consumed_mah = 0.0
        self.battery_current_a = 0.0
        self._current_link: MavlinkLink | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._closed = False
        self.error: BaseException | None = None
        self.events: list[tuple[float, str]] = []  # (sim time s, statustext)
        self.handler_errors: list[str] = []  # exceptions raised while handling a message
        self._last_wall_heartbeat = 0.0

    # -- public API --------------------------------------------------------------------------
    @property
    def ports(self) -> dict[str, int]:
        """Bound local UDP ports by link name (``api``, ``gcs``)."""
        return {link.name: link.local_port for link in self.links}

    def start(self) -> BuiltinVehicle:
        """Run the loop in a daemon thread; returns self."""
        self._thread = threading.Thread(target=self._thread_main, name="flatuav-vehicle",
                                        daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop the loop, close the sockets and the MCAP log."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout_s)
        self.close()

    def __enter__(self) -> BuiltinVehicle:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for link in self.links:
            link.close()
        if self.recorder is not None:
            self.recorder.close()

    def run(self, progress=None) -> None:
        """Run in this thread until :meth:`stop` or ``duration_s``; ``progress(t_s)`` per tick."""
        try:
            self._loop(progress)
        finally:
            self.close()

    def _thread_main(self) -> None:
        try:
            self._loop(None)
        except BaseException as exc:  # surfaced to the owner through .error
            self.error = exc
        finally:
            self.close()

    # -- loop --------------------------------------------------------------------------------
    def _loop(self, progress) -> None:
        cfg = self.config
        wall0 = time.monotonic()
        sim0 = self.t_s
        socks = [link.sock for link in self.links]
        by_fd = {link.sock.fileno(): link for link in self.links}
        while not self._stop.is_set():
            if cfg.duration_s is not None and self.t_s >= cfg.duration_s - 1e-9:
                break
            if cfg.lockstep:
                self._poll(socks, by_fd, 0.0)
            else:
                target_wall = wall0 + (self.t_s + self.dt_s - sim0) / cfg.speed
                while not self._stop.is_set():
                    remaining = target_wall - time.monotonic()
                    if remaining <= 0:
                        break
                    self._poll(socks, by_fd, remaining)
                lag = time.monotonic() - target_wall
                if lag > 0.5:  # cannot keep up: re-anchor rather than rush
                    wall0 += lag
                self._poll(socks, by_fd, 0.0)
            self.tick()
            if progress is not None:
                progress(self.t_s)

    def _poll(self, socks, by_fd, timeout_s: float) -> None:
        try:
            ready, _, _ = select.select(socks, [], [], max(0.0, timeout_s))
        except (OSError, ValueError):
            self._stop.set()
            return
        for sock in ready:
            link = by_fd[sock.fileno()]
            for msg in link.receive():
                try:
                    self._dispatch(msg, link)
                except Exception as exc:  # one bad message must not stop the vehicle
                    self.handler_errors.append(f"{msg.get_type()}: {exc!r}")
                    if msg.get_type() in ("COMMAND_LONG", "COMMAND_INT"):
                        self._send(link, link.mav.command_ack_encode(
                            msg.command, M.MAV_RESULT_FAILED, 0, 0, msg.get_srcSystem(),
                            msg.get_srcComponent()))

    def tick(self) -> None:
        """Advance one control period: failsafes, navigator, plant, telemetry, recording."""
        st = self.status
        dt = self.dt_s
        self.missions.poll()
        self._failsafes()
        pos, vel = self.state.position_ned_m, self.state.velocity_ned_m_s
        yaw = tm.quat_to_euler(self.state.quaternion_wxyz)[2]
        self.target = self.navigator.update(self.t_s, dt, st, pos, vel, yaw)
        if self.arm_driver is not None:
            self.target = self.arm_driver.apply(self.t_s, self.target)
        if st.armed and st.landed_state != ON_GROUND:
            tgt = self.target
            sp = Setpoint(tuple(tgt.position_ned_m), tuple(tgt.velocity_ned_m_s),
                          tuple(tgt.acceleration_ned_m_s2), float(tgt.yaw_rad),
                          float(tgt.arm_angle_rad), float(tgt.gripper))
            self.state = self.plant.step(sp, dt)
            self._detect_landing()
        else:
            self._ground_state()
        self.t_s += dt
        self._battery(dt)
        self._send_telemetry()
        if self.recorder is not None:
            record_tick(self.recorder, self)
            self.recorder.maybe_flush()

    # -- mission hooks -----------------------------------------------------------------------
    def _mission_changed(self, items) -> None:
        self.navigator.set_mission(items, self.missions.current_seq)
        self.status.mission_finished = False

    def _mission_current_set(self, seq: int) -> None:
        self.navigator.set_current(seq)
        self.status.mission_finished = False

    def _item_reached(self, seq: int) -> None:
        self._broadcast_each(lambda link: link.mav.mission_item_reached_encode(seq))

    def _current_changed(self, seq: int) -> None:
        self.missions.current_seq = seq
        self.broadcast_mission_current()

    def _mission_finished(self) -> None:
        self.statustext("Mission finished", M.MAV_SEVERITY_INFO)
        self.broadcast_mission_current()

    def broadcast_mission_current(self) -> None:
        snap = self.snapshot()
        self._broadcast_each(lambda link: tm.build(M.MAVLINK_MSG_ID_MISSION_CURRENT, link.mav,
                                                   snap))

    def _metadata(self) -> dict[str, str]:
        cfg = self.config
        return {"source": "flatuav sim (built-in vehicle)", "controller": cfg.controller,
                "speed": "lockstep" if cfg.lockstep else str(cfg.speed),
                "home": f"{cfg.home.lat_deg},{cfg.home.lon_deg},{cfg.home.alt_m}",
                "vehicle": str(cfg.vehicle or "default"), "frame": "local NED, body FRD"}


def run_vehicle(config: VehicleConfig | None = None, progress=None) -> BuiltinVehicle:
    """Run a vehicle in this thread until its ``duration_s`` or Ctrl-C; returns it (closed)."""
    vehicle = BuiltinVehicle(config)
    try:
        vehicle.run(progress)
    except KeyboardInterrupt:
        vehicle.close()
    return vehicle


__all__ = ["BuiltinVehicle", "VehicleConfig", "run_vehicle"]
