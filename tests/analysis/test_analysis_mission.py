"""Reports of a real PX4 mission flight (SIH, v1.14.3: takeoff + 4 waypoints 15 m apart at 8 m):
the manoeuvre is found where PX4 reached the plan's first and last points, compared by geometry,
with the lowest height against the plan's floor and the grasp's outcome against its tolerance.

The plans are built here from PX4's own logged mission items (navigator_mission_item lat/lon,
converted with pymap3d to the log's local origin), read with pyulog, not through flatuav."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pymap3d
import pytest
from pyulog import ULog
from scipy.spatial.transform import Rotation

from flatuav.analysis.analyse import analyse, summary_json
from flatuav.analysis.manoeuvre import by_position, phase_span
from flatuav.analysis.metrics_grasp import closest_approach, tip_offset_ned
from flatuav.analysis.plan_align import align_plan
from flatuav.analysis.report import load_flight
from flatuav.cli import main
from flatuav.planning.plan_io import REQUIRED_COLUMNS, Plan, load_plan, save_plan

SITL = "ulog/px4sih__mission_offboard.ulg"
PLAN_SPEED_M_S = 5.0


@pytest.fixture(scope="module")
def px4(sample_data):
    """What PX4 logged, read with pyulog: waypoints in local NED, reach times, positions."""
    ulog = ULog(str(sample_data / SITL), ["navigator_mission_item", "vehicle_local_position",
                                          "mission_result", "vehicle_status",
                                          "vehicle_local_position_groundtruth",
                                          "vehicle_attitude_groundtruth"])
    d = {x.name: x.data for x in ulog.data_list}
    lp = d["vehicle_local_position"]
    ref = (lp["ref_lat"][-1], lp["ref_lon"][-1], lp["ref_alt"][-1])
    items = d["navigator_mission_item"]
    wps = {}
    for i in range(len(items["timestamp"])):
        if items["nav_cmd"][i] == 16:  # MAV_CMD_NAV_WAYPOINT, altitude relative to home
            n, e, _ = pymap3d.geodetic2ned(items["latitude"][i], items["longitude"][i], ref[2], *ref)
            wps[int(items["sequence_current"][i])] = [n, e, -float(items["altitude"][i])]
    mr = d["mission_result"]
    reached = {}
    for t, s in zip(mr["timestamp"] / 1e6, mr["seq_reached"], strict=True):
        if s >= 0 and int(s) not in reached:
            reached[int(s)] = float(t)
    st = d["vehicle_status"]
    armed_s = float(st["timestamp"][np.flatnonzero(st["arming_state"] == 2)[0]] / 1e6)
    t = lp["timestamp"] / 1e6
    # SIH's ground truth is about its own site (SIH_LOC_*), not EKF2's origin: put it in the
    # estimate's frame through its geodetic origin (pymap3d), as the plans here live there
    gt, ga = d["vehicle_local_position_groundtruth"], d["vehicle_attitude_groundtruth"]
    shift = pymap3d.geodetic2ned(gt["ref_lat"][-1], gt["ref_lon"][-1], gt["ref_alt"][-1], *ref)
    truth_t = gt["timestamp"] / 1e6
    truth_q = np.column_stack([ga[f"q[{i}]"] for i in (1, 2, 3, 0)])  # scipy: x, y, z, w
    return {"waypoints": np.array([wps[k] for k in sorted(wps)]), "reached": reached,
            "t": t, "xyz": np.column_stack([lp["x"], lp["y"], lp["z"]]),
            "takeoff_z": float(lp["z"][np.flatnonzero(t >= armed_s)[0]]),
            "origin": [float(v) for v in ref],
            "truth_t": truth_t, "truth_xyz": np.column_stack([gt["x"], gt["y"], gt["z"]]) + shift,
            "truth_att_t": ga["timestamp"] / 1e6, "truth_q": truth_q}


def _plan(waypoints: np.ndarray, tmp: Path, name: str, *, grip=None, grip_t=None,
          tolerance=None, floor=None, home=None) -> Path:
    """A constant-speed plan along ``waypoints`` (local NED of the log, no home: no shift)."""
    seg = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
    knots = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.arange(0.0, knots[-1] / PLAN_SPEED_M_S + 1e-9, 0.02)
    xyz = np.column_stack([np.interp(t * PLAN_SPEED_M_S, knots, waypoints[:, k]) for k in range(3)])
    samples = {c: np.zeros(len(t)) for c in REQUIRED_COLUMNS}
    samples.update(t=t, x=xyz[:, 0], y=xyz[:, 1], z=xyz[:, 2])
    task: dict = {}
    if grip is not None:
        task.update(grip_point=list(map(float, grip)), grip_time_s=float(grip_t))
    if tolerance is not None:
        task["grip_tolerance_m"] = tolerance
    if home is not None:
        task["home"] = home
    constraints = {}
    if floor is not None:  # as the planner certifies it: the path's lowest height against the floor
        lowest = float(-xyz[:, 2].min())
        constraints["min_height"] = {
            "kind": "lower", "limit": floor, "max": lowest, "margin": lowest - floor,
            "where": float(t[int(np.argmax(xyz[:, 2]))]), "holds": lowest >= floor,
            "method": "samples", "units": "m"}
    return save_plan(Plan(samples=samples, task=task, constraints=constraints), tmp / name)


@pytest.fixture(scope="module")
def flight(sample_data):
    """The log read once, for the checks that need no page (reading it takes seconds)."""
    return load_flight(sample_data / SITL)


def _summary(flight, plan: Path, align: str | None = None) -> dict:
    """SUMMARY.json of the report (the same analysis the CLI runs), without re-reading the log."""
    return summary_json(analyse(flight, load_plan(plan), None, plan.name, align))


def _report(sample_data, plan: Path, tmp: Path, *extra: str) -> tuple[dict, str]:
    out = tmp / f"{plan.stem}.summary.json"  # not the plan's own name: report refuses that
    assert main(["report", str(sample_data / SITL), "--plan", str(plan), "-o",
                 str(tmp / f"{plan.stem}.html"), "--json", str(out), *extra]) == 0
    return json.loads(out.read_text()), (tmp / f"{plan.stem}.html").read_text()


def test_mission_manoeuvre_is_found_at_px4s_reach_times_and_compared_by_geometry(
        sample_data, px4, flight, tmp_path, capsys):
    wps = px4["waypoints"]
    doc, page = _report(sample_data, _plan(wps, tmp_path, "square.json"), tmp_path)
    al = doc["alignment"]
    assert al["mode"] == "geometry" and "Mission" in al["reason"]
    # item 0 (the plan's first point) and item 4 (its last, the same place: a closed loop);
    # PX4's own events, so only the position samples' spacing (8 ms) separates them
    assert al["manoeuvre"]["start_s"] == pytest.approx(px4["reached"][0], abs=0.02)
    assert al["manoeuvre"]["end_s"] == pytest.approx(px4["reached"][4], abs=0.02)
    assert "mission_result" in al["manoeuvre"]["source"]
    tr = doc["tracking"]
    planned = float(np.sum(np.linalg.norm(np.diff(wps, axis=0), axis=1))) / PLAN_SPEED_M_S
    assert tr["alignment"] == "geometry" and tr["time_aligned_rms_m"] is None
    assert tr["planned_duration_s"] == pytest.approx(planned, abs=0.03)
    assert tr["time_stretch"] == pytest.approx(
        (px4["reached"][4] - px4["reached"][0]) / planned, rel=0.01)
    # PX4 swings about a metre wide of each corner (acceptance radius 1 m), on the legs it is close
    assert tr["cross_track_rms_m"] < 1.0 and tr["cross_track_max_m"] < 2.0
    assert "Alignment: geometry" in page and "time stretch" in page
    err = capsys.readouterr().err
    assert "Alignment: geometry" in err and "time stretch" in err

    # the same plan 2 m lower: every flown point is at least ~2 m from it
    low = _summary(flight, _plan(wps + [0.0, 0.0, 2.0], tmp_path, "low.json"))
    assert low["alignment"]["mode"] == "geometry"
    base = tr["cross_track_rms_m"]
    assert 1.9 < low["tracking"]["cross_track_rms_m"] < 2.0 + base

    # forced time alignment compares the mission start with PX4's own timing: metres off
    timed = _summary(flight, _plan(wps, tmp_path, "timed.json"), "time")
    assert timed["alignment"]["mode"] == "time"
    assert timed["tracking"]["time_aligned_rms_m"] > 3.0


def test_manoeuvre_from_positions_alone_matches_px4s_acceptance(flight, px4):
    fd = flight
    plan = Plan(samples={"t": np.arange(len(px4["waypoints"])), **{
        c: px4["waypoints"][:, k] for k, c in enumerate("xyz")}, **{
        c: np.zeros(len(px4["waypoints"])) for c in ("vx", "vy", "vz")}})
    al = align_plan(plan, 0.0, "", fd.local_origin)
    span = phase_span(fd, 3)
    t, xyz = px4["t"], px4["xyz"]
    sel = (t >= span[0]) & (t <= span[1])
    m, text = by_position(t[sel], xyz[sel], al.position_ned_m[0], al.position_ned_m[-1], "Mission")
    assert m is not None, text
    # a 1 m ball is entered before PX4 accepts the item (it slows to ~1-2 m/s near a waypoint
    # and accepts inside its 1 m radius): within a second of PX4's own reach times
    assert abs(m.start_s - px4["reached"][0]) < 1.0
    assert abs(m.end_s - px4["reached"][4]) < 1.0
    assert m.end_s - m.start_s > 20.0  # the whole loop, not the first moments around the start


def test_lowest_height_below_the_floor_is_reported(sample_data, px4, flight, tmp_path):
    wps = px4["waypoints"]
    doc, page = _report(sample_data, _plan(wps, tmp_path, "floor.json", floor=7.9), tmp_path)
    lo = doc["lowest_height"]
    win = doc["alignment"]["manoeuvre"]
    sel = (px4["t"] >= win["start_s"]) & (px4["t"] <= win["end_s"])
    lowest = float(np.min(px4["takeoff_z"] - px4["xyz"][sel, 2]))  # above the take-off point
    assert lo["height_m"] == pytest.approx(lowest, abs=1e-4)
    assert lo["height_m"] < 7.9 and lo["verdict"] == "FAIL"
    assert win["start_s"] <= lo["t_s"] <= win["end_s"]
    verdict = {v["name"]: v for v in doc["verdicts"]}["lowest height (plan's floor)"]
    assert verdict["verdict"] == "FAIL" and verdict["limit"] == 7.9
    assert "BELOW the floor" in page
    ok = _summary(flight, _plan(wps, tmp_path, "floor_ok.json", floor=lowest - 0.05))
    assert ok["lowest_height"]["verdict"] == "PASS"


def test_grasp_is_judged_on_px4s_ground_truth_and_flips_with_the_tolerance(
        sample_data, px4, flight, tmp_path, capsys):
    """SIH logs the plant's truth beside EKF2's estimate (0.3 m apart, median): the grasp is the
    gripper tip's closest approach on the truth, against the tolerance, computed here from the
    truth with pyulog and scipy (a level plan with the arm straight down: the tip hangs 0.3 m
    below the centre, rotated by the true attitude)."""
    from scipy.spatial.transform import Slerp

    wps = px4["waypoints"]
    t, xyz = px4["truth_t"], px4["truth_xyz"]
    mid = 0.5 * (px4["reached"][1] + px4["reached"][2])
    k = int(np.argmin(np.abs(t - mid)))  # mid leg 2, where the vehicle truly was
    grip = xyz[k] + [0.0, 0.15, -0.3]  # 0.3 m above it and 0.15 m east
    obj = grip + [0.0, 0.0, 0.3]
    during = (t >= px4["reached"][0]) & (t <= px4["reached"][4])
    att = Slerp(px4["truth_att_t"], Rotation.from_quat(px4["truth_q"]))(t[during])
    tip = xyz[during] + att.apply([0.0, 0.0, 0.3])
    per_sample = float(np.min(np.linalg.norm(tip - obj, axis=1)))  # 50 Hz samples
    assert 0.1 < per_sample < 0.3
    grip_t = 1.5 * 15.0 / PLAN_SPEED_M_S
    tight = _summary(flight, _plan(wps, tmp_path, "grip_tight.json", grip=grip, grip_t=grip_t,
                                   tolerance=per_sample - 0.06))
    doc, page = _report(sample_data, _plan(wps, tmp_path, "grip_loose.json", grip=grip,
                                           grip_t=grip_t, tolerance=per_sample + 0.01), tmp_path)
    g = doc["grasp"]
    assert g["source"] == "ground truth" and "vehicle_local_position_groundtruth" in g["source_detail"]
    # between samples (5 m/s, 10 cm apart): no farther than the closest sample, and at 0.29 m
    # from the object a 10 cm chord comes at most (5 cm)^2 / (2 x 0.29 m) = 4 mm nearer
    tip_m = g["gripper_closest"]["distance_m"]
    assert per_sample - 0.01 <= tip_m <= per_sample + 1e-9
    assert g["decision"]["tip_closest_approach_m"] == tip_m and g["decision"]["passed"] is True
    assert g["verdict"] == "PASS" and tight["grasp"]["verdict"] == "FAIL"
    assert tight["grasp"]["decision"]["margin_m"] == pytest.approx(per_sample - 0.06 - tip_m)
    # the object, in the truth's frame (SIH_LOC), is where the test put it in EKF2's
    shift = np.subtract(g["grip_point_ned_m"], grip)
    assert np.allclose(g["object_ned_m"], obj + shift, atol=1e-6)
    est = {m["source"]: m for m in g["measures"]}["estimate"]
    assert np.allclose(est["object_ned_m"], obj, atol=1e-6)  # no shift: the plan has no home
    assert abs(est["gripper_closest"]["distance_m"] - tip_m) > 0.01  # EKF2 flew elsewhere
    assert "no arm angle in the log" in g["arm_source"] and "vehicle_attitude_groundtruth" in g["arm_source"]
    assert "arc length" in g["grip_time_how"]
    assert g["centre_at_grip_time_m"] >= g["centre_closest"]["distance_m"] - 1e-9
    assert "NED" in g["frame"]
    assert 'id="grasp"' in page and "Grasp PASS on the ground truth" in page
    assert "shown for comparison, does not decide" in page
    assert "Grasp PASS on the ground truth" in capsys.readouterr().err
    rows = {v["name"]: v for v in tight["verdicts"]}
    assert rows["grasp: gripper tip to object (ground truth)"]["verdict"] == "FAIL"
    assert not any(n.startswith("grasp: vehicle centre") for n in rows)  # one rule, one verdict


def test_gripper_tip_offset_matches_scipy_rotation():
    rng = np.random.default_rng(3)
    roll, pitch, yaw = rng.uniform(-0.6, 0.6, (3, 50))
    alpha = rng.uniform(-1.5, 1.5, 50)
    ours = tip_offset_ned(roll, pitch, yaw, alpha, 0.3)
    rot = Rotation.from_euler("ZYX", np.column_stack([yaw, pitch, roll]))
    body = 0.3 * np.column_stack([np.sin(alpha), np.zeros(50), np.cos(alpha)])
    assert np.allclose(ours, rot.apply(body), atol=1e-12)
    # level, arm down: 0.3 m below (NED z +); arm at +90 deg: forward along the heading
    assert np.allclose(tip_offset_ned([0.0], [0.0], [np.pi / 2], [0.0], 0.3), [[0, 0, 0.3]])
    assert np.allclose(tip_offset_ned([0.0], [0.0], [np.pi / 2], [np.pi / 2], 0.3), [[0, 0.3, 0]])


def test_closest_approach_is_found_between_samples():
    t = np.arange(0.0, 2.0, 0.02)
    xyz = np.column_stack([3.0 * t, np.zeros_like(t), np.full_like(t, -1.0)])  # 6 cm apart
    target = np.array([3.0 * 1.01, 0.02, -1.0])  # between two samples, 2 cm off the line
    a = closest_approach(t, xyz, target)
    assert a.distance_m == pytest.approx(0.02, abs=1e-9)
    assert a.t_s == pytest.approx(1.01, abs=1e-9)
    sample_only = np.min(np.linalg.norm(xyz - target, axis=1))
    assert sample_only > 0.035  # what a per-sample minimum would have said


def test_grasp_box_is_at_the_top_with_its_picture_in_chromium(sample_data, px4, tmp_path):
    import io

    from PIL import Image

    from flatuav.analysis.browser import WebDriverSession

    t, xyz = px4["t"], px4["xyz"]
    k = int(np.argmin(np.abs(t - 0.5 * (px4["reached"][1] + px4["reached"][2]))))
    plan = _plan(px4["waypoints"], tmp_path, "box.json", grip=xyz[k] + [0.0, 0.0, -0.3],
                 grip_t=4.5, tolerance=0.2, floor=7.9)
    _, page = _report(sample_data, plan, tmp_path)
    assert page.index('id="grasp"') < page.index("<table>")  # before the header table
    with WebDriverSession(width=1200, height=1000) as wd:
        wd.get((tmp_path / "box.html").resolve().as_uri())
        assert [e for e in wd.console_log() if e["level"] in ("SEVERE", "WARNING")] == []
        box = wd.execute(
            "const b = document.getElementById('grasp'); const r = b.getBoundingClientRect();"
            "const i = b.querySelector('img');"
            "return [r.left, r.top, r.right, r.bottom, window.devicePixelRatio, i.alt,"
            " i.complete, i.naturalWidth, b.innerText]")
        shot = wd.screenshot_png()
    (tmp_path / "grasp_box.png").write_bytes(shot)
    left, top, right, bottom, dpr, alt, done, width, text = box
    assert top < 200 and bottom - top > 300  # at the top of the page, picture included
    assert alt == "grasp_closest_approach" and done and width > 600
    assert "Grasp FAIL on the ground truth" in text and "BELOW the floor" in text
    assert "vehicle centre closest" in text and "Autopilot's estimate" in text
    img = np.asarray(Image.open(io.BytesIO(shot)).convert("RGB"), dtype=int)
    y0, y1 = int(top * dpr), int(min(bottom * dpr, img.shape[0]))
    region = img[y0:y1, int(left * dpr):int(right * dpr)]

    def share(rgb) -> float:
        return float(np.all(np.abs(region - rgb) < 40, axis=2).mean())

    assert share((31, 78, 156)) > 2e-4  # the flown centre's blue is drawn
    assert share((201, 42, 42)) > 2e-4  # the red FAIL border and the grip point's star
    assert share((134, 46, 156)) > 5e-5  # the object (purple x) and its tolerance circle


def test_mission_heights_are_taken_above_the_take_off_point(sample_data, px4, flight, tmp_path):
    """A mission's altitudes are relative to home (MAV_FRAME_GLOBAL_RELATIVE_ALT): a plan whose
    home altitude is off by 0.5 m from the estimator's origin is still compared at its heights
    above the take-off point, not 0.5 m away."""
    lat, lon, alt = px4["origin"]
    home = {"lat_deg": lat, "lon_deg": lon, "alt_m": alt + 0.5}
    rel = px4["waypoints"]  # z = -(altitude above home) of PX4's own mission items
    doc = _summary(flight, _plan(rel, tmp_path, "home.json", home=home))
    assert doc["plan"]["shift_ned_m"][2] == pytest.approx(px4["takeoff_z"], abs=1e-6)
    assert any("above the take-off point" in n for n in doc["notes"])
    no_home = _summary(flight, _plan(rel, tmp_path, "no_home.json"))
    # PX4 flew 8 m above its home: the vertical error is smaller than in the log's raw frame
    assert doc["tracking"]["per_axis_rms_m"][2] < no_home["tracking"]["per_axis_rms_m"][2]
    assert doc["tracking"]["per_axis_rms_m"][2] < 0.3


def test_offboard_plan_clock_starts_where_the_setpoints_leave_the_first_point():
    """An Offboard flight that first flies to the plan's first point and holds there: plan t = 0
    is where the setpoints start the plan, not the Offboard start (4 s earlier here)."""
    import pandas as pd

    from flatuav.analysis.flight_data import FlightData
    from flatuav.analysis.phases import phases_from_status

    t_plan = np.arange(0.0, 6.0 + 1e-9, 0.02)
    s = t_plan / 6.0
    x = 8.0 * (10 * s**3 - 15 * s**4 + 6 * s**5)  # rest to rest, 8 m north at 5 m height
    samples = {c: np.zeros(len(t_plan)) for c in REQUIRED_COLUMNS}
    samples.update(t=t_plan, x=x, z=np.full(len(t_plan), -5.0))
    plan = Plan(samples=samples, task={"grip_point": [4.0, 0.0, -5.0], "grip_time_s": 3.0,
                                       "grip_tolerance_m": 0.05})
    t = np.arange(0.0, 30.0, 0.02)
    start, hold, clock = 10.0, 13.0, 14.0  # Offboard at 10 s, at the first point 13 s, plan 14 s
    go = np.clip((t - start) / (hold - start), 0.0, 1.0)
    sp = np.column_stack([np.zeros_like(t), -3.0 * (1 - go), -2.0 - 3.0 * go])  # from (0,-3,-2)
    run = (t >= clock) & (t <= clock + 6.0)
    sp[run, 0] = np.interp(t[run] - clock, t_plan, x)
    sp[t > clock + 6.0, 0] = 8.0
    frame = pd.DataFrame(sp, index=pd.Index(t), columns=["x", "y", "z"])
    status = pd.DataFrame({"nav_state": np.where(t >= start, 14, 4),
                           "arming_state": np.full(len(t), 2)}, index=pd.Index(t))
    fd = FlightData("synthetic", 0.0, float(t[-1]), position=frame.copy(), position_sp=frame,
                    status=status, phases=phases_from_status(status, float(t[-1])))
    an = analyse(fd, plan)
    assert an.alignment.mode == "time"
    assert an.alignment.t0_s == pytest.approx(clock, abs=0.02)
    assert "setpoints leave the plan's first point" in an.alignment.t0_reason
    assert an.tracking.time_aligned.rms_m < 0.01  # it flew exactly its setpoints
    assert an.grasp.centre.distance_m < 1e-6 and an.grasp.passed is True
    assert an.grasp.centre_at_grip_m < 0.01  # at the planned grip time, on the right clock
    fd.position_sp = None  # without setpoints: the Offboard start, 4 s early
    late = analyse(fd, plan)
    assert late.alignment.t0_s == pytest.approx(start)
    assert late.tracking.time_aligned.rms_m > 1.0


def test_unknown_alignment_is_one_line_and_exit_2(sample_data, tmp_path, capsys):
    code = main(["report", str(sample_data / SITL), "--align", "clock", "-o",
                 str(tmp_path / "r.html")])
    err = capsys.readouterr().err
    assert code == 2 and "--align must be 'time' or 'geometry'" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "r.html").exists()
