"""Helpers to talk to a :class:`~flatuav.hil.vehicle.BuiltinVehicle` from tests and scripts."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from pymavlink.dialects.v20 import common as mavlink2

from .config import VehicleConfig
from .core import BuiltinVehicle


def free_udp_port() -> int:
    """A UDP port that was free a moment ago on 127.0.0.1."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _poll(pred: Callable[[], bool], going: Callable[[], bool], period_s: float) -> bool:
    """Look at ``pred`` every ``period_s`` (wall clock) while ``going()``; once more at the end."""
    while going():
        if pred():
            return True
        time.sleep(period_s)
    return bool(pred())


def wait_until(pred: Callable[[], bool], timeout_s: float, period_s: float = 0.02) -> bool:
    """Poll ``pred`` every ``period_s`` (wall clock) until it is true or ``timeout_s`` passes."""
    deadline = time.monotonic() + timeout_s
    return _poll(pred, lambda: time.monotonic() < deadline, period_s)


def wait_simulated(vehicle: BuiltinVehicle, pred: Callable[[], bool], simulated_s: float,
                   period_s: float = 0.02) -> bool:
    """Poll ``pred`` every ``period_s`` until it is true or the vehicle's own clock has run
    ``simulated_s`` more seconds: the wait follows the flight, however busy the machine is (a
    vehicle at ``speed=10`` that a loaded machine slows to 2x still gets its simulated time).

    A vehicle whose clock stops (stopped, or its thread died) ends the wait once the wall clock
    has passed what ``simulated_s`` takes at half real time, plus 30 s.
    """
    until_s = vehicle.t_s + simulated_s
    wall_deadline = time.monotonic() + simulated_s * 2.0 + 30.0
    return _poll(pred, lambda: vehicle.t_s < until_s and time.monotonic() < wall_deadline, period_s)


def start_vehicle(client_port: int | None = None, **overrides) -> BuiltinVehicle:
    """Start a vehicle (API link on a free port, no GCS link) sending to ``client_port``."""
    cfg = VehicleConfig(api_local_port=0, gcs_local_port=None,
                        api_remote=("127.0.0.1", client_port or free_udp_port()), **overrides)
    return BuiltinVehicle(cfg).start()


@contextmanager
def connected_vehicle(**overrides) -> Iterator[tuple[BuiltinVehicle, RawClient]]:
    """A started vehicle (``start_vehicle(**overrides)``) and a :class:`RawClient` linked to its
    API port; both are stopped and closed on exit."""
    client = RawClient(0)
    vehicle = start_vehicle(client.port, **overrides)
    client.addr = ("127.0.0.1", vehicle.ports["api"])
    try:
        yield vehicle, client
    finally:
        vehicle.stop()
        client.close()


class RawClient:
    """A pymavlink UDP endpoint talking to ``127.0.0.1:vehicle_port``.

    Notes
    -----
    :class:`RawClient` is a bare pymavlink endpoint (system 255, component 190, like a GCS) on its own
    UDP port: it writes to the vehicle's local port, so the vehicle answers it, and reads with
    timeouts. :func:`start_vehicle` starts a vehicle on free ports in a background thread.
    """

    def __init__(self, vehicle_port: int, system_id: int = 255, component_id: int = 190) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.addr = ("127.0.0.1", vehicle_port)
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.backlog: list = []  # received but not yet matched (newest last, bounded)

    @property
    def port(self) -> int:
        return int(self.sock.getsockname()[1])

    def send(self, msg) -> None:
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.sock.sendto(buf, self.addr)

    def send_raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.addr)

    def _read(self) -> list:
        try:
            data, _ = self.sock.recvfrom(65535)
        except TimeoutError:
            return []
        return [m for m in (self.mav.parse_buffer(data) or [])
                if not isinstance(m, mavlink2.MAVLink_bad_data)]

    def recv_match(self, kind: str | tuple[str, ...], timeout_s: float = 3.0,
                   cond: Callable | None = None):
        """The next message of type ``kind`` (satisfying ``cond``) within the timeout, or None."""
        kinds = (kind,) if isinstance(kind, str) else kind

        def match(msg) -> bool:
            return msg.get_type() in kinds and (cond is None or cond(msg))

        for i, msg in enumerate(self.backlog):
            if match(msg):
                del self.backlog[i]
                return msg
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            msgs = self._read()
            for i, msg in enumerate(msgs):
                if match(msg):  # a datagram may carry several messages: keep the others
                    self.backlog.extend(msgs[:i] + msgs[i + 1:])
                    return msg
            self.backlog.extend(msgs)
            if len(self.backlog) > 5000:
                del self.backlog[:-2000]
        return None

    def drain(self) -> None:
        """Drop everything received so far (telemetry piles up while a test is not reading)."""
        self.backlog.clear()
        self.sock.setblocking(False)
        try:
            while True:
                self.sock.recvfrom(65535)
        except (BlockingIOError, InterruptedError):
            pass
        finally:
            self.sock.settimeout(0.05)
        self.mav.buf = bytearray()
        self.mav.buf_index = 0

    def collect(self, duration_s: float) -> list:
        """Every message received during ``duration_s`` (the backlog is dropped)."""
        self.backlog.clear()
        out = []
        deadline = time.monotonic() + duration_s
        while time.monotonic() < deadline:
            out.extend(self._read())
        return out

    def command(self, command: int, *params: float, timeout_s: float = 2.0):
        """Send COMMAND_LONG (7 params, missing = 0) and return its COMMAND_ACK (or None)."""
        p = list(params) + [0.0] * (7 - len(params))
        self.drain()
        self.send(self.mav.command_long_encode(1, 1, command, 0, *p))
        return self.recv_match("COMMAND_ACK", timeout_s, lambda m: m.command == command)

    def close(self) -> None:
        self.sock.close()


def upload_items(client: RawClient, items: list, mission_type: int = 0,
                 timeout_s: float = 3.0) -> int | None:
    """Client side of a mission upload: MISSION_COUNT, answer each MISSION_REQUEST_INT with
    ``items[seq]`` (MISSION_ITEM_INT messages), return the MISSION_ACK type (None: no ACK)."""
    client.drain()
    client.send(client.mav.mission_count_encode(1, 1, len(items), mission_type))
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = client.recv_match(("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), 0.5)
        if msg is None:
            continue
        if msg.get_type() == "MISSION_ACK":
            return int(msg.type)
        if msg.mission_type == mission_type and msg.seq < len(items):
            client.send(items[msg.seq])
    return None


def download_items(client: RawClient, mission_type: int = 0, use_int: bool = True,
                   timeout_s: float = 3.0) -> list:
    """Client side of a download; returns the received item messages in seq order."""
    client.drain()
    client.send(client.mav.mission_request_list_encode(1, 1, mission_type))
    count = client.recv_match("MISSION_COUNT", timeout_s,
                              lambda m: m.mission_type == mission_type)
    if count is None:
        raise TimeoutError("no MISSION_COUNT")
    items = []
    kind = "MISSION_ITEM_INT" if use_int else "MISSION_ITEM"
    for seq in range(count.count):
        encode = client.mav.mission_request_int_encode if use_int else \
            client.mav.mission_request_encode
        client.send(encode(1, 1, seq, mission_type))
        item = client.recv_match(kind, timeout_s, lambda m, s=seq: m.seq == s)
        if item is None:
            raise TimeoutError(f"no {kind} {seq}")
        items.append(item)
    client.send(client.mav.mission_ack_encode(1, 1, mavlink2.MAV_MISSION_ACCEPTED, mission_type))
    return items
