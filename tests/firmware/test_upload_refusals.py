"""`flatuav upload` refusals that need no vehicle: limits and geofence before anything is sent,
no autopilot on the link."""

from __future__ import annotations

import socket
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from export_plan_factory import HOME, grasp_plan  # noqa: E402

from flatuav.cli import main  # noqa: E402
from flatuav.firmware_bridge.mission import build_mission  # noqa: E402
from flatuav.firmware_bridge.mission_fence import Circle, Fence  # noqa: E402
from flatuav.firmware_bridge.qgc import write_qgc_plan  # noqa: E402
from flatuav.firmware_bridge.upload import PlanRefused, UploadFailed, fly_plan  # noqa: E402
from flatuav.planning.plan_io import save_plan  # noqa: E402
from flatuav.planning.spec import Obstacle  # noqa: E402


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Listener:
    """A UDP socket on the port the URL would send to: proves nothing was sent there."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]

    def received(self) -> int:
        count = 0
        while True:
            try:
                self.sock.recv(4096)
                count += 1
            except BlockingIOError:
                return count


def test_plan_over_the_limits_is_refused_before_connecting() -> None:
    listener = _Listener()
    with pytest.raises(PlanRefused, match="nothing sent.*plan speed"):
        fly_plan(grasp_plan(duration_s=3.0), f"udpout://127.0.0.1:{listener.port}", fly=True)
    time.sleep(0.2)
    assert listener.received() == 0
    listener.sock.close()


def test_plan_leaving_a_geofence_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    fence = Fence(circles=[Circle((HOME["lat_deg"], HOME["lon_deg"]), 3.0)])
    with pytest.raises(PlanRefused, match="outside every inclusion zone"):
        fly_plan(grasp_plan(), "udpin://127.0.0.1:1", fence=fence)
    plan_path = save_plan(grasp_plan(), tmp_path / "PLAN.json")
    fence_file = write_qgc_plan(build_mission(grasp_plan()), tmp_path / "fence.plan", fence)
    code = main(["upload", str(plan_path), "--connect", "udpin://127.0.0.1:1", "--fence", str(fence_file)])
    assert code == 2
    assert "leaves the geofence" in capsys.readouterr().err


def test_no_autopilot_on_the_link_is_a_clear_error(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    port = _free_udp_port()
    with pytest.raises(UploadFailed, match="no autopilot heard"):
        fly_plan(grasp_plan(), f"udpin://127.0.0.1:{port}", connect_timeout_s=0.5)
    plan_path = save_plan(grasp_plan(), tmp_path / "PLAN.json")
    assert main(["upload", str(plan_path), "--connect", "bogus://x"]) == 2
    assert "--connect: unknown connection scheme 'bogus'" in capsys.readouterr().err
    assert main(["upload", str(plan_path), "--mode", "teleport"]) == 2


def test_mission_legs_cutting_past_an_obstacle_are_refused() -> None:
    from flatuav.firmware_bridge.mission import MissionOptions

    plan = grasp_plan()
    # just outside the arm length (0.30 m) from the plan inside its bend; loose legs cut closer
    plan.task = replace(plan.task, obstacles=(Obstacle("sphere", (1.5, 1.0, -2.05), 0.0),))  # a point obstacle: plan 0.33 m, legs 0.28 m
    with pytest.raises(PlanRefused, match="mission legs pass .* less than the arm length"):
        fly_plan(plan, "udpin://127.0.0.1:1", options=MissionOptions(tolerance_m=0.5))


@pytest.mark.parametrize(("args", "named"), [
    (["--timeout", "0"], "--timeout must be > 0"),
    (["--timeout", "-1"], "--timeout must be > 0"),
    (["--timeout", "nan"], "--timeout must be a finite number (s)"),
    (["--timeout", "inf"], "--timeout must be a finite number (s)"),
    (["--timeout", "1e9"], "--timeout must be > 0 and <= 86400 (s)"),
    (["--speed", "nan"], "--speed must be a finite number"),
    (["--speed", "0"], "--speed must be > 0"),
    (["--tolerance", "nan"], "tolerance_m must be a finite number (m)"),
    (["--acceptance-radius", "-1"], "acceptance_radius_m must be > 0"),
    (["--connect", "udpout://localhsot:14540"], "--connect: host 'localhsot' not found"),
    (["--connect", "udpin://0.0.0.0:70000"], "--connect must be a port number 1..65535"),
])  # fmt: skip
def test_bad_upload_options_are_one_line_exit_2_and_nothing_is_sent(
        args: list[str], named: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    listener = _Listener()
    plan_path = save_plan(grasp_plan(), tmp_path / "PLAN.json")
    argv = ["upload", str(plan_path), "--connect", f"udpout://127.0.0.1:{listener.port}", "--fly", *args]
    started = time.monotonic()
    assert main(argv) == 2
    took = time.monotonic() - started
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and named in err, err
    assert took < 2.0  # refused up front, not after a connect wait
    time.sleep(0.1)
    assert listener.received() == 0
    listener.sock.close()


def test_the_connect_wait_honours_timeout(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    plan_path = save_plan(grasp_plan(), tmp_path / "PLAN.json")
    started = time.monotonic()
    code = main(["upload", str(plan_path), "--connect", f"udpin://127.0.0.1:{_free_udp_port()}", "--timeout", "0.5"])
    took = time.monotonic() - started
    assert code == 3
    assert "no autopilot heard on udpin://127.0.0.1:" in capsys.readouterr().err
    assert 0.4 < took < 3.0, took  # the old fixed 10 s wait is gone
