"""One flight of a plan on the built-in vehicle through MAVSDK, on the vehicle's lockstep clock.
Frames: the plan's local NED about its ``task.home`` (the vehicle's home); the MCAP log is local NED
about that home, body FRD, timestamps in µs of the vehicle's simulated clock."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flatuav.errors import FlatuavError, Interrupted
from flatuav.outputs import (
    StagedOutput,
    check_output_file,
    keep_interrupted_recording,
    recording_failed,
    write_failure,
)

__all__ = ["BuiltinFlight", "autopilot_limits", "fly_builtin"]


@dataclass(frozen=True)
class BuiltinFlight:
    """What :func:`fly_builtin` gave.

    Attributes
    ----------
    log:
        The flight's MCAP log (written whatever the outcome).
    error:
        Why the flight failed, on one line (the :class:`~flatuav.errors.VehicleError` /
        :class:`~flatuav.errors.UploadFailed` message), or None when it flew and landed.
    report:
        The uploader's report (None when the flight failed before it was made).
    sim_s:
        The vehicle's clock when the flight ended, s (simulated, from the vehicle's boot).
    wall_s:
        Wall-clock time from the vehicle's start to its stop, s.
    api_port:
        The UDP port the vehicle's API link was bound to (chosen by the OS).
    stopped_by:
        ``"sim_timeout"`` when the vehicle's clock reached ``sim_timeout_s`` before the flight
        ended, ``"cancel"`` when the cancel flag stopped it, else None.
    events:
        What the vehicle said (its STATUSTEXTs), as (simulated s since boot, text).
    """

    log: Path
    error: str | None
    report: Any
    sim_s: float
    wall_s: float
    api_port: int
    stopped_by: str | None = None
    events: tuple[tuple[float, str], ...] = ()

    @property
    def ok(self) -> bool:
        """The plan was flown and the vehicle landed."""
        return self.error is None and self.report is not None and bool(self.report.landed)

    @property
    def outcome(self) -> str:
        """``"landed"``, or ``"failed: <why>"``."""
        if self.ok:
            return "landed"
        return f"failed: {self.error or 'the vehicle did not land'}"

    @property
    def rate(self) -> float:
        """Simulated seconds per wall second of the whole run (connection and landing included)."""
        return self.sim_s / self.wall_s if self.wall_s > 0 else math.nan


def autopilot_limits(plan_doc: Any) -> dict[str, float]:
    """The plan's speed/climb/descent bounds as PX4 MPC_* parameters, as a user would set them in
    QGroundControl for the paper's vehicle (PX4 allows at most 8 m/s up and 4 m/s down)."""
    limits = plan_doc.task.limits

    def bound(value: float | None, default: float) -> float:
        return default if value is None else value

    out = {"MPC_XY_VEL_MAX": max(bound(limits.speed_m_s, 12.0), 0.5)}
    out["MPC_Z_VEL_MAX_UP"] = min(bound(limits.climb_rate_m_s, 3.0), 8.0)
    out["MPC_Z_VEL_MAX_DN"] = min(bound(limits.descent_rate_m_s, 1.5), 4.0)
    out["NAV_MC_ALT_RAD"] = 0.2  # accept a waypoint within 0.2 m vertically (PX4 default 0.8 m)
    return out


