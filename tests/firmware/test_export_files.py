"""Mission files read back by the real readers (MAVSDK's QGC importer, pymavlink's MAVWPLoader),
the offboard CSV and the `flatuav export` command."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from export_plan_factory import HOME, grasp_plan  # noqa: E402

from flatuav.cli import main  # noqa: E402
from flatuav.errors import InputError  # noqa: E402
from flatuav.firmware_bridge.mission import MissionOptions, build_mission, items_match  # noqa: E402
from flatuav.firmware_bridge.mission_fence import (  # noqa: E402
    Circle,
    Fence,
    Polygon,
    fence_from_items,
    load_fence,
)
from flatuav.firmware_bridge.mission_io import read_mission_json, write_mission_json  # noqa: E402
from flatuav.firmware_bridge.offboard import (  # noqa: E402
    CSV_COLUMNS,
    VehicleClock,
    jitter_stats,
    offboard_stream,
    read_offboard_csv,
    run_stream,
    write_offboard_csv,
)
from flatuav.firmware_bridge.qgc import read_wpl, write_qgc_plan, write_wpl  # noqa: E402
from flatuav.firmware_bridge.qgc_mavsdk import import_qgc_plan  # noqa: E402
from flatuav.geodesy import Home, ned_to_geodetic  # noqa: E402
from flatuav.planning.plan_io import save_plan  # noqa: E402

H = Home(**HOME)


@pytest.mark.parametrize("gripper_action,end", [("gripper", "land"), ("servo", "rtl")])
def test_qgc_plan_loads_in_mavsdk_with_the_items_we_wrote(tmp_path: Path, gripper_action: str, end: str) -> None:
    build = build_mission(grasp_plan(), MissionOptions(tolerance_m=0.03, gripper_action=gripper_action, end=end))
    path = write_qgc_plan(build, tmp_path / "m.plan")
    doc = json.loads(path.read_text())
    assert doc["fileType"] == "Plan" and doc["version"] == 1
    mission = doc["mission"]
    assert (mission["firmwareType"], mission["vehicleType"], mission["version"]) == (12, 2, 2)
    assert mission["plannedHomePosition"] == [H.lat_deg, H.lon_deg, H.alt_m]
    assert all(len(it["params"]) == 7 and it["type"] == "SimpleItem" for it in mission["items"])
    land_or_takeoff = [it for it in mission["items"] if it["command"] in (21, 22)]
    assert all(it["AltitudeMode"] == 1 and "Altitude" in it for it in land_or_takeoff)
    if end == "land":
        assert mission["items"][-1]["params"][3] is None  # NaN yaw written as null
    imported, fence_items = import_qgc_plan(path)
    assert items_match(build.items, imported) == []
    assert fence_items == []
    # the importer really compares: a changed latitude shows up
    mission["items"][2]["params"][4] += 1e-6
    path.write_text(json.dumps(doc))
    assert any("lat/lon" in d for d in items_match(build.items, import_qgc_plan(path)[0]))


def test_geofence_round_trips_through_mavsdk(tmp_path: Path) -> None:
    lat, lon, _ = ned_to_geodetic(np.array([[-20, -20, 0], [-20, 20, 0], [20, 20, 0], [20, -20, 0]]), H)
    fence = Fence(polygons=[Polygon(list(zip(lat.tolist(), lon.tolist(), strict=True)))],
                  circles=[Circle((H.lat_deg + 1e-4, H.lon_deg), 2.5, inclusion=False)])  # fmt: skip
    path = write_qgc_plan(build_mission(grasp_plan()), tmp_path / "f.plan", fence)
    _, fence_items = import_qgc_plan(path)
    back = fence_from_items(fence_items)
    assert len(back.polygons) == 1 and len(back.circles) == 1 and not back.circles[0].inclusion
    np.testing.assert_allclose(back.polygons[0].vertices_deg, fence.polygons[0].vertices_deg, atol=1e-7)
    assert back.circles[0].radius_m == pytest.approx(2.5)
    loaded = load_fence(path)
    np.testing.assert_allclose(loaded.polygons[0].vertices_deg, fence.polygons[0].vertices_deg)


def test_bad_plan_file_is_refused_by_mavsdk_with_a_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.plan"
    bad.write_text(json.dumps({"fileType": "Plan", "version": 1, "mission": {"version": 2, "items": []}}))
    with pytest.raises(InputError, match="FAILED_TO_PARSE_QGC_PLAN"):
        import_qgc_plan(bad)
    with pytest.raises(InputError, match="no geoFence"):
        load_fence(bad)


def test_wpl_loads_in_pymavlink_with_the_items_we_wrote(tmp_path: Path) -> None:
    build = build_mission(grasp_plan(), MissionOptions(tolerance_m=0.02))
    path = write_wpl(build.items, tmp_path / "m.txt")
    assert path.read_text().splitlines()[0] == "QGC WPL 110"
    back = read_wpl(path)
    assert items_match(build.items, back) == []
    assert [it.current for it in back] == [it.current for it in build.items]
    assert math.isnan(back[-1].param4)
    (tmp_path / "junk.txt").write_text("QGC WPL 110\n0 1 2\n")
    with pytest.raises(InputError, match="junk.txt"):
        read_wpl(tmp_path / "junk.txt")


def test_mission_json_round_trip(tmp_path: Path) -> None:
    build = build_mission(grasp_plan())
    path = write_mission_json(build, tmp_path / "m.json")
    assert items_match(build.items, read_mission_json(path)) == []
    assert json.loads(path.read_text())["max_deviation_m"] == build.max_deviation_m


def test_offboard_stream_csv_round_trip_and_values(tmp_path: Path) -> None:
    plan = grasp_plan(rate_hz=100.0)
    stream = offboard_stream(plan)
    assert np.allclose(np.diff(stream.t_s), 0.02)
    assert len(stream) == int(plan.duration_s * 50) + 1
    # at the plan's own sample times (every 2nd at 100 Hz) the stream is the plan
    np.testing.assert_allclose(stream.position_ned_m, plan.position_ned_m[::2], atol=1e-9)
    np.testing.assert_allclose(stream.velocity_ned_m_s, plan.velocity_ned_m_s[::2], atol=1e-9)
    path = write_offboard_csv(stream, tmp_path / "o.csv")
    lines = path.read_text().splitlines()
    assert lines[0].startswith("#") and "NED" in lines[0]
    assert tuple(lines[1].split(",")) == CSV_COLUMNS
    back = read_offboard_csv(path)
    np.testing.assert_allclose(back.position_ned_m, stream.position_ned_m, atol=1e-6)
    np.testing.assert_allclose(back.yaw_rad, stream.yaw_rad, atol=1e-6)


def test_run_stream_sends_every_setpoint_in_order_and_reports_timing() -> None:
    stream = offboard_stream(grasp_plan(duration_s=1.0))
    got: list[int] = []
    stats = run_stream(stream, got.append, time_scale=10.0)
    assert got == list(range(len(stream)))
    assert stats.count == len(stream) and stats.period_ms == pytest.approx(2.0)
    assert stats.max_late_ms >= 0.0 and np.isfinite(stats.std_interval_ms)
    stopped: list[int] = []
    run_stream(stream, stopped.append, time_scale=10.0, should_stop=lambda: len(stopped) >= 5)
    assert stopped == [0, 1, 2, 3, 4]


@pytest.mark.realtime  # times sends against the wall clock: not beside other load
@pytest.mark.parametrize("vehicle_rate", [0.5, 2.0])
def test_run_stream_on_the_vehicle_clock_follows_a_vehicle_slower_or_faster_than_real_time(vehicle_rate) -> None:
    # A vehicle whose clock runs at vehicle_rate x the wall clock and is heard in 4 ms steps (a
    # lockstep SITL on a loaded machine, or `flatuav sim --speed`): each setpoint goes out when the
    # vehicle's clock, not ours, reaches its time, so the whole 0.4 s plan takes 0.4 / rate wall s.
    import time

    stream = offboard_stream(grasp_plan(duration_s=0.4))
    t0 = time.perf_counter()

    def heard_s() -> float:
        return 100.0 + np.floor((time.perf_counter() - t0) * vehicle_rate / 0.004) * 0.004

    clock = VehicleClock(heard_s, time_scale=vehicle_rate)
    vehicle_times: list[float] = []
    begun = time.perf_counter()
    stats = run_stream(stream, lambda i: vehicle_times.append(heard_s()), time_scale=vehicle_rate, clock=clock)
    wall_s = time.perf_counter() - begun
    assert stats.count == len(stream)
    assert wall_s == pytest.approx((stream.t_s[-1] - stream.t_s[0]) / vehicle_rate, rel=0.25, abs=0.02)
    # on the vehicle's time base: late by at most one message step (+ scheduling), never early
    elapsed = np.asarray(vehicle_times) - vehicle_times[0]
    assert np.all(elapsed >= stream.t_s - stream.t_s[0] - 0.0041)
    assert stats.p99_late_ms < 15.0


def test_vehicle_clock_extrapolates_a_little_never_runs_back_and_sees_a_stall() -> None:
    heard = {"s": 5.0}
    clock = VehicleClock(lambda: heard["s"], time_scale=1.0, max_extrapolation_s=0.05)
    import time

    time.sleep(0.08)
    assert clock() == pytest.approx(5.05)  # ran on 50 ms past the last message, then stopped
    heard["s"] = 5.02  # a message older than where the estimate got to
    assert clock() >= 5.05  # never backwards
    assert not clock.advances(0.05)  # nothing new heard: a stalled vehicle
    heard["s"] = 6.0
    assert clock.advances(0.05) and clock() == pytest.approx(6.0, abs=0.01)


def test_jitter_stats_from_known_times() -> None:
    sched = np.arange(5) * 0.02
    sent = sched + np.array([0.0, 0.001, 0.0, 0.003, 0.0])
    stats = jitter_stats(sent, sched, 0.02)
    assert stats.max_late_ms == pytest.approx(3.0)
    assert stats.mean_interval_ms == pytest.approx(20.0)


def test_export_cli_writes_every_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    plan_path = save_plan(grasp_plan(), tmp_path / "PLAN.json")
    out = tmp_path / "out"
    out.mkdir()  # an output file's folder must exist (flatuav.outputs.check_output_file)
    code = main(["export", str(plan_path), "--servo", str(out / "s.csv"), "--mission", str(out / "m.plan"),
                 "--waypoints", str(out / "m.txt"), "--offboard", str(out / "o.csv"),
                 "--mission-json", str(out / "m.json"), "--tolerance", "0.05"])  # fmt: skip
    assert code == 0
    text = capsys.readouterr().out
    assert "cross-track bound" in text and "measured" in text
    assert "within task.limits and the airframe" in text
    for name in ("s.csv", "m.plan", "m.txt", "o.csv", "m.json"):
        assert (out / name).stat().st_size > 0
    assert items_match(read_mission_json(out / "m.json"), import_qgc_plan(out / "m.plan")[0]) == []
    assert (out / "s.csv").read_text().splitlines()[0].startswith("t_s")


def test_export_cli_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    plan_path = save_plan(grasp_plan(), tmp_path / "PLAN.json")
    assert main(["export", str(plan_path)]) == 2
    assert "nothing to write" in capsys.readouterr().err
    assert main(["export", str(tmp_path / "nope.json"), "--mission", str(tmp_path / "m.plan")]) == 2
    assert "no such plan file" in capsys.readouterr().err
    fence_plan = write_qgc_plan(build_mission(grasp_plan()), tmp_path / "fence.plan",
                                Fence(circles=[Circle((H.lat_deg, H.lon_deg), 2.0)]))  # fmt: skip
    code = main(["export", str(plan_path), "--mission", str(tmp_path / "m.plan"), "--fence", str(fence_plan)])
    assert code == 2
    assert "leaves the geofence" in capsys.readouterr().err
    assert not (tmp_path / "m.plan").exists()


def test_export_of_a_real_planner_plan(tmp_path: Path) -> None:
    repo = Path(__file__).resolve().parents[2]
    plan_path = tmp_path / "PLAN.json"
    assert main(["plan", str(repo / "examples" / "paper_grasp.toml"), "-o", str(plan_path)]) == 0
    out = tmp_path / "out"
    out.mkdir()
    assert main(["export", str(plan_path), "--mission", str(out / "m.plan"), "--waypoints", str(out / "m.txt"),
                 "--mission-json", str(out / "m.json"), "--offboard", str(out / "o.csv")]) == 0  # fmt: skip
    written = read_mission_json(out / "m.json")
    assert items_match(written, import_qgc_plan(out / "m.plan")[0]) == []
    assert items_match(written, read_wpl(out / "m.txt")) == []
    from flatuav.planning.plan_io import load_plan

    plan = load_plan(plan_path)
    build = build_mission(plan)
    assert build.max_deviation_m <= 0.10
    grip = [k for k, it in enumerate(build.items) if it.command == 211]
    assert len(grip) == 1  # the plan's gripper closes once, at the grip point
    stream = read_offboard_csv(out / "o.csv")
    np.testing.assert_allclose(stream.position_ned_m[-1], plan.position_ned_m[-1], atol=1e-5)
    assert stream.t_s[-1] == pytest.approx(plan.duration_s - plan.samples["t"][0], abs=1e-5)


@pytest.mark.parametrize(("args", "named"), [
    (["--servo-number", "-1"], "--servo-number (DO_SET_SERVO servo instance) must be >= 1 and <= 16, got -1"),
    (["--servo-number", "0"], "must be >= 1 and <= 16, got 0"),
    (["--servo-number", "17"], "must be >= 1 and <= 16, got 17"),
    (["--tolerance", "nan"], "tolerance_m must be a finite number (m)"),
    (["--tolerance", "1e300"], "tolerance_m must be >= 0.01 and <= 1000 (m)"),
    (["--acceptance-radius", "0"], "acceptance_radius_m must be > 0"),
    (["--acceptance-radius", "inf"], "acceptance_radius_m must be a finite number"),
])  # fmt: skip
def test_bad_export_options_are_refused_before_anything_is_written(
        args: list[str], named: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    plan_path = save_plan(grasp_plan(), tmp_path / "PLAN.json")
    out = tmp_path / "m.plan"
    assert main(["export", str(plan_path), "--mission", str(out), "--gripper-action", "servo", *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and named in err, err
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["PLAN.json"]


def _home_arg(home: Home, north_m: float = 0.0, up_m: float = 0.0) -> str:
    """``--home`` text for ``home`` moved ``north_m`` north and ``up_m`` up (WGS-84, m AMSL)."""
    lat, lon, alt = ned_to_geodetic(np.array([north_m, 0.0, -up_m]), home)
    return f"{float(lat):.9f},{float(lon):.9f},{float(alt):.4f}"


def test_export_home_places_a_plan_without_task_home(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A plan written by another tool without task.home: refused naming --home, then exported at
    --home exactly as the same plan carrying that home (MAVSDK's own QGC importer reads both)."""
    import dataclasses

    with_home = grasp_plan()
    without = dataclasses.replace(with_home, task=dataclasses.replace(with_home.task, home=None))
    bare = save_plan(without, tmp_path / "BARE.json")
    assert "home" not in json.loads(bare.read_text())["task"] or json.loads(bare.read_text())["task"]["home"] is None
    assert main(["export", str(bare), "--mission", str(tmp_path / "bare.plan")]) == 2
    err = capsys.readouterr().err
    assert "task.home missing" in err and "--home LAT,LON,ALT" in err and err.count("\n") == 1, err
    assert not (tmp_path / "bare.plan").exists()
    assert main(["export", str(bare), "--mission", str(tmp_path / "bare.plan"), "--home", _home_arg(H)]) == 0
    table = "".join(c for c in capsys.readouterr().out if not c.isspace() and c not in "│┌┐└┘├┤┬┴┼─")
    assert "(deg,deg,mAMSL;from--home)" in table and f"{H.lat_deg:.7f},{H.lon_deg:.7f}" in table
    reference = save_plan(with_home, tmp_path / "PLAN.json")
    assert main(["export", str(reference), "--mission", str(tmp_path / "ref.plan")]) == 0
    bare_doc, ref_doc = (json.loads((tmp_path / n).read_text()) for n in ("bare.plan", "ref.plan"))
    assert bare_doc["mission"]["plannedHomePosition"] == pytest.approx([H.lat_deg, H.lon_deg, H.alt_m])
    assert items_match(import_qgc_plan(tmp_path / "bare.plan")[0], import_qgc_plan(tmp_path / "ref.plan")[0]) == []
    assert bare_doc["mission"]["items"] == ref_doc["mission"]["items"]


@pytest.mark.parametrize(("north_m", "up_m", "accepted"), [(0.0, 0.6, True), (0.7, 0.0, True),
                                                          (0.0, 1.5, False), (25.0, 0.0, False)])
def test_export_home_must_agree_with_the_plans_own_home(north_m: float, up_m: float, accepted: bool,
                                                        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    plan_path = save_plan(grasp_plan(), tmp_path / "PLAN.json")
    given = _home_arg(H, north_m, up_m)
    code = main(["export", str(plan_path), "--offboard", str(tmp_path / "o.csv"), "--home", given])
    err = capsys.readouterr().err
    if accepted:  # the same point typed again: the plan's own home is used
        assert code == 0 and (tmp_path / "o.csv").is_file(), err
        return
    assert code == 2 and err.count("\n") == 1, err
    apart = math.hypot(north_m, up_m)
    assert f"is {apart:.1f} m from the plan's task.home" in err
    assert f"{H.lat_deg:.7f},{H.lon_deg:.7f},{H.alt_m:.2f}" in err  # both points named
    assert given.split(",")[0][:9] in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["PLAN.json"]
