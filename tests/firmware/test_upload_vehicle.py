"""`flatuav upload` end to end: MAVSDK 4.x against the built-in vehicle (hil.vehicle, in-process,
real UDP on 127.0.0.1) - upload, read back, fly a mission and an offboard stream at speed-up,
a mission beyond the vehicle's capacity, and the link dropping mid-upload (through a UDP relay
that stops forwarding)."""

from __future__ import annotations

import re
import select
import signal
import socket
import sys
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

sys.path.insert(0, str(Path(__file__).parent))
from export_plan_factory import HOME, grasp_plan, wiggle_plan  # noqa: E402

from flatuav.cli import main  # noqa: E402
from flatuav.errors import Interrupted  # noqa: E402
from flatuav.firmware_bridge.mission import MissionOptions, build_mission  # noqa: E402
from flatuav.firmware_bridge.upload import UploadFailed, fly_plan  # noqa: E402
from flatuav.geodesy import Home, geodetic_to_ned  # noqa: E402
from flatuav.hil.vehicle import BuiltinVehicle, VehicleConfig  # noqa: E402
from flatuav.hil.vehicle.px4_modes import FlightMode  # noqa: E402
from flatuav.planning.plan_io import save_plan  # noqa: E402

SPEED = 5.0
pytestmark = [pytest.mark.timeout(120), pytest.mark.realtime]  # realtime: see tests/conftest.py


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _vehicle(client_port: int, **extra) -> BuiltinVehicle:
    extra.setdefault("gcs_local_port", None)
    cfg = VehicleConfig(api_local_port=0, api_remote=("127.0.0.1", client_port),
                        speed=SPEED, home=Home(HOME["lat_deg"], HOME["lon_deg"], HOME["alt_m"]), **extra)  # fmt: skip
    return BuiltinVehicle(cfg).start()


@pytest.fixture
def vehicle_and_url():
    port = _free_udp_port()
    vehicle = _vehicle(port)
    yield vehicle, f"udpin://127.0.0.1:{port}"
    vehicle.stop()
    assert vehicle.error is None


def _stored(vehicle: BuiltinVehicle) -> list:
    return list(vehicle.missions.lists[mavlink2.MAV_MISSION_TYPE_MISSION])


def test_mission_upload_is_read_back_identical_and_stored(vehicle_and_url) -> None:
    vehicle, url = vehicle_and_url
    stages: set[str] = set()
    report = fly_plan(grasp_plan(), url, mode="mission", fly=False, progress=lambda s, a, b: stages.add(s), timeout_s=20)
    build = build_mission(grasp_plan())
    assert report.readback_matches and report.readback_differences == []
    assert report.items == len(build.items) == len(_stored(vehicle))
    assert {"connect", "health", "upload", "verify"} <= stages
    stored = _stored(vehicle)
    assert [(s.command, s.x, s.y) for s in stored] == [(b.command, b.x, b.y) for b in build.items]
    assert not vehicle.status.armed  # not flown without --fly


def test_fly_mission_passes_the_waypoints_closes_the_gripper_and_lands(vehicle_and_url) -> None:
    vehicle, url = vehicle_and_url
    plan = grasp_plan()
    track: list[np.ndarray] = []
    done = threading.Event()

    def sample() -> None:  # the vehicle's position every ~2 ms wall (10 ms simulated at 5x)
        while not done.is_set():
            track.append(np.array(vehicle.state.position_ned_m, dtype=float))
            time.sleep(0.002)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    try:
        report = fly_plan(plan, url, mode="mission", fly=True, timeout_s=20, time_scale=SPEED)
    finally:
        done.set()
        sampler.join(2)
    assert report.flown and report.landed and report.readback_matches
    assert vehicle.status.gripper == 1.0  # DO_GRIPPER grab executed at the grip point
    assert not vehicle.status.armed
    path = np.array(track)
    build = build_mission(plan)
    home = Home(**HOME)
    for it in build.items:
        if it.command == 16:
            # PX4's acceptance (and the built-in vehicle's): within the item's radius horizontally
            # and NAV_MC_ALT_RAD (0.8 m) vertically at the same moment, + 5 cm sampling slack
            wp = geodetic_to_ned(it.lat_deg, it.lon_deg, it.z + home.alt_m, home)
            horizontal = np.linalg.norm(path[:, :2] - wp[:2], axis=1)
            vertical = np.abs(path[:, 2] - wp[2])
            inside = (horizontal < it.param2 + 0.05) & (vertical < 0.8 + 0.05)
            assert inside.any(), f"waypoint {it.seq} never reached"
    assert any("NAV_MC_ALT_RAD" in n for n in report.notes)


