"""Which MAVLink links real PX4 v1.14 SITL runs when flatuav starts it, asked of PX4 itself: its
console's ``[mavlink] mode: ..., udp port L remote port R`` line per link (mavlink_main.cpp
``task_main``), its ``mavlink_ifN`` threads and the UDP ports its process has bound
(``/proc/<pid>/fd`` against ``/proc/net/udp``); and that a ground station connects to the GCS
link on the port flatuav prints. none_iris through the bridge in lockstep, as a flight runs it;
free instances, loopback only. CI cost: ~10 s per PX4 (three PX4s); the script tests, none
(``sh`` runs the scripts with a stand-in ``mavlink`` command)."""

from __future__ import annotations

import os
import re
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.realtime  # PX4 boots on the wall clock: see tests/conftest.py

_LINK_LINE = re.compile(r"\[mavlink\] mode: (\w+), data rate: \d+ B/s on udp port (\d+) remote port (\d+)")


def _udp_ports_bound(pid: int) -> set[int]:
    """The local ports of the UDP sockets process ``pid`` holds (IPv4)."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[len("socket:["):-1])
    ports = set()
    for line in Path("/proc/net/udp").read_text().splitlines()[1:]:
        fields = line.split()
        if fields[9] in inodes:
            ports.add(int(fields[1].split(":")[1], 16))
    return ports


def _mavlink_threads(pid: int) -> set[str]:
    names = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            names.add((task / "comm").read_text().strip())
        except OSError:
            continue
    return {name for name in names if name.startswith("mavlink_")}


class _LockstepPx4:
    """PX4 none_iris started as a flight starts it (:class:`Px4Process` with ``mavlink_links``
    and a port map of its own), flying the bridge's plant in lockstep until closed."""

    def __init__(self, build: Path, links: tuple[str, ...], workdir: Path) -> None:
        from flatuav.hil.bridge import BridgeConfig, HilBridge
        from flatuav.hil.bridge.px4_process import Px4Process, free_instance, mavlink_port_map

        self.ports = mavlink_port_map(build, links)
        instance = free_instance(10, 250)  # a run with its own ports: from 10 up, as campaigns
        self.bridge = HilBridge(BridgeConfig(instance=instance, speed=0, duration_s=None,
                                             connect_timeout_s=90))
        self.px4 = self.bridge.px4 = Px4Process(build, instance, self.bridge.port, 10016,
                                                workdir=workdir, mavlink_ports=self.ports,
                                                mavlink_links=links)
        self.thread = threading.Thread(target=self.bridge.run, daemon=True)
        self.thread.start()
        self.px4.wait_for_output("Startup script returned successfully", 90.0)

    def close(self) -> None:
        self.bridge.stop()
        self.thread.join(30)
        self.px4.stop()


def test_a_flight_starts_px4s_api_link_alone(px4_build, tmp_path):
    """FLIGHT_LINKS: PX4 reports one link, the API link in onboard mode on the run's own ports, runs
    one MAVLink thread pair, and has bound the API port and none of the GCS, payload or gimbal
    ports PX4 would otherwise use (its own 18570/14280/13030 + N)."""
    from flatuav.hil.bridge.px4_process import FLIGHT_LINKS

    assert FLIGHT_LINKS == ("api",)
    run = _LockstepPx4(px4_build, FLIGHT_LINKS, tmp_path / "px4")
    try:
        links = _LINK_LINE.findall(run.px4.output())
        assert links == [("Onboard", str(run.ports["udp_offboard_port_local"]),
                          str(run.ports["udp_offboard_port_remote"]))]
        assert _mavlink_threads(run.px4.proc.pid) == {"mavlink_if0", "mavlink_rcv_if0"}
        bound = _udp_ports_bound(run.px4.proc.pid)
        n = run.px4.instance
        assert run.ports["udp_offboard_port_local"] in bound
        assert not bound & {18570 + n, 14280 + n, 13030 + n, 14580 + n}
        assert run.px4.gcs_link_ports is None
    finally:
        run.close()


def test_with_the_gcs_link_a_ground_station_connects_where_flatuav_says(px4_build, tmp_path):
    """``mavlink_links=("gcs", "api")``: PX4 reports the GCS link (normal mode) and the API link on
    the ports of ``Px4Process.gcs_link_ports`` / the port map; a ground station listening on the
    GCS link's remote port hears PX4's HEARTBEAT (PX4 autopilot, system id instance + 1), and PX4
    answers its PARAM_REQUEST_READ."""
    from pymavlink import mavutil

    run = _LockstepPx4(px4_build, ("gcs", "api"), tmp_path / "px4")
    try:
        gcs_local, gcs_remote = run.px4.gcs_link_ports
        links = _LINK_LINE.findall(run.px4.output())
        assert sorted(links) == sorted([("Normal", str(gcs_local), str(gcs_remote)),
                                        ("Onboard", str(run.ports["udp_offboard_port_local"]),
                                         str(run.ports["udp_offboard_port_remote"]))])
        assert _mavlink_threads(run.px4.proc.pid) == {"mavlink_if0", "mavlink_rcv_if0",
                                                      "mavlink_if1", "mavlink_rcv_if1"}
        gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_remote}", source_system=255)
        try:
            beat = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=30)
            assert beat is not None and beat.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4
            assert beat.get_srcSystem() == run.px4.instance + 1
            gcs.mav.param_request_read_send(beat.get_srcSystem(), 1, b"MAV_SYS_ID", -1)
            value = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=30)
            assert value is not None and value.param_id == "MAV_SYS_ID"
            # an INT32 parameter's bytes in the float field (PX4: PARAM_ENCODE_BYTEWISE)
            as_int = struct.unpack("<i", struct.pack("<f", value.param_value))[0]
            assert as_int == run.px4.instance + 1
        finally:
            gcs.close()
    finally:
        run.close()


