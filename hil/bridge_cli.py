"""``flatuav hil``: bridge PX4 SITL (simulator_mavlink, TCP 4560 + instance) to our plant."""

from __future__ import annotations

import math
import signal
import time
from pathlib import Path

from flatuav import validate as v
from flatuav.commandline import App, Option
from flatuav.errors import Interrupted, VehicleError
from flatuav.outputs import (
    StagedOutput,
    check_output_file,
    keep_interrupted_recording,
    recording_failed,
)

from .vehicle_cli import attach_live_replay, check_live_options

#: PX4 instance N shifts every SITL port by N, the highest being the GCS link's 18570 + N
MAX_INSTANCE = 65535 - 18570


def hil(
    px4: Path | None = Option(None, "--px4", help="PX4-Autopilot tree to start (built "
                              "with make px4_sitl_default); default: wait for a PX4"),
    instance: int = Option(0, help="PX4 instance: TCP port 4560 + instance"),
    port: int | None = Option(None, help="TCP port (default 4560 + instance)"),
    host: str = Option("127.0.0.1", help="address to listen on"),
    connect_timeout: float = Option(60.0, help="seconds to wait for PX4 to connect"),
    duration: float | None = Option(None, help="stop after this many simulated seconds"),
    speed: float = Option(1.0, help="simulated s per wall s (0: as fast as PX4 answers)"),
    home: str = Option("47.397742,8.545594,488.0", help="home LAT,LON,ALT_AMSL"),
    vehicle: Path | None = Option(None, help="vehicle TOML (default: planning's)"),
    arm_angle: float = Option(0.0, help="arm angle held by the joint servo, rad"),
    imu_rate: float = Option(250.0, help="HIL_SENSOR rate, Hz (lockstep step)"),
    gps_rate: float = Option(10.0, help="HIL_GPS rate, Hz (>= 5 for PX4's EKF2)"),
    accel_noise: float = Option(0.02, help="accelerometer noise std, m/s^2"),
    gyro_noise: float = Option(0.002, help="gyro noise std, rad/s"),
    accel_bias: str = Option("0,0,0", help="accelerometer bias X,Y,Z, m/s^2 FRD"),
    gyro_bias: str = Option("0,0,0", help="gyro bias X,Y,Z, rad/s FRD"),
    mag: str | None = Option(None, help="Earth magnetic field N,E,D in gauss (default: "
                             "PX4's default home, Zurich; give your home's WMM field)"),
    seed: int = Option(0, help="noise seed"),
    record: Path | None = Option(None, "--record", "-o",
                                 help="MCAP log (default flatuav-hil-<time>.mcap)"),
    rerun: bool = Option(False, "--rerun", help="stream the flight live to a Rerun "
                         "viewer (with --spawn or --connect)"),
    rerun_spawn: bool = Option(False, "--spawn", help="with --rerun: start a viewer"),
    rerun_connect: str | None = Option(
        None, "--connect", help="with --rerun: viewer URL, e.g. rerun+http://127.0.0.1:9876/proxy"),
) -> None:
    """Run the PX4 SITL bridge: PX4's simulator_mavlink flies our quadrotor + arm plant."""
    from rich.progress import BarColumn, TextColumn, TimeElapsedColumn

    from flatuav.console import progress_bar, stderr_console

    check_live_options(rerun, rerun_spawn, rerun_connect)
    from .bridge.sensors import SensorConfig
    from .bridge.server import BridgeConfig, BridgeError, HilBridge

    console = stderr_console()
    # every option checked (the host resolved once, here) before anything listens or is written
    v.integer(instance, "--instance", 0, MAX_INSTANCE, "PX4 uses ports up to 18570 + instance")
    if port is not None:
        v.port(port, "--port", allow_zero=True)
    listen_on = v.resolve_host(host, "--host")
    out = record or Path(time.strftime("flatuav-hil-%Y%m%d-%H%M%S.mcap"))
    # recorded under a temporary name, renamed onto -o when PX4 has connected and the first step
    # ran: a failed start (port taken, PX4 never connects) leaves an earlier log as it was
    staged = StagedOutput(check_output_file(out, [vehicle], "-o"))
    sensors = SensorConfig(
        imu_rate_hz=v.positive(imu_rate, "--imu-rate", "Hz", 4000.0),
        gps_rate_hz=v.in_range(gps_rate, "--gps-rate", 5.0, 100.0, "Hz; PX4's EKF2 needs >= 5"),
        accel_noise_m_s2=v.in_range(accel_noise, "--accel-noise", 0.0, 100.0, "m/s^2"),
        gyro_noise_rad_s=v.in_range(gyro_noise, "--gyro-noise", 0.0, 10.0, "rad/s"),
        accel_bias_m_s2=v.vector3(accel_bias, "--accel-bias", "m/s^2", "body FRD", 100.0),
        gyro_bias_rad_s=v.vector3(gyro_bias, "--gyro-bias", "rad/s", "body FRD", 10.0),
        seed=v.integer(seed, "--seed", 0, 2**63 - 1))
    if mag is not None:
        sensors.mag_ned_gauss = v.vector3(mag, "--mag", "gauss", "NED", 10.0)
    cfg = BridgeConfig(host=listen_on, port=port, instance=instance, px4_dir=px4,
                       connect_timeout_s=v.positive(connect_timeout, "--connect-timeout", "s", 86_400.0),
                       duration_s=None if duration is None else v.positive(duration, "--duration", "s simulated"),
                       speed=v.in_range(speed, "--speed", 0.0, 1000.0, "simulated s per wall s; 0: as fast as PX4"),
                       home=v.parse_home(home, "--home"), vehicle=vehicle, sensors=sensors,
                       arm_angle_rad=v.in_range(arm_angle, "--arm-angle", -math.pi, math.pi, "rad"),
                       record=staged.path)
    try:
        bridge = HilBridge(cfg)  # BridgeError is a VehicleError: one line, exit 3
    except BaseException:  # (a log whose first bytes do not fit: exit 4, nothing left)
        staged.discard()
        raise
    try:
        live = attach_live_replay(bridge.recorder, rerun, rerun_spawn, rerun_connect)
    except BaseException:
        bridge.close()
        staged.discard()
        raise
    console.print(f"flatuav hil: waiting for PX4 on TCP {host}:{bridge.port}"
                  + (f" (starting {px4})" if px4 else "") + f"; log {out}")
    console.print(px4_links_line(instance))
    with progress_bar(TextColumn("[bold]hil[/] t={task.fields[t]:7.2f} s {task.fields[armed]}"),
                  BarColumn() if duration else TextColumn(""), TimeElapsedColumn(),
                  console=console) as progress:
        task = progress.add_task("hil", total=duration or None, t=0.0, armed="")
        last = [0.0]

        def on_step(t_s: float) -> None:
            if not staged.published:  # PX4 is connected and the first step ran
                staged.publish()
            if t_s - last[0] >= 0.25:
                last[0] = t_s
                progress.update(task, completed=t_s, t=t_s,
                                armed="ARMED" if bridge.armed else "disarmed")

        try:
            stats = bridge.run(on_step)
        except BridgeError as exc:
            progress.stop()
            if not staged.published:
                staged.discard()
                raise VehicleError(f"{exc} (no log written)") from None
            raise VehicleError(f"{exc} (log closed: {out})") from None
        except (KeyboardInterrupt, Interrupted) as exc:
            progress.stop()
            bridge.close()
            if staged.published:
                keep_interrupted_recording(out, f"t={bridge.t_s:.2f} s")
            else:
                staged.discard()
            if live is not None:
                live.close()
            raise exc if isinstance(exc, Interrupted) else Interrupted(signal.SIGINT) from None
        except OSError as exc:  # the log stopped taking bytes (full, I/O error, folder removed)
            progress.stop()
            bridge.close()
            if live is not None:
                live.close()
            raise recording_failed(staged, exc, f"t={bridge.t_s:.2f} s") from None
        except Exception:
            staged.discard()  # only before PX4 connected: after that the log is kept, closed
            raise
    if not staged.published and staged.path.exists():
        staged.publish()
    if live is not None:
        live.close()
    console.print(f"done: {stats.steps} lockstep steps ({bridge.t_s:.2f} s simulated), "
                  f"{stats.actuator_msgs} HIL_ACTUATOR_CONTROLS; log {out}")


