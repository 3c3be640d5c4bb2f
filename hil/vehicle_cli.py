"""``flatuav sim``: run the built-in vehicle (our plant + controllers as a PX4 quadrotor on MAVLink).
Frames: local NED about its home, body FRD (the MCAP log's uORB-shaped topics).
"""

from __future__ import annotations

import signal
import time
from pathlib import Path

from flatuav import validate
from flatuav.commandline import App, Option
from flatuav.errors import InputError, Interrupted, VehicleError
from flatuav.outputs import (
    StagedOutput,
    check_output_file,
    keep_interrupted_recording,
    recording_failed,
    write_failure,
)


def check_live_options(rerun: bool, spawn: bool, connect: str | None) -> None:
    """Raise InputError for an inconsistent ``--rerun`` / ``--spawn`` / ``--connect``."""
    if not rerun and (spawn or connect):
        raise InputError("--spawn / --connect need --rerun")
    if rerun and spawn == bool(connect):
        raise InputError("--rerun: give exactly one of --spawn or --connect URL")
    if connect:
        validate.url_host(connect, "--connect")


def attach_live_replay(recorder, rerun: bool, spawn: bool, connect: str | None):
    """Hand a recorder's flushed batches to a live Rerun replay (``--rerun``); returns the sink."""
    check_live_options(rerun, spawn, connect)
    if not rerun:
        return None
    if recorder is None:
        raise InputError("--rerun needs the run to record (it streams what the recorder writes)")
    from flatuav.logs.replay_live import live_sink

    recorder.sink = live_sink(spawn=spawn, connect=connect)
    recorder.flush_interval_s = min(recorder.flush_interval_s, 0.5)
    return recorder.sink


