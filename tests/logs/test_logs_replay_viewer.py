"""flatuav replay in the real Rerun 0.41 viewer (headless: Xvfb + Mesa lavapipe), driven over gRPC.

What the viewer resolves for ``world/vehicle`` at sampled times must equal the log's latest
``vehicle_local_position`` and ``vehicle_attitude`` at those times, for every log kind; no view
reports an error; at the grip time the 3D view shows the vehicle somewhere else than at launch.
Set ``FLATUAV_WRITE_DOC_IMAGES=1`` to store the grip-time screenshot as docs/img/replay_grip.png.
"""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from flatuav.cli import main
from flatuav.examples import example_path
from flatuav.frames import quaternion_to_rotation
from flatuav.logs import open_log
from flatuav.logs.mcap_writer import LogWriter
from flatuav.logs.px4_topics import PX4_FORMATS
from flatuav.logs.replay import replay, vehicle_pose
from flatuav.logs.replay_scene import hold
from flatuav.logs.replay_viewer import (
    headless_viewer,
    save_screenshot,
    vehicle_transform,
    viewer_state,
)
from flatuav.planning.planner import plan_file

REPO = Path(__file__).resolve().parents[2]
BOOT_S = 3.0  # the synthetic flight's plan starts 3 s after boot


@pytest.fixture(scope="module")
def grasp_plan():
    """The shipped obstacle grasp, planned (grip point, two obstacles, eq. 18 clearance)."""
    return plan_file(example_path("obstacle_grasp")).plan


def _fly_plan(path: Path, plan) -> None:
    """An MCAP flight that follows ``plan`` 0.1 m behind in x, position at 50 Hz and attitude at
    250 Hz on their own clocks (offset 1.3 ms), the arm at 100 Hz: as our recorders write."""
    t_plan = np.asarray(plan.samples["t"], dtype=float)
    t_end = t_plan[-1] + 1.0

    def at(times, column):
        return np.interp(times - BOOT_S, t_plan, np.asarray(plan.samples[column], dtype=float))

    t_pos = np.arange(1.0, BOOT_S + t_end, 0.02)
    t_att = np.arange(1.0013, BOOT_S + t_end, 0.004)
    t_arm = np.arange(1.0, BOOT_S + t_end, 0.01)
    q = np.column_stack([at(t_att, c) for c in ("qw", "qx", "qy", "qz")])
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    us = lambda t: np.round(t * 1e6).astype(np.uint64)  # noqa: E731
    with LogWriter(path) as log:
        lpos = log.topic("vehicle_local_position", PX4_FORMATS["vehicle_local_position"])
        log.write_batch(lpos, {"timestamp": us(t_pos), "x": at(t_pos, "x") - 0.1,
                               "y": at(t_pos, "y"), "z": at(t_pos, "z"),
                               "vx": at(t_pos, "vx"), "vy": at(t_pos, "vy"),
                               "vz": at(t_pos, "vz")})
        att = log.topic("vehicle_attitude", PX4_FORMATS["vehicle_attitude"])
        log.write_batch(att, {"timestamp": us(t_att), **{f"q[{i}]": q[:, i] for i in range(4)}})
        arm = log.topic("arm_state", PX4_FORMATS["arm_state"])
        log.write_batch(arm, {"timestamp": us(t_arm), "alpha_rad": at(t_arm, "arm_angle"),
                              "alpha_setpoint_rad": at(t_arm, "arm_angle"),
                              "gripper": at(t_arm, "gripper")})
        status = log.topic("vehicle_status", PX4_FORMATS["vehicle_status"])
        t_st = np.arange(1.0, BOOT_S + t_end, 0.5)
        log.write_batch(status, {"timestamp": us(t_st), "arming_state": np.full(len(t_st), 2),
                                 "nav_state": np.where(t_st >= BOOT_S, 14, 4).astype(np.uint8)})


