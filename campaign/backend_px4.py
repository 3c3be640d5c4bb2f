"""The ``px4`` backend's single run: one plan on real PX4 SITL through ``flatuav hil`` in lockstep
under FlightConditions and PX4 parameters, classified ok / failed / error; the build's parameter list.
Frames: PX4 local NED about the plan's home, body FRD; times on PX4's lockstep clock (s).
"""

from __future__ import annotations

import difflib
import json
import lzma
import math
import tempfile
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flatuav.errors import InputError, VehicleError

from .backend import RunOutcome, RunRequest

__all__ = ["STATUSES", "Px4Param", "Px4RunOutcome", "check_px4_params", "check_spec", "fly_px4_run",
           "fly_run", "plan_arm_trajectory", "px4_parameters"]

STATUSES = ("ok", "failed", "error")
#: What a PX4 run may take in wall seconds by default, behind its simulated-time limits.
WALL_TIMEOUT_S = 900.0
#: The pilot's stages (:attr:`Px4RunOutcome.stage`) from the take-off on: the vehicle is flying.
FLYING_STAGES = ("take-off", "plan", "hold", "landing")
#: The names of a run's files in its campaign folder (:func:`fly_run`).
ULOG_NAME, MCAP_NAME, CONSOLE_NAME, RUN_INFO_NAME = ("px4_offboard.ulg", "flight_px4.mcap",
                                                     "px4_console.log", "px4_run.json")


# -- the build's parameters -------------------------------------------------------------------------

@dataclass(frozen=True)
class Px4Param:
    """One parameter of a PX4 build: ``type`` is ``"INT32"`` or ``"FLOAT"`` (PX4's param types);
    ``minimum``/``maximum``/``units``/``description`` come from the build's parameter metadata
    where it has the parameter (else None / "")."""

    name: str
    type: str
    minimum: float | None = None
    maximum: float | None = None
    units: str = ""
    description: str = ""


_PARAMS_CACHE: dict[tuple[str, int, int], dict[str, Px4Param]] = {}
_PARAMS_LOCK = threading.Lock()


def px4_parameters(px4_build: str | Path) -> dict[str, Px4Param]:
    """Every parameter the build's firmware has, with its type, by name (cached per build).

    Parameters
    ----------
    px4_build : path
        A ``px4_sitl_default`` folder or a PX4-Autopilot tree.

    Returns
    -------
    dict
        Name -> :class:`Px4Param`.

    Notes
    -----
    The names and types are the firmware's own, asked of a PX4 started once for it
    (:func:`flatuav.hil.bridge.px4_process.list_parameters`, about 0.05 s wall). The build's metadata
    (``etc/extras/parameters.json.xz``) adds ranges and units: in v1.14.3 it lists the 1627 runtime
    parameters with the same types, plus 21 lowercase UAVCAN-node ones the SITL firmware does not
    have, which is why it is not the list itself. The cache key is the binary's path, size and
    modification time.
    """
    from flatuav.hil.bridge.px4_process import list_parameters, px4_binary, px4_build_dir

    binary = px4_binary(Path(px4_build))
    info = binary.stat()
    key = (str(binary.resolve()), info.st_size, info.st_mtime_ns)
    with _PARAMS_LOCK:
        if key not in _PARAMS_CACHE:
            meta = _metadata(px4_build_dir(Path(px4_build)))
            names = list_parameters(Path(px4_build))
            _PARAMS_CACHE[key] = {
                name: Px4Param(name, kind, *meta.get(name, (None, None, "", ""))) for name, kind in names.items()}
        return dict(_PARAMS_CACHE[key])


def _metadata(build: Path) -> dict[str, tuple[float | None, float | None, str, str]]:
    path = build / "etc" / "extras" / "parameters.json.xz"
    try:
        doc = json.loads(lzma.decompress(path.read_bytes()))
    except (OSError, ValueError, lzma.LZMAError):
        return {}
    out = {}
    for p in doc.get("parameters", []):
        lo, hi = p.get("min"), p.get("max")
        out[p["name"]] = (None if lo is None else float(lo), None if hi is None else float(hi),
                          str(p.get("units", "")), str(p.get("shortDesc", "")))
    return out


