"""The steps of ``flatuav demo`` (see :mod:`flatuav.demo`), each usable on its own.
Frames: every file written is local NED about the plan's home (PLAN.json, MCAP, .rrd), except the
report's top-view axes, which say so on the figure.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, Progress, TaskID, TextColumn, TimeElapsedColumn

from .builtin_flight import autopilot_limits
from .errors import InputError, VehicleError
from .outputs import atomic_output, output_set


@dataclass(frozen=True)
class PlanStep:
    """What :func:`plan` made: the plan file and its headline numbers (s, m, NED)."""

    spec: str
    plan_json: str
    duration_s: float
    uniform_scaling_duration_s: float
    grip_miss_m: float
    grip_tolerance_m: float
    lowest_z_m: float
    grip_time_s: float
    paper_curve_grip_miss_m: float | None
    constraint_margins: dict[str, float]
    smallest_margin: tuple[str, float]


@dataclass(frozen=True)
class ArmMotion:
    """The arm motion the arm MCU's pins give: time since the manoeuvre start (s), arm angle (rad),
    gripper (0 open, 1 closed)."""

    t_s: Any
    arm_angle_rad: Any
    gripper: Any


@dataclass(frozen=True)
class ServoStep:
    """What :func:`servo` measured on the arm MCU's pins (µs) and the arm motion they give."""

    frames: int
    csv: str
    arm_driver: str
    frames_measured: int
    max_error_us: dict[str, float]
    max_period_error_us: float
    wall_s: float
    arm_motion: ArmMotion = field(repr=False, compare=False)


@dataclass(frozen=True)
class FlightStep:
    """One flight of the built-in vehicle through MAVSDK (:func:`fly`)."""

    mode: str
    log: str
    wall_s: float
    items: int
    readback_matches: bool
    waypoint_bound_m: float | None
    landed: bool
    jitter: dict[str, Any] | None
    arm_driven_by: str
    sim_s: float = 0.0  # the vehicle's simulated clock at the end of the run, s
    clock: str = ""  # what the flight's waits ran on (lockstep: the vehicle's clock, driven)


@dataclass(frozen=True)
class Px4FlightStep:
    """The offboard flight on real PX4 SITL through ``flatuav hil`` (:func:`fly_px4`)."""

    ulog: str
    mcap: str
    plan_start_s: float
    plan_end_s: float
    settle_error_m: float
    landed: bool
    sim_s: float
    wall_s: float
    lockstep_rate: float
    params: dict[str, float]
    arm_driven_by: str


@dataclass(frozen=True)
class ReportStep:
    """One report: its HTML, its SUMMARY.json content, the grasp numbers (m, s) and, for the PX4
    flight, its Rerun recording and the plant's ground-truth grasp."""

    html: str
    summary: dict[str, Any]
    grasp: dict[str, float | None]
    rerun: str | None = None
    grasp_truth: dict[str, float] | None = None


@dataclass
class DemoResults:
    """Everything ``flatuav demo`` did, in the order it did it; :meth:`to_json` is summary.json."""

    out_dir: str
    plan: PlanStep | None = None
    servo: ServoStep | None = None
    flights: dict[str, FlightStep | Px4FlightStep] = field(default_factory=dict)
    reports: dict[str, ReportStep] = field(default_factory=dict)
    rerun: str | None = None
    wall_time_s: float | None = None
    headline: dict[str, Any] | None = None

    def to_json(self) -> dict[str, Any]:
        """The results as summary.json stores them (the arm motion arrays are left out)."""
        doc = asdict(self)
        if doc["servo"] is not None:
            doc["servo"].pop("arm_motion")
        doc["reports"] = {name: {k: v for k, v in report.items() if v is not None}
                          for name, report in doc["reports"].items()}
        doc["reports"]["rerun"] = doc.pop("rerun")
        return doc


