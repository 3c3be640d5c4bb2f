"""The ``builtin`` backend: a run flown on the built-in MAVLink vehicle through MAVSDK offboard on
its lockstep clock (:func:`flatuav.campaign.builtin_flight.fly_builtin`). Frames: PX4 local NED
about the plan's home, body FRD; times on the vehicle's simulated clock (s since its boot)."""

from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path

from flatuav.errors import InputError

from .backend import RunOutcome, RunRequest
from .params import Parameter
from .sampling import run_vehicle_and_gains
from .spec import DEFAULT_HOVER_S

__all__ = ["INFRASTRUCTURE_FAILURES", "WAIT_SLACK_S", "flight_problem", "fly_run", "why_not"]

#: Slack of each wait of the flight (take-off, first point, landing), s of the vehicle's clock.
WAIT_SLACK_S = 60.0
#: The beginnings of what the uploader says when the link or the vehicle's process failed, not
#: the flight (:class:`flatuav.errors.UploadFailed` texts of :mod:`flatuav.firmware_bridge`): an
#: infrastructure ``error``, flown again. Everything else the uploader says is what the vehicle
#: did (a take-off or approach that did not complete, a refusal): ``failed``.
INFRASTRUCTURE_FAILURES = ("link to the vehicle", "no autopilot heard", "the vehicle's clock stood still",
                           "built-in vehicle failed")
AIRBORNE_M = 0.5          # above this height the vehicle has left the ground
MAX_TILT_DEG = 90.0       # beyond this the controller has lost the vehicle
#: PX4 nav_state values (vehicle_status): OFFBOARD, AUTO_LAND, AUTO_TAKEOFF.
OFFBOARD_NAV_STATE, LAND_NAV_STATE, TAKEOFF_NAV_STATE = 14, 18, 17


def why_not(parameter: Parameter) -> str | None:
    """Why the built-in vehicle cannot vary ``parameter`` (None: it can): its telemetry is the
    plant's true state, so the sensor parameters (PX4 HIL's) do not apply."""
    if parameter.target == "conditions" and parameter.name.startswith("sensors."):
        return ("the built-in vehicle's telemetry is the plant's true state (the sensor "
                "parameters are PX4 HIL's)")
    return None


def fly_run(request: RunRequest) -> RunOutcome:
    """Fly one run on the built-in vehicle (the backend contract, :mod:`flatuav.campaign.backend`).

    The vehicle is a fresh :class:`flatuav.hil.vehicle.BuiltinVehicle` on ports the OS picks,
    under the run's :class:`~flatuav.hil.conditions.FlightConditions`, with the run's vehicle and
    gains (sampled ``model.*`` and ``gains.*`` values applied) and the arm following the arm MCU's
    output for the plan (:func:`flatuav.campaign.backend_px4.plan_arm_trajectory`, from OFFBOARD
    entry). It hovers ``hover_s`` at the plan's first point before the stream.

    Status ``ok``: it flew the plan and landed. ``failed``: the flight did not finish (a take-off,
    approach or landing that did not complete, a ground contact before the landing, a tilt past
    90 degrees, a state that stopped being finite, the vehicle's clock reaching
    ``sim_timeout_s``); the message says which. ``error``, retried: the link or the vehicle's
    thread failed, or the cancel flag stopped it; ``error``, not retried: a bad input file.
    """
    started = time.perf_counter()
    try:
        with tempfile.TemporaryDirectory(prefix="flatuav-run-") as tmp:
            return _fly(request, Path(tmp), started)
    except InputError as exc:
        return RunOutcome("error", retryable=False, message=str(exc).splitlines()[0],
                          wall_s=time.perf_counter() - started)


