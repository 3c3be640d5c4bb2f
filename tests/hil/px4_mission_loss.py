"""Measurement, not a test: MAVSDK mission uploads to real PX4 SITL through a lossy UDP relay.

``python tests/hil/px4_mission_loss.py FIRST LAST`` starts PX4 v1.14 SITL (SIH, airframe 10040;
``FLATUAV_PX4_BUILD`` or ``../shared/px4/px4_sitl_default``) on a free instance N, puts a relay on
UDP 14540+N (where PX4's API link sends) and connects MAVSDK to the relay. For each seed it uploads
a 6-item mission with 20 % of the MAVLink messages dropped each way (each message of a datagram on
its own: PX4 packs several into one; seeded streams per direction and message id, like the built-in
vehicle's ``--loss``), then, with the loss off: sends the last item again when MAVSDK gave up (as
QGC does) and downloads the mission. One JSON line per seed: MAVSDK's result, whether PX4's final
MISSION_ACK was among the dropped messages, whether PX4 holds the whole mission, what a repeated
last item got. The figures are in docs/reference/builtin-vehicle.md ("Packet loss and mission
uploads"); tests/hil/test_vehicle_faults.py checks the same on the built-in vehicle.
"""

from __future__ import annotations

import json
import math
import os
import random
import socket
import struct
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.mission_raw.mission_raw import MissionItem, MissionRaw, MissionRawError
from pymavlink.dialects.v20 import common as M

from flatuav.hil.bridge.px4_process import API_PORT, Px4Process, free_instance

LOSS = 0.2
SIH_HOME = (45.467116, -73.757837)  # SIH_LOC_LAT0 / LON0
MAVSDK_GCS_ID = (245, 190)  # Mavsdk::DEFAULT_SYSTEM_ID_GCS, MAV_COMP_ID_MISSIONPLANNER
MISSION_ACK = M.MAVLINK_MSG_ID_MISSION_ACK


def frames(data: bytes) -> Iterator[tuple[int, bytes]]:
    """(message id, frame bytes) of each MAVLink 1/2 frame in a datagram."""
    i = 0
    while i < len(data):
        if data[i] == 0xFD and i + 10 <= len(data):
            end = i + 12 + data[i + 1] + (13 if data[i + 2] & 0x01 else 0)  # + signature
            yield data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16), data[i:end]
        elif data[i] == 0xFE and i + 6 <= len(data):
            end = i + 8 + data[i + 1]
            yield data[i + 5], data[i:end]
        else:
            end = i + 1
        i = end


class LossyRelay:
    """PX4 <-> MAVSDK over UDP, dropping messages at ``loss`` (seeded per direction and message id)."""

    def __init__(self, px4_side_port: int, mavsdk_port: int) -> None:
        self.px4_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.px4_side.bind(("127.0.0.1", px4_side_port))
        self.mavsdk_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.mavsdk_side.bind(("127.0.0.1", 0))
        self.mavsdk = ("127.0.0.1", mavsdk_port)
        self.px4: tuple[str, int] | None = None
        self.lock = threading.Lock()
        self.reset(0, 0.0)
        for target in (self._from_px4, self._to_px4):
            threading.Thread(target=target, daemon=True).start()

    def reset(self, seed: int, loss: float) -> None:
        with self.lock:
            self.seed, self.loss = seed, loss
            self.streams: dict[tuple[str, int], random.Random] = {}
            self.dropped: dict[tuple[str, int], int] = {}
            self.acks_from_px4: list[bytes] = []

    def _drop(self, direction: str, msg_id: int) -> bool:
        with self.lock:
            if self.loss <= 0.0:
                return False
            key = (direction, msg_id)
            stream = self.streams.setdefault(key, random.Random(f"{self.seed}:relay:{direction}:{msg_id}"))
            lost = stream.random() < self.loss
            if lost:
                self.dropped[key] = self.dropped.get(key, 0) + 1
            return lost

    def _from_px4(self) -> None:  # "tx": what PX4 sends
        while True:
            data, self.px4 = self.px4_side.recvfrom(65535)
            for msg_id, frame in frames(data):
                if msg_id == MISSION_ACK:
                    self.acks_from_px4.append(frame)
                if not self._drop("tx", msg_id):
                    self.mavsdk_side.sendto(frame, self.mavsdk)

    def _to_px4(self) -> None:  # "rx": what PX4 receives
        while True:
            data, _ = self.mavsdk_side.recvfrom(65535)
            for msg_id, frame in frames(data):
                if self.px4 is not None and not self._drop("rx", msg_id):
                    self.px4_side.sendto(frame, self.px4)

    def send_to_px4(self, frame: bytes) -> None:
        """Send a frame to PX4 from the relay's side (PX4 sees its usual partner)."""
        self.px4_side.sendto(frame, self.px4)


