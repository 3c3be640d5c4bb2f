"""``flatuav export``: PLAN.json -> servo schedule, QGC .plan, WPL 110, offboard CSV, MISSION.json.
Frames written: .plan/WPL WGS-84 with altitude relative to home; CSV local NED about ``task.home``.
"""

from __future__ import annotations

from pathlib import Path

from flatuav import validate
from flatuav.commandline import App, Argument, Option
from flatuav.errors import InputError


def export(
    plan_path: Path = Argument(..., help="PLAN.json from `flatuav plan`."),
    servo: Path | None = Option(None, "--servo", help="Write the 3-channel servo pulse schedule CSV (µs, 50 Hz)."),
    calibration: Path | None = Option(None, "--calibration", help="Servo calibration TOML (default: packaged)."),
    mission: Path | None = Option(None, "--mission", help="Write the QGroundControl .plan file."),
    waypoints: Path | None = Option(None, "--waypoints", help="Write the QGC WPL 110 text file."),
    offboard: Path | None = Option(None, "--offboard", help="Write the 50 Hz offboard setpoint CSV (local NED)."),
    mission_json: Path | None = Option(None, "--mission-json", help="Write the MAVSDK mission_raw items as JSON."),
    fence: Path | None = Option(None, "--fence", help="Geofence (.plan with geoFence): refuse a plan leaving it, and write it into the .plan."),
    tolerance: float = Option(0.10, "--tolerance", help="Waypoint decimation bound on cross-track deviation, m."),
    acceptance_radius: float = Option(0.30, "--acceptance-radius", help="Waypoint acceptance radius, m."),
    gripper_action: str = Option("gripper", "--gripper-action", help="gripper (DO_GRIPPER), servo (DO_SET_SERVO: built-in vehicle, ArduPilot), actuator (DO_SET_ACTUATOR: PX4) or none."),
    servo_number: int = Option(3, "--servo-number", help="DO_SET_SERVO servo number of the gripper (built-in vehicle: FLAT_GRIP_SERVO = 3)."),
    end: str = Option("land", "--end", help="land (NAV_LAND) or rtl (NAV_RETURN_TO_LAUNCH)."),
    projection: str = Option("pymap3d", "--projection", help="NED -> WGS-84: pymap3d (ellipsoidal) or px4 (PX4's spherical AEQD)."),
    vehicle: Path | None = Option(None, "--vehicle", help="Vehicle TOML whose limits the plan is checked against (default: packaged)."),
    home: str | None = Option(None, "--home", help="LAT,LON,ALT (deg, deg, m AMSL, WGS-84) of the plan's NED origin, for a plan without task.home; a plan that has one must agree within 1 m."),
) -> None:
    """Export a plan as a mission (.plan, WPL 110, MISSION.json), an offboard stream and a servo schedule."""
    from rich.console import Console

    from flatuav.outputs import output_set

    from .mission import MissionOptions

    out = Console(highlight=False)
    if not any((servo, mission, waypoints, offboard, mission_json)):
        raise InputError("export: nothing to write (give --servo, --mission, --waypoints, --offboard or --mission-json)")
    options = MissionOptions(tolerance_m=tolerance, acceptance_radius_m=acceptance_radius,
                             gripper_action=gripper_action, servo_number=servo_number, end=end,
                             projection=projection)  # fmt: skip
    options.validate()  # every option checked before the plan is read or anything written
    home_given = validate.parse_home(home, "--home") if home is not None else None
    with output_set(inputs=[plan_path, calibration, fence, vehicle]) as outs:
        targets = {what: outs.file(path, what) for what, path in (
            ("--mission", mission), ("--waypoints", waypoints), ("--mission-json", mission_json),
            ("--offboard", offboard), ("--servo", servo)) if path is not None}
        written = _export(out, plan_path, targets, calibration, fence, vehicle, options, home_given)
    final = {"--mission": mission, "--waypoints": waypoints, "--mission-json": mission_json,
             "--offboard": offboard, "--servo": servo}
    for flag, what in written:
        out.print(f"wrote {final[flag]}  [dim]{what}[/]", markup=True)


#: How far (m) ``export --home`` may lie from a plan's own ``task.home`` (the same point typed
#: again with fewer digits: 1e-5 deg is 1.1 m of latitude).
HOME_AGREEMENT_M = 1.0


def mission_home(plan, given, source: str):
    """The WGS-84 origin to place the plan's NED samples at: ``task.home``, else ``--home``.

    Parameters
    ----------
    plan:
        The loaded plan (:class:`flatuav.planning.plan_io.Plan`).
    given:
        The ``--home`` point (:class:`flatuav.geodesy.Home`), or None.
    source:
        The plan's file name, for messages.

    Raises
    ------
    InputError
        Neither exists, or both do and lie more than :data:`HOME_AGREEMENT_M` apart (the message
        names both points and their distance).
    """
    import numpy as np

    from flatuav.geodesy import geodetic_to_ned

    own = plan.task.home
    if own is None:
        if given is None:
            raise InputError(f"{source}: task.home missing (the WGS-84 point of the plan's NED origin): "
                             "give --home LAT,LON,ALT (deg, deg, m AMSL)")
        return given
    if given is None:
        return own
    apart_m = float(np.linalg.norm(geodetic_to_ned(given.lat_deg, given.lon_deg, given.alt_m, own)))
    if apart_m > HOME_AGREEMENT_M:
        raise InputError(f"{source}: --home {_home_text(given)} is {apart_m:.1f} m from the plan's task.home "
                         f"{_home_text(own)} (at most {HOME_AGREEMENT_M:g} m): drop --home, or export a plan "
                         "without task.home")
    return own