def test_flatuav_hil_by_hand_prints_the_gcs_link_a_ground_station_then_reaches(px4_build, tmp_path):
    """``flatuav hil --px4`` starts PX4's own px4-rc.mavlink (its four links, PX4's ports) and
    prints where the GCS link is; a ground station that adds a UDP link to that port (sends to
    it, as QGroundControl's "comm link" does) hears PX4's HEARTBEAT back on its own socket (PX4
    answers where a GCS link's first datagram came from: mavlink_receiver.cpp)."""
    from pymavlink import mavutil

    from flatuav.hil.bridge.px4_process import free_instance

    instance = free_instance(1, 9)
    proc = subprocess.Popen([sys.executable, "-m", "flatuav", "hil", "--px4", str(px4_build),
                             "--instance", str(instance), "--speed", "0", "--duration", "600",
                             "-o", str(tmp_path / "hil.mcap")],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path,
                            env={**os.environ, "COLUMNS": "300"})
    try:
        printed = ""
        deadline = time.monotonic() + 60
        while "GCS link" not in printed and time.monotonic() < deadline:
            printed += proc.stdout.readline()
        match = re.search(r"PX4's GCS link: UDP (\d+) \(PX4 sends to UDP (\d+)", printed)
        assert match, printed
        gcs_local = int(match.group(1))
        assert (gcs_local, int(match.group(2))) == (18570 + instance, 14550)
        gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{gcs_local}", source_system=255)
        try:
            beat = None
            deadline = time.monotonic() + 60
            while beat is None and time.monotonic() < deadline:
                gcs.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID,
                                       0, 0, 0)
                beat = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
            assert beat is not None and beat.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4
            assert beat.get_srcSystem() == instance + 1
        finally:
            gcs.close()
        # and PX4 runs its own four links (the by-hand start is PX4's, unchanged)
        px4_pids = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True,
                                  text=True).stdout.split()
        assert any(_mavlink_threads(int(pid)) >= {f"mavlink_if{k}" for k in range(4)}
                   for pid in px4_pids if Path(f"/proc/{pid}").exists())
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _mavlink_commands(script: Path, instance: int = 3) -> list[str]:
    """The ``mavlink`` commands ``script`` runs for PX4 instance ``instance`` under SIH (every
    block of the script taken), by ``sh`` with a stand-in ``mavlink`` that prints its arguments."""
    done = subprocess.run(["sh", "-c", 'mavlink() { echo "mavlink $*"; }; px4_instance=$1; '
                           'PX4_SIMULATOR=sihsim; . "$2"', "sh", str(instance), str(script)],
                          capture_output=True, text=True, check=True)
    return done.stdout.splitlines()


def _port_of(command: str) -> int:
    return int(re.search(r" -u\s+(\d+)", command).group(1))


@pytest.mark.parametrize("links", [("api",), ("gcs", "api"), ("payload", "gimbal", "sih"), None])
def test_the_script_starts_the_chosen_links_with_px4s_own_lines(px4_build, tmp_path, links):
    """The run's px4-rc.mavlink, run by sh: with PX4's own ports it runs exactly the build's
    ``mavlink`` commands of the links kept (GCS: its nine 50/20/10 Hz stream lines too), in order;
    with a port map, the links kept start on the map's ports and nothing else starts."""
    from flatuav.hil.bridge.px4_process import (
        MAVLINK_LINKS,
        MAVLINK_SCRIPT,
        mavlink_port_map,
        write_mavlink_script,
    )

    build_script = px4_build / "etc" / "init.d-posix" / MAVLINK_SCRIPT
    px4s = _mavlink_commands(build_script)
    px4s_port = {"gcs": 18573, "api": 14583, "payload": 14283, "gimbal": 13033, "sih": 19453}
    assert {_port_of(c) for c in px4s} == set(px4s_port.values())  # the build is PX4 v1.14's
    kept = set(MAVLINK_LINKS) if links is None else set(links)
    (tmp_path / "own").mkdir()
    (tmp_path / "map").mkdir()
    own = _mavlink_commands(write_mavlink_script(px4_build, tmp_path / "own", None, links))
    assert own == [c for c in px4s if _port_of(c) in {px4s_port[k] for k in kept}]
    ports = mavlink_port_map(px4_build, links)
    mapped = _mavlink_commands(write_mavlink_script(px4_build, tmp_path / "map", ports, links))
    starts = [c for c in mapped if c.startswith("mavlink start")]
    assert sorted(_port_of(c) for c in starts) == sorted(ports[MAVLINK_LINKS[k] + "_local"] for k in kept)
    assert len(mapped) == len(own)  # the same streams, on other ports


def test_a_flight_without_the_api_link_is_refused_before_anything_starts(px4_build, tmp_path):
    from flatuav.campaign.px4_flight import run_px4_flight
    from flatuav.errors import InputError

    with pytest.raises(InputError, match="API link"):
        run_px4_flight(None, px4_build, tmp_path / "out", mavlink_links=("gcs",))
    with pytest.raises(InputError, match="unknown PX4 MAVLink link"):
        run_px4_flight(None, px4_build, tmp_path / "out", mavlink_links=("api", "camera"))
    assert not (tmp_path / "out").exists()