def mission(seed: int) -> list[MissionItem]:
    """6 waypoints near SIH's home; the altitudes say which seed uploaded them."""
    return [MissionItem(i, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT, int(i == 0), 1, 0.0, 1.0, 0.0,
                        math.nan, round((SIH_HOME[0] + 1e-4 * i) * 1e7), round(SIH_HOME[1] * 1e7), 5.0 + i + 0.01 * seed, 0)
            for i in range(6)]  # fmt: skip


def _float32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def measure(seeds: range) -> None:
    build = Path(os.environ.get("FLATUAV_PX4_BUILD", "../shared/px4/px4_sitl_default"))
    instance = free_instance()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        mavsdk_port = s.getsockname()[1]
    relay = LossyRelay(API_PORT + instance, mavsdk_port)
    with Px4Process(build, instance, autostart=10040) as px4:
        px4.wait_ready(120)
        mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        mavsdk.add_any_connection(f"udpin://127.0.0.1:{mavsdk_port}")
        raw = MissionRaw(mavsdk.first_autopilot(30.0))
        gcs = M.MAVLink(None, srcSystem=MAVSDK_GCS_ID[0], srcComponent=MAVSDK_GCS_ID[1])
        for seed in seeds:
            items = mission(seed)
            relay.reset(seed, LOSS)
            t0 = time.monotonic()
            try:
                raw.upload_mission(items)
                result = "SUCCESS"
            except MissionRawError as exc:
                result = str(exc).split(";")[0]
            upload_s = time.monotonic() - t0
            lost = {f"{d}:{m}": n for (d, m), n in relay.dropped.items()}
            ack_lost = relay.dropped.get(("tx", MISSION_ACK), 0)
            relay.reset(seed, 0.0)
            reack = None
            if result != "SUCCESS":  # as QGC: the last item again (PX4's "the GCS did not receive the last ack")
                last = items[-1]
                again = M.MAVLink_mission_item_int_message(
                    instance + 1, 1, last.seq, last.frame, last.command, last.current, last.autocontinue, last.param1,
                    last.param2, last.param3, last.param4, last.x, last.y, last.z, 0)  # fmt: skip  (MAV_SYS_ID 1 + N)
                relay.send_to_px4(bytes(again.pack(gcs)))
                time.sleep(1.0)
                parser = M.MAVLink(None)
                parser.robust_parsing = True
                reack = [m.type for f in list(relay.acks_from_px4) for m in (parser.parse_buffer(f) or [])
                         if m.get_type() == "MISSION_ACK"]  # fmt: skip
            time.sleep(0.3)
            try:
                down = raw.download_mission()
                holds = [(d.x, d.y, _float32(d.z)) for d in down] == [(i.x, i.y, _float32(i.z)) for i in items]
            except MissionRawError as exc:
                holds = f"download failed: {exc}"
            time.sleep(0.5)  # MAVSDK sends the download's final ACK after download_mission returns
            print(json.dumps({"seed": seed, "upload": result, "upload_s": round(upload_s, 2), "final_ack_lost": ack_lost,
                              "px4_holds_mission": holds, "repeated_last_item_got": reack, "lost": lost}), flush=True)  # fmt: skip
        mavsdk.destroy()


if __name__ == "__main__":
    measure(range(int(sys.argv[1]), int(sys.argv[2]) + 1))