def check_px4_params(px4_build: str | Path, values: Mapping[str, Any]) -> dict[str, float | int]:
    """``values`` checked against the build's parameter list, typed for setting.

    Returns name -> value (``int`` for INT32 parameters, ``float`` for FLOAT ones). Raises
    :class:`InputError` naming the first parameter that the build does not have (with the nearest
    names), an INT32 given a fraction, a non-finite value, or a value outside the build's
    metadata range.
    """
    known = px4_parameters(px4_build)
    out: dict[str, float | int] = {}
    for name, value in values.items():
        param = known.get(name)
        if param is None:
            near = difflib.get_close_matches(name, known, n=3)
            hint = f" (did you mean {', '.join(near)}?)" if near else ""
            raise InputError(f"px4.{name}: this PX4 build has no parameter {name}{hint}")
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise InputError(f"px4.{name} = {value!r}: not a finite number")
        if param.type == "INT32":
            if float(value) != int(value):
                raise InputError(f"px4.{name} = {value!r}: {name} is an INT32 parameter (a whole number)")
            value = int(value)
        else:
            value = float(value)
        low = -math.inf if param.minimum is None else param.minimum
        high = math.inf if param.maximum is None else param.maximum
        if not low <= value <= high:
            raise InputError(f"px4.{name} = {value:g}: outside the build's range [{low:g}, {high:g}]"
                             f"{' ' + param.units if param.units else ''}")
        out[name] = value
    return out


def check_spec(spec: Any) -> None:
    """The px4 backend's ``check`` hook (:data:`flatuav.campaign.backend.BACKENDS`), called with
    the parsed campaign spec before anything starts: ``[campaign].px4`` must be a PX4 build, and
    each ``px4.NAME`` of ``[vary]`` a parameter that build has, with every value its distribution
    can draw of the parameter's type and within the build's range (:func:`check_px4_params`).

    Raises
    ------
    flatuav.errors.InputError
        One line naming the spec, the key and what is wrong (exit 2).
    """
    from flatuav.hil.bridge.px4_process import px4_binary

    src = str(spec.source)
    try:
        px4_binary(Path(spec.px4))
    except InputError as exc:
        raise InputError(f"{src}: [campaign].px4 (or --px4): {exc}") from None
    names = [name for name in spec.vary if name.startswith("px4.")]
    if not names:
        return
    known = px4_parameters(spec.px4)
    for name in names:
        dist, param = spec.vary[name], known.get(name[4:])
        try:
            for value in _values_drawn(dist, param, name):
                check_px4_params(spec.px4, {name[4:]: value})
        except InputError as exc:
            raise InputError(f"{src}: [vary].{exc}") from None


def _values_drawn(dist: Any, param: Px4Param | None, name: str) -> list[Any]:
    """The values of a spec distribution to check against PX4 parameter ``param``: a fixed value
    or each choice, else both ends of its support (the finite ones where PX4 has no bound)."""
    if dist.kind in ("fixed", "choice") or param is None:
        return list(dist.args)
    if param.type == "INT32":
        raise InputError(f"{name} = {dist.text()}: {param.name} is an INT32 parameter (whole "
                         "numbers): draw it with a choice of whole numbers")
    low, high = dist.support
    ends = []
    for end, bound in ((low, param.minimum), (high, param.maximum)):
        if not math.isfinite(end) and bound is not None:
            lo = "-inf" if param.minimum is None else f"{param.minimum:g}"
            hi = "inf" if param.maximum is None else f"{param.maximum:g}"
            raise InputError(f"{name} = {dist.text()}: can draw any value; bound it with min and "
                             f"max within the build's range [{lo}, {hi}]")
        if math.isfinite(end):
            ends.append(end)
    return ends


# -- one run ----------------------------------------------------------------------------------------

