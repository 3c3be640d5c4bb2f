"""The simulator side of PX4's ``simulator_mavlink``: TCP server, lockstep, plant, sensors.
Frames: local NED (home at the origin), body FRD.
"""

from __future__ import annotations

import math
import os
import select
import socket
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from flatuav.errors import VehicleError
from flatuav.geodesy import PX4_SITL_HOME, Home
from flatuav.planning.vehicle import VehicleParams

from ..conditions import FlightConditions
from ..plant import Plant, VehicleState
from ..vehicle.fast_pack import packer
from . import geometry, motors
from .px4_process import Px4Process, px4_binary
from .recorder import BridgeRecorder
from .relay import OffboardRelay
from .sensors import SensorConfig, SensorModel
from .step_kernel import TRUTH_SIZE, ground_and_truth
from .wire import StreamSplitter

M = mavlink2
DEFAULT_PORT = 4560
_HIL_SENSOR = packer(M.MAVLINK_MSG_ID_HIL_SENSOR)
_HIL_GPS = packer(M.MAVLINK_MSG_ID_HIL_GPS)
_HIL_STATE_QUATERNION = packer(M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION)
#: Wall seconds the bridge waits, holding PX4's clock, for a client that asked it to hold.
HOLD_LIMIT_S = 30.0
#: Wall seconds of silence from PX4's API link, with PINGs of the relay unanswered, after which a
#: clock held for PX4 to read something is let on by one step. Seen on a loaded machine (load
#: 12-14 on 2 cores, 9 of 16 px4 campaign attempts): PX4's receiver stopped answering while its
#: clock stood still, and answered again only once the clock moved; see :meth:`HilBridge._wait_for_client`.
NUDGE_AFTER_S = 2.0
#: ... and within :data:`NUDGE_AGAIN_WITHIN_S` wall seconds of the last such step, after this much
#: silence: PX4's silences came in bursts of up to 44 steps a run, at about the same place of each
#: simulated second (x.18-x.27 s), and ended after a few steps of its clock.
NUDGE_AGAIN_S = 0.25
NUDGE_AGAIN_WITHIN_S = 5.0


class BridgeError(VehicleError, RuntimeError):
    """PX4 did not connect, stopped answering or died; the message says which and when."""


@dataclass
class BridgeConfig:
    """Options of ``flatuav hil`` (see :class:`HilBridge`)."""

    host: str = "127.0.0.1"
    port: int | None = None  # None: 4560 + instance; 0: any free port
    instance: int = 0
    px4_dir: Path | None = None
    px4_autostart: int = 10016
    connect_timeout_s: float = 60.0
    step_timeout_s: float = 10.0
    duration_s: float | None = None
    speed: float = 1.0  # simulated s per wall s; 0 = as fast as PX4 answers
    home: Home = PX4_SITL_HOME
    vehicle: str | Path | VehicleParams | None = None  # a vehicle TOML or its parameters
    sensors: SensorConfig = field(default_factory=SensorConfig)
    arm_angle_rad: float = 0.0
    record: str | Path | None = None
    #: This flight's vehicle uncertainty, wind, arm timing and sensor errors (default: nominal).
    conditions: FlightConditions = field(default_factory=FlightConditions)
    #: Relay PX4's API link (UDP 14540/14580 + instance, or the ports of ``mavlink_ports``)
    #: through the bridge (:class:`~flatuav.hil.bridge.relay.OffboardRelay`), so a client on the
    #: simulated clock can ask it to hold PX4's clock until PX4 has read its setpoint
    #: (:meth:`HilBridge.run_until`).
    offboard_relay: bool = False
    #: PX4's own UDP port map when it runs with one (:func:`~flatuav.hil.bridge.px4_process.mavlink_port_map`):
    #: a PX4 the bridge starts gets it, and the relay takes PX4's API link on its ports.
    mavlink_ports: dict[str, int] | None = None

    @property
    def tcp_port(self) -> int:
        return DEFAULT_PORT + self.instance if self.port is None else self.port