def plan(spec: Path, out: Path, console: Console) -> PlanStep:
    """Plan ``spec`` into ``out/plan.json`` (+ plan figures) and print the constraint table."""
    from flatuav.planning.certify import violations
    from flatuav.planning.plan_cli import constraints_table
    from flatuav.planning.plan_io import save_plan
    from flatuav.planning.planner import plan_file
    from flatuav.planning.plots import write_figures

    result = plan_file(spec)
    with output_set(inputs=[spec]) as outs:  # renamed into place together when all are written
        save_plan(result.plan, outs.file(out / "plan.json", "plan.json"))
        write_figures(result, outs.folder(out, "--out"))
    console.print(constraints_table(result.plan.constraints))
    broken = violations(result.plan.constraints)
    if broken:
        raise InputError(f"{spec}: the plan breaks a bound: {broken[0]}")
    console.print(
        f"time-optimal {result.timing.duration_s:.2f} s, uniform scaling (paper) "
        f"{result.uniform.duration_s:.2f} s; grip point passed at "
        f"{result.grip_miss.distance_m * 100:.1f} cm at t = {result.grip_time_s:.2f} s"
    )
    margins = {name: entry.margin for name, entry in result.plan.constraints.items()}
    return PlanStep(
        spec=str(spec),
        plan_json=str(out / "plan.json"),
        duration_s=float(result.timing.duration_s),
        uniform_scaling_duration_s=float(result.uniform.duration_s),
        grip_miss_m=float(result.grip_miss.distance_m),
        grip_tolerance_m=float(result.plan.task.grip_tolerance_m),
        lowest_z_m=float(max(result.plan.samples["z"])),
        grip_time_s=float(result.grip_time_s),
        paper_curve_grip_miss_m=(
            float(result.paper_grip_miss.distance_m) if result.paper_grip_miss is not None else None
        ),
        constraint_margins={name: float(m) for name, m in margins.items()},
        smallest_margin=min(margins.items(), key=lambda kv: _relative_margin(result, kv)),
    )


def _relative_margin(result: Any, item: tuple[str, float]) -> float:
    entry = result.plan.constraints[item[0]]
    limit = abs(entry.limit)
    return item[1] / limit if limit > 0 else item[1]


def servo(plan_json: Path, out: Path, console: Console) -> ServoStep:
    """Turn the plan's arm motion into the 3-channel 50 Hz pulse schedule (``servo.csv``) and play
    it on the arm MCU: the real firmware ELF in simavr when the AVR tools are here, else the
    Python servo model. Returns what was measured on the MCU's pins, and the arm trajectory
    (``arm_t_s``, ``arm_angle_rad``, ``gripper``) those pulses give, which the plant's arm follows.
    """
    from flatuav.firmware_bridge.mcu_playback import (
        play_schedule_on_simulated_mcu,
        pulses_to_arm,
        python_servo_model,
    )
    from flatuav.firmware_bridge.mcu_sim import tools_available
    from flatuav.firmware_bridge.servo import load_calibration, servo_schedule, write_schedule_csv
    from flatuav.planning.plan_io import load_plan

    calibration = load_calibration(None)
    schedule = servo_schedule(load_plan(plan_json), calibration)
    with atomic_output(out / "servo.csv", inputs=[plan_json]) as tmp:
        write_schedule_csv(schedule, tmp)
    available, reason = tools_available()
    if available:
        with _progress(console, "arm MCU (firmware in simavr)") as (progress, bar):
            def on_progress(done: float, total: float, *_: Any) -> None:
                progress.update(bar, completed=done, total=total or 1)

            playback = play_schedule_on_simulated_mcu(schedule, calibration, progress=on_progress)
        if playback.error:
            raise VehicleError(f"arm MCU in simavr: {playback.error}")
    else:
        console.print(f"[yellow]AVR tools missing ({reason}); using the Python servo model[/]")
        playback = python_servo_model(schedule, calibration)
    t_s, arm_angle_rad, gripper = pulses_to_arm(playback, calibration)
    errors = {name: float(e) for name, e in playback.max_error_us.items()}
    console.print(
        f"servo schedule: {len(schedule)} frames at 50 Hz -> {playback.driver}; "
        f"pins vs schedule max error {max(errors.values()):.2f} µs over {playback.frames_measured} frames"
    )
    return ServoStep(frames=len(schedule), csv=str(out / "servo.csv"), arm_driver=playback.driver,
                     frames_measured=int(playback.frames_measured), max_error_us=errors,
                     max_period_error_us=float(playback.max_period_error_us),
                     wall_s=float(playback.wall_time_s),
                     arm_motion=ArmMotion(t_s, arm_angle_rad, gripper))