def sim(
    api_port: int = Option(14580, help="local UDP port of the API link (PX4: 14580)"),
    api_remote: str = Option("127.0.0.1:14540", help="where the API link sends first"),
    gcs_port: int = Option(18570, help="local UDP port of the GCS link (PX4: 18570)"),
    gcs_remote: str = Option("127.0.0.1:14550", help="where the GCS link sends first"),
    no_gcs: bool = Option(False, "--no-gcs", help="run without the GCS link"),
    speed: float = Option(1.0, help="simulated seconds per wall second"),
    lockstep: bool = Option(False, help="the vehicle's own clock, as fast as the CPU allows; a "
                            "client that drives it (flatuav upload) holds it between its steps"),
    wait_for_client: bool = Option(False, "--wait-for-client", help="with --lockstep: the clock "
                                   "starts only when a client drives it (the same flight every run)"),
    duration: float | None = Option(None, help="stop after this many simulated seconds"),
    home: str = Option("47.397742,8.545594,488.0", help="home LAT,LON,ALT_AMSL"),
    vehicle: Path | None = Option(None, help="vehicle TOML (default: planning's)"),
    gains: Path | None = Option(None, help="controller gains TOML"),
    controller: str = Option("smpid", help="smpid (the paper's) or pid"),
    record: Path | None = Option(None, "--record", "-o",
                                 help="MCAP log path (default flatuav-sim-<time>.mcap)"),
    loss: float = Option(0.0, help="fraction of datagrams dropped each way (fault test)"),
    loss_model: str = Option("random", help="random (Bernoulli) or even (spread evenly)"),
    rerun: bool = Option(False, "--rerun", help="stream the flight live to a Rerun "
                         "viewer (with --spawn or --connect)"),
    rerun_spawn: bool = Option(False, "--spawn", help="with --rerun: start a viewer"),
    rerun_connect: str | None = Option(
        None, "--connect", help="with --rerun: viewer URL, e.g. rerun+http://127.0.0.1:9876/proxy"),
) -> None:
    """Run the built-in vehicle: a PX4-like quadrotor with the arm, on PX4's UDP ports."""
    from rich.progress import BarColumn, TextColumn, TimeElapsedColumn

    from flatuav.console import progress_bar, stderr_console

    check_live_options(rerun, rerun_spawn, rerun_connect)
    if wait_for_client and not lockstep:
        raise InputError("--wait-for-client needs --lockstep (on the wall clock the vehicle never waits)")
    from .vehicle.config import VehicleConfig
    from .vehicle.core import BuiltinVehicle

    console = stderr_console()
    out = record or Path(time.strftime("flatuav-sim-%Y%m%d-%H%M%S.mcap"))
    # every option checked (hosts resolved once, here) before anything is bound or written;
    # recorded under a temporary name, renamed onto -o once the sockets are bound: a failed start
    # (port taken, no viewer) leaves an earlier log of that name as it was
    staged = StagedOutput(check_output_file(out, [vehicle, gains], "-o"))
    validate.port(gcs_port, "--gcs-port", allow_zero=True)  # checked with --no-gcs too
    cfg = VehicleConfig(
        api_local_port=api_port, api_remote=validate.host_port(api_remote, "--api-remote"),
        gcs_local_port=None if no_gcs else gcs_port,
        gcs_remote=validate.host_port(gcs_remote, "--gcs-remote"), speed=speed, lockstep=lockstep,
        wait_for_client=wait_for_client,
        duration_s=duration, home=validate.parse_home(home, "--home"), vehicle=vehicle, gains=gains,
        controller=controller, record=staged.path, loss_fraction=loss, loss_model=loss_model,
    )
    cfg.validate()
    try:
        v = BuiltinVehicle(cfg)
        try:
            live = attach_live_replay(v.recorder, rerun, rerun_spawn, rerun_connect)
        except BaseException:
            v.close()
            raise
    except OSError as exc:
        staged.discard()
        if write_failure(exc) is not None:  # the log's first bytes did not fit
            raise write_failure(exc) from None
        raise VehicleError(f"{exc} (is PX4 SITL or another flatuav sim running? use --api-port / "
                           "--gcs-port; no log written)") from None
    except BaseException:
        staged.discard()
        raise
    staged.publish()
    ports = v.ports
    console.print(f"flatuav sim: API link on UDP {ports['api']} -> {cfg.api_remote[0]}:"
                  f"{cfg.api_remote[1]}" + (f", GCS link on UDP {ports['gcs']} -> "
                                            f"{cfg.gcs_remote[0]}:{cfg.gcs_remote[1]}"
                                            if 'gcs' in ports else "")
                  + f"; speed {'lockstep' if lockstep else f'{speed:g}x'}; log {out}")
    columns = [TextColumn("[bold]sim[/] t={task.fields[t]:7.1f} s {task.fields[mode]}"),
               BarColumn() if duration else TextColumn(""), TimeElapsedColumn()]
    with progress_bar(*columns, console=console, transient=False) as progress:
        task = progress.add_task("sim", total=duration or None, t=0.0, mode="")
        last = [0.0]

        def on_tick(t_s: float) -> None:
            if t_s - last[0] >= 0.5:
                last[0] = t_s
                st = v.status
                progress.update(task, completed=t_s, t=t_s,
                                mode=f"{st.mode.px4_name} {'ARMED' if st.armed else 'disarmed'}")

        try:
            v.run(on_tick)
        except (KeyboardInterrupt, Interrupted) as exc:
            v.close()
            keep_interrupted_recording(out, f"t={v.t_s:.1f} s simulated")
            if live is not None:
                live.close()
            raise exc if isinstance(exc, Interrupted) else Interrupted(signal.SIGINT) from None
        except OSError as exc:  # the log stopped taking bytes (full, I/O error, folder removed)
            v.close()
            if live is not None:
                live.close()
            raise recording_failed(staged, exc, f"t={v.t_s:.1f} s simulated") from None
    if live is not None:
        live.close()
    console.print(f"done at t={v.t_s:.1f} s simulated; "
                  f"log written to {out}")


def register(app: App) -> None:
    """Add ``flatuav sim``.

    Notes
    -----
    Connect MAVSDK to ``udpin://0.0.0.0:14540``, QGroundControl / MAVProxy to UDP 14550, as with PX4
    SITL. Every run records an MCAP log (uORB-shaped topics plus the raw MAVLink traffic). The
    clock: the wall clock (``--speed N``, for a ground station or a live view), or with
    ``--lockstep`` the vehicle's own, which ``flatuav upload`` drives (docs/concepts/simulated-clock.md).
    """
    app.command("sim")(sim)