def fly_builtin(
    plan: Any,
    log_path: Path | str,
    *,
    mode: str = "offboard",
    arm_trajectory: Any | None = None,
    autopilot_params: Mapping[str, float] | None = None,
    max_speed: float | None = None,
    timeout_s: float = 120.0,
    progress: Callable[[str, float, float], None] | None = None,
    vehicle_options: Mapping[str, Any] | None = None,
    inputs: Iterable[Path | None] = (),
    hover_s: float = 0.0,
    sim_timeout_s: float | None = None,
    cancel: Any | None = None,
) -> BuiltinFlight:
    """Fly ``plan`` once on a fresh built-in vehicle through MAVSDK: take off, the plan, land.

    Parameters
    ----------
    plan:
        :class:`flatuav.planning.plan_io.Plan` (local NED about ``task.home``; the vehicle's home
        is put there, PX4 SITL's default site when the plan has none).
    log_path:
        Where the flight's MCAP log goes (recorded under a temporary name, renamed onto this one
        once the vehicle runs: a failed start leaves an earlier file of that name as it was).
    mode:
        ``"offboard"`` (the 50 Hz setpoint stream: the plan's own timing) or ``"mission"``.
    arm_trajectory:
        :class:`flatuav.hil.vehicle.arm_driver.ArmTrajectory`: what the arm MCU outputs, played
        from OFFBOARD entry (the plan's t = 0); None: the mission's DO_GRIPPER / DO_SET_SERVO
        items (or nothing, offboard) move the arm.
    autopilot_params:
        PX4 parameters set through MAVSDK before the flight; None: :func:`autopilot_limits` of
        the plan.
    max_speed:
        At most this many simulated seconds per wall second (to watch the flight); None: as fast
        as the CPU allows. The flight is the same either way.
    timeout_s:
        Slack of each wait of the flight, s of the vehicle's clock (see
        :func:`flatuav.firmware_bridge.upload.fly_plan`).
    progress:
        ``progress(stage, done, total)``, as :func:`~flatuav.firmware_bridge.upload.fly_plan`'s.
    vehicle_options:
        More :class:`flatuav.hil.vehicle.VehicleConfig` fields (e.g. ``controller="pid"``,
        ``vehicle=path``); the ports, clock and recording are this function's.
    inputs:
        Files the caller read (a log path equal to one of them is refused).
    hover_s:
        Offboard: simulated seconds the vehicle hovers, settled, at the plan's first point before
        the stream starts (at least 1 s; :func:`flatuav.firmware_bridge.upload.fly_plan`).
    sim_timeout_s:
        The vehicle stops when its clock reaches this (s simulated since boot; None: no limit);
        the flight then ends with ``stopped_by == "sim_timeout"``.
    cancel:
        Anything with ``is_set()`` (a ``threading.Event``, a campaign's ``CancelFlag``), polled
        every 50 ms of wall time: once set the vehicle stops at its next step and the flight ends
        with ``stopped_by == "cancel"`` (the uploader sees the link go, within ~5 s).

    Returns
    -------
    BuiltinFlight
        The log path and the outcome (``ok``, ``error``, the uploader's ``report``), the vehicle's
        simulated time and the wall time.

    Raises
    ------
    flatuav.errors.InputError
        A bad plan, option or log path (nothing flown).
    flatuav.errors.OutputError
        The log could not be written (disk full, its folder removed): it is kept closed at its
        last whole flush and marked incomplete (exit 4).
    flatuav.errors.Interrupted, KeyboardInterrupt
        SIGINT / SIGTERM: the vehicle is put in Hold and stopped; its log so far is kept, closed
        and marked interrupted at the simulated time it stopped.

    Notes
    -----
    Ports: the vehicle binds its API link to a UDP port the OS picks (no GCS link) and sends
    nothing until MAVSDK writes to it; MAVSDK connects with ``udpout://127.0.0.1:<that port>`` from
    a port of its own choosing. Nothing is fixed, so several flights run at once on one machine
    (in processes or threads; MAVSDK 4.x is a native library in this process, with no
    ``mavsdk_server`` and no gRPC port). The clock: the vehicle's lockstep clock, driven by the
    uploader (``docs/concepts/simulated-clock.md``).
    """
    from flatuav.firmware_bridge.upload import fly_plan
    from flatuav.geodesy import PX4_SITL_HOME
    from flatuav.hil.vehicle import BuiltinVehicle, VehicleConfig

    log_path = Path(log_path)
    staged = StagedOutput(check_output_file(log_path, list(inputs), "log"))
    home = plan.task.home if plan.task.home is not None else PX4_SITL_HOME
    config = VehicleConfig(**{**dict(vehicle_options or {}), "api_local_port": 0, "api_remote": None,
                              "gcs_local_port": None, "lockstep": True, "wait_for_client": True,
                              "max_speed": max_speed, "home": home, "record": staged.path,
                              "arm_trajectory": arm_trajectory, "duration_s": sim_timeout_s})
    params = dict(autopilot_limits(plan) if autopilot_params is None else autopilot_params)
    wall0 = time.monotonic()
    try:
        vehicle = BuiltinVehicle(config)
    except BaseException:
        staged.discard()
        raise
    try:
        vehicle.start()
    except BaseException:  # an interrupt inside Thread.start: the loop may already run
        vehicle.stop()
        staged.discard()
        raise
    staged.publish()
    port = vehicle.ports["api"]
    report, error = None, None
    cancelled = threading.Event()
    watching = _watch_cancel(vehicle, cancel, cancelled) if cancel is not None else None
    try:
        report = fly_plan(plan, f"udpout://127.0.0.1:{port}", mode=mode, fly=True, progress=progress,
                          timeout_s=timeout_s, autopilot_params=params, hover_s=hover_s,
                          vehicle_params=vehicle.plant.vehicle)
    except (KeyboardInterrupt, Interrupted) as exc:  # the flight's log so far is kept, marked
        vehicle.stop(because=exc)  # interrupted; the interrupt line names it
        stopped_s = vehicle.stopped_at_s if vehicle.stopped_at_s is not None else vehicle.t_s
        keep_interrupted_recording(log_path, f"t={stopped_s:.1f} s simulated")
        raise
    except Exception as exc:
        vehicle.stop()
        if write_failure(vehicle.error) is not None:  # its log could not be written: exit 4
            raise recording_failed(staged, vehicle.error,
                                   f"t={vehicle.t_s:.1f} s simulated") from None
        if not isinstance(exc, FlatuavError) or exc.exit_code == 2:  # bad input: nothing flown
            raise
        error = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    finally:
        if watching is not None:
            watching.set()
        vehicle.stop()
    if write_failure(vehicle.error) is not None:
        raise recording_failed(staged, vehicle.error, f"t={vehicle.t_s:.1f} s simulated")
    if vehicle.error is not None:
        error = f"built-in vehicle failed: {vehicle.error}"
    stopped_by = "cancel" if cancelled.is_set() else (
        "sim_timeout" if sim_timeout_s is not None and vehicle.t_s >= sim_timeout_s - 1e-9
        and report is None else None)
    return BuiltinFlight(log=log_path, error=error, report=report, sim_s=float(vehicle.t_s),
                         wall_s=time.monotonic() - wall0, api_port=port, stopped_by=stopped_by,
                         events=tuple(vehicle.events))


def _watch_cancel(vehicle: Any, cancel: Any, cancelled: threading.Event) -> threading.Event:
    """Stop ``vehicle`` at its next step once ``cancel.is_set()`` (polled every 50 ms wall) and
    set ``cancelled``; returns the event that ends the watch."""
    done = threading.Event()

    def watch() -> None:
        while not done.wait(0.05):
            if cancel.is_set():
                cancelled.set()
                vehicle.stop(because=RuntimeError(f"cancelled: {getattr(cancel, 'reason', '')}"
                                                  .rstrip(": ")))
                return

    threading.Thread(target=watch, name="flatuav-builtin-cancel", daemon=True).start()
    return done

