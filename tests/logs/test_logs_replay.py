"""flatuav replay: the .rrd holds the expected entities, checked with the `rerun rrd print` CLI."""

from __future__ import annotations

import re
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

from flatuav.cli import main
from flatuav.logs.mcap_writer import LogWriter
from flatuav.logs.px4_topics import PX4_FORMATS
from flatuav.planning.plan_io import REQUIRED_COLUMNS, Plan, save_plan

RERUN = str(Path(sys.executable).with_name("rerun"))
N = 120
YAW = np.deg2rad(60.0)


def _rrd_rows(path: Path, verbosity: str = "") -> tuple[dict[str, dict[str, int]], str]:
    args = [RERUN, "rrd", "print", str(path)] + ([verbosity] if verbosity else [])
    text = subprocess.run(args, capture_output=True, text=True, check=True, timeout=120).stdout
    rows: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    pattern = r"with (\d+) rows .* - (/\S+) - data columns: \[([^\]]*)\]"
    for count, entity, columns in re.findall(pattern, text):
        for column in columns.split():
            rows[entity][column] += int(count)
    return rows, text


def _synthetic_flight(path: Path) -> None:
    t = (1_000_000 + np.arange(N) * 20_000).astype(np.uint64)  # 50 Hz from 1 s after boot
    x = np.linspace(0.0, 5.0, N, dtype=np.float32)
    with LogWriter(path) as log:
        att = log.topic("vehicle_attitude", PX4_FORMATS["vehicle_attitude"])
        log.write_batch(att, {"timestamp": t, "q[0]": np.full(N, np.cos(YAW / 2), np.float32),
                              "q[3]": np.full(N, np.sin(YAW / 2), np.float32)})
        lpos = log.topic("vehicle_local_position", PX4_FORMATS["vehicle_local_position"])
        log.write_batch(lpos, {"timestamp": t, "x": x, "z": np.full(N, -2.0, np.float32),
                               "vx": np.full(N, 1.0, np.float32)})
        motors = log.topic("actuator_motors", PX4_FORMATS["actuator_motors"])
        log.write_batch(motors, {"timestamp": t, **{f"control[{i}]": np.full(N, 0.5, np.float32)
                                                    for i in range(4)}})
        arm = log.topic("arm_state", PX4_FORMATS["arm_state"])
        log.write_batch(arm, {"timestamp": t, "alpha_rad": np.linspace(0, 1, N, dtype=np.float32)})
        status = log.topic("vehicle_status", PX4_FORMATS["vehicle_status"])
        log.write_batch(status, {"timestamp": t[::10], "nav_state": np.where(
            np.arange(len(t[::10])) >= 2, 14, 4).astype(np.uint8)})


def _plan(path: Path) -> None:
    t = np.linspace(0.0, 2.0, 101)
    samples = {c: np.zeros_like(t) for c in REQUIRED_COLUMNS}
    samples["t"], samples["x"], samples["z"] = t, 2.5 * t, np.full_like(t, -2.0)
    save_plan(Plan(samples=samples), path)


def test_replay_with_plan_writes_expected_entities(tmp_path, capsys) -> None:
    flight, plan, rrd = tmp_path / "flight.mcap", tmp_path / "plan.json", tmp_path / "out.rrd"
    _synthetic_flight(flight)
    _plan(plan)
    assert main(["replay", str(flight), "--plan", str(plan), "--save", str(rrd)]) == 0
    assert "plan t=0 at 1.400 s" in capsys.readouterr().out  # first OFFBOARD vehicle_status
    rows, _text = _rrd_rows(rrd)
    # translation and rotation in the same rows (one write per time: a Transform3D write
    # replaces the whole transform)
    assert rows["/world/vehicle"]["Transform3D:translation"] == N
    assert rows["/world/vehicle"]["Transform3D:quaternion"] == N
    assert rows["/world/vehicle/arm"]["Transform3D:quaternion"] == N
    assert rows["/world/plan/position"]["Points3D:positions"] == 101
    assert rows["/world/plan/path"]["LineStrips3D:strips"] == 1
    assert rows["/world/trail"]["LineStrips3D:strips"] == 1
    for entity in ("/plots/yaw/yaw", "/plots/position/x/flown", "/plots/position/x/plan",
                   "/plots/velocity/x/flown", "/plots/motors/m4", "/plots/arm/angle/alpha",
                   "/plots/tracking/norm", "/plots/mode/flight_mode"):
        assert sum(rows[entity].values()) > 0, entity
    assert rows["/plots/mode/flight_mode"]["StateChange:state"] == 2  # LOITER, then OFFBOARD
    assert not rows["/plots/motors/m5"]
    assert rows["/world"]["ViewCoordinates:xyz"] == 1
    _rows, data = _rrd_rows(rrd, "-vvv")
    # PX4 (w, x, y, z) = (cos 30°, 0, 0, sin 30°) must arrive as Rerun (x, y, z, w)
    assert "[[0.0, 0.0, 0.5, 0.8660254]]" in data


def test_replay_of_a_real_log_has_px4_messages(sample_data, tmp_path) -> None:
    source = sample_data / "ulog" / "pyulog__sample_px4_events.ulg"
    rrd = tmp_path / "events.rrd"
    assert main(["replay", str(source), "--save", str(rrd)]) == 0
    rows, _text = _rrd_rows(rrd)
    from flatuav import logs

    log = logs.open_log(source)
    assert rows["/log"]["TextLog:text"] == len(log.messages) > 0
    # one transform per time of the union of position and attitude stamps
    times = set(log.frame("vehicle_attitude").index) | set(
        log.frame("vehicle_local_position").index)
    start = max(log.frame("vehicle_attitude").index[0],
                log.frame("vehicle_local_position").index[0])
    assert rows["/world/vehicle"]["Transform3D:quaternion"] == len(
        [t for t in times if t >= start])


@pytest.mark.parametrize("args, message", [
    (["--save", "x.rrd", "--blueprint", "x.json"], "expects a .rbl"),
    (["--spawn", "--screenshot-to", "x.png"], "--screenshot-to expects"),
    (["--spawn", "--save", "x.rrd"], "exactly one"),
    ([], "exactly one"),
    (["--save", "x.txt"], "expects a .rrd"),
])
def test_replay_argument_errors(tmp_path, capsys, args, message) -> None:
    flight = tmp_path / "f.mcap"
    _synthetic_flight(flight)
    args = [a if a != "x.rrd" else str(tmp_path / a) for a in args]
    assert main(["replay", str(flight), *args]) == 2
    assert message in capsys.readouterr().err
