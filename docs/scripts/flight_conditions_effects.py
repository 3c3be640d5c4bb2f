"""Measure what each FlightConditions field does to the paper grasp; writes the table and the picture of
docs/concepts/flight-conditions.md. Frames: PX4 local NED about the plan's home (z = 0 the ground), m.

Run from the repository root: ``.venv/bin/python docs/scripts/flight_conditions_effects.py``
(closed loop, about 2 min) and add ``--px4 ../shared/px4/px4_sitl_default`` for the PX4 HIL rows
(about 1 min of wall clock per flight).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from flatuav.campaign.backend_px4 import fly_px4_run, plan_arm_trajectory
from flatuav.hil.closed_loop import ClosedLoop, Setpoint
from flatuav.hil.conditions import FlightConditions
from flatuav.hil.model import rotation_body_to_ned

DOCS = Path(__file__).resolve().parents[1]
SETTLE_S = 5.0  # hover at the plan's first point before its t = 0 (the air and the integrators settle)
SEEDS = range(8)  # turbulence: this many flights per intensity

#: (group, label, conditions) of each closed-loop row; the turbulence rows are flown once per seed.
CLOSED_LOOP = [
    ("mass", "mass_scale 0.9", dict(mass_scale=0.9)),
    ("mass", "mass_scale 1.1", dict(mass_scale=1.1)),
    ("mass", "inertia_scale 0.7", dict(inertia_scale=0.7)),
    ("mass", "inertia_scale 1.5", dict(inertia_scale=1.5)),
    ("mass", "arm_mass_kg 0.3", dict(arm_mass_kg=0.3)),
    ("mass", "payload_mass_kg 0.05", dict(payload_mass_kg=0.05)),
    ("mass", "payload_mass_kg 0.1", dict(payload_mass_kg=0.1)),
    ("mass", "com_offset x 0.02 m", dict(com_offset_frd_m=(0.02, 0.0, 0.0))),
    ("mass", "com_offset z 0.03 m", dict(com_offset_frd_m=(0.0, 0.0, 0.03))),
    ("wind", "drag alone (calm)", dict(aero_drag=True)),
    ("wind", "1 m/s headwind", dict(wind_mean_m_s=1.0, wind_from_deg=0.0)),
    ("wind", "3 m/s headwind", dict(wind_mean_m_s=3.0, wind_from_deg=0.0)),
    ("wind", "3 m/s tailwind", dict(wind_mean_m_s=3.0, wind_from_deg=180.0)),
    ("wind", "1 m/s crosswind", dict(wind_mean_m_s=1.0, wind_from_deg=90.0)),
    ("wind", "3 m/s crosswind", dict(wind_mean_m_s=3.0, wind_from_deg=90.0)),
    ("turbulence", "sigma_w 0.25 m/s", dict(turbulence_m_s=0.25)),
    ("turbulence", "sigma_w 0.5 m/s", dict(turbulence_m_s=0.5)),
    ("arm", "servo_latency 20 ms", dict(servo_latency_s=0.02)),
    ("arm", "servo_latency 40 ms", dict(servo_latency_s=0.04)),
    ("arm", "servo_latency 100 ms", dict(servo_latency_s=0.1)),
    ("arm", "arm_timing_offset -0.1 s", dict(arm_timing_offset_s=-0.1)),
    ("arm", "arm_timing_offset +0.1 s", dict(arm_timing_offset_s=0.1)),
]
#: PX4 HIL rows (the sensors exist there only), and one wind row to compare with the closed loop,
#: flown with the pilot's drag feed-forward (its default whenever the plant has drag) and without.
PX4_ROWS = [
    ("px4", "PX4 nominal (1)", dict(seed=1)),
    ("px4", "PX4 nominal (2)", dict(seed=2)),
    ("px4", "PX4 nominal (3)", dict(seed=3)),
    ("px4", "PX4 imu_noise_scale 3", dict(imu_noise_scale=3.0)),
    ("px4", "PX4 imu_delay 20 ms", dict(imu_delay_s=0.02)),
    ("px4", "PX4 gps_noise 0.5 m", dict(gps_noise_m=0.5)),
    ("px4", "PX4 gps_noise 1.5 m", dict(gps_noise_m=1.5)),
    ("px4", "PX4 gps_delay 0.1 s", dict(gps_delay_s=0.1)),
    ("px4", "PX4 gps_delay 0.2 s", dict(gps_delay_s=0.2)),
    ("px4", "PX4 3 m/s crosswind", dict(wind_mean_m_s=3.0, wind_from_deg=90.0)),
    ("px4", "PX4 3 m/s crosswind, no drag feed-forward",
     dict(wind_mean_m_s=3.0, wind_from_deg=90.0, drag_feedforward=False)),
]


def grasp_target(plan) -> tuple[np.ndarray, np.ndarray]:
    """(grip point, object): the object is the planned gripper tip at the grip (as the analysis)."""
    s, t = plan.samples, plan.task.grip_time_s

    def at(col: str) -> float:
        return float(np.interp(t, s["t"], s[col]))

    rot = rotation_body_to_ned(at("roll"), at("pitch"), at("yaw"))
    tip = plan.vehicle.arm_length_m if plan.vehicle is not None else 0.30
    grip = np.asarray(plan.task.grip_point_ned_m, float)
    return grip, grip + rot @ (tip * np.array([math.sin(at("arm_angle")), 0.0, math.cos(at("arm_angle"))]))


def fly_closed_loop(plan, conditions: FlightConditions, reference: np.ndarray | None = None) -> dict:
    """Hover SETTLE_S at the first point, fly the plan with the arm on its MCU schedule, hold 2 s;
    the tip's and centre's closest approach (cm) and, against the ``reference`` flight's centres
    (the nominal one), the largest distance after the grip (cm)."""
    s = plan.samples
    loop = ClosedLoop(conditions=conditions)
    start = tuple(float(v) for v in plan.position_ned_m[0])
    loop.reset(start, float(s["yaw"][0]), float(s["arm_angle"][0]))
    loop.step(Setpoint(start, yaw_rad=float(s["yaw"][0]), arm_angle_rad=float(s["arm_angle"][0])), SETTLE_S)
    loop.follow_arm(plan_arm_trajectory(plan))
    grip, target = grasp_target(plan)
    tip_len = plan.vehicle.arm_length_m if plan.vehicle is not None else 0.30
    tips, centres, after = [], [], []
    for tk in np.arange(0.0, float(s["t"][-1]) + 2.0, 0.02):
        def at(col: str, tk=tk) -> float:
            return float(np.interp(tk, s["t"], s[col]))

        loop.step(Setpoint((at("x"), at("y"), at("z")), (at("vx"), at("vy"), at("vz")),
                           (at("ax"), at("ay"), at("az")), at("yaw")), 0.02)
        x = loop.x
        rot = rotation_body_to_ned(*x[0:3])
        tips.append(x[3:6] + rot @ (tip_len * np.array([math.sin(x[6]), 0.0, math.cos(x[6])])))
        centres.append(x[3:6].copy())
        after.append(tk > plan.task.grip_time_s)
    centres_a = np.array(centres)
    row = {"tip_cm": 100 * float(np.linalg.norm(np.array(tips) - target, axis=1).min()),
           "centre_cm": 100 * float(np.linalg.norm(centres_a - grip, axis=1).min()),
           "centres": centres_a}
    if reference is not None:
        row["after_grip_cm"] = 100 * float(np.linalg.norm(centres_a - reference, axis=1)[np.array(after)].max())
    return row


def fly_px4(plan, px4: Path, conditions: FlightConditions, folder: Path,
            drag_feedforward: bool | None = None) -> dict[str, float]:
    from flatuav.logs import open_log

    out = fly_px4_run(plan, px4, folder, conditions, drag_feedforward=drag_feedforward)
    row = {"status": out.status, "sim_s": out.sim_s, "wall_s": out.wall_s, "notes": out.notes,
           "settle_error_cm": 100 * out.settle_error_m}
    if out.status == "ok":
        truth = open_log(out.mcap)
        pos = truth.frame("vehicle_local_position_groundtruth")
        att = truth.frame("vehicle_attitude_groundtruth")
        t = np.asarray(pos.index, float)
        sel = (t >= out.plan_start_s) & (t <= out.plan_end_s + 2.0)
        xyz = pos[["x", "y", "z"]].to_numpy(float)[sel]
        q = att[["q[0]", "q[1]", "q[2]", "q[3]"]].to_numpy(float)
        tq = np.asarray(att.index, float)
        qi = np.column_stack([np.interp(t[sel], tq, q[:, k]) for k in range(4)])
        from flatuav.frames import quaternion_to_rotation

        arm = truth.frame("arm_state")
        grip, target = grasp_target(plan)
        row["centre_cm"] = 100 * float(np.linalg.norm(xyz - grip, axis=1).min())
        alpha = np.interp(t[sel], np.asarray(arm.index, float), arm["alpha_rad"].to_numpy(float))
        tip = np.array([p + quaternion_to_rotation(qq / np.linalg.norm(qq)) @ (0.30 * np.array(
            [math.sin(a), 0.0, math.cos(a)])) for p, qq, a in zip(xyz, qi, alpha, strict=True)])
        row["tip_cm"] = 100 * float(np.linalg.norm(tip - target, axis=1).min())
    else:
        row["message"] = out.message
    return row


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--px4", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=Path("/tmp/flatuav-conditions"))
    args = ap.parse_args()
    from flatuav.examples import example_path
    from flatuav.planning.planner import plan_file

    plan = plan_file(example_path("paper_grasp")).plan
    rows: list[dict] = []
    t0 = time.monotonic()
    nominal = fly_closed_loop(plan, FlightConditions())
    reference = nominal.pop("centres")
    rows.append({"group": "nominal", "label": "nominal", **nominal, "after_grip_cm": 0.0})
    for group, label, kw in CLOSED_LOOP:
        seeds = SEEDS if "turbulence_m_s" in kw else (0,)
        flights = [fly_closed_loop(plan, FlightConditions(**kw, seed=seed), reference) for seed in seeds]
        for f in flights:
            del f["centres"]
        row = {k: float(np.mean([f[k] for f in flights])) for k in flights[0]}
        if len(flights) > 1:
            row["tip_cm_max"] = max(f["tip_cm"] for f in flights)
        rows.append({"group": group, "label": label, **row})
        print(rows[-1], flush=True)
    print(f"closed loop: {time.monotonic() - t0:.0f} s")
    if args.px4 is not None:
        for group, label, kw in PX4_ROWS:
            folder = args.out / label.replace(" ", "_").replace("/", "")
            kw = {"seed": 1, **kw}
            ff = kw.pop("drag_feedforward", None)
            rows.append({"group": group, "label": label,
                         **fly_px4(plan, args.px4, FlightConditions(**kw), folder, ff)})
            print(rows[-1], flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "effects.json").write_text(json.dumps(rows, indent=1))
    picture(rows, plan.task.grip_tolerance_m * 100, args.out / "flight_conditions_effects.png")
    print(table(rows))
    return 0


def picture(rows: list[dict], tolerance_cm: float, path: Path, clip_cm: float = 40.0) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8.5, 0.3 * len(rows) + 1.4))
    colours = {"nominal": "0.3", "mass": "tab:blue", "wind": "tab:orange", "turbulence": "tab:red",
               "arm": "tab:green", "px4": "tab:purple"}
    y = np.arange(len(rows))[::-1]
    for yy, r in zip(y, rows, strict=True):
        if "tip_cm" not in r:  # the flight did not finish: say so where the bar would be
            ax.text(0.3, yy, f"{r['status']}: {r.get('message', '').split(';')[0][:70]}", va="center",
                    fontsize=7, color=colours[r["group"]])
            continue
        ax.barh(yy, min(r["tip_cm"], clip_cm), color=colours[r["group"]])
        if r["tip_cm"] > clip_cm:
            ax.text(clip_cm, yy, f" {r['tip_cm']:.0f} cm", va="center", fontsize=7)
        if "tip_cm_max" in r:
            ax.plot([r["tip_cm"], min(r["tip_cm_max"], clip_cm)], [yy, yy], color="k", lw=1)
    ax.axvline(tolerance_cm, color="k", ls="--", lw=1)
    ax.text(tolerance_cm, y[0] + 0.7, f" grip tolerance {tolerance_cm:g} cm", fontsize=8, va="bottom")
    ax.set_yticks(y, [r["label"] for r in rows], fontsize=8)
    ax.set_xlim(0, clip_cm + 6)
    ax.set_xlabel("gripper tip's closest approach to the object, cm "
                  "(turbulence: mean of 8 seeds, line to the worst)", fontsize=8)
    px4 = "; purple: PX4 HIL, one flight each" if any(r["group"] == "px4" for r in rows) else ""
    ax.set_title(f"The paper grasp under one condition at a time (closed-loop SM-PID{px4})",
                 fontsize=9)
    ax.set_ylim(-0.8, len(rows) + 0.2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def table(rows: list[dict]) -> str:
    """The Markdown table of the page."""
    lines = ["| condition | tip closest, cm | centre closest, cm | after the grip, cm |", "|---|---|---|---|"]
    for r in rows:
        if "tip_cm" not in r:
            lines.append(f"| {r['label']} | {r['status']}: {r.get('message', '').split(';')[0]} | | |")
            continue
        tip = f"{r['tip_cm']:.1f}" + (f" (worst {r['tip_cm_max']:.1f})" if "tip_cm_max" in r else "")
        after = f"{r['after_grip_cm']:.1f}" if "after_grip_cm" in r else ""
        lines.append(f"| {r['label']} | {tip} | {r['centre_cm']:.1f} | {after} |")
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
