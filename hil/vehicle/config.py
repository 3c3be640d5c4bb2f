"""Options of the built-in vehicle (``flatuav sim`` and :class:`flatuav.hil.vehicle.BuiltinVehicle`)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from flatuav import validate as v
from flatuav.errors import InputError
from flatuav.geodesy import PX4_SITL_HOME, Home

from ..conditions import FlightConditions

if TYPE_CHECKING:
    from flatuav.planning.vehicle import VehicleParams

    from ..controllers.gains import Gains

#: PX4 SITL's UDP ports (``px4-rc.mavlink``): API link local 14580 -> remote 14540, GCS 18570 -> 14550.
API_LOCAL_PORT = 14580
API_REMOTE_PORT = 14540
GCS_LOCAL_PORT = 18570
GCS_REMOTE_PORT = 14550
MAX_SPEED = 1000.0  # --speed: simulated s per wall s
MAX_DURATION_S = 30 * 86_400.0  # --duration: a month simulated


@dataclass
class VehicleConfig:
    """Everything a run needs; defaults are PX4 SITL's.

    Ports: ``*_local_port`` is where the vehicle listens (0 = pick a free port, read
    :attr:`BuiltinVehicle.ports` afterwards), ``*_remote`` where it sends until a client writes.
    ``*_remote`` None: send nothing on that link until a client writes to it.
    ``speed``: simulated seconds per wall second (1 = real time) on the wall clock.
    ``lockstep=True``: the vehicle's own clock, stepped as fast as the CPU allows (``speed`` is
    ignored), held by a client that drives it (:mod:`flatuav.hil.vehicle.clock`);
    ``wait_for_client``: in lockstep, the clock runs only on a client's grants (from t = 0);
    ``max_speed``: in lockstep, at most this many simulated s per wall s (None: no cap), to watch
    a flight that stays on the vehicle's clock. ``duration_s``: stop after this much simulated time
    (None: until stopped). ``record``: MCAP output path (None: no recording).
    """

    api_local_port: int = API_LOCAL_PORT
    api_remote: tuple[str, int] | None = ("127.0.0.1", API_REMOTE_PORT)
    gcs_local_port: int | None = GCS_LOCAL_PORT  # None: no GCS link
    gcs_remote: tuple[str, int] | None = ("127.0.0.1", GCS_REMOTE_PORT)
    bind_host: str = "127.0.0.1"
    speed: float = 1.0
    lockstep: bool = False
    wait_for_client: bool = False
    max_speed: float | None = None
    duration_s: float | None = None
    home: Home = PX4_SITL_HOME
    #: vehicle TOML or parameters (None: planning's default); what the controller assumes
    vehicle: str | Path | VehicleParams | None = None
    gains: str | Path | Gains | None = None  # gains TOML or gains (None: the defaults)
    controller: str = "smpid"
    control_rate_hz: float = 50.0
    physics_rate_hz: float = 1000.0
    record: str | Path | None = None
    loss_fraction: float = 0.0
    loss_model: str = "random"  # or "even" (reproducible: the same fraction, evenly spread)
    seed: int = 0
    mission_protocol_timeout_s: float = 5.0
    mission_retry_timeout_s: float = 0.25
    #: What the arm MCU outputs (``hil.vehicle.arm_driver.ArmTrajectory``), played from the first
    #: OFFBOARD entry; None: the navigator's arm commands (DO_SET_SERVO / DO_GRIPPER) move the arm.
    arm_trajectory: object | None = None
    #: This flight's vehicle uncertainty, wind and arm timing (:class:`flatuav.hil.closed_loop.
    #: ClosedLoop`'s ``conditions``); None: nominal. Its sensor errors do not apply here.
    conditions: FlightConditions | None = None

    def validate(self) -> None:
        """Raise :class:`InputError` naming the first bad option (checks of :mod:`flatuav.validate`)."""
        v.positive(self.speed, "--speed", "simulated s per wall s", MAX_SPEED)
        if self.max_speed is not None:
            v.positive(self.max_speed, "max_speed", "simulated s per wall s", MAX_SPEED)
        if (self.wait_for_client or self.max_speed is not None) and not self.lockstep:
            raise InputError("wait_for_client and max_speed need lockstep=True (the vehicle's own clock)")
        if self.duration_s is not None:
            v.positive(self.duration_s, "--duration", "s simulated", MAX_DURATION_S)
        v.in_range(self.loss_fraction, "--loss", 0.0, 1.0, "fraction of datagrams", high_open=True)
        v.port(self.api_local_port, "--api-port", allow_zero=True)
        if self.gcs_local_port is not None:
            v.port(self.gcs_local_port, "--gcs-port", allow_zero=True)
        for option, remote in (("--api-remote", self.api_remote), ("--gcs-remote", self.gcs_remote)):
            if remote is not None:
                v.port(remote[1], option)
        h = self.home
        v.geodetic_home(h.lat_deg, h.lon_deg, h.alt_m, "--home")
        if self.loss_model not in ("random", "even"):
            raise InputError(f"--loss-model must be random or even, got {self.loss_model!r}")
        if self.controller not in ("smpid", "pid"):
            raise InputError(f"--controller must be smpid or pid, got {self.controller!r}")
        v.integer(self.seed, "seed", 0, 2**63 - 1)