@dataclass
class BridgeStats:
    steps: int = 0
    sensor_msgs: int = 0
    gps_msgs: int = 0
    state_msgs: int = 0
    actuator_msgs: int = 0
    armed_steps: int = 0
    lockstep_started_s: float | None = None
    state_interval_s: float | None = None
    #: simulated times (s) at which PX4 fell silent on its API link while the client held its
    #: clock for it, and the bridge let the clock on one step (:data:`NUDGE_AFTER_S`)
    nudges_s: list[float] = field(default_factory=list)


class HilBridge:
    """Serve one PX4 SITL instance over TCP and fly the plant with its motor outputs.

    Notes
    -----
    Protocol (PX4 v1.14/v1.15 ``src/modules/simulation/simulator_mavlink/SimulatorMavlink.cpp``):
    PX4 is the TCP *client* of 127.0.0.1:4560 + instance. On connecting it sends a HEARTBEAT and
    ``COMMAND_LONG SET_MESSAGE_INTERVAL(HIL_STATE_QUATERNION, 5000 us)`` (ground truth at 200 Hz).
    Each HIL_SENSOR with id 0 sets PX4's lockstep clock to its ``time_usec``; PX4 answers with one
    HIL_ACTUATOR_CONTROLS per step once its outputs run (``mode`` = 1 | 128 when armed, ``flags`` bit 0
    = lockstep) and sends nothing while no HIL_SENSOR arrives. So the simulator owns time: until PX4's
    first HIL_ACTUATOR_CONTROLS it streams sensors paced by the wall clock; from then on each step is
    HIL_SENSOR(t) -> wait for HIL_ACTUATOR_CONTROLS -> step the plant by dt -> t += dt.

    The plant is :class:`flatuav.hil.plant.Plant` (open loop, 1 kHz RK4) driven through
    :mod:`flatuav.hil.bridge.motors` and :mod:`flatuav.hil.bridge.geometry`; a flat ground at the home altitude holds
    it while the thrust is below its weight. The arm (which PX4 does not control) is held at
    ``arm_angle_rad`` by a PD joint servo. Frames: local NED (home at the origin), body FRD.

    ``config.conditions`` (:class:`flatuav.hil.conditions.FlightConditions`) make the plant the
    true vehicle (mass, inertia, arm, centre of mass; the payload taken when the arm's gripper
    closes), add the wind's drag, delay the arm's schedule (:meth:`follow_arm`) and add the
    sensor errors (:class:`flatuav.hil.bridge.sensors.SensorModel`).
    """

    def __init__(self, config: BridgeConfig | None = None) -> None:
        self.cfg = config or BridgeConfig()
        cfg = self.cfg
        if cfg.px4_dir is not None:
            px4_binary(cfg.px4_dir)  # PX4 not found -> InputError before anything starts
        vehicle = None if cfg.vehicle is None else _load_vehicle(cfg.vehicle)
        self.plant = Plant(vehicle, conditions=cfg.conditions)
        self.plant.reset((0.0, 0.0, 0.0), 0.0, cfg.arm_angle_rad, rotors_spinning=False)
        # the plant's numba kernels compiled (or loaded from numba's cache) now, not inside the
        # first step once PX4 is connected: on a cold cache and a loaded machine that step took
        # over 5 s and a PX4 stand-in waiting for its next HIL_SENSOR gave up (the truth kernel
        # is compiled by the first _sense below)
        warm = Plant(vehicle, conditions=cfg.conditions)
        warm.reset((0.0, 0.0, 0.0), 0.0, cfg.arm_angle_rad, rotors_spinning=False)
        warm.step(np.zeros(4), 0.0, 1.0 / cfg.sensors.imu_rate_hz)
        vp = self.plant.vehicle
        self.max_thrust_n = vp.max_rotor_force_n
        self.f_limits = (vp.min_rotor_force_n, vp.max_rotor_force_n)
        self.sensors = SensorModel(cfg.sensors, cfg.home, cfg.conditions)
        self.dt_s = 1.0 / cfg.sensors.imu_rate_hz
        self.t_s = 0.0
        self.mav = M.MAVLink(None, srcSystem=1, srcComponent=51)  # a simulator, not an autopilot
        self.mav.robust_parsing = True
        self.splitter = StreamSplitter(self.mav)
        self._outgoing: list[bytes] = []  # frames of this step, sent together by _flush_sends
        #: The truth after the last step (:data:`flatuav.hil.bridge.step_kernel.TRUTH`), and as floats
        self.truth = np.zeros(TRUTH_SIZE)
        self.truth_values: list[float] = self.truth.tolist()
        self.on_ground = True
        self.last_thrusts = np.zeros(4)
        self._no_force = np.zeros(4)
        self._mag_ned = np.asarray(cfg.sensors.mag_ned_gauss, dtype=float)
        self._resting_xy = np.zeros(2)
        self._sense(hold_xy=False)
        try:  # first: a taken UDP port leaves nothing else open
            self.relay = OffboardRelay(cfg.instance, cfg.host, cfg.mavlink_ports) \
                if cfg.offboard_relay else None
        except OSError as exc:
            raise BridgeError(f"cannot relay PX4's API link of instance {cfg.instance}: {exc} "
                              f"(another client on its UDP port?)") from None
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        # SO_REUSEADDR on a TCP listener (Linux): a restart may bind over connections left in
        # TIME_WAIT, but a port another socket is listening on is still refused (EADDRINUSE), so a
        # second bridge on a live port fails here (tests/hil/test_two_instances.py)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.listener.bind((cfg.host, cfg.tcp_port))
        except OSError as exc:
            self.listener.close()
            if self.relay is not None:
                self.relay.close()
            raise BridgeError(f"cannot listen on TCP {cfg.host}:{cfg.tcp_port}: {exc} "
                              f"(another simulator running? use --instance/--port)") from None
        self.listener.listen(1)
        self.conn: socket.socket | None = None
        self._recv_timeout_s = 0.0  # the SO_RCVTIMEO set on PX4's connection (0: none)
        self.px4: Px4Process | None = None
        self.controls = np.zeros(16)
        self.armed = False
        self.stats = BridgeStats()
        self.recorder = BridgeRecorder(cfg.record, self._metadata(), home=cfg.home) if cfg.record else None
        self.arm_setpoint_rad = cfg.arm_angle_rad
        self._arm_trajectory = None  # (ArmTrajectory, simulated start s) once follow_arm() ran
        self._next_state_s = 0.0
        self._closed = False
        self._stop = threading.Event()
        # the client's hold on the clock (run_until / release, from another thread)
        self._hold = threading.Condition()
        self._hold_s: float | None = None  # no HIL_SENSOR for t >= this until released
        self._hold_setpoint: tuple[float, float, float] | None = None  # ... or until PX4 read it
        self._hold_request: int | None = None  # ... or until PX4 read more requests than this
        self._held_since: float | None = None  # time.monotonic() the present hold began
        self._nudged_wall = -math.inf  # time.monotonic() the clock was last let on for a silent PX4
        self.parked_s = -1.0  # bridge time at which it last waited for the client
        #: The earliest bridge time a :meth:`wait_until` waits for (inf: none): the loop notifies
        #: the waiters when its clock reaches it (a float comparison per step, no lock)
        self._wake_at_s = math.inf
        self.px4_clock_s = 0.0  # time of the last HIL_SENSOR sent: PX4's lockstep clock
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)

    @property
    def port(self) -> int:
        return int(self.listener.getsockname()[1])

    # -- connection --------------------------------------------------------------------------
    def _accept(self) -> None:
        cfg = self.cfg
        if cfg.px4_dir is not None:
            self.px4 = Px4Process(cfg.px4_dir, cfg.instance, self.port, cfg.px4_autostart,
                                  mavlink_ports=cfg.mavlink_ports)
        deadline = time.monotonic() + cfg.connect_timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                where = f" (PX4 log: {self.px4.log_path})" if self.px4 else \
                    " (start PX4 with PX4_SYS_AUTOSTART=10016, e.g. 'make px4_sitl none_iris')"
                raise BridgeError(f"no PX4 connected to TCP {cfg.host}:{self.port} within "
                                  f"{cfg.connect_timeout_s:g} s{where}")
            if self.px4 is not None and self.px4.poll() is not None:
                raise BridgeError(f"PX4 exited with code {self.px4.poll()} before connecting; "
                                  f"last output:\n{self.px4.tail()}")
            ready, _, _ = select.select([self.listener], [], [], min(0.2, remaining))
            if ready:
                self.conn, _ = self.listener.accept()
                self.conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                return

    def _send(self, message_packer, values: tuple) -> None:
        """Queue the frame of one message (a :class:`~flatuav.hil.vehicle.fast_pack.Packer` and
        its field values) for this step's one write (:meth:`_flush_sends`)."""
        mav = self.mav
        self._outgoing.append(message_packer.pack(mav, values))
        mav.seq = (mav.seq + 1) & 0xFF

    def _flush_sends(self) -> None:
        """Write this step's frames in one ``sendall`` (one syscall and one wake-up of PX4's
        simulator thread per step instead of one per message; PX4 reads them in the same order)."""
        assert self.conn is not None
        if not self._outgoing:
            return
        buf = b"".join(self._outgoing)
        self._outgoing.clear()
        if self.recorder is not None:
            self.recorder.add_raw("tx", buf, self.t_s)
        try:
            self.conn.sendall(buf)
        except (ConnectionResetError, BrokenPipeError):  # PX4 gone: see the read side
            raise self._died("closed the connection (reset; died mid-run?)") from None
        except OSError as exc:
            raise self._died(f"sending failed ({exc})") from None

    def _died(self, what: str) -> BridgeError:
        code = None
        if self.px4 is not None:  # a closed socket usually means the process is exiting
            try:
                code = self.px4.proc.wait(2.0)
            except Exception:
                code = self.px4.poll()
        if code is not None:  # one line; PX4's own output stays in its file
            return BridgeError(f"PX4 exited with code {code} at t={self.t_s:.3f} s simulated "
                               f"({what}; its output: {self.px4.log_path})")
        return BridgeError(f"PX4 {what} at t={self.t_s:.3f} s simulated")

    def _receive(self, timeout_s: float, min_time_us: int = 0) -> bool:
        """Read what PX4 sent (waiting up to ``timeout_s``); True once HIL_ACTUATOR_CONTROLS
        stamped ``>= min_time_us`` came (PX4 stamps them with the clock the last HIL_SENSOR
        set, so this pairs each step with its own answer). Then the relay's datagrams, once.

        PX4's connection is read with a blocking ``recv`` and the kernel's receive timeout
        (``SO_RCVTIMEO``): one syscall per read where a ``select`` before each ``recv`` took two.
        The relay is served after the step's answer (and while the clock is held,
        :meth:`_idle`): a datagram of the client or PX4's API link waits at most one step of
        wall time (0.4 ms at 10x)."""
        conn = self.conn
        assert conn is not None
        got = False
        if timeout_s > 0 and timeout_s != self._recv_timeout_s:
            seconds = int(timeout_s)
            conn.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO,
                            struct.pack("ll", seconds, int((timeout_s - seconds) * 1e6)))
            self._recv_timeout_s = timeout_s
        flags = 0 if timeout_s > 0 else socket.MSG_DONTWAIT
        deadline = None
        while not got:
            if deadline is not None and time.monotonic() > deadline:
                break  # PX4 spoke, but not the answer, for the whole timeout
            try:
                data = conn.recv(65536, flags)
            except (BlockingIOError, TimeoutError):  # the timeout, or nothing there (no wait)
                break
            except ConnectionResetError:  # a process that dies with bytes unread sends RST, not FIN
                raise self._died("closed the connection (reset; died mid-run?)") from None
            except OSError as exc:
                raise self._died(f"connection failed ({exc})") from None
            if deadline is None:
                deadline = time.monotonic() + timeout_s
            if not data:
                raise self._died("closed the connection (died mid-run?)")
            if self.recorder is not None:
                self.recorder.add_raw("rx", data, self.t_s)
            for msg in self.splitter.feed(data):
                if self._handle(msg) and msg.time_usec >= min_time_us:
                    got = True
        if self.relay is not None:
            self.relay.pump()
        return got

    def _handle(self, msg) -> bool:
        kind = msg.get_type()
        if kind == "HIL_ACTUATOR_CONTROLS":
            self.controls = np.array(msg.controls, dtype=float)
            self.armed = bool(msg.mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            self.stats.actuator_msgs += 1
            return True
        if kind == "COMMAND_LONG" and msg.command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            if int(msg.param1) == M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION:
                self.stats.state_interval_s = None if msg.param2 < 0 else max(
                    msg.param2 * 1e-6, self.dt_s)
        return False

    # -- physics -----------------------------------------------------------------------------
    def _step_plant(self) -> None:
        plant = self.plant
        if self.armed:
            thrusts = motors.command_to_thrust(self.controls[:4], self.max_thrust_n)
            wrench = geometry.iris_wrench(thrusts)
            forces = geometry.plant_forces_for_wrench(wrench, plant.model, *self.f_limits)
        else:
            thrusts = forces = self._no_force
        x = plant.x
        if self._arm_trajectory is not None:  # what the servos carry out now, delayed
            trajectory, t0 = self._arm_trajectory
            self.arm_setpoint_rad, gripper = trajectory.at(self.t_s - t0 - self.cfg.conditions.arm_delay_s)
            plant.grip(gripper)
        arm_err = self.arm_setpoint_rad - float(x[6])
        limit = plant.vehicle.arm_max_torque_n_m
        torque = min(max(2.0 * arm_err - 0.3 * float(x[13]), -limit), limit)
        self.last_thrusts = thrusts
        hold_xy = self.on_ground and plant.physics is not None and plant.physics.has_aero
        if hold_xy:
            self._resting_xy[:] = x[3:5]
        plant.advance(forces, torque, self.dt_s)
        self._sense(hold_xy)

    def _sense(self, hold_xy: bool) -> None:
        """The flat ground at z = 0 (no sinking; resting on it levels the vehicle and stops it;
        with ``hold_xy``, under drag, friction holds it where it stood before the step), then the
        truth the sensors and the recorder read (:attr:`truth`), in one compiled call."""
        plant = self.plant
        self.on_ground = ground_and_truth(plant.x, plant.force_cmd, plant.arm_torque,
                                          plant.external_force, plant.prm, self._resting_xy,
                                          hold_xy, self._mag_ned, self.truth)
        self.truth_values = self.truth.tolist()

    def _ground_contact(self) -> bool:
        """Apply the flat ground to the plant's present state (as the loop does at its start);
        True when the vehicle rests on it."""
        self._sense(hold_xy=False)
        return self.on_ground

    @property
    def state(self) -> VehicleState:
        """The plant's state after the last step (built on demand from :attr:`truth`)."""
        v = self.truth
        x = self.plant.x
        return VehicleState(t_s=self.plant.t_s, position_ned_m=v[0:3].copy(),
                            velocity_ned_m_s=v[3:6].copy(), acceleration_ned_m_s2=v[6:9].copy(),
                            quaternion_wxyz=v[9:13].copy(), angular_velocity_frd_rad_s=v[13:16].copy(),
                            arm_angle_rad=float(x[6]), arm_rate_rad_s=float(x[13]),
                            rotor_forces_n=self.plant.prm[8] * x[14:18] ** 2)

    def _send_sensors(self) -> None:
        v = self.truth_values
        t = self.t_s
        sensors = self.sensors
        position, velocity = v[0:3], v[3:6]
        sensors.observe(position, velocity)
        self._send(_HIL_SENSOR, sensors.hil_sensor_values(t, v[2], v[13:16], v[16:19], v[19:22]))
        self.stats.sensor_msgs += 1
        if sensors.gps_due(t):
            self._send(_HIL_GPS, sensors.hil_gps_values(t, position, velocity))
            self.stats.gps_msgs += 1
        interval = self.stats.state_interval_s
        if interval is not None and t + 1e-9 >= self._next_state_s:
            self._next_state_s = max(self._next_state_s + interval, t)  # average rate kept
            self._send(_HIL_STATE_QUATERNION, sensors.hil_state_quaternion_values(
                t, position, velocity, v[9:13], v[13:16], v[6:9]))
            self.stats.state_msgs += 1
        self._flush_sends()
        self.px4_clock_s = t
        if self.relay is not None:
            self.relay.now_s = t

    # -- main loop ---------------------------------------------------------------------------
    def run(self, progress: Callable[[float], None] | None = None) -> BridgeStats:
        """Accept PX4, run until ``duration_s`` (or Ctrl-C / PX4 closing); returns statistics.

        Raises :class:`BridgeError` (after closing the log) if PX4 does not connect in time,
        stops answering or dies.
        """
        try:
            self._accept()
            self._loop(progress)
        except BaseException as exc:
            if self.recorder is not None:  # why the run ended, in the log's closing record
                from flatuav.outputs import stop_reason

                self.recorder.stop_reason = f"{stop_reason(exc)} at t={self.t_s:.2f} s"
            raise
        finally:
            self.close()
        return self.stats

    def _loop(self, progress) -> None:
        cfg = self.cfg
        wall0 = time.monotonic()
        lockstep = False
        self._set_time(self.dt_s)
        self._ground_contact()
        while (cfg.duration_s is None or self.t_s <= cfg.duration_s + 1e-9) and \
                not self._stop.is_set():
            if self._held():
                self._wait_for_client()
                if self._stop.is_set():
                    break
            self._send_sensors()
            if self.recorder is not None:  # the log's flush (once a wall second) while PX4 works
                self.recorder.maybe_flush()
            if lockstep:
                if not self._receive(cfg.step_timeout_s, int(round(self.t_s * 1e6))):
                    raise self._died(f"sent no HIL_ACTUATOR_CONTROLS for {cfg.step_timeout_s:g} "
                                     f"s (stalled)")
            else:
                if self._receive(0.0):
                    lockstep = True
                    self.stats.lockstep_started_s = self.t_s
                    self.sensors.restart_noise()  # the same noise from here on, however PX4 booted
            self._step_plant()
            self.stats.steps += 1
            self.stats.armed_steps += int(self.armed)
            if self.recorder is not None:
                self.recorder.add_step(self)
            if progress is not None:
                progress(self.t_s)
            self._set_time(self.t_s + self.dt_s)
            pace = cfg.speed if cfg.speed > 0 else (1.0 if not lockstep else 0.0)
            if pace > 0:
                ahead = wall0 + self.t_s / pace - time.monotonic()
                if ahead > 0:
                    self._idle(ahead)
                elif ahead < -0.5:
                    wall0 -= ahead

    def follow_arm(self, trajectory) -> None:
        """From now (simulated time) on, the arm's joint servo follows ``trajectory`` (a
        :class:`flatuav.hil.vehicle.arm_driver.ArmTrajectory`, time from its start, rad) instead
        of holding ``arm_angle_rad``: what the arm MCU outputs once a plan's clock starts. The
        servos carry it out ``conditions.arm_delay_s`` late (servo latency + arm timing offset);
        its gripper takes the conditions' payload when it closes."""
        self._arm_trajectory = (trajectory, self.t_s)

    # -- the client's hold on the clock -------------------------------------------------------
    def run_until(self, t_s: float, setpoint_ned_m: tuple[float, float, float] | None = None,
                  after_request: int | None = None) -> None:
        """Let the bridge run until simulated ``t_s`` and hold PX4's clock there (before the
        HIL_SENSOR of ``t_s``), for a client on the simulated clock (another thread).

        Parameters
        ----------
        t_s:
            Bridge time to stop at (s, the time of the next HIL_SENSOR; see :meth:`wait_until`).
        setpoint_ned_m:
            Position (NED m) of the offboard setpoint the client has just sent: the bridge also
            holds the clock until PX4 has read it (needs ``offboard_relay``), so the setpoint acts
            from the step it was meant for, however late the client's thread or MAVSDK ran.
        after_request:
            Hold the clock where it is until PX4 has read more than this many commands or
            parameter sets (:attr:`RelayStats.requests_read`; needs ``offboard_relay``): the client
            is about to send one, which then takes effect on a known step; PX4 answers it while the
            bridge runs on to ``t_s``.
        """
        with self._hold:
            self._hold_s = float(t_s)
            if setpoint_ned_m is not None and self.relay is not None:
                self._hold_setpoint = tuple(float(c) for c in setpoint_ned_m)
            if after_request is not None and self.relay is not None:
                self._hold_request = int(after_request)
        self._wake()

    def release(self) -> None:
        """Drop the client's hold: the bridge runs freely (as fast as PX4 answers, or paced)."""
        with self._hold:
            self._hold_s = None
        self._wake()

    def _wake(self) -> None:
        """Interrupt the bridge's wait (:meth:`_idle`) from another thread."""
        with self._hold:
            if self._wake_w is not None:
                os.write(self._wake_w, b"x")

    def wait_until(self, t_s: float, timeout_s: float) -> bool:
        """Block until the bridge's time reaches ``t_s`` (it is held there if :meth:`run_until`
        asked for it); False after ``timeout_s`` wall seconds or when the bridge stopped.

        A notified wait, no polling: the bridge's loop notifies when its clock reaches the
        earliest time waited for (:meth:`_set_time`), when it parks for the client, stops or
        closes."""
        deadline = time.monotonic() + timeout_s
        with self._hold:
            while True:
                # the time asked for is set before the clock is read: the loop writes t_s before
                # it reads _wake_at_s, so one of the two sees the other (no lost wake-up)
                self._wake_at_s = min(self._wake_at_s, t_s - 1e-9)
                if self.t_s >= t_s - 1e-9 or self._stop.is_set() or self._closed:
                    break
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self._hold.wait(remaining)
        return self.t_s >= t_s - 1e-9

    def _set_time(self, t_s: float) -> None:
        """The bridge's clock moves to ``t_s`` (s); wakes the :meth:`wait_until` callers whose
        time has come."""
        self.t_s = t_s
        if t_s >= self._wake_at_s:
            self._notify_waiters()

    def _notify_waiters(self) -> None:
        """Wake every :meth:`wait_until` (each looks at the clock and waits again if early)."""
        with self._hold:
            self._wake_at_s = math.inf
            self._hold.notify_all()

    def _held(self) -> bool:
        if self._hold_s is None and self._hold_setpoint is None and self._hold_request is None:
            return False  # no hold asked for (each read is atomic; a hold set now counts next step)
        with self._hold:
            if self._hold_request is not None:
                if self.relay is not None and self.relay.stats.requests_read > self._hold_request:
                    self._hold_request = None
                else:
                    return True
            if self._hold_setpoint is not None:
                if self.relay is not None and self.relay.acknowledged(self._hold_setpoint):
                    self._hold_setpoint = None
                else:
                    return True
            return self._hold_s is not None and self.t_s >= self._hold_s - 1e-9

    def _wait_for_client(self) -> None:
        """PX4's clock stands still here (no HIL_SENSOR) until the client moves the hold on and
        PX4 has read the client's setpoint; the relay keeps forwarding meanwhile."""
        with self._hold:
            self.parked_s = self.t_s
        self._notify_waiters()
        started = time.monotonic()
        if self._held_since is None:
            self._held_since = started
        quiet = True  # nothing came in the last wait: look at PX4 (two syscalls) only then
        while self._held() and not self._stop.is_set():
            if quiet and self._px4_gone():  # it will never read the setpoint: say so now, not after the limit
                raise self._died("closed the connection while its clock was held (died?)")
            if time.monotonic() - self._held_since > HOLD_LIMIT_S:
                raise BridgeError(f"the client held PX4's clock at t={self.t_s:.3f} s simulated "
                                  f"for {HOLD_LIMIT_S:g} s (wall) without moving on or PX4 reading "
                                  f"its setpoint ({self._hold_reason()})")
            if self.relay is not None:
                self.relay.ping_again()  # the clock stands still: only a lost datagram is waited for
                now = time.monotonic()
                after = NUDGE_AGAIN_S if now - self._nudged_wall < NUDGE_AGAIN_WITHIN_S else NUDGE_AFTER_S
                # only a hold for PX4 to read something; a client's hold at a time stays put
                with self._hold:
                    for_px4 = self._hold_setpoint is not None or self._hold_request is not None
                if (for_px4 and self.relay.waiting_for_px4 and now - started > after
                        and self.relay.px4_silent_s() > after):
                    # PX4 reads nothing while its clock stands still: one step on, then hold again
                    self.stats.nudges_s.append(round(self.t_s, 6))
                    self._nudged_wall = now
                    return
            quiet = not self._idle(0.05)
        self._held_since = None

    def _hold_reason(self) -> str:
        """Which of the client's holds kept the clock, and what the relay saw: for the error."""
        with self._hold:
            request, setpoint, hold_s = self._hold_request, self._hold_setpoint, self._hold_s
        relay = self.relay
        seen = "" if relay is None else f"; {relay.describe()}"
        if request is not None:
            return f"waiting for PX4 to read a command: {relay.stats.requests_read} read, more than {request} wanted{seen}"
        if setpoint is not None:
            return (f"waiting for PX4 to read the setpoint N {setpoint[0]:.3f} E {setpoint[1]:.3f} "
                    f"D {setpoint[2]:.3f} m{seen}")
        return f"the client did not move its hold on from t={hold_s:.3f} s{seen}"

    def _px4_gone(self) -> bool:
        """True when PX4 has exited (the one this bridge or its caller started) or closed the TCP
        connection (seen without reading: a PX4 held between steps sends nothing to read)."""
        if self.px4 is not None and self.px4.poll() is not None:
            return True
        if self.conn is None:
            return False
        try:
            return self.conn.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT) == b""
        except (BlockingIOError, InterruptedError):
            return False
        except OSError:  # reset
            return True

    def _idle(self, seconds: float) -> bool:
        """Wait up to ``seconds`` (wall) for the relay's traffic or the client's call, serving
        both; False when nothing came."""
        watched = [self._wake_r, *self.relay.sockets] if self.relay is not None else [self._wake_r]
        ready, _, _ = select.select(watched, [], [], seconds)
        if self._wake_r in ready:
            try:
                os.read(self._wake_r, 4096)
            except BlockingIOError:
                pass
        if self.relay is not None and ready:
            self.relay.pump()
        return bool(ready)

    def stop(self) -> None:
        """Ask a running :meth:`run` (another thread) to finish after the current step."""
        self._stop.set()
        self._wake()
        self._notify_waiters()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for sock in (self.conn, self.listener):
            if sock is not None:
                try:
                    sock.close()
                except OSError:
                    pass
        if self.px4 is not None:
            self.px4.stop()
        if self.recorder is not None:
            self.recorder.close()
        if self.relay is not None:
            self.relay.close()
        with self._hold:
            os.close(self._wake_r)
            os.close(self._wake_w)
            self._wake_w = None
        self._notify_waiters()

    def _metadata(self) -> dict[str, str]:
        cfg = self.cfg
        return {"source": "flatuav hil (PX4 SITL bridge)", "airframe": "none_iris (10016)",
                "home": f"{cfg.home.lat_deg},{cfg.home.lon_deg},{cfg.home.alt_m}",
                "imu_rate_hz": str(cfg.sensors.imu_rate_hz), "frame": "local NED, body FRD"}


def _load_vehicle(vehicle):
    from flatuav.planning.vehicle import VehicleParams, load_vehicle

    return vehicle if isinstance(vehicle, VehicleParams) else load_vehicle(vehicle)


def run_bridge(config: BridgeConfig, progress=None) -> BridgeStats:
    """Build a :class:`HilBridge` and run it (blocking)."""
    return HilBridge(config).run(progress)


__all__ = ["BridgeConfig", "BridgeError", "BridgeStats", "HilBridge", "run_bridge"]