def px4_links_line(instance: int) -> str:
    """Where a ground station and MAVSDK find PX4 instance ``instance`` started with PX4's own
    ``px4-rc.mavlink`` (its four links on PX4's ports, as ``flatuav hil --px4`` starts it)."""
    from .bridge.px4_process import api_link_ports, gcs_link_ports

    gcs_local, gcs_remote = gcs_link_ports(instance)
    api_local, api_remote = api_link_ports(instance)
    return (f"flatuav hil: PX4's GCS link: UDP {gcs_local} (PX4 sends to UDP {gcs_remote}, where QGroundControl "
            f"listens; or add a UDP link to 127.0.0.1:{gcs_local}); API link (MAVSDK): "
            f"udpin://0.0.0.0:{api_remote} (PX4 listens on UDP {api_local})")


def register(app: App) -> None:
    """Add ``flatuav hil``.

    Notes
    -----
    ``flatuav hil --px4 ~/PX4-Autopilot`` starts ``build/px4_sitl_default/bin/px4`` (airframe 10016
    none_iris) in a fresh working folder; without ``--px4`` it waits for a PX4 you start yourself
    (``make px4_sitl none_iris`` or ``PX4_SYS_AUTOSTART=10016 build/px4_sitl_default/bin/px4``).
    Connect QGroundControl/MAVSDK to PX4 as usual (UDP 14550 / 14540 + instance): PX4 runs its
    own ``px4-rc.mavlink`` (GCS, API, payload and gimbal links on PX4's ports), and the command
    prints where the GCS and API links are (:func:`px4_links_line`).
    """
    app.command("hil")(hil)