@dataclass
class Px4RunOutcome:
    """What one ``px4`` run gave.

    Attributes
    ----------
    status:
        ``ok``: the plan was flown (the grasp may still be a miss; ``landed`` says whether PX4
        landed after it); ``failed``: the flight did not finish (a failsafe: PX4 left OFFBOARD or
        disarmed in the air; PX4 refused to arm, or was farther than 0.5 m from the plan's first
        point when the plan's clock started (:func:`~flatuav.campaign.px4_flight.climb_duration_s`,
        ``SETTLE_HOLD_S``);
        the simulated-time budget ran out in flight); ``error``: the infrastructure failed (PX4
        or our processes exited, PX4 stopped answering, the wall-clock watchdog, PX4 SITL's own
        sensor fault after arming, cancelled, the budget used up before the take-off).
    retryable:
        For ``error``: flying again may succeed (every infrastructure failure but a simulated-time
        budget used up before the take-off, which the same run would use up again); False for
        ``ok`` and ``failed``.
    message:
        One line: why the run ended early ("" for ``ok``).
    vehicle_said:
        PX4's own last warnings (STATUSTEXT of WARNING severity or worse), oldest first.
    sim_s, wall_s:
        Simulated seconds (PX4's lockstep clock) and wall seconds of the whole run.
    ulog, mcap, console:
        PX4's ULog, the bridge's MCAP (the plant's ground truth as
        ``vehicle_local_position_groundtruth`` ...) and PX4's console output, in the run's
        folder (None when not written).
    plan_start_s, plan_end_s:
        Bridge (= PX4) times at which the plan's t = 0 and last setpoints were sent (NaN when the
        plan was not flown): the grasp window in both logs.
    stage:
        How far the run got (``health``, ``take-off``, ``plan``, ... ``done``).
    notes:
        What the pilot noticed without ending the run (e.g. that the plan started before PX4 had
        settled on its first point), and ``settle_error_m``: how far PX4's estimate was from the
        plan's first point when the plan's clock started (averaged over the hold's last second), m.
    instance:
        The PX4 instance number it had.
    drag_feedforward:
        Whether the plan's acceleration setpoints carried the predicted drag (``drag_feedforward``
        of :func:`fly_px4_run`).
    """

    status: str
    retryable: bool
    message: str
    vehicle_said: list[str]
    sim_s: float
    wall_s: float
    ulog: Path | None
    mcap: Path | None
    console: Path | None
    plan_start_s: float = math.nan
    plan_end_s: float = math.nan
    landed: bool = False
    stage: str = ""
    instance: int = -1
    params: dict[str, float | int] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    settle_error_m: float = math.nan
    drag_feedforward: bool = False


def plan_arm_trajectory(plan: Any):
    """The arm's schedule as the arm MCU outputs it for ``plan``: the 50 Hz servo schedule
    (:func:`flatuav.firmware_bridge.servo.servo_schedule`) through the ideal MCU
    (:func:`flatuav.firmware_bridge.mcu_playback.python_servo_model`) and the servo calibration
    inverted (:func:`flatuav.firmware_bridge.mcu_playback.pulses_to_arm`), as an
    :class:`flatuav.hil.vehicle.arm_driver.ArmTrajectory` (s from the plan's t = 0, rad, 0/1).
    The MCU's own timing errors are the conditions' ``arm_timing_offset_s``."""
    from flatuav.firmware_bridge.mcu_playback import pulses_to_arm, python_servo_model
    from flatuav.firmware_bridge.servo import load_calibration, servo_schedule
    from flatuav.hil.vehicle.arm_driver import ArmTrajectory

    calibration = load_calibration(None)
    t_s, angle, gripper = pulses_to_arm(python_servo_model(servo_schedule(plan, calibration)), calibration)
    return ArmTrajectory(t_s, angle, gripper)