def test_fly_offboard_stream_tracks_the_plan_with_measured_jitter(vehicle_and_url) -> None:
    vehicle, url = vehicle_and_url
    plan = grasp_plan()
    seen: list[tuple[int, np.ndarray]] = []

    def progress(stage: str, done: float, total: float) -> None:
        if stage == "offboard":
            seen.append((int(done), np.array(vehicle.state.position_ned_m, dtype=float)))

    report = fly_plan(plan, url, mode="offboard", fly=True, progress=progress, timeout_s=20, time_scale=SPEED)
    assert report.flown and report.landed and report.jitter is not None
    assert report.setpoints == report.jitter.count == len(seen) == int(plan.duration_s * 50) + 1
    # paced on the vehicle's own clock (its ATTITUDE_QUATERNION stamps), which runs SPEED x ours
    assert report.jitter.time_base == "vehicle clock" and report.jitter.period_ms == pytest.approx(20.0)
    rate = float(next(n for n in report.notes if "clock ran at" in n).split("clock ran at ")[1].split("x")[0])
    assert rate == pytest.approx(SPEED, rel=0.15)
    assert report.jitter.max_late_ms >= 0 and np.isfinite(report.jitter.p99_late_ms)
    # the vehicle followed the stream: it reached the plan's last point (held there, then landed)
    assert not any("not within" in n for n in report.notes)
    np.testing.assert_allclose(vehicle.state.position_ned_m[:2], plan.position_ned_m[-1][:2], atol=0.3)
    # and it was on its way while streaming: at the grip time, near the grip point
    grip_k = int(plan.task.grip_time_s * 50)
    assert np.linalg.norm(seen[grip_k][1] - plan.task.grip_point_ned_m) < 1.0
    assert vehicle.status.gripper == 1.0  # the grab command sent at the grip time
    assert any("gripper grab at t = 4.00 s (MAV_CMD_DO_GRIPPER): SUCCESS" in n for n in report.notes)
    assert vehicle.status.mode != FlightMode.OFFBOARD


