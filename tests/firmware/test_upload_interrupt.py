"""SIGINT / SIGTERM during `flatuav upload`: at once during the connect wait (no vehicle at all),
and mid-flight against real PX4 v1.14 SITL (SIH 10040), where the vehicle is put in Hold."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pyulog import ULog

from flatuav.hil.bridge.px4_process import Px4Process, free_instance

sys.path.insert(0, str(Path(__file__).parent))
from export_plan_factory import grasp_plan  # noqa: E402

from flatuav.planning.plan_io import save_plan  # noqa: E402

pytestmark = pytest.mark.realtime  # on the wall clock: see tests/conftest.py

SIH = 10040
NAV_STATE_AUTO_MISSION = 3  # vehicle_status.nav_state (msg/VehicleStatus.msg)
NAV_STATE_AUTO_LOITER = 4  # PX4's Hold mode
PLAN_LIMITS = ["--param", "MPC_XY_VEL_MAX=4", "--param", "MPC_Z_VEL_MAX_UP=8", "--param", "MPC_Z_VEL_MAX_DN=4"]


def _udp_bound(port: int) -> bool:
    """True once some process has a UDP socket on ``port`` (``/proc/net/udp``: local port in hex)."""
    needle = f":{port:04X} "
    with open("/proc/net/udp") as table:
        return any(needle in line.split()[1] + " " for line in list(table)[1:])


def _free_udp_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _upload(plan: Path, *args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "flatuav", "upload", str(plan), *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip


def _error_lines(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if line.startswith("error:")]


@pytest.mark.timeout(60)
@pytest.mark.parametrize(("signum", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_during_the_connect_wait_ends_upload_within_a_second(tmp_path: Path, signum: int,
                                                                     code: int) -> None:  # fmt: skip
    plan = save_plan(grasp_plan(), tmp_path / "PLAN.json")
    port = _free_udp_port()
    proc = _upload(plan, "--connect", f"udpin://127.0.0.1:{port}", "--timeout", "60")
    try:
        deadline = time.monotonic() + 30
        while not _udp_bound(port):  # MAVSDK listens: the connect wait has begun
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
            time.sleep(0.02)
        time.sleep(0.3)
        sent = time.monotonic()
        proc.send_signal(signum)
        out, err = proc.communicate(timeout=10)
        took = time.monotonic() - sent
    finally:
        proc.kill()
    assert proc.returncode == code, err
    assert took < 1.0, f"upload took {took:.2f} s to end after {signal.Signals(signum).name}"
    assert _error_lines(err) == [f"error: interrupted by {signal.Signals(signum).name}: nothing was written; "
                                 "no partial output left"], err  # fmt: skip
    assert "Traceback" not in err


@pytest.mark.timeout(240)
def test_sigint_mid_mission_puts_px4_in_hold_and_exits_130(px4_build: Path, tmp_path: Path) -> None:
    from flatuav.cli import main

    plan = tmp_path / "plan.json"
    assert main(["plan", "--example", "paper_grasp", "-o", str(plan)]) == 0
    with Px4Process(px4_build, free_instance(), autostart=SIH, workdir=tmp_path / "px4") as px4:
        px4.wait_ready(90)
        proc = _upload(plan, "--connect", px4.mavsdk_url, "--timeout", "90", "--mode", "mission", "--fly",
                       "--anchor", "vehicle", *PLAN_LIMITS)  # fmt: skip
        try:
            px4.wait_for_output("Armed by external command", 90)
            time.sleep(6.0)  # climbing in the mission's takeoff (SIH: ~3 m/s up)
            assert proc.poll() is None, proc.communicate()
            proc.send_signal(signal.SIGINT)
            out, err = proc.communicate(timeout=15)
        finally:
            proc.kill()
        assert proc.returncode == 130, err + out
        lines = _error_lines(err)
        assert len(lines) == 1 and "Traceback" not in err, err
        assert lines[0].startswith("error: interrupted by SIGINT: vehicle commanded to Hold (PX4 Hold mode) at "), err
        time.sleep(3.0)  # PX4 keeps flying with nobody connected: it must stay in Hold, in the air
        px4.stop()  # the logger closes the ULog
        ulogs = px4.ulogs()
    assert ulogs, "PX4 wrote no ULog"
    log = ULog(str(ulogs[-1]), ["vehicle_status", "vehicle_land_detected"])
    status = log.get_dataset("vehicle_status").data
    nav, t_nav = status["nav_state"], status["timestamp"]
    changes = [(int(t), int(s)) for i, (t, s) in enumerate(zip(t_nav, nav, strict=True)) if i == 0 or s != nav[i - 1]]
    states = [s for _, s in changes]
    assert NAV_STATE_AUTO_MISSION in states, changes
    # the last mode change is mission -> Hold, and PX4 stayed in Hold to the end of the log (it did
    # not fly the mission on unattended, and no failsafe changed it)
    assert states[-1] == NAV_STATE_AUTO_LOITER and states[-2] == NAV_STATE_AUTO_MISSION, changes
    hold_since = changes[-1][0]
    landed = log.get_dataset("vehicle_land_detected").data
    after = landed["timestamp"] >= hold_since
    assert after.any() and not landed["landed"][after].any(), "the vehicle landed after the Hold"