def fly_px4_run(
    plan: Any,
    px4_build: str | Path,
    workdir: str | Path,
    conditions: Any | None = None,
    px4_params: Mapping[str, Any] | None = None,
    *,
    arm_trajectory: Any | None = None,
    tuning: bool = True,
    sim_timeout_s: float | None = None,
    wall_timeout_s: float = WALL_TIMEOUT_S,
    cancel: threading.Event | Any | None = None,
    instance: int | None = None,
    vehicle: Any | None = None,
    drag_feedforward: bool | None = None,
) -> Px4RunOutcome:
    """Fly one plan on real PX4 SITL (none_iris) through ``flatuav hil`` in lockstep.

    Parameters
    ----------
    plan:
        :class:`flatuav.planning.plan_io.Plan` (local NED about ``task.home``).
    px4_build:
        A ``px4_sitl_default`` build folder or a PX4-Autopilot tree.
    workdir:
        The run's own folder (made if missing): its logs end up there, PX4 works in ``px4/``
        inside it (removed at the end).
    conditions:
        :class:`flatuav.hil.conditions.FlightConditions` of the plant and sensors (None: nominal).
    px4_params:
        PX4 parameters (``px4.NAME`` of a campaign spec), checked against the build's list
        (:func:`check_px4_params`) and set after the plan's limits and
        :data:`flatuav.campaign.px4_flight.PX4_TUNING` (``tuning=False``: without those).
    arm_trajectory:
        The arm's schedule from the plan's t = 0 (default: :func:`plan_arm_trajectory`).
    sim_timeout_s:
        Simulated-time budget of the run (default: the plan's duration + 400 s); each stage has
        a tighter limit of its own in simulated time.
    wall_timeout_s:
        The wall-clock watchdog behind them.
    cancel:
        Anything with ``is_set()`` (a ``threading.Event``, the campaign's cancel flag): the run
        ends ``error`` (retryable) at its next check once it is set.
    instance:
        PX4 instance number (default: a free one from 10 up).
    vehicle:
        The nominal vehicle the plant is (a :class:`flatuav.planning.vehicle.VehicleParams` or a
        TOML path; default: the plan's vehicle block, else the default vehicle); the conditions
        make it the true one.
    drag_feedforward:
        Add the drag the plan's vehicle would feel at the plan's velocity through still air to the
        plan's acceleration setpoints (:func:`flatuav.campaign.px4_flight.run_px4_flight`); default
        (None): whenever the plant applies drag, which a campaign's wind always turns on. The wind
        is not known to the pilot. ``False`` flies the plan's acceleration alone.

    Returns
    -------
    Px4RunOutcome
        Never raises for what happened in the run; raises :class:`InputError` for a bad build or
        parameter (nothing started), and passes interrupts on after stopping everything.

    Notes
    -----
    Each run has its own PX4 instance and UDP port map (a copy of the build's
    ``px4-rc.mavlink`` with ports of its own: PX4 sends every instance above 9 to UDP 14549
    otherwise) and its TCP port 4560 + N, held by the bridge from before PX4 starts. PX4 is
    started with PR_SET_PDEATHSIG from the calling thread (a dead worker takes its PX4 along) and
    its process group is stopped at the end; nothing else is touched.
    """
    from flatuav.hil.bridge.px4_process import sensor_fault_after_arming

    from .px4_flight import (
        PX4_TUNING,
        Px4FlightFailed,
        Px4SimBudgetExceeded,
        autopilot_limits,
        run_px4_flight,
    )

    checked = check_px4_params(px4_build, dict(px4_params or {}))
    params: dict[str, float | int] = {**autopilot_limits(plan), **PX4_TUNING} if tuning else {}
    params.update(checked)
    if arm_trajectory is None:
        arm_trajectory = plan_arm_trajectory(plan)
    out = Path(workdir)
    event = _CancelEvent(cancel) if cancel is not None else None
    _route_mavsdk_log()
    flight = run_px4_flight(plan, Path(px4_build), out, arm_trajectory, params, instance,
                            timeout_s=wall_timeout_s, conditions=conditions, own_ports=True,
                            sim_timeout_s=sim_timeout_s, cancel=event, vehicle=vehicle,
                            drag_feedforward=drag_feedforward)
    failure = flight.failure
    if isinstance(failure, InputError):
        raise failure
    console = flight.console.read_text(errors="replace") if flight.console is not None else ""
    message = "" if failure is None else str(failure).splitlines()[0]
    if sensor_fault_after_arming(console):
        status, retryable = "error", True
        message = ("PX4 SITL stopped its own simulated sensors after arming (its known fault): "
                   + (message or "the flight was flown on regardless"))
    elif failure is None:
        status, retryable = "ok", False
    elif isinstance(failure, Px4FlightFailed):
        status, retryable = "failed", False
    elif isinstance(failure, Px4SimBudgetExceeded) and flight.stage in FLYING_STAGES:
        status, retryable = "failed", False  # still flying when its simulated time ran out
    else:
        status, retryable = "error", not isinstance(failure, Px4SimBudgetExceeded)
    mcap = flight.mcap if flight.mcap.exists() else None
    return Px4RunOutcome(status, retryable, message, list(flight.said), float(flight.sim_s),
                         float(flight.wall_s), flight.ulog, mcap, flight.console, flight.plan_start_s,
                         flight.plan_end_s, bool(flight.landed), flight.stage, flight.instance, params,
                         list(flight.notes), float(flight.settle_error_m), bool(flight.drag_feedforward))