def test_mission_beyond_capacity_is_refused_and_nothing_starts(vehicle_and_url, tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    vehicle, url = vehicle_and_url
    fly_plan(grasp_plan(), url, mode="mission", timeout_s=20)  # a first, good mission
    before = _stored(vehicle)
    plan = wiggle_plan(periods=220)
    options = MissionOptions(tolerance_m=0.03)
    assert len(build_mission(plan, options).items) > 2000
    with pytest.raises(UploadFailed, match="exceed its mission capacity"):
        fly_plan(plan, url, mode="mission", fly=True, timeout_s=20, options=options)
    assert [it.x for it in _stored(vehicle)] == [it.x for it in before]
    assert not vehicle.status.armed
    plan_path = save_plan(plan, tmp_path / "LONG.json")
    assert main(["upload", str(plan_path), "--connect", url, "--tolerance", "0.03", "--fly"]) == 3
    assert "TOO_MANY_MISSION_ITEMS" in capsys.readouterr().err
    assert not vehicle.status.armed


class _Relay:
    """UDP relay vehicle <-> MAVSDK. It stops forwarding (the link drops) once ``cut_after`` client
    messages of type ``cut_type`` went through, and with ``tamper`` set it shifts the latitude of
    every MISSION_ITEM_INT the vehicle sends (re-packed with a valid CRC). ``item_delay_s`` holds
    each MISSION_ITEM_INT from the client that long, like a slow radio, so a transfer lasts long
    enough to be interrupted halfway on a loaded machine."""

    def __init__(self, client_port: int, cut_type: str = "MISSION_ITEM_INT") -> None:
        self.client = ("127.0.0.1", client_port)
        self.vside = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.vside.bind(("127.0.0.1", 0))
        self.cside = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.cside.bind(("127.0.0.1", 0))
        self.port = self.vside.getsockname()[1]
        self.cut_type = cut_type
        self.cut_after: int | None = None
        self.seen = 0
        self.tamper = False
        self.tampered = 0
        self.item_delay_s = 0.0
        self.cut = threading.Event()
        self.vehicle_addr = None
        self._stop = threading.Event()
        self._from_client = mavlink2.MAVLink(None)
        self._from_client.robust_parsing = True
        self._from_vehicle = mavlink2.MAVLink(None)
        self._from_vehicle.robust_parsing = True
        self._repack = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _vehicle_to_client(self, data: bytes) -> bytes:
        if not self.tamper:
            return data
        out = b""
        for msg in self._from_vehicle.parse_buffer(data) or []:
            if msg.get_type() == "MISSION_ITEM_INT" and msg.command == 16:
                msg.x += 50  # 5e-6 deg: 0.55 m north
                self.tampered += 1
            self._repack.seq = msg.get_seq()
            out += msg.pack(self._repack, force_mavlink1=False)
        return out

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self.vside, self.cside], [], [], 0.05)
            for sock in ready:
                data, addr = sock.recvfrom(65535)
                if sock is self.vside:
                    self.vehicle_addr = addr
                    if not self.cut.is_set():
                        self.cside.sendto(self._vehicle_to_client(data), self.client)
                    continue
                for msg in self._from_client.parse_buffer(data) or []:
                    if msg.get_type() == "MISSION_ITEM_INT" and self.item_delay_s:
                        time.sleep(self.item_delay_s)
                    if msg.get_type() == self.cut_type:
                        self.seen += 1
                        if self.cut_after is not None and self.seen >= self.cut_after:
                            self.cut.set()
                if not self.cut.is_set() and self.vehicle_addr is not None:
                    self.vside.sendto(data, self.vehicle_addr)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.vside.close()
        self.cside.close()


@pytest.fixture
def relayed():
    client_port = _free_udp_port()
    relay = _Relay(client_port)
    vehicle = _vehicle(relay.port, mission_protocol_timeout_s=1.0)
    yield vehicle, relay, f"udpin://127.0.0.1:{client_port}"
    vehicle.stop()
    relay.close()
    assert vehicle.error is None


def test_link_dropping_mid_upload_is_a_clear_error_and_keeps_the_old_mission(relayed) -> None:
    vehicle, relay, url = relayed
    fly_plan(grasp_plan(), url, mode="mission", timeout_s=20)
    before = _stored(vehicle)
    relay.cut_after = relay.seen + 5
    start = time.monotonic()
    with pytest.raises(UploadFailed, match="link to the vehicle lost during the mission upload"):
        fly_plan(grasp_plan(duration_s=12.0, scale=1.3), url, mode="mission", fly=True, timeout_s=20,
                 options=MissionOptions(tolerance_m=0.02))  # fmt: skip
    assert time.monotonic() - start < 20
    assert relay.cut.is_set()
    time.sleep(1.5)  # past the vehicle's protocol timeout: the half transfer is dropped
    key = [(it.command, it.x, it.y, it.z) for it in before]
    assert [(it.command, it.x, it.y, it.z) for it in _stored(vehicle)] == key
    assert vehicle.missions.transfer is None
    assert not vehicle.status.armed


def test_readback_mismatch_clears_the_mission_and_does_not_fly(relayed) -> None:
    vehicle, relay, url = relayed
    relay.tamper = True
    with pytest.raises(UploadFailed, match="differs, cleared and not started: item 2: lat/lon"):
        fly_plan(grasp_plan(), url, mode="mission", fly=True, timeout_s=20)
    assert relay.tampered > 0
    assert _stored(vehicle) == []  # cleared
    assert not vehicle.status.armed