def fly(
    plan_json: Path,
    out: Path,
    mode: str,
    speed: float | None,
    console: Console,
    arm_motion: ArmMotion | None = None,
) -> FlightStep:
    """Fly ``plan_json`` on the built-in vehicle through MAVSDK in ``mode``, record MCAP
    (:func:`flatuav.builtin_flight.fly_builtin`: the vehicle's lockstep clock, driven by the
    uploader, so the flight does not depend on how busy the machine is).

    ``speed``: at most this many simulated seconds per wall second (None: as fast as the CPU
    allows). ``arm_motion``: what the arm MCU output, which the plant's arm then follows in an
    offboard flight (see :func:`servo`)."""
    from flatuav.planning.plan_io import load_plan

    from .builtin_flight import fly_builtin

    record = out / f"flight_{mode}.mcap"
    # Offboard streams the plan on its own clock, so there the arm follows what the arm MCU output
    # (from OFFBOARD entry = plan t = 0); in a mission the DO_GRIPPER/DO_SET_SERVO items move it.
    arm = None
    if mode == "offboard" and arm_motion is not None:
        from flatuav.hil.vehicle.arm_driver import ArmTrajectory

        arm = ArmTrajectory(arm_motion.t_s, arm_motion.arm_angle_rad, arm_motion.gripper)
    plan_doc = load_plan(plan_json)
    started = time.perf_counter()
    with _progress(console, f"{mode} flight") as (progress, bar), \
            _mavsdk_log(out / f"mavsdk_{mode}.log", console):
        def on_progress(stage: str, done: float, total: float) -> None:
            progress.update(bar, description=f"{mode}: {stage}", completed=done, total=total or 1)

        flight = fly_builtin(plan_doc, record, mode=mode, arm_trajectory=arm, max_speed=speed,
                             progress=on_progress, timeout_s=120.0, inputs=[plan_json])
    if flight.report is None or flight.error is not None:
        raise VehicleError(f"{mode} flight on the built-in vehicle: {flight.outcome.removeprefix('failed: ')}")
    report = flight.report
    for line in report.lines():
        console.print(f"  {line}")
    return FlightStep(mode=mode, log=str(record), wall_s=round(time.perf_counter() - started, 2),
                      items=report.items, readback_matches=report.readback_matches,
                      waypoint_bound_m=report.max_deviation_m, landed=report.landed,
                      jitter=None if report.jitter is None else report.jitter.summary(),
                      arm_driven_by="arm MCU output (see servo)" if arm is not None
                      else "mission DO_GRIPPER / DO_SET_SERVO items",
                      sim_s=round(flight.sim_s, 2), clock=report.clock)


