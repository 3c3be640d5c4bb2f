"""The steps of ``flatuav demo`` (see :mod:`flatuav.demo`), each usable on its own.

Frames: every file written is local NED about the plan's home (PLAN.json, MCAP, .rrd), except the
report's top-view axes, which say so on the figure.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, Progress, TaskID, TextColumn, TimeElapsedColumn

from .errors import InputError, VehicleError


def plan(spec: Path, out: Path, console: Console) -> dict[str, Any]:
    """Plan ``spec`` into ``out/plan.json`` (+ plan figures) and print the constraint table."""
    from flatuav.planning.certify import violations
    from flatuav.planning.plan_cli import constraints_table
    from flatuav.planning.plan_io import save_plan
    from flatuav.planning.planner import plan_file
    from flatuav.planning.plots import write_figures

    result = plan_file(spec)
    save_plan(result.plan, out / "plan.json")
    write_figures(result, out)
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
    return {
        "spec": str(spec),
        "plan_json": str(out / "plan.json"),
        "duration_s": result.timing.duration_s,
        "uniform_scaling_duration_s": result.uniform.duration_s,
        "grip_miss_m": result.grip_miss.distance_m,
        "grip_time_s": result.grip_time_s,
        "paper_curve_grip_miss_m": (
            result.paper_grip_miss.distance_m if result.paper_grip_miss is not None else None
        ),
        "constraint_margins": margins,
        "smallest_margin": min(margins.items(), key=lambda kv: _relative_margin(result, kv)),
    }


def _relative_margin(result: Any, item: tuple[str, float]) -> float:
    entry = result.plan.constraints[item[0]]
    limit = abs(entry.limit)
    return item[1] / limit if limit > 0 else item[1]


def servo(plan_json: Path, out: Path, console: Console) -> dict[str, Any]:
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
    write_schedule_csv(schedule, out / "servo.csv")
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
    return {"frames": len(schedule), "csv": str(out / "servo.csv"), "arm_driver": playback.driver,
            "frames_measured": int(playback.frames_measured), "max_error_us": errors,
            "max_period_error_us": float(playback.max_period_error_us),
            "wall_s": float(playback.wall_time_s),
            "_arm_trajectory": (t_s, arm_angle_rad, gripper)}


def fly(
    plan_json: Path,
    out: Path,
    mode: str,
    speed: float,
    console: Console,
    arm_trajectory: tuple | None = None,
) -> dict[str, Any]:
    """Start the built-in vehicle, fly ``plan_json`` through MAVSDK in ``mode``, record MCAP.

    ``arm_trajectory`` (t_s from the manoeuvre start, arm angle rad, gripper 0/1): what the arm
    MCU output, which the plant's arm then follows (see :func:`servo`)."""
    from flatuav.firmware_bridge.upload import fly_plan
    from flatuav.hil.vehicle import BuiltinVehicle, VehicleConfig
    from flatuav.hil.vehicle.testing import free_udp_port
    from flatuav.planning.plan_io import load_plan

    record = out / f"flight_{mode}.mcap"
    record.unlink(missing_ok=True)
    client_port = free_udp_port()
    # Offboard streams the plan on its own clock, so there the arm follows what the arm MCU output
    # (from OFFBOARD entry = plan t = 0); in a mission the DO_GRIPPER/DO_SET_SERVO items move it.
    arm = None
    if mode == "offboard" and arm_trajectory is not None:
        from flatuav.hil.vehicle.arm_driver import ArmTrajectory

        arm = ArmTrajectory(*arm_trajectory)
    config = VehicleConfig(api_local_port=0, api_remote=("127.0.0.1", client_port),
                           gcs_local_port=None, speed=speed, record=record, arm_trajectory=arm)
    plan_doc = load_plan(plan_json)
    started = time.perf_counter()
    mavsdk_log = out / f"mavsdk_{mode}.log"
    with _progress(console, f"{mode} flight") as (progress, bar), _MavsdkLog(mavsdk_log, console):
        def on_progress(stage: str, done: float, total: float) -> None:
            progress.update(bar, description=f"{mode}: {stage}", completed=done, total=total or 1)

        vehicle = BuiltinVehicle(config).start()
        try:
            report = fly_plan(plan_doc, f"udpin://127.0.0.1:{client_port}", mode=mode, fly=True,
                              progress=on_progress, time_scale=speed, timeout_s=120.0,
                              autopilot_params=autopilot_limits(plan_doc))
        finally:
            vehicle.stop()
    if vehicle.error is not None:
        raise VehicleError(f"built-in vehicle failed during the {mode} flight: {vehicle.error}")
    for line in report.lines():
        console.print(f"  {line}")
    return {"mode": mode, "log": str(record), "wall_s": round(time.perf_counter() - started, 2),
            "items": report.items, "readback_matches": report.readback_matches,
            "waypoint_bound_m": report.max_deviation_m, "landed": report.landed,
            "jitter": None if report.jitter is None else report.jitter.summary(),
            "arm_driven_by": "arm MCU output (see servo)" if arm is not None
            else "mission DO_GRIPPER / DO_SET_SERVO items"}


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