def test_link_dropping_mid_offboard_stream_is_a_clear_error(relayed) -> None:
    vehicle, relay, url = relayed
    relay.cut_type = "SET_POSITION_TARGET_LOCAL_NED"
    relay.cut_after = 150  # 25 priming setpoints, then about 125 of the 401-point stream
    # at 5x the rest of the stream outlasts MAVSDK's 3 s heartbeat timeout, so the loss is seen
    # either during the stream or as the unanswered landing command
    with pytest.raises(UploadFailed, match="link to the vehicle lost"):
        fly_plan(grasp_plan(), url, mode="offboard", fly=True, timeout_s=20, time_scale=SPEED)
    assert relay.cut.is_set()
    time.sleep(1.5 / SPEED + 0.5)  # PX4's COM_OF_LOSS_T = 1 s of simulated time
    assert vehicle.status.mode != FlightMode.OFFBOARD  # the vehicle's failsafe took over


def test_plan_leaving_the_vehicles_own_geofence_is_refused(vehicle_and_url) -> None:
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.mission_raw.mission_raw import MissionRaw

    from flatuav.firmware_bridge.mission_fence import Circle, Fence
    from flatuav.firmware_bridge.qgc import write_qgc_plan
    from flatuav.firmware_bridge.qgc_mavsdk import import_qgc_plan, to_mavsdk_items
    from flatuav.firmware_bridge.upload import PlanRefused

    vehicle, url = vehicle_and_url
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        fence_file = write_qgc_plan(build_mission(grasp_plan()), Path(tmp) / "f.plan",
                                    Fence(circles=[Circle((HOME["lat_deg"], HOME["lon_deg"]), 3.0)]))  # fmt: skip
        _, fence_items = import_qgc_plan(fence_file)
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    sdk.add_any_connection(url)
    system = sdk.first_autopilot(10.0)
    assert system is not None
    MissionRaw(system).upload_geofence(to_mavsdk_items(fence_items))
    sdk.destroy()
    assert len(vehicle.missions.lists[mavlink2.MAV_MISSION_TYPE_FENCE]) == 1
    with pytest.raises(PlanRefused, match="outside every inclusion zone"):
        fly_plan(grasp_plan(), url, mode="mission", fly=True, timeout_s=20)
    assert _stored(vehicle) == [] and not vehicle.status.armed


def test_vehicle_refusing_an_item_gives_a_clear_error_and_nothing_starts(vehicle_and_url) -> None:
    # A command no PX4 (nor the built-in vehicle) knows: MAV_CMD_USER_1 (31000) is answered with
    # MISSION_ACK MAV_MISSION_UNSUPPORTED; the upload API reports it and stores nothing.
    from flatuav.firmware_bridge.upload_link import VehicleLink, upload_mission

    vehicle, url = vehicle_and_url
    items = build_mission(grasp_plan()).items
    items[3].command = 31000
    link = VehicleLink(url, 10.0, None)
    try:
        with pytest.raises(UploadFailed, match=r"vehicle refused the mission upload \(UNSUPPORTED\); nothing started"):
            upload_mission(link, items, None, 20.0)
    finally:
        link.close()
    assert _stored(vehicle) == [] and not vehicle.status.armed