def fly_px4(plan_json: Path, out: Path, px4_dir: Path, console: Console,
            arm_motion: ArmMotion | None = None) -> Px4FlightStep:
    """Fly ``plan_json`` offboard on real PX4 SITL (none_iris) through ``flatuav hil``: PX4's
    cascaded controllers on our plant, the arm following the arm MCU's output from the plan's
    t = 0. Writes ``px4_offboard.ulg`` (PX4's own log) and ``flight_px4.mcap`` (the plant)."""
    from flatuav.hil.vehicle.arm_driver import ArmTrajectory
    from flatuav.planning.plan_io import load_plan

    from .demo_px4 import PX4_TUNING, fly_on_px4

    plan_doc = load_plan(plan_json)
    params = {**autopilot_limits(plan_doc), **PX4_TUNING}
    arm = (ArmTrajectory(arm_motion.t_s, arm_motion.arm_angle_rad, arm_motion.gripper)
           if arm_motion is not None else None)
    with _progress(console, "PX4 SITL") as (progress, bar), \
            _mavsdk_log(out / "mavsdk_px4.log", console):
        def on_progress(stage: str, done: float, total: float) -> None:
            progress.update(bar, description=f"PX4: {stage}", completed=done, total=total or 1)

        on_progress("starting PX4 and flatuav hil, waiting for EKF2", 0, 1)
        flight = fly_on_px4(plan_doc, px4_dir, out, arm, params, progress=on_progress)
    if flight.ulog is None:
        raise InputError(f"PX4 wrote no ULog (console: {out / 'px4_console.log'})")
    console.print(f"  PX4 flew the plan: settled {flight.settle_error_m * 100:.1f} cm from its first "
                  f"point, plan t = 0 at {flight.plan_start_s:.2f} s PX4 time, "
                  f"{'landed and disarmed' if flight.landed else 'NOT landed'}; "
                  f"{flight.sim_s:.1f} s simulated in {flight.wall_s:.1f} s "
                  f"({flight.rate:.2f}x real time)")
    return Px4FlightStep(ulog=str(flight.ulog), mcap=str(flight.mcap),
                         plan_start_s=float(flight.plan_start_s), plan_end_s=float(flight.plan_end_s),
                         settle_error_m=float(flight.settle_error_m), landed=bool(flight.landed),
                         sim_s=float(flight.sim_s), wall_s=round(flight.wall_s, 2),
                         lockstep_rate=float(flight.rate), params=dict(flight.params),
                         arm_driven_by="arm MCU output (see servo)" if arm is not None else "held")


def reports(out: Path, console: Console) -> tuple[dict[str, ReportStep], str]:
    """Reports of both flights, Figures 16–19 of the offboard flight, and its Rerun replay.

    Returns the reports by flight mode and the path of the Rerun recording (``flight.rrd``)."""
    from flatuav.analysis.analyse import summary_json
    from flatuav.analysis.report import make_report

    done: dict[str, ReportStep] = {}
    for mode, html in (("offboard", "report.html"), ("mission", "report_mission.html")):
        analysis, files = make_report(out / f"flight_{mode}.mcap", out / html, out / "plan.json",
                                      json_path=out / f"report_{mode}.json",
                                      figures_dir=out if mode == "offboard" else None)
        done[mode] = ReportStep(html=str(files.html), summary=summary_json(analysis),
                                grasp=grasp_numbers(analysis))
        console.print(f"  {mode}: {files.html}")
    rrd = _replay(out / "flight_offboard.mcap", out / "plan.json", out / "flight.rrd")
    console.print(f"  Rerun recording: {rrd}")
    return done, rrd


def report_px4(out: Path, flight: Px4FlightStep, console: Console) -> ReportStep:
    """Report of PX4's own ULog against the plan (plan t = 0 where the demo started its clock),
    Figures 16–19 in ``out/figures_px4`` and the Rerun recording ``flight_px4.rrd``."""
    from flatuav.analysis.analyse import summary_json
    from flatuav.analysis.report import make_report

    figures = out / "figures_px4"
    figures.mkdir(exist_ok=True)
    analysis, files = make_report(flight.ulog, out / "report_px4.html", out / "plan.json",
                                  offset_s=flight.plan_start_s, align="time",
                                  json_path=out / "report_px4.json", figures_dir=figures)
    console.print(f"  px4: {files.html} (from PX4's ULog; figures in {figures})")
    rrd = _replay(Path(flight.ulog), out / "plan.json", out / "flight_px4.rrd")
    console.print(f"  Rerun recording of the PX4 flight: {rrd}")
    return ReportStep(html=str(files.html), summary=summary_json(analysis), rerun=rrd,
                      grasp=grasp_numbers(analysis),
                      grasp_truth=truth_grasp(Path(flight.mcap), out / "plan.json",
                                              flight.plan_start_s, flight.plan_end_s))