def reports(out: Path, console: Console) -> dict[str, Any]:
    """Reports of both flights, Figures 16–19 of the offboard flight, and its Rerun replay."""
    from flatuav.analysis.analyse import summary_json
    from flatuav.analysis.report import make_report

    done: dict[str, Any] = {}
    for mode, html in (("offboard", "report.html"), ("mission", "report_mission.html")):
        analysis, files = make_report(out / f"flight_{mode}.mcap", out / html, out / "plan.json",
                                      json_path=out / f"report_{mode}.json",
                                      figures_dir=out if mode == "offboard" else None)
        done[mode] = {"html": str(files.html), "summary": summary_json(analysis)}
        console.print(f"  {mode}: {files.html}")
    done["rerun"] = _replay(out / "flight_offboard.mcap", out / "plan.json", out / "flight.rrd")
    console.print(f"  Rerun recording: {done['rerun']}")
    return done


def _replay(log: Path, plan_json: Path, rrd: Path) -> str:
    from flatuav.logs import open_log
    from flatuav.logs.replay import replay
    from flatuav.planning.plan_io import load_plan

    rrd.unlink(missing_ok=True)
    replay(open_log(log), save=rrd, plan=load_plan(plan_json))
    return str(rrd)


def headline(results: dict[str, Any]) -> dict[str, Any]:
    """The three numbers (tracking RMS, max attitude deviation, smallest constraint margin) and
    the grasp's outcome of each flight."""
    offboard = results["reports"]["offboard"]["summary"]
    tracking = offboard.get("tracking") or {}
    attitude = offboard.get("attitude") or {}
    rms = tracking.get("time_aligned_rms_m")
    dev = attitude.get("max_dev_deg") or {}
    worst_dev = max((v for v in dev.values() if v is not None), default=None) if dev else None
    margin_name, margin = results["plan"]["smallest_margin"]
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
    grasps = {mode: grasp_row(results["reports"][mode]["summary"], mode)
              for mode in ("offboard", "mission") if mode in results["reports"]}
    rows += [row for row in grasps.values() if row is not None]
    if failed:
        rows.append({"what": "report verdicts failed", "value": str(len(failed)),
                     "verdict": ", ".join(failed)})
    return {"tracking_rms_m": rms, "max_attitude_deviation_deg": worst_dev,
            "smallest_margin": {"constraint": margin_name, "margin": margin},
            "grasp": {m: (results["reports"][m]["summary"].get("grasp") or {}).get("verdict")
                      for m in grasps}, "rows": rows}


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


class _MavsdkLog:
    """Route MAVSDK's own log lines to a file (errors also to the console) during a flight."""

    def __init__(self, path: Path, console: Console) -> None:
        self._path, self._console = path, console
        self._fh = None

    def __enter__(self) -> _MavsdkLog:
        from mavsdk.logging import LogLevel, log_subscribe

        self._fh = self._path.open("w")

        def handler(level: LogLevel, message: str, file: str | None, line: int) -> bool:
            self._fh.write(f"{level.name} {message} ({file}:{line})\n")
            if level >= LogLevel.ERROR:
                self._console.print(f"[red]MAVSDK: {escape(message)}[/]", highlight=False)
            return True  # handled: keep MAVSDK's coloured lines off the terminal

        log_subscribe(handler)
        return self

    def __exit__(self, *exc) -> None:
        from mavsdk.logging import log_unsubscribe

        log_unsubscribe()
        self._fh.close()


@contextmanager
def _progress(console: Console, title: str) -> Iterator[tuple[Progress, TaskID]]:
    """A transient rich progress bar, yielding (progress, task id)."""
    with Progress(TextColumn("{task.description}"), BarColumn(), TimeElapsedColumn(),
                  console=console, transient=True) as progress:
        yield progress, progress.add_task(title, total=1)


__all__ = ["plan", "servo", "fly", "reports", "headline"]
