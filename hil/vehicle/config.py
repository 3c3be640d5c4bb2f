"""Options of the built-in vehicle (``flatuav sim`` and :class:`flatuav.hil.vehicle.BuiltinVehicle`)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from flatuav.errors import InputError
from flatuav.geodesy import PX4_SITL_HOME, Home

#: PX4 SITL's UDP ports (``px4-rc.mavlink``): API link local 14580 -> remote 14540, GCS 18570 -> 14550.
API_LOCAL_PORT = 14580
API_REMOTE_PORT = 14540
GCS_LOCAL_PORT = 18570
GCS_REMOTE_PORT = 14550


@dataclass
class VehicleConfig:
    """Everything a run needs; defaults are PX4 SITL's.

    Ports: ``*_local_port`` is where the vehicle listens (0 = pick a free port, read
    :attr:`BuiltinVehicle.ports` afterwards), ``*_remote`` where it sends until a client writes.
    ``speed``: simulated seconds per wall second (1 = real time); ``lockstep=True`` runs as fast as
    the CPU allows (ignores ``speed``). ``duration_s``: stop after this much simulated time
    (None: until stopped). ``record``: MCAP output path (None: no recording).
    """

    api_local_port: int = API_LOCAL_PORT
    api_remote: tuple[str, int] = ("127.0.0.1", API_REMOTE_PORT)
    gcs_local_port: int | None = GCS_LOCAL_PORT  # None: no GCS link
    gcs_remote: tuple[str, int] = ("127.0.0.1", GCS_REMOTE_PORT)
    bind_host: str = "127.0.0.1"
    speed: float = 1.0
    lockstep: bool = False
    duration_s: float | None = None
    home: Home = PX4_SITL_HOME
    vehicle: str | Path | None = None  # vehicle TOML (None: planning's default)
    gains: str | Path | None = None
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

    def validate(self) -> None:
        """Raise :class:`InputError` naming the first bad option."""
        if not (math.isfinite(self.speed) and self.speed > 0):
            raise InputError(f"--speed must be a positive number, got {self.speed}")
        if self.duration_s is not None and not (math.isfinite(self.duration_s)
                                                and self.duration_s > 0):
            raise InputError(f"--duration must be a positive number of seconds, got {self.duration_s}")
        if not 0.0 <= self.loss_fraction < 1.0:
            raise InputError(f"--loss must be in [0, 1), got {self.loss_fraction}")
        for name in ("api_local_port", "gcs_local_port"):
            port = getattr(self, name)
            if port is not None and not 0 <= port <= 65535:
                raise InputError(f"{name} must be a UDP port 0..65535, got {port}")
        for name in ("api_remote", "gcs_remote"):
            host, port = getattr(self, name)
            if not 1 <= int(port) <= 65535:
                raise InputError(f"{name} port must be 1..65535, got {port}")
        h = self.home
        if not (-90 <= h.lat_deg <= 90 and -180 <= h.lon_deg <= 180 and math.isfinite(h.alt_m)):
            raise InputError(f"--home must be LAT,LON,ALT with |lat|<=90, |lon|<=180, got {h}")
        if self.loss_model not in ("random", "even"):
            raise InputError(f"--loss-model must be random or even, got {self.loss_model!r}")
        if self.controller not in ("smpid", "pid"):
            raise InputError(f"--controller must be smpid or pid, got {self.controller!r}")