def truth_grasp(mcap: Path, plan_json: Path, start_s: float, end_s: float) -> dict[str, float]:
    """Closest approach (m) of the plant's true centre (``vehicle_local_position_groundtruth``,
    local NED about the plan's home) to the grip point, and its lowest height (m), between the
    bridge times ``start_s`` and ``end_s`` of the plan's clock."""
    import numpy as np

    from flatuav.logs import open_log
    from flatuav.planning.plan_io import load_plan

    truth = open_log(mcap).frame("vehicle_local_position_groundtruth")
    t = np.asarray(truth.index, dtype=float)
    xyz = truth[["x", "y", "z"]].to_numpy(dtype=float)[(t >= start_s) & (t <= end_s)]
    grip = np.asarray(load_plan(plan_json).task.grip_point_ned_m, dtype=float)
    return {"closest_m": float(np.linalg.norm(xyz - grip, axis=1).min()),
            "lowest_height_m": float(-xyz[:, 2].max())}


def grasp_numbers(analysis: Any) -> dict[str, float | None]:
    """From a report's analysis: closest approach of the vehicle centre to the grip point (m, and
    when, s from plan t = 0), the distance at the planned grip time, and the lowest height above
    the local origin (m) during the plan window. Frame: the log's local NED."""
    import numpy as np

    aligned, pos = analysis.plan, analysis.flight.position
    out: dict[str, float | None] = {"closest_m": None, "closest_at_s": None,
                                    "at_grip_time_m": None, "lowest_height_m": None}
    if aligned is None or pos is None or len(pos) == 0:
        return out
    a, b = aligned.window_s
    window = pos[(pos.index >= a) & (pos.index <= b)]
    if len(window) == 0:
        return out
    out["lowest_height_m"] = float(-window["z"].max())
    if aligned.grip_point_ned_m is not None:
        xyz = window[["x", "y", "z"]].to_numpy(dtype=float)
        dist = np.linalg.norm(xyz - np.asarray(aligned.grip_point_ned_m, float), axis=1)
        k = int(np.argmin(dist))
        out["closest_m"] = float(dist[k])
        out["closest_at_s"] = float(window.index[k] - aligned.t0_s)
        if aligned.grip_time_s is not None:
            at = np.array([np.interp(aligned.grip_time_s, window.index, window[c]) for c in "xyz"])
            out["at_grip_time_m"] = float(np.linalg.norm(at - aligned.grip_point_ned_m))
    return out


def _replay(log: Path, plan_json: Path, rrd: Path) -> str:
    from flatuav.logs import open_log
    from flatuav.logs.replay import replay
    from flatuav.planning.plan_io import load_plan

    with atomic_output(rrd, inputs=[log, plan_json], what="--out") as tmp:
        replay(open_log(log), save=tmp, plan=load_plan(plan_json))
    return str(rrd)


