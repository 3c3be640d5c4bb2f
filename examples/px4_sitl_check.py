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
    log. Exit code 0 = pass. PX4 cannot be built on flatuav's CI machines, so CI runs the same
    bridge against :mod:`flatuav.hil.bridge.standin` instead; this script is the check against the real one.
    """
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
        if not wait_until(tel.health_all_ok, timeout_s):
            return [f"PX4 health never all ok: {tel.health()}"]
        action.set_takeoff_altitude(2.5)
        action.arm()
        action.takeoff()
        # PX4 ends a takeoff once within NAV_MC_ALT_RAD (0.8 m) below the target and holds where
        # it is (navigator/mission_block.cpp, takeoff.cpp): done = Hold in the air, not 2.5 m exactly
        from mavsdk.plugins.telemetry.telemetry import FlightMode, LandedState

        time.sleep(1.0)
        if not wait_until(lambda: tel.flight_mode() == FlightMode.HOLD
                          and tel.landed_state() == LandedState.IN_AIR, 30.0):
            failures.append(f"no takeoff: {tel.flight_mode()}, {tel.position()}")
        time.sleep(5.0)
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
    if truth["z"].min() > -(2.5 - 0.8):
        failures.append(f"plant never climbed within PX4's 0.8 m takeoff acceptance of 2.5 m "
                        f"(min z {truth['z'].min():.2f})")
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