# -- the campaign backend ---------------------------------------------------------------------------

def fly_run(request: RunRequest) -> RunOutcome:
    """Fly one campaign run on real PX4 SITL (the backend contract, :mod:`flatuav.campaign.backend`).

    The run's input files (``plan.json``, ``vehicle.toml``) are written into a temporary folder of
    its own, and :func:`fly_px4_run` flies the plan on the request's PX4 build under its
    FlightConditions and ``px4_params`` (after the plan's limits and the demo's tuning), the arm
    on its MCU schedule from the plan (:func:`plan_arm_trajectory`, as the demo flies it), within
    ``sim_timeout_s`` of PX4's simulated time and ``wall_timeout_s`` on the wall clock, stopping
    at its next check once the cancel flag is set. ``model.*`` values make the plant's vehicle
    another one (the plan was made for it).

    Returns
    -------
    RunOutcome
        ``status``/``retryable``/``message`` as :class:`Px4RunOutcome`'s (a flight result is
        ``ok`` or ``failed``, never retried; PX4 or our processes exiting, the watchdog, PX4 SITL's
        sensor fault after arming are retryable errors; a bad input file or PX4 build is an
        ``error`` not retried). Files, as bytes: PX4's ULog ``px4_offboard.ulg`` (the log
        reported on), the bridge's ``flight_px4.mcap`` with the plant's ground truth
        (``report_options["truth"]``: the grasp is judged on it, as ``flatuav report
        px4_offboard.ulg --truth flight_px4.mcap``; the plan's t = 0 is ``offset_s`` on PX4's
        clock), PX4's console output ``px4_console.log`` and ``px4_run.json`` (PX4 instance,
        parameters set, stage reached, notes, PX4's own warnings). Frames: PX4 local NED.
    """
    started = time.perf_counter()
    if not request.px4_build:
        return RunOutcome("error", message="backend px4: the run names no PX4 build "
                          "([campaign].px4 or --px4)", wall_s=time.perf_counter() - started)
    try:
        with tempfile.TemporaryDirectory(prefix=f"flatuav-px4-run-{request.run}-") as tmp:
            from flatuav.planning.plan_io import load_plan

            folder = Path(tmp)
            (folder / "plan.json").write_bytes(request.inputs["plan.json"])
            plan = load_plan(folder / "plan.json")
            flight = fly_px4_run(plan, request.px4_build, folder / "flight", request.conditions,
                                 request.px4_params, sim_timeout_s=request.sim_timeout_s,
                                 wall_timeout_s=request.wall_timeout_s, cancel=request.cancel,
                                 vehicle=_run_vehicle(request, plan, folder),
                                 # [campaign].drag_feedforward: true = whenever the plant has drag
                                 drag_feedforward=None if request.options.get("drag_feedforward", True)
                                 else False)
            return _run_outcome(flight, request)
    except InputError as exc:  # a bad input file, or no PX4 build at that path on this worker
        return RunOutcome("error", message=str(exc), wall_s=time.perf_counter() - started)
    except VehicleError as exc:  # PX4 would not list its parameters before the flight: infrastructure
        return RunOutcome("error", retryable=True, message=str(exc).splitlines()[0],
                          wall_s=time.perf_counter() - started)