def headline(results: DemoResults) -> dict[str, Any]:
    """The three numbers (tracking RMS, max attitude deviation, smallest constraint margin) and
    the grasp's outcome of each flight."""
    offboard = results.reports["offboard"].summary
    tracking = offboard.get("tracking") or {}
    attitude = offboard.get("attitude") or {}
    rms = tracking.get("time_aligned_rms_m")
    dev = attitude.get("max_dev_deg") or {}
    worst_dev = max((v for v in dev.values() if v is not None), default=None) if dev else None
    margin_name, margin = results.plan.smallest_margin
    verdicts = offboard.get("verdicts", [])
    attitude_verdicts = [v for v in verdicts if v.get("name", "").endswith("deviation")]
    attitude_ok = bool(attitude_verdicts) and all(v.get("passed") for v in attitude_verdicts)
    failed = [v["name"] for v in verdicts if not v.get("passed")]
    rows = [
        {"what": "tracking RMS (offboard, time-aligned to the plan)",
         "value": "n/a" if rms is None else f"{rms:.3f} m", "verdict": ""},
        {"what": f"max attitude deviation from the {attitude.get('reference', 'plan')}",
         "value": "n/a" if worst_dev is None else f"{worst_dev:.2f}°",
         "verdict": "within the paper's ±1°/±4°" if attitude_ok else "outside the paper's ±1°/±4°"},
        {"what": f"smallest constraint margin of the plan ({margin_name})", "value": f"{margin:.3g}",
         "verdict": "ok" if margin >= 0 else "VIOLATED"},
    ]
    grasps = {mode: grasp_row(results.reports[mode].summary, mode)
              for mode in ("offboard", "mission", "px4") if mode in results.reports}
    rows += [row for row in grasps.values() if row is not None]
    if failed:
        rows.append({"what": "report verdicts failed", "value": str(len(failed)),
                     "verdict": ", ".join(failed)})
    doc = {"tracking_rms_m": rms, "max_attitude_deviation_deg": worst_dev,
           "smallest_margin": {"constraint": margin_name, "margin": margin},
           "grasp": {m: (results.reports[m].summary.get("grasp") or {}).get("verdict")
                     for m in grasps}, "rows": rows}
    if "px4" in results.reports:
        doc["comparison"] = controller_comparison(results)
    return doc


def _controller_numbers(report: ReportStep) -> dict[str, Any]:
    """One column of the comparison: the report's own grasp and lowest height (SUMMARY.json)
    when it has them, else :func:`grasp_numbers` of the demo."""
    summary, grasp = report.summary, dict(report.grasp or {})
    g, low = summary.get("grasp") or {}, summary.get("lowest_height") or {}
    if g.get("centre_closest"):
        grasp["closest_m"] = g["centre_closest"]["distance_m"]
        grasp["at_grip_time_m"] = g.get("centre_at_grip_time_m", grasp.get("at_grip_time_m"))
        grasp["tip_closest_m"] = (g.get("gripper_closest") or {}).get("distance_m")
    if low.get("height_m") is not None:
        grasp["lowest_height_m"] = low["height_m"]
    tracking, attitude = summary.get("tracking") or {}, summary.get("attitude") or {}
    dev = [v for v in (attitude.get("max_dev_deg") or {}).values() if v is not None]
    rms_dev = [v for v in (attitude.get("rms_dev_deg") or {}).values() if v is not None]
    return {"tracking_rms_m": tracking.get("time_aligned_rms_m"),
            "tracking_max_m": tracking.get("time_aligned_max_m"),
            "attitude_max_dev_deg": max(dev) if dev else None,
            "attitude_rms_dev_deg": max(rms_dev) if rms_dev else None,
            "attitude_reference": attitude.get("reference"), **grasp}