def _check_poses(client, log, times: np.ndarray) -> None:
    """The viewer's world-from-vehicle transform at each time = the log's latest samples."""
    pos_t, pos, att_t, att = vehicle_pose(log)
    for t in times:
        client.set_time("time", duration=float(t), play_state="paused")
        matrix = vehicle_transform(client)
        assert matrix is not None, f"no transform for world/vehicle at {t:.3f} s"
        if pos is not None:
            want = hold(pos_t, pos, np.array([t]))[0]
            assert np.allclose(matrix[:3, 3], want, atol=1e-4), (t, matrix[:3, 3], want)
        if att is not None:
            want = quaternion_to_rotation(hold(att_t, att, np.array([t])))[0]
            assert np.allclose(matrix[:3, :3], want, atol=1e-5), (t, matrix[:3, :3], want)


def _no_view_errors(client) -> None:
    state = viewer_state(client)
    assert state.views
    errors = [(v.name, r.summary) for v in state.views for r in v.reports
              if r.severity == "error"]
    assert not errors


def _view_pixels(client, view_name_start: str, path: Path) -> np.ndarray:
    view = next(v for v in viewer_state(client).views if v.name.startswith(view_name_start))
    save_screenshot(client, path, view.view_id)
    return np.asarray(Image.open(path).convert("RGB"), dtype=np.int16)


def test_grasp_replay_in_the_viewer(tmp_path, grasp_plan) -> None:
    flight, rrd = tmp_path / "grasp.mcap", tmp_path / "grasp.rrd"
    _fly_plan(flight, grasp_plan)
    log = open_log(flight)
    summary = replay(log, save=rrd, plan=grasp_plan)
    assert summary.plan_start_s == pytest.approx(BOOT_S, abs=0.5)
    grip_s = summary.grip_time_s
    assert grip_s == pytest.approx(summary.plan_start_s + grasp_plan.task.grip_time_s)
    # the flight trails the plan by 0.1 m in x, with the planned attitude and arm: its gripper
    # tip is 0.1 m from where the plan puts the tip at the grip time, plus what the vehicle
    # moves between 50 Hz position samples (held, as the viewer shows them)
    speed = float(np.interp(grip_s - BOOT_S, grasp_plan.samples["t"],
                            np.linalg.norm(grasp_plan.velocity_ned_m_s, axis=1)))
    assert 0.1 - 0.001 < summary.grip_miss_m < 0.1 + speed * 0.02 + 0.001
    with headless_viewer(rrd) as client:
        _check_poses(client, log, np.array([1.5, BOOT_S + 0.0101, grip_s, grip_s + 1.2345,
                                            BOOT_S + grasp_plan.duration_s]))
        # the arm: rotation about body y by +alpha puts the tip at L (sin a, 0, cos a) (eq. 1)
        arm = log.frame("arm_state")
        client.set_time("time", duration=grip_s - 1.0, play_state="paused")
        alpha = float(hold(arm.index.to_numpy(), arm["alpha_rad"].to_numpy(float),
                           np.array([grip_s - 1.0]))[0])
        assert abs(alpha) > 0.05
        matrix = vehicle_transform(client, "/world/vehicle/arm")
        assert np.allclose(matrix[:3, :3] @ [0, 0, 1], [np.sin(alpha), 0, np.cos(alpha)],
                           atol=1e-5)
        _no_view_errors(client)
        names = {v.name for v in viewer_state(client).views}
        assert any(n.startswith("arm angle") for n in names)
        assert any(n.startswith("x (m, NED)") for n in names)
        client.set_time("time", duration=1.5, play_state="paused")
        vehicle_transform(client)
        launch = _view_pixels(client, "3D scene", tmp_path / "launch.png")
        client.set_time("time", duration=grip_s, play_state="paused")
        vehicle_transform(client)
        grip = _view_pixels(client, "3D scene", tmp_path / "grip.png")
        save_screenshot(client, tmp_path / "window.png")
    assert grip.std() > 10  # not a blank view
    # the vehicle (frame drawn ~1.3 m wide, ~30 px here) left its launch place and is drawn at
    # the grip point: both places change; a view that did not move the vehicle changes nothing
    changed = np.abs(grip - launch).max(axis=2) > 40
    assert changed.sum() > 400, "the 3D view at the grip time looks like the launch frame"
    if os.environ.get("FLATUAV_WRITE_DOC_IMAGES") == "1":
        (REPO / "docs" / "img").mkdir(parents=True, exist_ok=True)
        shutil.copy(tmp_path / "window.png", REPO / "docs" / "img" / "replay_grip.png")


