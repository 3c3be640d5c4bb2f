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

from flatuav.campaign.builtin_flight import autopilot_limits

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
    grip_planning_tolerance_m: float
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
    #: the plan's home in PX4's local frame (EKF origin), NED m: every setpoint was shifted by it
    plan_offset_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class ReportStep:
    """One report: its HTML, its SUMMARY.json content, the grasp's numbers (:func:`grasp_numbers`:
    m, s) and, for the PX4 flight, its Rerun recording."""

    html: str
    summary: dict[str, Any]
    grasp: dict[str, Any]
    rerun: str | None = None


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
    from flatuav.planning.plan_cli import constraints_table, grip_line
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
        f"{result.uniform.duration_s:.2f} s; {grip_line(result)}"
    )
    margins = {name: entry.margin for name, entry in result.plan.constraints.items()}
    return PlanStep(
        spec=str(spec),
        plan_json=str(out / "plan.json"),
        duration_s=float(result.timing.duration_s),
        uniform_scaling_duration_s=float(result.uniform.duration_s),
        grip_miss_m=float(result.grip_miss.distance_m),
        grip_tolerance_m=float(result.plan.task.grip_tolerance_m),
        grip_planning_tolerance_m=float(result.plan.task.grip_planning_tolerance_m),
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
    (:func:`flatuav.campaign.builtin_flight.fly_builtin`: the vehicle's lockstep clock, driven by the
    uploader, so the flight does not depend on how busy the machine is).

    ``speed``: at most this many simulated seconds per wall second (None: as fast as the CPU
    allows). ``arm_motion``: what the arm MCU output, which the plant's arm then follows in an
    offboard flight (see :func:`servo`)."""
    from flatuav.campaign.builtin_flight import fly_builtin
    from flatuav.planning.plan_io import load_plan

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

    from .demo_px4 import PX4_TUNING, autopilot_limits, fly_on_px4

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
    offset = flight.plan_offset_ned_m
    console.print(f"  PX4's EKF origin: the plan's home is at N {offset[0]:.3f}, E {offset[1]:.3f}, "
                  f"D {offset[2]:.3f} m in its local frame; the setpoints are shifted by that")
    console.print(f"  PX4 flew the plan: {flight.settle_error_m * 100:.1f} cm from its first "
                  f"point when it started, plan t = 0 at {flight.plan_start_s:.2f} s PX4 time, "
                  f"{'landed and disarmed' if flight.landed else 'NOT landed'}; "
                  f"{flight.sim_s:.1f} s simulated in {flight.wall_s:.1f} s "
                  f"({flight.rate:.2f}x real time)")
    return Px4FlightStep(ulog=str(flight.ulog), mcap=str(flight.mcap),
                         plan_start_s=float(flight.plan_start_s), plan_end_s=float(flight.plan_end_s),
                         settle_error_m=float(flight.settle_error_m), landed=bool(flight.landed),
                         sim_s=float(flight.sim_s), wall_s=round(flight.wall_s, 2),
                         lockstep_rate=float(flight.rate), params=dict(flight.params),
                         arm_driven_by="arm MCU output (see servo)" if arm is not None else "held",
                         plan_offset_ned_m=tuple(float(v) for v in flight.plan_offset_ned_m))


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
    with the plant's ground truth from ``flight_px4.mcap`` (``--truth``: the grasp is judged on
    it), Figures 16–19 in ``out/figures_px4`` and the Rerun recording ``flight_px4.rrd``."""
    from flatuav.analysis.analyse import summary_json
    from flatuav.analysis.report import make_report

    figures = out / "figures_px4"
    figures.mkdir(exist_ok=True)
    analysis, files = make_report(flight.ulog, out / "report_px4.html", out / "plan.json",
                                  offset_s=flight.plan_start_s, align="time",
                                  json_path=out / "report_px4.json", figures_dir=figures,
                                  truth_path=flight.mcap)
    console.print(f"  px4: {files.html} (from PX4's ULog, the grasp on the plant's ground truth "
                  f"in {Path(flight.mcap).name}; figures in {figures})")
    rrd = _replay(Path(flight.ulog), out / "plan.json", out / "flight_px4.rrd")
    console.print(f"  Rerun recording of the PX4 flight: {rrd}")
    return ReportStep(html=str(files.html), summary=summary_json(analysis), rerun=rrd,
                      grasp=grasp_numbers(analysis))


def grasp_numbers(analysis: Any) -> dict[str, Any]:
    """The grasp of a report's analysis, as the demo shows it (local NED of the log, m; s from
    plan t = 0).

    Keys: ``verdict``, ``source``, ``tolerance_m``, ``margin_m`` (the one rule,
    :func:`flatuav.analysis.grasp_verdict.grasp_verdict`); ``truth`` and ``estimate``: for each
    source of states the log has (None otherwise), ``tip_closest_m`` (gripper tip to the object),
    ``closest_m`` (vehicle centre to the grip point), ``closest_at_s`` and ``at_grip_time_m``
    (centre at the planned grip time); ``lowest_height_m`` above the take-off point over the plan
    window (the report's, on the estimate).
    """
    from flatuav.analysis.grasp_verdict import ESTIMATE, TRUTH

    out: dict[str, Any] = {"verdict": None, "source": None, "tolerance_m": None,
                           "margin_m": None, "truth": None, "estimate": None,
                           "lowest_height_m": None}
    if analysis.lowest is not None:
        out["lowest_height_m"] = float(analysis.lowest.height_m)
    g = analysis.grasp
    if g is None:
        return out
    t0 = analysis.plan.t0_s if analysis.plan is not None else 0.0
    out.update(verdict=g.verdict.label, source=g.verdict.source, tolerance_m=g.tolerance_m,
               margin_m=g.verdict.margin_m)
    for key, source in (("truth", TRUTH), ("estimate", ESTIMATE)):
        m = g.measure(source)
        if m is None:
            continue
        out[key] = {"tip_closest_m": None if m.tip is None else m.tip.distance_m,
                    "closest_m": None if m.centre is None else m.centre.distance_m,
                    "closest_at_s": None if m.centre is None else m.centre.t_s - t0,
                    "at_grip_time_m": m.centre_at_grip_m}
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
    failed = [v["name"] for v in verdicts if v.get("passed") is False]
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
    decided = {m: report_grasp_verdict(results.reports[m].summary) for m in grasps}
    doc = {"tracking_rms_m": rms, "max_attitude_deviation_deg": worst_dev,
           "smallest_margin": {"constraint": margin_name, "margin": margin},
           "grasp": {m: v.label if v is not None else None for m, v in decided.items()},
           "grasp_decision": {m: v.to_json() if v is not None else None
                              for m, v in decided.items()},
           "rows": rows}
    if "px4" in results.reports:
        doc["comparison"] = controller_comparison(results)
    return doc


def report_grasp_verdict(summary: dict[str, Any]) -> Any:
    """:func:`flatuav.analysis.grasp_verdict.grasp_verdict` of a report's SUMMARY.json ``grasp``
    (its deciding source's gripper tip against its tolerance), or None without a grasp."""
    from flatuav.analysis.grasp_verdict import grasp_verdict

    g = summary.get("grasp")
    if not g:
        return None
    tip = (g.get("gripper_closest") or {}).get("distance_m")
    return grasp_verdict(tip, g.get("tolerance_m"), g["source"], g.get("source_detail", ""))


def _controller_numbers(report: ReportStep) -> dict[str, Any]:
    """One column of the comparison: tracking and attitude from the report's SUMMARY.json, the
    grasp from :func:`grasp_numbers`."""
    summary, grasp = report.summary, report.grasp or {}
    tracking, attitude = summary.get("tracking") or {}, summary.get("attitude") or {}
    dev = [v for v in (attitude.get("max_dev_deg") or {}).values() if v is not None]
    rms_dev = [v for v in (attitude.get("rms_dev_deg") or {}).values() if v is not None]
    truth, estimate = grasp.get("truth") or {}, grasp.get("estimate") or {}
    return {"tracking_rms_m": tracking.get("time_aligned_rms_m"),
            "tracking_max_m": tracking.get("time_aligned_max_m"),
            "attitude_max_dev_deg": max(dev) if dev else None,
            "attitude_rms_dev_deg": max(rms_dev) if rms_dev else None,
            "attitude_reference": attitude.get("reference"),
            "lowest_height_m": grasp.get("lowest_height_m"),
            "estimate_closest_m": estimate.get("closest_m"),
            "estimate_tip_closest_m": estimate.get("tip_closest_m"),
            "truth_closest_m": truth.get("closest_m"),
            "truth_tip_closest_m": truth.get("tip_closest_m"),
            "at_grip_time_m": (truth or estimate).get("at_grip_time_m"),
            "has_estimate": bool(estimate), "verdict": report_grasp_verdict(summary)}


def controller_comparison(results: DemoResults) -> dict[str, Any]:
    """PX4's cascaded controllers (real PX4 SITL + flatuav hil) beside the built-in vehicle's
    SM-PID, both offboard on the same plant and plan: tracking, attitude deviation from each
    controller's own setpoint, lowest height, the closest approaches of the vehicle centre and of
    the gripper tip on each source of states, and the grasp verdict by the one rule
    (:func:`report_grasp_verdict`: the gripper tip on the plant's ground truth)."""
    plan = results.plan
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
            ("centre to grip point, closest: autopilot's estimate", "estimate_closest_m", "cm",
             100.0, 2),
            ("gripper tip to object, closest: autopilot's estimate", "estimate_tip_closest_m",
             "cm", 100.0, 2),
            ("centre to grip point, closest: plant's ground truth", "truth_closest_m", "cm",
             100.0, 2),
            ("gripper tip to object, closest: plant's ground truth", "truth_tip_closest_m", "cm",
             100.0, 2),
            ("centre at the planned grip time", "at_grip_time_m", "cm", 100.0, 1)):
        values = [fmt(px4.get(key), unit, scale, digits), fmt(builtin.get(key), unit, scale, digits)]
        if key.startswith("estimate_") and not builtin["has_estimate"]:
            values[1] = "no estimator"
        rows.append({"what": what, "values": values})

    def verdict(numbers: dict[str, Any]) -> str:
        v = numbers["verdict"]
        if v is None or v.passed is None:
            return "n/a"
        margin = v.margin_m * 100
        return (f"{v.label} on the {v.source}, "
                + (f"{margin:.2f} cm to spare" if v.passed else f"missed by {-margin:.2f} cm"))
    tolerance = px4["verdict"].tolerance_m if px4["verdict"] is not None else None
    rows.append({"what": "grasp: gripper tip within "
                 + ("n/a" if tolerance is None else f"{tolerance * 100:g} cm") + " of the object",
                 "values": [verdict(px4), verdict(builtin)]})
    flight = results.flights["px4"]
    notes = [f"the plan's lowest height is {-plan.lowest_z_m:.3f} m; it passes the grip point at "
             f"{plan.grip_miss_m * 100:.2f} cm",
             "PX4's estimate rows are from its ULog (EKF2, about its EKF origin: the plan's home "
             f"is at D {flight.plan_offset_ned_m[2] * 100:+.1f} cm in it, and PX4 was sent the "
             "plan shifted by that), its ground-truth rows from flatuav hil's plant "
             "(flight_px4.mcap, about the plan's home, with the "
             "arm's logged angle); the built-in vehicle flies on its plant's true state (no "
             "estimator); the grasp is judged on the ground truth (one rule: the gripper tip's "
             "closest approach <= task.grip_tolerance_m, unrounded); attitude references: PX4 "
             f"{px4.get('attitude_reference')}, built-in {builtin.get('attitude_reference')}",
             f"PX4 lockstep: {flight.sim_s:.1f} s simulated in {flight.wall_s:.1f} s wall "
             f"({flight.lockstep_rate:.2f}x)"]
    numbers = {name: {k: v for k, v in col.items() if k != "verdict"}
               | {"verdict": None if col["verdict"] is None else col["verdict"].to_json()}
               for name, col in (("px4", px4), ("builtin", builtin))}
    return {"title": "PX4 v1.14 cascaded controllers vs built-in SM-PID (offboard, same plant)",
            "columns": ["PX4 SITL + flatuav hil", "built-in vehicle"], "rows": rows,
            "notes": [n for n in notes if n], **numbers}