def controller_comparison(results: DemoResults) -> dict[str, Any]:
    """PX4's cascaded controllers (real PX4 SITL + flatuav hil) beside the built-in vehicle's
    SM-PID, both offboard on the same plant and plan: tracking, attitude deviation from each
    controller's own setpoint, lowest height, and the grasp's closest approach (vehicle centre)."""
    plan = results.plan
    tolerance = plan.grip_tolerance_m or 0.05
    px4 = _controller_numbers(results.reports["px4"])
    builtin = _controller_numbers(results.reports["offboard"])

    def fmt(value: float | None, unit: str, scale: float = 1.0, digits: int = 3) -> str:
        return "n/a" if value is None else f"{value * scale:.{digits}f} {unit}"

    rows = []
    for what, key, unit, scale, digits in (
            ("tracking RMS (time-aligned)", "tracking_rms_m", "m", 1.0, 3),
            ("tracking max", "tracking_max_m", "m", 1.0, 3),
            ("max attitude deviation from own setpoint", "attitude_max_dev_deg", "°", 1.0, 2),
            ("RMS attitude deviation from own setpoint", "attitude_rms_dev_deg", "°", 1.0, 2),
            ("lowest height (plan window)", "lowest_height_m", "m", 1.0, 3),
            ("closest approach to the grip point", "closest_m", "cm", 100.0, 1),
            ("closest approach of the gripper tip", "tip_closest_m", "cm", 100.0, 1),
            ("distance at the planned grip time", "at_grip_time_m", "cm", 100.0, 1)):
        rows.append({"what": what, "values": [fmt(px4.get(key), unit, scale, digits),
                                              fmt(builtin.get(key), unit, scale, digits)]})

    def verdict(numbers: dict[str, Any]) -> str:
        closest = numbers.get("closest_m")
        if closest is None:
            return "n/a"
        return "GRASP (within tolerance)" if closest <= tolerance else \
            f"miss by {(closest - tolerance) * 100:.1f} cm"
    rows.append({"what": f"grasp (tolerance {tolerance * 100:.0f} cm)",
                 "values": [verdict(px4), verdict(builtin)]})
    truth = results.reports["px4"].grasp_truth or {}
    rows.append({"what": "closest approach, plant ground truth (MCAP)",
                 "values": [fmt(truth.get("closest_m"), "cm", 100.0, 1), "(as above)"]})
    rows.append({"what": "grasp on the ground truth", "values": [verdict(truth), ""]})
    flight = results.flights["px4"]
    notes = [f"the plan's lowest height is {-plan.lowest_z_m:.3f} m",
             "PX4's rows are from its ULog (EKF2 estimate; local origin = EKF origin = the plan's "
             "home) except the ground-truth ones; the built-in vehicle logs its plant's state; "
             f"attitude references: PX4 "
             f"{px4.get('attitude_reference')}, built-in {builtin.get('attitude_reference')}",
             f"PX4 lockstep: {flight.sim_s:.1f} s simulated in {flight.wall_s:.1f} s wall "
             f"({flight.lockstep_rate:.2f}x)"]
    return {"title": "PX4 v1.14 cascaded controllers vs built-in SM-PID (offboard, same plant)",
            "columns": ["PX4 SITL + flatuav hil", "built-in vehicle"], "rows": rows,
            "notes": [n for n in notes if n], "px4": px4, "builtin": builtin}


def grasp_row(summary: dict[str, Any], mode: str) -> dict[str, str] | None:
    """Headline row of one report's grasp outcome (closest approach to the grip point, NED m)."""
    g = summary.get("grasp")
    if not g or not g.get("centre_closest"):
        return None
    value = f"{g['centre_closest']['distance_m']:.3f} m"
    if g.get("gripper_closest"):
        value += f" / tip {g['gripper_closest']['distance_m']:.3f} m"
    tol = g.get("tolerance_m")
    return {"what": f"grasp ({mode}): closest approach of centre / gripper to the grip point",
            "value": value, "verdict": f"{g['verdict']} (tolerance {tol:g} m)" if tol else "n/a"}


def _mavsdk_log(path: Path, console: Console):
    """MAVSDK's own log lines to ``path`` during a flight; warnings and errors also on the console."""
    from flatuav.firmware_bridge.upload_link import mavsdk_log

    return mavsdk_log(path, lambda text: console.print(f"[yellow]MAVSDK: {escape(text)}[/]",
                                                       highlight=False))


@contextmanager
def _progress(console: Console, title: str) -> Iterator[tuple[Progress, TaskID]]:
    """A transient rich progress bar, yielding (progress, task id)."""
    with Progress(TextColumn("{task.description}"), BarColumn(), TimeElapsedColumn(),
                  console=console, transient=True) as progress:
        yield progress, progress.add_task(title, total=1)


__all__ = ["ArmMotion", "DemoResults", "FlightStep", "PlanStep", "Px4FlightStep", "ReportStep",
           "ServoStep", "autopilot_limits", "fly", "fly_px4", "headline", "plan", "report_px4",
           "reports", "servo"]
