"""``flatuav upload``: check a plan, upload it to a vehicle with MAVSDK, read it back, fly it."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from flatuav.commandline import App, Argument, Option
from flatuav.errors import InputError

if TYPE_CHECKING:
    from flatuav.geodesy import Home

MAX_TIMEOUT_S = 86_400.0  # --timeout: at most a day
MAX_SPEED = 1000.0  # --speed: the simulated vehicle's speed-up


def upload(
    plan_path: Path = Argument(..., help="PLAN.json from `flatuav plan`."),
    connect: str = Option("udpin://0.0.0.0:14540", "--connect", help="MAVSDK connection URL."),
    mode: str = Option("mission", "--mode", help="mission (upload + read back) or offboard (50 Hz setpoints)."),
    fly: bool = Option(False, "--fly", help="Arm, take off, fly the plan and land."),
    timeout: float = Option(60.0, "--timeout", help="Limit of the connect and the upload (wall clock) and of the health wait, and slack of each flight wait (s of the vehicle's clock)."),
    fence: Path | None = Option(None, "--fence", help="Geofence (.plan with geoFence); default: the vehicle's own."),
    vehicle: Path | None = Option(None, "--vehicle", help="Vehicle TOML for the airframe limits (default: packaged)."),
    speed: float = Option(1.0, "--speed", help="Expected speed-up of a simulated vehicle that sends no attitude timestamps (every wait follows the vehicle's own clock when it does)."),
    tolerance: float = Option(0.10, "--tolerance", help="Waypoint decimation bound, m."),
    acceptance_radius: float = Option(0.30, "--acceptance-radius", help="Waypoint acceptance radius, m."),
    gripper_action: str = Option("gripper", "--gripper-action", help="gripper (DO_GRIPPER), servo (DO_SET_SERVO: built-in vehicle, ArduPilot), actuator (DO_SET_ACTUATOR: PX4) or none."),
    projection: str = Option("pymap3d", "--projection", help="pymap3d or px4."),
    strict: bool = Option(False, "--strict", help="Refuse plans faster than the autopilot's MPC_* limits (default: warn)."),
    anchor: str = Option("plan", "--anchor", help="plan: the plan's NED origin is its task.home (refused far from the vehicle); vehicle: it is the vehicle's home (shift printed, every check on the shifted plan)."),
    anchored_plan: Path | None = Option(None, "--anchored-plan", help="With --anchor vehicle: also write the plan as flown (task.home = the vehicle's home), for 'flatuav report LOG --plan'."),
    param: list[str] = Option([], "--param", help="NAME=VALUE: set a REAL32 autopilot parameter before the checks (repeatable), e.g. MPC_Z_VEL_MAX_DN=4."),
) -> None:
    """Upload a plan to a vehicle (MAVSDK 4.x), verify it by reading it back, optionally fly it."""
    from rich.console import Console
    from rich.progress import BarColumn, TextColumn, TimeElapsedColumn

    from flatuav import validate
    from flatuav.console import progress_bar
    from flatuav.planning.plan_io import load_plan
    from flatuav.planning.vehicle import load_vehicle

    from .mission import MissionOptions
    from .mission_fence import load_fence
    from .upload import fly_plan
    from .upload_link import mavsdk_log

    out = Console(highlight=False)
    connect = validate.mavsdk_url(connect, "--connect")
    timeout = validate.positive(timeout, "--timeout", "s", MAX_TIMEOUT_S)
    speed = validate.positive(speed, "--speed", "x real time", MAX_SPEED)
    plan = load_plan(plan_path)
    options = MissionOptions(tolerance_m=tolerance, acceptance_radius_m=acceptance_radius,
                             gripper_action=gripper_action, projection=projection)  # fmt: skip
    options.validate()
    geofence = load_fence(fence) if fence else None
    airframe = load_vehicle(vehicle)
    autopilot_params = parse_params(param)
    if anchored_plan is not None and anchor != "vehicle":
        raise InputError("--anchored-plan needs --anchor vehicle (with --anchor plan the plan file is already as flown)")
    if anchored_plan is not None:  # checked before anything flies; written atomically after
        from flatuav.outputs import check_output_file

        check_output_file(anchored_plan, [plan_path, fence, vehicle], "--anchored-plan")
    def mavsdk_problem(text: str) -> None:
        print(f"warning: MAVSDK: {text}", file=sys.stderr, flush=True)

    with mavsdk_log(None, mavsdk_problem), \
            progress_bar(TextColumn("{task.description:<10}"), BarColumn(),
                         TextColumn("{task.completed:.0f}/{task.total:.0f}"), TimeElapsedColumn(),
                         console=out, transient=False) as bar:
        tasks: dict[str, int] = {}

        def progress(stage: str, done: float, total: float) -> None:
            if stage not in tasks:
                tasks[stage] = bar.add_task(stage, total=max(total, 1))
            bar.update(tasks[stage], completed=done, total=max(total, 1))

        report = fly_plan(plan, connect, mode=mode, fly=fly, progress=progress, timeout_s=timeout,
                          connect_timeout_s=timeout, fence=geofence,
                          vehicle_params=airframe, options=options, time_scale=speed,
                          strict_autopilot_limits=strict, autopilot_params=autopilot_params,
                          anchor=anchor, say=bar.console.print)  # fmt: skip
    for line in report.lines():
        out.print(line)
    if anchored_plan is not None and report.plan_origin is not None:
        write_anchored_plan(plan_path, anchored_plan, report.plan_origin)
        out.print(f"wrote {anchored_plan} (task.home = the vehicle's home)")


def write_anchored_plan(plan_path: Path, out_path: Path, home: Home) -> None:
    """Copy PLAN.json with ``task.home`` replaced: the plan where ``--anchor vehicle`` flew it."""
    from flatuav.outputs import atomic_output

    doc = json.loads(plan_path.read_text())
    doc["task"]["home"] = {"lat_deg": home.lat_deg, "lon_deg": home.lon_deg, "alt_m": home.alt_m}
    with atomic_output(out_path, inputs=[plan_path], what="--anchored-plan") as tmp:
        tmp.write_text(json.dumps(doc, separators=(",", ":")))


def parse_params(pairs: list[str]) -> dict[str, float]:
    """``["MPC_Z_VEL_MAX_DN=4", ...]`` -> ``{"MPC_Z_VEL_MAX_DN": 4.0}``; bad pairs: InputError."""
    out: dict[str, float] = {}
    for pair in pairs:
        name, sep, raw = pair.partition("=")
        try:
            value = float(raw)
        except ValueError:
            value = math.nan
        if not sep or not name.strip() or len(name.strip()) > 16 or not math.isfinite(value):
            raise InputError(f"--param must be NAME=NUMBER with a PX4 name of at most 16 characters, got {pair!r}")
        out[name.strip()] = value
    return out


def register(app: App) -> None:
    """Add ``flatuav upload``.

    Notes
    -----
    Exit codes: 0 done, 2 bad input or plan refused (limits/geofence/distance; nothing sent), 3 the
    vehicle refused, the link was lost, the read-back differs (nothing started) or a flight wait timed
    out (:class:`flatuav.errors.UploadFailed`), 130 / 143 SIGINT / SIGTERM (mid-flight: the vehicle is
    put in Hold first, and the one interrupt line says so).
    """
    app.command("upload")(upload)