def test_upload_cli_success_prints_the_comparison(vehicle_and_url, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    vehicle, url = vehicle_and_url
    plan_path = save_plan(grasp_plan(), tmp_path / "PLAN.json")
    assert main(["upload", str(plan_path), "--connect", url, "--tolerance", "0.05"]) == 0
    out = capsys.readouterr().out
    assert "read back identical item by item" in out and "cross-track bound" in out
    assert len(_stored(vehicle)) == len(build_mission(grasp_plan(), MissionOptions(tolerance_m=0.05)).items)


def test_plan_for_another_place_is_refused(vehicle_and_url) -> None:
    from flatuav.firmware_bridge.upload import PlanRefused

    vehicle, url = vehicle_and_url
    plan = grasp_plan()
    plan.task = replace(plan.task, home=Home(HOME["lat_deg"] + 0.01, HOME["lon_deg"], HOME["alt_m"]))
    with pytest.raises(PlanRefused, match="reaches 11.. m from the vehicle's home"):
        fly_plan(plan, url, mode="mission", fly=True, timeout_s=20)
    assert _stored(vehicle) == [] and not vehicle.status.armed


@pytest.mark.parametrize(("mode", "stage", "interrupt"), [
    ("mission", "mission", KeyboardInterrupt()),
    ("mission", "mission", Interrupted(signal.SIGTERM)),
    ("offboard", "offboard", Interrupted(signal.SIGINT)),
])  # fmt: skip
def test_interrupt_during_a_flight_holds_the_vehicle(vehicle_and_url, mode: str, stage: str,
                                                     interrupt: BaseException) -> None:  # fmt: skip
    vehicle, url = vehicle_and_url

    def progress(at: str, done: float, total: float) -> None:
        if at == stage and done >= 3:
            raise interrupt  # what Ctrl-C / the flatuav command's SIGINT/SIGTERM handlers raise

    with pytest.raises(type(interrupt)) as err:
        fly_plan(grasp_plan(), url, mode=mode, fly=True, progress=progress, timeout_s=20, time_scale=SPEED)
    assert err.value.action.startswith("vehicle commanded to Hold (PX4 Hold mode) at "), err.value.action
    deadline = time.monotonic() + 3.0
    while vehicle.status.mode != FlightMode.AUTO_LOITER and time.monotonic() < deadline:
        time.sleep(0.02)
    assert vehicle.status.mode == FlightMode.AUTO_LOITER and vehicle.status.armed


def test_sigint_mid_upload_cancels_the_transfer_and_nothing_starts(relayed) -> None:
    import os

    from flatuav.cli import install_signal_handlers

    vehicle, relay, url = relayed
    relay.item_delay_s = 0.1  # 14 items: the transfer lasts about 1.4 s, the Ctrl-C comes at the first
    sent: list[float] = []

    def progress(stage: str, done: float, total: float) -> None:  # runs on MAVSDK's thread
        if stage == "upload" and 0 < done < total and not sent:
            sent.append(done)
            os.kill(os.getpid(), signal.SIGINT)  # a real Ctrl-C, handled by the main thread

    previous = install_signal_handlers()
    try:
        with pytest.raises(Interrupted) as err:
            fly_plan(grasp_plan(), url, mode="mission", fly=True, progress=progress, timeout_s=20,
                     time_scale=SPEED)  # fmt: skip
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)
    assert sent and err.value.exit_code == 130
    assert err.value.action == "mission upload cancelled, nothing started (the vehicle keeps its previous mission)"
    time.sleep(0.3)
    assert _stored(vehicle) == [] and not vehicle.status.armed


@dataclass
class _GcsInterference:
    """A mission flight the uploader lost because a ground station on the GCS link sent one command."""

    error: UploadFailed
    started_s: float  # time.monotonic() when fly_plan was called, when the command went, when it failed
    commanded_s: float
    ended_s: float
    commanded_vehicle_s: float  # the vehicle's clock when the command went and when the upload failed
    ended_vehicle_s: float
    vehicle: BuiltinVehicle


