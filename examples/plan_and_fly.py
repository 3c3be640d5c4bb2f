"""Plan the shipped grasp, fly it offboard on the built-in vehicle through MAVSDK, report the log.

The library API end to end (frames: PX4 local NED). Run: ``python examples/plan_and_fly.py [OUT]``.
"""

import socket
import sys
from pathlib import Path

from flatuav.analysis import load_flight, summary_json
from flatuav.analysis.analyse import analyse
from flatuav.examples import example_path
from flatuav.firmware_bridge import fly_plan
from flatuav.hil.vehicle import BuiltinVehicle, VehicleConfig
from flatuav.logs import open_log
from flatuav.planning import plan_file

SPEED = 4.0  # simulated seconds per wall second
#: PX4 velocity limits the plan needs (m/s), set before the flight as QGroundControl would
PX4_LIMITS = {"MPC_XY_VEL_MAX": 12.0, "MPC_Z_VEL_MAX_UP": 4.0, "MPC_Z_VEL_MAX_DN": 4.0}


def main(out: Path = Path("plan_and_fly")) -> None:
    out.mkdir(parents=True, exist_ok=True)
    plan = plan_file(example_path("paper_grasp")).plan
    print(f"plan: {plan.duration_s:.2f} s, {len(plan.samples['t'])} samples")
    log_path = _fly(plan, out / "flight.mcap")
    log = open_log(log_path)
    print(f"log: {log_path} ({log.format}), {len(log.topics)} topics, {log.duration_s:.1f} s")
    summary = summary_json(analyse(load_flight(log_path), plan))
    print(f"tracking RMS: {summary['tracking']['time_aligned_rms_m']:.3f} m")
    for verdict in summary["verdicts"]:
        print(f"  {'pass' if verdict['passed'] else 'FAIL'}  {verdict['name']}")


def _fly(plan, record: Path) -> Path:
    """Start the built-in vehicle, upload and fly ``plan`` offboard through MAVSDK, stop it."""
    port = _free_udp_port()
    config = VehicleConfig(api_local_port=0, api_remote=("127.0.0.1", port), gcs_local_port=None,
                           speed=SPEED, record=record)
    vehicle = BuiltinVehicle(config).start()
    try:
        report = fly_plan(plan, f"udpin://127.0.0.1:{port}", mode="offboard", fly=True,
                          time_scale=SPEED, timeout_s=120.0, autopilot_params=PX4_LIMITS)
    finally:
        vehicle.stop()
    print("\n".join(report.lines()))
    return record


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


if __name__ == "__main__":
    main(*(Path(a) for a in sys.argv[1:2]))