def _fly(request: RunRequest, folder: Path, started: float) -> RunOutcome:
    from flatuav.firmware_bridge.upload_link import mavsdk_log
    from flatuav.planning.plan_io import load_plan

    from .backend_px4 import plan_arm_trajectory
    from .builtin_flight import fly_builtin

    (folder / "plan.json").write_bytes(request.inputs["plan.json"])
    plan = load_plan(folder / "plan.json")
    vehicle, gains = run_vehicle_and_gains(request, plan, folder)
    options = {"vehicle": vehicle, "gains": gains, "conditions": request.conditions,
               "controller": str(request.options.get("controller", "smpid"))}
    log = folder / "flight.mcap"
    if request.cancel.is_set():
        return RunOutcome("error", retryable=True, message=f"stopped: {request.cancel.reason}",
                          wall_s=time.perf_counter() - started)
    with mavsdk_log(folder / "mavsdk.log"):
        flight = fly_builtin(plan, log, mode="offboard", arm_trajectory=plan_arm_trajectory(plan),
                             timeout_s=WAIT_SLACK_S, vehicle_options=options,
                             hover_s=float(request.options.get("hover_s", DEFAULT_HOVER_S)),
                             sim_timeout_s=request.sim_timeout_s, cancel=request.cancel)
    files = {name: (folder / name).read_bytes() for name in ("flight.mcap", "mavsdk.log")
             if (folder / name).is_file()}
    wall_s = time.perf_counter() - started
    logged = "flight.mcap" if "flight.mcap" in files else None

    def outcome(status: str, message: str, retryable: bool = False) -> RunOutcome:
        return RunOutcome(status, retryable=retryable, message=message, sim_s=flight.sim_s,
                          wall_s=wall_s, files=files, log=logged if status != "error" else None)

    if flight.stopped_by == "cancel":
        return outcome("error", f"stopped: {request.cancel.reason}", retryable=True)
    if flight.stopped_by == "sim_timeout":
        return outcome("failed", f"timeout: the flight did not finish within "
                                 f"{request.sim_timeout_s:g} s simulated ({flight.error})")
    problem = flight_problem(log, flight.events) if logged else None
    if problem is not None:
        return outcome("failed", problem)
    if flight.error is not None:
        if flight.error.startswith(INFRASTRUCTURE_FAILURES):
            return outcome("error", flight.error, retryable=True)
        return outcome("failed", flight.error)
    if not flight.ok:
        return outcome("failed", "the vehicle did not land")
    return outcome("ok", "")


def flight_problem(log: Path, events: tuple[tuple[float, str], ...]) -> str | None:
    """Why a built-in vehicle flight did not really finish although the uploader may have gone
    on (the vehicle's landing detector takes a ground hit for a landing), from its MCAP log and
    its STATUSTEXTs (simulated s, text); None when it did.

    The closed-loop backend's rules: the state stopped being finite; the tilt passed
    :data:`MAX_TILT_DEG`; once airborne (above :data:`AIRBORNE_M`), the vehicle's landing detector
    fired before the vehicle was sent to land (AUTO_LAND): it hit the ground.
    """
    import numpy as np

    from flatuav.logs import open_log

    flight = open_log(log)
    pos = flight.frame("vehicle_local_position", fields=["timestamp", "x", "y", "z"])
    att = flight.frame("vehicle_attitude", fields=["timestamp", "q[0]", "q[1]", "q[2]", "q[3]"])
    status = flight.frame("vehicle_status", fields=["timestamp", "nav_state"])
    t = pos["timestamp"].to_numpy(float) * 1e-6
    xyz = pos[["x", "y", "z"]].to_numpy(float)
    q = att[["q[0]", "q[1]", "q[2]", "q[3]"]].to_numpy(float)
    bad = ~(np.all(np.isfinite(xyz), axis=1))
    if bad.any():
        return f"lost: the simulated state stopped being finite at t = {t[int(np.argmax(bad))]:.2f} s"
    cos_tilt = np.clip(1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2), -1.0, 1.0)
    tilt = np.degrees(np.arccos(cos_tilt))
    if np.any(~np.isfinite(tilt)) or np.any(tilt > MAX_TILT_DEG):
        k = int(np.argmax(~np.isfinite(tilt) | (tilt > MAX_TILT_DEG)))
        ta = att["timestamp"].to_numpy(float)[k] * 1e-6
        height = -float(np.interp(ta, t, xyz[:, 2]))
        return f"lost control: tilt {tilt[k]:.0f} deg at t = {ta:.2f} s, height {height:.2f} m"
    airborne = -xyz[:, 2] > AIRBORNE_M
    if not airborne.any():
        return None
    airborne_s = float(t[int(np.argmax(airborne))])
    nav_t = status["timestamp"].to_numpy(float) * 1e-6
    nav = status["nav_state"].to_numpy(int)
    landing = nav_t[nav == LAND_NAV_STATE]
    land_s = float(landing[0]) if len(landing) else math.inf
    for at_s, text in events:
        if text == "Landing detected" and airborne_s < at_s < land_s - 1e-9:
            k = min(int(np.searchsorted(t, at_s)), len(t) - 1)
            state = int(nav[max(int(np.searchsorted(nav_t, at_s, side="right")) - 1, 0)])
            phase = {OFFBOARD_NAV_STATE: "plan", TAKEOFF_NAV_STATE: "take-off"}.get(state, "hold")
            return (f"crashed: hit the ground at t = {at_s:.2f} s, N {xyz[k, 0]:.2f} E "
                    f"{xyz[k, 1]:.2f} m (phase {phase})")
    return None
