"""Real-PX4 check of ``flatuav hil``: PX4 SITL (none_iris) flies our plant, MAVSDK commands it.
Frames: PX4 local NED (the bridge's home at the origin), body FRD.
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
import time
from pathlib import Path


def wait_until(pred, timeout_s: float, period_s: float = 0.2) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(period_s)
    return False


def check(px4_dir: Path, log_path: Path, timeout_s: float = 120.0, instance: int = 0) -> list[str]:
    """Fly PX4 SITL (instance ``-i N``: TCP 4560 + N, API link UDP 14540 + N) through the bridge;
    return the failures (empty = pass). ``px4_dir``: a PX4-Autopilot tree or its px4_sitl_default.

    Notes
    -----
    Needs a PX4-Autopilot tree built with ``make px4_sitl_default`` (PX4 v1.14 or v1.15)::

        PX4_AUTOPILOT_DIR=~/PX4-Autopilot examples/px4_sitl_check.sh

    It starts the bridge with ``--px4`` (PX4 in a fresh working folder, TCP 4560, lockstep), connects
    MAVSDK to PX4's API link (UDP 14540), waits for PX4's health (EKF2 on our HIL sensors), arms,
    takes off to 2.5 m (PX4 ends it within NAV_MC_ALT_RAD below), holds, lands and disarms, then checks the plant's ground truth in the MCAP
    log: the climb reached PX4's take-off acceptance (within NAV_MC_ALT_RAD = 0.8 m below 2.5 m,
    ``navigator/takeoff.cpp``), the hold (its last 4 s) stayed within 0.1 m in height and 0.1 m sideways, and
    the landing came down no faster than PX4's MPC_LAND_SPEED (0.7 m/s) + 0.2 m/s to the take-off
    point (within 0.1 m) and stayed on the ground, disarmed. Measured (v1.14.3): peak 1.84 m, hold
    1.72-1.75 m with 1 cm of drift, descent 0.65 m/s, touchdown 2 cm from the take-off point.
    ``tests/hil/test_bridge_px4_sitl.py`` runs it against the real PX4 build in CI.
    """
    import numpy as np
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action.action import Action
    from mavsdk.plugins.telemetry.telemetry import Telemetry

    from flatuav.hil.bridge import BridgeConfig, HilBridge
    from flatuav.logs import open_log

    failures: list[str] = []
    bridge = HilBridge(BridgeConfig(px4_dir=px4_dir, instance=instance, speed=1.0, record=log_path,
                                    connect_timeout_s=60.0))
    errors: list[BaseException] = []

    def serve() -> None:
        try:
            bridge.run()
        except BaseException as exc:  # reported below
            errors.append(exc)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        mavsdk.add_any_connection(f"udpin://127.0.0.1:{14540 + instance}")
        system = mavsdk.first_autopilot(60.0)
        if system is None:
            return [f"PX4 never appeared on UDP {14540 + instance} (bridge errors: {errors})"]
        tel, action = Telemetry(system), Action(system)
        # health_all_ok is not yet "would arm": PX4's pre-arm checks also hold a new position
        # estimate on probation for 1 s (commander's arming checks; MAVSDK's Health.is_armable)
        if not wait_until(lambda: tel.health_all_ok() and tel.health().is_armable, timeout_s):
            return [f"PX4 health never all ok and armable: {tel.health()}"]
        action.set_takeoff_altitude(2.5)
        from mavsdk.plugins.action.action import ActionError

        for attempt in range(3):  # a check that flips back for a moment denies one arm command
            try:
                action.arm()
                break
            except ActionError:
                if attempt == 2:
                    raise
                wait_until(lambda: tel.health().is_armable, 10.0)
                time.sleep(1.0)
        action.takeoff()
        # PX4 ends a takeoff once within NAV_MC_ALT_RAD (0.8 m) below the target and holds where
        # it is (navigator/mission_block.cpp, takeoff.cpp): done = Hold in the air, not 2.5 m exactly
        from mavsdk.plugins.telemetry.telemetry import FlightMode, LandedState

        time.sleep(1.0)
        if not wait_until(lambda: tel.flight_mode() == FlightMode.HOLD
                          and tel.landed_state() == LandedState.IN_AIR, 30.0):
            failures.append(f"no takeoff: {tel.flight_mode()}, {tel.position()}")
        hold_from_s = bridge.t_s
        time.sleep(5.0)
        hold_to_s = bridge.t_s
        action.land()
        if not wait_until(lambda: not tel.armed(), 60.0):
            failures.append("did not land and disarm")
    finally:
        mavsdk.destroy()
        bridge.stop()
        thread.join(15.0)
    if errors:
        failures.append(f"bridge: {errors[0]}")
    truth = open_log(log_path).frame("vehicle_local_position_groundtruth")
    t = truth.index.to_numpy(float)
    north, east, height = (truth["x"].to_numpy(float), truth["y"].to_numpy(float),
                           -truth["z"].to_numpy(float))
    if not 2.5 - 0.8 <= height.max() <= 2.5 + 0.2:
        failures.append(f"the climb peaked at {height.max():.2f} m: not within PX4's 0.8 m takeoff "
                        "acceptance below 2.5 m (nor above it by more than 0.2 m)")
    if failures:
        return failures
    hold = (t >= hold_from_s + 1.0) & (t <= hold_to_s)  # PX4's hold settles its take-off overshoot
    if hold.sum() < 100:
        return failures + [f"no ground truth during the hold ({hold_from_s:.1f}-{hold_to_s:.1f} s)"]
    drift = np.hypot(north[hold] - north[hold][0], east[hold] - east[hold][0]).max()
    if np.ptp(height[hold]) > 0.1 or drift > 0.1 or not 2.5 - 0.8 <= height[hold].mean() <= 2.5:
        failures.append(f"the hold moved: height {height[hold].min():.2f}-{height[hold].max():.2f} m, "
                        f"{drift:.2f} m sideways in {hold_to_s - hold_from_s - 1.0:.1f} s")
    after = t > hold_to_s
    step = max(1, int(round(0.1 / np.median(np.diff(t)))))  # descent speed over 0.1 s
    descent = np.diff(height[after][::step]) / np.diff(t[after][::step])
    if descent.size == 0 or -descent.min() > 0.7 + 0.2:
        failures.append(f"landed at {-descent.min():.2f} m/s, faster than PX4's MPC_LAND_SPEED 0.7 m/s")
    landed = after & (np.abs(height) < 0.01)  # the ground is the home's height, z = 0
    if not landed.any() or abs(height[-1]) > 0.01:
        failures.append(f"did not end on the ground (last height {height[-1]:.2f} m)")
    elif np.hypot(north[landed][0] - north[0], east[landed][0] - east[0]) > 0.1:
        failures.append(f"touched down {np.hypot(north[landed][0] - north[0], east[landed][0] - east[0]):.2f} "
                        "m from where it took off")
    return failures


def main() -> int:
    parser = argparse.ArgumentParser(description="fly PX4 SITL through flatuav hil")
    parser.add_argument("px4_dir", nargs="?", default=os.environ.get("PX4_AUTOPILOT_DIR"))
    parser.add_argument("--log", type=Path, default=Path("px4_sitl_check.mcap"))
    args = parser.parse_args()
    if not args.px4_dir:
        print("give the PX4-Autopilot directory (or set PX4_AUTOPILOT_DIR)", file=sys.stderr)
        return 2
    failures = check(Path(args.px4_dir).expanduser(), args.log)
    for failure in failures:
        print("FAIL:", failure)
    print("PASS" if not failures else "FAILED", f"(log {args.log})")
    return 0 if not failures else 1


if __name__ == "__main__":
    sys.exit(main())