def grasp_row(summary: dict[str, Any], mode: str) -> dict[str, str] | None:
    """Headline row of one report's grasp: the gripper tip's closest approach to the object and
    the vehicle centre's to the grip point (NED m), with the verdict of the one rule
    (:func:`report_grasp_verdict`) and the source it was taken on."""
    g = summary.get("grasp")
    verdict = report_grasp_verdict(summary)
    if not g or verdict is None:
        return None
    tip, centre = g.get("gripper_closest"), g.get("centre_closest")
    value = "n/a" if tip is None else f"{tip['distance_m']:.3f} m"
    if centre is not None:
        value += f" (centre {centre['distance_m']:.3f} m)"
    text = verdict.label
    if verdict.passed is not None:
        margin = verdict.margin_m * 100
        text += (f" on the {verdict.source}, tolerance {verdict.tolerance_m:g} m ("
                 + (f"{margin:.2f} cm to spare)" if verdict.passed else f"missed by {-margin:.2f} cm)"))
    return {"what": f"grasp ({mode}): gripper tip's closest approach to the object "
                    "(vehicle centre's to the grip point)",
            "value": value, "verdict": text}


@contextmanager
def _mavsdk_log(path: Path, console: Console) -> Iterator[None]:
    """MAVSDK's own log lines to ``path`` during a flight; warnings and errors also on the console.

    Written like every output (renamed into place when the block ends; a full disk: exit 4)."""
    from flatuav.firmware_bridge.upload_link import mavsdk_log

    with atomic_output(path, what="--out") as tmp, \
            mavsdk_log(tmp, lambda text: console.print(f"[yellow]MAVSDK: {escape(text)}[/]",
                                                       highlight=False)):
        yield


@contextmanager
def _progress(console: Console, title: str) -> Iterator[tuple[Progress, TaskID]]:
    """A transient rich progress bar, yielding (progress, task id)."""
    with Progress(TextColumn("{task.description}"), BarColumn(), TimeElapsedColumn(),
                  console=console, transient=True) as progress:
        yield progress, progress.add_task(title, total=1)


__all__ = ["ArmMotion", "DemoResults", "FlightStep", "PlanStep", "Px4FlightStep", "ReportStep",
           "ServoStep", "autopilot_limits", "fly", "fly_px4", "grasp_numbers", "headline", "plan",
           "report_grasp_verdict", "report_px4", "reports", "servo"]