def _mission_with_a_gcs_command(command: int, *params: float, timeout_s: float) -> _GcsInterference:
    """Fly the grasp mission on a fresh built-in vehicle; at mission item 3 a second client (the
    pilot's ground station, on the vehicle's GCS port) sends ``command``; the upload must fail."""
    from flatuav.hil.vehicle.testing import RawClient

    pilot = RawClient(0)
    client_port = _free_udp_port()
    vehicle = _vehicle(client_port, gcs_local_port=0)
    pilot.addr = ("127.0.0.1", vehicle.ports["gcs"])
    acks: list = []
    commanded: list[float] = []

    def progress(stage: str, done: float, total: float) -> None:
        if stage == "mission" and done >= 3 and not acks:
            commanded.extend((time.monotonic(), vehicle.t_s))
            acks.append(pilot.command(command, *params))

    try:
        started = time.monotonic()
        with pytest.raises(UploadFailed) as err:
            fly_plan(grasp_plan(), f"udpin://127.0.0.1:{client_port}", mode="mission", fly=True,
                     progress=progress, timeout_s=timeout_s, time_scale=SPEED)  # fmt: skip
        ended, ended_vehicle_s = time.monotonic(), vehicle.t_s
    finally:
        vehicle.stop()
        pilot.close()
    assert acks and acks[0] is not None and acks[0].result == mavlink2.MAV_RESULT_ACCEPTED
    return _GcsInterference(err.value, started, commanded[0], ended, commanded[1], ended_vehicle_s, vehicle)


def test_a_mission_that_stops_progressing_is_a_clear_error_not_an_endless_wait() -> None:
    """The pilot switches the vehicle to Hold from a ground station on the GCS link mid-mission:
    the item stops advancing and the vehicle stops moving, so the uploader gives up after its
    stall time (30 s + longest hold + --timeout, on the vehicle's clock) and says where it stopped."""
    run = _mission_with_a_gcs_command(mavlink2.MAV_CMD_DO_SET_MODE,  # PX4 AUTO.LOITER: main mode 4, sub mode 3
                                      mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3, timeout_s=2.0)  # fmt: skip
    message = str(run.error)
    assert message.startswith("mission stalled: no new item and under 1 m of movement for 32 s, at item "), message
    assert "flight mode HOLD" in message and "armed" in message and "\n" not in message
    # the stall time after the switch on the vehicle's clock (SPEED x faster than the wall clock),
    # not a deadline on the whole flight
    assert 32.0 <= run.ended_vehicle_s - run.commanded_vehicle_s < 36.0
    assert run.ended_s - run.started_s < 40.0
    assert run.vehicle.error is None


def test_a_failed_flight_ends_with_what_the_vehicle_said() -> None:
    """A kill switch mid-mission (forced disarm from the GCS link): the uploader fails at once (the
    vehicle disarmed for 1 s, not its stall time), and its line ends with what the vehicle said: the
    built-in vehicle, like PX4's commander, sends "Disarmed in air" (CRITICAL STATUSTEXT); its INFO
    texts ("Armed by external command") are left out. The second is the vehicle's."""
    run = _mission_with_a_gcs_command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196, timeout_s=30.0)
    message = str(run.error)
    assert re.match(r"the vehicle was disarmed while flying the mission \(at item [34] of \d+, after \d+ s\): ",
                    message), message  # fmt: skip
    assert "landed state ON_GROUND, disarmed" in message
    assert message.endswith("; the vehicle said: 'Disarmed in air'"), message
    # 1 s disarmed on the vehicle's clock, not the stall time (30 s + --timeout)
    assert 1.0 <= run.ended_vehicle_s - run.commanded_vehicle_s < 1.5
    assert "Armed by external command" not in message and "\n" not in message


def test_autopilot_params_are_set_through_mavsdk_before_the_checks(vehicle_and_url) -> None:
    from flatuav.planning.planner import plan_file

    vehicle, url = vehicle_and_url
    plan = plan_file(Path(__file__).resolve().parents[2] / "examples" / "paper_grasp.toml").plan
    before = fly_plan(plan, url, mode="mission", fly=False, timeout_s=20)
    assert vehicle.params.get("MPC_Z_VEL_MAX_DN") == pytest.approx(1.5)  # PX4's default
    limits = {"MPC_Z_VEL_MAX_DN": 4.0, "MPC_Z_VEL_MAX_UP": 8.0, "MPC_XY_VEL_MAX": 12.0}
    after = fly_plan(plan, url, mode="mission", fly=False, timeout_s=20, autopilot_params=limits)
    for name, value in limits.items():
        assert vehicle.params.get(name) == pytest.approx(value)  # PARAM_SET reached the vehicle
        assert f"set autopilot parameter {name} = {value:g}" in after.notes
    assert [n for n in before.notes if "autopilot will cap" in n]  # descends at 3.2 m/s > 1.5
    assert not [n for n in after.notes if "autopilot will cap" in n]
    assert after.readback_matches


