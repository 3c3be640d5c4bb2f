"""Plan the shipped grasp, fly it offboard on the built-in vehicle through MAVSDK (its lockstep clock:
as fast as the CPU allows, the same flight on a busy machine), report the log. Frames: PX4 local NED.
Run: ``python examples/plan_and_fly.py [OUT]``."""

import sys
from pathlib import Path

from flatuav.analysis import load_flight, summary_json
from flatuav.analysis.analyse import analyse
from flatuav.campaign.builtin_flight import fly_builtin
from flatuav.examples import example_path
from flatuav.logs import open_log
from flatuav.planning import plan_file

#: PX4 velocity limits the plan needs (m/s), set before the flight as QGroundControl would
PX4_LIMITS = {"MPC_XY_VEL_MAX": 12.0, "MPC_Z_VEL_MAX_UP": 4.0, "MPC_Z_VEL_MAX_DN": 4.0}


def main(out: Path = Path("plan_and_fly")) -> None:
    out.mkdir(parents=True, exist_ok=True)
    plan = plan_file(example_path("paper_grasp")).plan
    print(f"plan: {plan.duration_s:.2f} s, {len(plan.samples['t'])} samples")
    flight = fly_builtin(plan, out / "flight.mcap", mode="offboard", autopilot_params=PX4_LIMITS)
    if flight.report is not None:
        print("\n".join(flight.report.lines()))
    print(f"flight: {flight.outcome}, {flight.sim_s:.1f} s simulated in {flight.wall_s:.1f} s")
    log = open_log(flight.log)
    print(f"log: {flight.log} ({log.format}), {len(log.topics)} topics, {log.duration_s:.1f} s")
    summary = summary_json(analyse(load_flight(flight.log), plan))
    print(f"tracking RMS: {summary['tracking']['time_aligned_rms_m']:.3f} m")
    for verdict in summary["verdicts"]:
        print(f"  {'pass' if verdict['passed'] else 'FAIL'}  {verdict['name']}")


if __name__ == "__main__":
    main(*(Path(a) for a in sys.argv[1:2]))