@pytest.mark.parametrize("source", [
    "ulog/px4sih__mission_offboard.ulg", "tlog/px4_sih_mission.tlog", "ros2"])
def test_poses_of_real_logs_in_the_viewer(tmp_path, sample_data, source) -> None:
    path = (Path(__file__).parent / "data" / "px4_ros2_bag" / "px4_ros2_bag_0.mcap"
            if source == "ros2" else sample_data / source)
    log = open_log(path)
    rrd = tmp_path / "real.rrd"
    summary = replay(log, save=rrd)
    pos_t, pos, att_t, att = vehicle_pose(log)
    # the pose starts once both topics have a sample (the ROS 2 bag has attitude only)
    t0 = att_t[0] if pos_t is None else max(pos_t[0], att_t[0])
    t1 = att_t[-1] if pos_t is None else pos_t[-1]
    samples = t0 + (t1 - t0) * np.array([0.02, 0.3, 0.55, 0.8, 0.99]) + 0.0007
    with headless_viewer(rrd) as client:
        _check_poses(client, log, samples)
        _no_view_errors(client)
        names = {v.name for v in viewer_state(client).views}
    assert not any(n.startswith("arm") for n in names)  # no arm in these logs: no arm panels
    assert not summary.has_arm
    if pos is not None:  # the vehicle really moves in the viewer
        assert np.ptp(pos, axis=0).max() > 1.0


def test_screenshot_to_gives_the_opening_view(tmp_path, capsys, sample_data) -> None:
    rrd, png = tmp_path / "out.rrd", tmp_path / "out.png"
    blueprint = tmp_path / "layout.rbl"
    source = sample_data / "ulog" / "px4sih__mission_offboard.ulg"
    assert main(["replay", str(source), "--save", str(rrd), "--blueprint", str(blueprint),
                 "--screenshot-to", str(png)]) == 0
    assert f"wrote {png}" in capsys.readouterr().out
    image = np.asarray(Image.open(png).convert("RGB"), dtype=np.int16)
    assert image.shape[0] >= 600 and image.shape[1] >= 1000
    assert image.std() > 10
    assert blueprint.stat().st_size > 1000


def test_sim_streams_live_to_the_viewer(tmp_path) -> None:
    """``flatuav sim --rerun --connect URL``: while it runs, the viewer gets the same pose as the
    MCAP log the run writes."""
    from flatuav.hil.vehicle.testing import free_udp_port

    out = tmp_path / "live.mcap"
    with headless_viewer(None) as client:
        assert main(["sim", "--duration", "3", "--lockstep", "--api-port", "0", "--no-gcs",
                     "--api-remote", f"127.0.0.1:{free_udp_port()}", "-o", str(out),
                     "--rerun", "--connect", client.url]) == 0
        deadline = time.monotonic() + 60
        while not any(r.timelines for r in viewer_state(client).recordings):
            assert time.monotonic() < deadline, "no live recording arrived"
            time.sleep(0.5)
        log = open_log(out)
        _check_poses(client, log, np.array([0.5, 1.2345, 2.9]))
        _no_view_errors(client)
        names = {v.name for v in viewer_state(client).views}
    assert any(n.startswith("arm angle") for n in names)
    assert any(n.startswith("flight mode") for n in names)


def test_live_options_need_each_other(tmp_path, capsys) -> None:
    assert main(["sim", "--duration", "1", "--lockstep", "--rerun", "-o",
                 str(tmp_path / "x.mcap")]) == 2
    assert "exactly one of --spawn or --connect" in capsys.readouterr().err
    assert main(["sim", "--duration", "1", "--spawn", "-o", str(tmp_path / "y.mcap")]) == 2
    assert "need --rerun" in capsys.readouterr().err