@pytest.mark.parametrize("bad", ["MPC_Z_VEL_MAX_DN", "=4", "MPC_Z_VEL_MAX_DN=fast",
                                 "MPC_Z_VEL_MAX_DN=nan", "A_NAME_LONGER_THAN_16=1"])  # fmt: skip
def test_bad_param_option_is_one_line_exit_2(tmp_path: Path, capsys, bad: str) -> None:
    save_plan(grasp_plan(), tmp_path / "plan.json")
    code = main(["upload", str(tmp_path / "plan.json"), "--connect", "udpin://127.0.0.1:9",
                 "--param", bad])  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "--param" in err


def _plan_made_elsewhere():
    plan = grasp_plan()
    plan.task = replace(plan.task, home=Home(HOME["lat_deg"] + 0.01, HOME["lon_deg"], HOME["alt_m"] + 5.0))
    return plan


def test_anchor_vehicle_flies_a_plan_made_elsewhere_at_the_vehicles_home(vehicle_and_url, tmp_path: Path,
                                                                        capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    vehicle, url = vehicle_and_url
    plan_path = save_plan(_plan_made_elsewhere(), tmp_path / "PLAN.json")
    assert main(["upload", str(plan_path), "--connect", url]) == 2
    err = capsys.readouterr().err
    assert "reaches 11" in err and "--anchor vehicle" in err  # the refusal names the way out
    assert _stored(vehicle) == []
    anchored = tmp_path / "anchored.json"
    assert main(["upload", str(plan_path), "--connect", url, "--anchor", "vehicle", "--anchored-plan", str(anchored)]) == 0
    out = " ".join(capsys.readouterr().out.split())
    # 0.01 deg of latitude south (1111.9 m on PX4's sphere) and 5 m down, named with both homes
    assert "anchor vehicle: plan shifted N -1111.9 m" in out and "E 0.0 m, up -5.0 m" in out
    assert f"from task.home {HOME['lat_deg'] + 0.01:.7f}" in out and f"vehicle's home {HOME['lat_deg']:.7f}" in out
    assert "read back identical item by item" in out
    stored = _stored(vehicle)
    expected = build_mission(grasp_plan()).items  # the same plan about the vehicle's home
    assert [(s.command, s.x, s.y, round(s.z, 3)) for s in stored] == [(e.command, e.x, e.y, round(e.z, 3)) for e in expected]
    import json

    assert json.loads(anchored.read_text())["task"]["home"]["lat_deg"] == pytest.approx(HOME["lat_deg"], abs=1e-7)
    assert not vehicle.status.armed


def test_anchor_vehicle_runs_the_fence_check_on_the_anchored_plan(vehicle_and_url) -> None:
    from flatuav.firmware_bridge.mission_fence import Circle, Fence
    from flatuav.firmware_bridge.upload import PlanRefused

    vehicle, url = vehicle_and_url
    around_vehicle = Fence(circles=[Circle((HOME["lat_deg"], HOME["lon_deg"]), 3.0)])
    said: list[str] = []
    with pytest.raises(PlanRefused, match="outside every inclusion zone"):
        fly_plan(_plan_made_elsewhere(), url, mode="offboard", fly=True, fence=around_vehicle, anchor="vehicle",
                 timeout_s=20, say=said.append)  # fmt: skip
    assert said and said[0].startswith("anchor vehicle: plan shifted")  # said before the checks ran
    assert not vehicle.status.armed


def test_bad_anchor_is_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    plan_path = save_plan(grasp_plan(), tmp_path / "PLAN.json")
    assert main(["upload", str(plan_path), "--anchor", "moon"]) == 2
    assert "--anchor must be plan or vehicle" in capsys.readouterr().err
    assert main(["upload", str(plan_path), "--anchored-plan", str(tmp_path / "a.json")]) == 2