def _run_vehicle(request: RunRequest, plan: Any, folder: Path) -> Any:
    """The plant's nominal vehicle: the run's ``vehicle.toml`` (else the plan's, else None: the
    default), with the sampled ``model.*`` fields."""
    import dataclasses

    from flatuav.planning.vehicle import load_vehicle

    from .sampling import run_inputs

    vehicle = plan.vehicle
    if "vehicle.toml" in request.inputs:
        (folder / "vehicle.toml").write_bytes(request.inputs["vehicle.toml"])
        vehicle = load_vehicle(folder / "vehicle.toml")
    model = run_inputs(request.params, request.seed).model
    if model:
        vehicle = dataclasses.replace(vehicle or load_vehicle(),
                                      **{k: float(v) for k, v in model.items()})
    return vehicle


def _finite(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def _run_outcome(flight: Px4RunOutcome, request: RunRequest) -> RunOutcome:
    """The campaign's :class:`RunOutcome` of one :func:`fly_px4_run`, its files read as bytes."""
    message = flight.message
    if flight.status == "error" and request.cancel.is_set():
        message = f"stopped: {request.cancel.reason} ({flight.message})"
    elif flight.status == "ok":
        message = "; ".join([*flight.notes, *([] if flight.landed else
                                              ["PX4 had not landed 60 s simulated after the plan"])])
    files: dict[str, bytes] = {}
    for path, name in ((flight.ulog, ULOG_NAME), (flight.mcap, MCAP_NAME),
                       (flight.console, CONSOLE_NAME)):
        if path is not None and path.is_file():
            files[name] = path.read_bytes()
    info = {"format": "flatuav-px4-run", "version": 1, "status": flight.status,
            "retryable": flight.retryable, "message": flight.message, "stage": flight.stage,
            "instance": flight.instance, "landed": flight.landed, "sim_s": flight.sim_s,
            "wall_s": flight.wall_s, "plan_start_s": _finite(flight.plan_start_s),
            "plan_end_s": _finite(flight.plan_end_s),
            "settle_error_m": _finite(flight.settle_error_m), "notes": flight.notes,
            "vehicle_said": flight.vehicle_said, "px4_params": flight.params,
            "drag_feedforward": flight.drag_feedforward,
            "times": "PX4's lockstep clock (s since its boot)", "frames": "PX4 local NED"}
    files[RUN_INFO_NAME] = json.dumps(info, indent=1).encode()
    log = ULOG_NAME if ULOG_NAME in files else MCAP_NAME if MCAP_NAME in files else None
    options: dict[str, Any] = {}
    if log == ULOG_NAME and MCAP_NAME in files:
        options["truth"] = MCAP_NAME
    if log is not None and math.isfinite(flight.plan_start_s):
        options.update(offset_s=float(flight.plan_start_s), align="time")
    return RunOutcome(flight.status, flight.retryable, message, flight.sim_s, flight.wall_s,
                      metrics={k: info[k] for k in ("instance", "stage", "landed", "plan_start_s",
                                                    "settle_error_m")},
                      files=files, log=log, report_options=options)


_MAVSDK_ROUTED = threading.Lock()
_mavsdk_routed = False


def _route_mavsdk_log() -> None:
    """Once per process: MAVSDK's own log lines (debug and info by the hundred per run, printed on
    stderr otherwise, i.e. on a campaign's console) go to Python's ``logging`` as
    ``flatuav.mavsdk``, warnings and errors at WARNING, the rest at DEBUG. MAVSDK has one log
    callback per process, so runs in one worker share it; PX4's own words reach each run through
    its STATUSTEXTs."""
    global _mavsdk_routed
    with _MAVSDK_ROUTED:
        if _mavsdk_routed:
            return
        import logging

        from mavsdk.logging import LogLevel, log_subscribe

        from flatuav.errors import called_from_c

        logger = logging.getLogger("flatuav.mavsdk")

        @called_from_c
        def handler(level, message: str, file: str | None, line: int) -> bool:
            logger.log(logging.WARNING if level >= LogLevel.WARN else logging.DEBUG, "%s (%s:%s)",
                       message, file, line)
            return True

        log_subscribe(handler)
        _mavsdk_routed = True


class _CancelEvent:
    """``threading.Event``'s ``is_set`` over any flag that has one (the campaign's CancelFlag)."""

    def __init__(self, flag: Any) -> None:
        self.flag = flag

    def is_set(self) -> bool:
        return bool(self.flag.is_set())