def _home_text(home) -> str:
    return f"{home.lat_deg:.7f},{home.lon_deg:.7f},{home.alt_m:.2f}"


def _export(out, plan_path: Path, targets: dict[str, Path], calibration: Path | None,
            fence: Path | None, vehicle: Path | None, options, home_given=None) -> list[tuple[str, str]]:
    """Write every requested file to its temporary in ``targets``; return (flag, description).

    ``home_given``: the ``--home`` point (:class:`flatuav.geodesy.Home`) or None."""
    from rich.table import Table

    from flatuav.planning.plan_io import load_plan
    from flatuav.planning.vehicle import load_vehicle

    from .mission import COMMAND_NAMES, build_mission
    from .mission_fence import fence_violation, load_fence
    from .mission_io import write_mission_json
    from .mission_limits import check_plan_limits
    from .offboard import offboard_stream, write_offboard_csv
    from .qgc import write_qgc_plan, write_wpl

    mission, waypoints, mission_json = (targets.get(k) for k in ("--mission", "--waypoints", "--mission-json"))
    offboard, servo = targets.get("--offboard"), targets.get("--servo")
    tolerance, projection = options.tolerance_m, options.projection
    plan = load_plan(plan_path)
    written: list[tuple[str, str]] = []
    if mission or waypoints or mission_json or home_given is not None:  # a --home is checked even
        home = mission_home(plan, home_given, str(plan_path))  # when only the CSVs are written
    if mission or waypoints or mission_json:
        build = build_mission(plan, options, str(plan_path), home=home)
        geofence = load_fence(fence) if fence else None
        if geofence is not None:
            why = fence_violation(plan.samples["t"], plan.position_ned_m, geofence, build.home, projection)
            if why:
                raise InputError(f"{plan_path}: {why} (fence {fence})")
        if mission:
            write_qgc_plan(build, mission, geofence)
            written.append(("--mission", "QGC .plan (WGS-84, alt rel. home)"))
        if waypoints:
            write_wpl(build.items, waypoints)
            written.append(("--waypoints", "QGC WPL 110 (WGS-84, alt rel. home)"))
        if mission_json:
            write_mission_json(build, mission_json)
            written.append(("--mission-json", "MISSION.json (mission_raw items)"))
        counts: dict[str, int] = {}
        for it in build.items:
            name = COMMAND_NAMES.get(it.command, str(it.command))
            counts[name] = counts.get(name, 0) + 1
        table = Table(title=f"mission from {plan_path}", show_header=False)
        table.add_row("home (NED origin)", f"{_home_text(home)} (deg, deg, m AMSL; "
                      + ("from --home" if plan.task.home is None else "the plan's task.home") + ")")
        table.add_row("items", f"{len(build.items)} (" + ", ".join(f"{n} {k}" for k, n in counts.items()) + ")")
        table.add_row("waypoints kept", f"{len(build.waypoint_indices)} of {len(plan.samples['t'])} samples")
        table.add_row("cross-track bound", f"{build.max_deviation_m * 100:.1f} cm measured (tolerance {tolerance * 100:.1f} cm)")
        table.add_row("projection", f"{projection}; PX4 would place waypoints up to {build.projection_difference_m * 1000:.1f} mm off")
        if build.plan_obstacle_distance_m < float("inf"):
            table.add_row("obstacle clearance", f"plan {build.plan_obstacle_distance_m:.2f} m, mission legs "
                          f"{build.legs_obstacle_distance_m:.2f} m (to the nearest surface)")  # fmt: skip
        broken = check_plan_limits(plan, load_vehicle(vehicle))
        table.add_row("limits", "within task.limits and the airframe" if not broken
                      else "[red]" + "; ".join(str(v) for v in broken) + " (upload will refuse)[/]")  # fmt: skip
        table.add_row("gripper events", ", ".join(f"t={plan.samples['t'][i]:.2f}s->{'grab' if s else 'release'}" for i, s in build.gripper_events) or "none")
        out.print(table)
    if offboard:
        stream = offboard_stream(plan)
        write_offboard_csv(stream, offboard)
        written.append(("--offboard", f"offboard CSV ({len(stream)} setpoints @ 50 Hz, local NED)"))
    if servo:
        try:
            from .servo import load_calibration, servo_schedule, write_schedule_csv
        except ImportError as exc:
            raise InputError(f"export --servo: the servo schedule module is not available ({exc})") from None
        schedule = servo_schedule(plan, load_calibration(calibration))
        write_schedule_csv(schedule, servo)
        written.append(("--servo", f"servo schedule ({len(schedule.t_s)} rows, µs @ 50 Hz)"))
    return written


def register(app: App) -> None:
    """Add ``flatuav export``.

    Notes
    -----
    Frames written: the QGC ``.plan`` and WPL files are WGS-84 with altitude relative to home
    (MAV_FRAME_GLOBAL_RELATIVE_ALT); the offboard CSV is PX4 local NED about ``task.home``; the servo
    schedule is pulse widths in µs at 50 Hz (:mod:`flatuav.firmware_bridge.servo`).
    """
    app.command("export")(export)
