"""One MAVLink 2 link over UDP, the way PX4's ``mavlink`` module runs it in SITL."""

from __future__ import annotations

import errno
import random
import socket
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink2

TrafficCallback = Callable[[str, str, bytes], None]  # (link name, "rx"|"tx", bytes)
#: Largest datagram a batch is sent in (MAVSDK reads datagrams of up to 2048 bytes,
#: src/mavsdk/core/udp_connection.hpp; a MAVLink 2 packet is at most 280).
MAX_DATAGRAM_BYTES = 1400


@dataclass
class LinkStats:
    """Counters of one link."""

    rx_datagrams: int = 0
    rx_messages: int = 0
    rx_bad_frames: int = 0
    rx_dropped: int = 0
    tx_messages: int = 0
    tx_dropped: int = 0
    unknown_messages: dict[int, int] = field(default_factory=dict)
    #: datagrams the loss injection dropped, by direction ("rx" | "tx") and MAVLink message id (of
    #: a received datagram's first frame): which messages of a protocol exchange were lost
    dropped_by_message: dict[tuple[str, int], int] = field(default_factory=dict)


class MavlinkLink:
    """A UDP MAVLink endpoint speaking as system ``system_id`` component ``component_id``.

    Parameters
    ----------
    name:
        ``"api"`` or ``"gcs"`` (used in logs).
    local_port:
        UDP port to bind (0: any free port; read :attr:`local_port` afterwards).
    remote:
        (host, port) to send to until a partner writes to us (None: nothing is sent until then).
    loss_fraction:
        Fraction in [0, 1) of datagrams dropped in each direction (fault injection).
    loss_model:
        ``"random"`` (independent drops) or ``"even"`` (the same fraction, evenly spread).

    Notes
    -----
    PX4 SITL (``ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink``) starts two UDP instances: the API /
    offboard link bound to local port 14580 sending to 14540, and the GCS link bound to 18570 sending
    to 14550. Each sends to its configured remote until a datagram arrives, then answers whoever wrote
    last. Encoding and decoding are pymavlink's (dialect ``common``, MAVLink 2). PX4 sends one message
    per datagram; the vehicle sends the messages of one control step (and the replies to one read)
    together, several whole messages to a datagram, which every MAVLink parser reads (MAVSDK's
    ``UdpConnection`` parses all messages of a datagram): one system call, not five, per step.

    Packet loss can be injected (both directions, seeded) to test the protocols' retries.
    """

    def __init__(
        self,
        name: str,
        local_port: int,
        remote: tuple[str, int] | None,
        *,
        bind_host: str = "127.0.0.1",
        system_id: int = 1,
        component_id: int = 1,
        loss_fraction: float = 0.0,
        loss_model: str = "random",
        seed: int = 0,
        on_traffic: TrafficCallback | None = None,
    ) -> None:
        self.name = name
        self.remote = remote
        self.stats = LinkStats()
        self.loss_fraction = loss_fraction
        self.loss_model = loss_model
        self._seed = seed
        self._streams: dict[tuple[str, int], random.Random] = {}
        self._credit = {"rx": 0.0, "tx": 0.0}
        self._on_traffic = on_traffic
        # No SO_REUSEADDR: on Linux it lets a second UDP socket bind the same port (both then share
        # the datagrams), so a second vehicle on PX4's ports would start. UDP has no TIME_WAIT.
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((bind_host, local_port))
        except OSError as exc:
            self.sock.close()
            if exc.errno == errno.EADDRINUSE:
                raise OSError(f"{name} link: cannot bind UDP port {local_port} on {bind_host}: it is "
                              "already in use") from exc
            raise OSError(f"{name} link: cannot bind UDP {bind_host}:{local_port}: {exc}") from exc
        self.sock.setblocking(False)
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.partner_seen = False
        self.new_partner = False  # a datagram came from an address not heard before (cleared by the reader)
        self._batch: list[bytes] | None = None  # messages for one datagram (begin_batch .. flush)

    @property
    def local_port(self) -> int:
        """The bound UDP port."""
        return int(self.sock.getsockname()[1])

    def fileno(self) -> int:
        return self.sock.fileno()

    def receive(self) -> list[mavlink2.MAVLink_message]:
        """Read every pending datagram; return the decoded messages (bad frames are counted)."""
        out: list[mavlink2.MAVLink_message] = []
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:  # ICMP from an earlier send to a closed port
                continue
            except OSError:
                break
            self.stats.rx_datagrams += 1
            msg_id = _datagram_msgid(data)
            if self._drop("rx", msg_id):
                self.stats.rx_dropped += 1
                self._count_drop("rx", msg_id)
                continue
            if self.remote != (addr[0], addr[1]):
                self.remote = (addr[0], addr[1])
                self.new_partner = True
            self.partner_seen = True
            if self._on_traffic is not None:
                self._on_traffic(self.name, "rx", data)
            out.extend(self._decode(data))
            if self.mav.buf_len() > 0:  # bytes left over: a truncated packet
                self.stats.rx_bad_frames += 1
        return out

    def _reset_parser(self) -> None:
        self.mav.buf = bytearray()
        self.mav.buf_index = 0
        self.mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
        self.mav.have_prefix_error = False

    def _decode(self, data: bytes) -> list[mavlink2.MAVLink_message]:
        # A MAVLink packet never spans UDP datagrams: start each datagram with a clean parser so
        # a truncated packet cannot swallow the next datagram's packets.
        self._reset_parser()
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception:  # pymavlink raises on some corruptions even in robust mode
            self.stats.rx_bad_frames += 1
            self._reset_parser()
            return []
        good = []
        for msg in msgs:
            if isinstance(msg, mavlink2.MAVLink_bad_data):
                self.stats.rx_bad_frames += 1  # bad prefix, CRC, length or flags
                continue
            if isinstance(msg, mavlink2.MAVLink_unknown):  # valid frame, id not in common
                mid = int(msg.get_type().rsplit("_", 1)[1])
                self.stats.unknown_messages[mid] = self.stats.unknown_messages.get(mid, 0) + 1
                continue
            good.append(msg)
        self.stats.rx_messages += len(good)
        return good

    def send(self, msg: mavlink2.MAVLink_message) -> None:
        """Encode with this link's sequence number and send to the current remote (or add it to
        the datagram being put together, :meth:`begin_batch`)."""
        self.send_packed(msg.get_msgId(), msg.pack(self.mav))

    def send_packed(self, msg_id: int, buf: bytes) -> None:
        """Send message ``msg_id`` already packed with this link's current sequence number
        (:func:`flatuav.hil.vehicle.telemetry.encode`), as :meth:`send` does."""
        self.mav.seq = (self.mav.seq + 1) % 256
        self.stats.tx_messages += 1
        if self._on_traffic is not None:
            self._on_traffic(self.name, "tx", bytes(buf))
        if self._drop("tx", msg_id):
            self.stats.tx_dropped += 1
            self._count_drop("tx", msg_id)
            return
        if self._batch is not None:
            self._batch.append(buf)
        else:
            self._sendto(buf)

    def begin_batch(self) -> None:
        """Collect what :meth:`send` sends until :meth:`flush`, to send it in as few datagrams as
        fit (:data:`MAX_DATAGRAM_BYTES` each, whole messages, in order)."""
        if self._batch is None:
            self._batch = []

    @property
    def batched(self) -> int:
        """Messages collected since :meth:`begin_batch`."""
        return len(self._batch) if self._batch is not None else 0

    def flush(self) -> None:
        """Send what was collected since :meth:`begin_batch` and stop collecting."""
        batch, self._batch = self._batch, None
        if not batch:
            return
        datagram = bytearray()
        for buf in batch:
            if datagram and len(datagram) + len(buf) > MAX_DATAGRAM_BYTES:
                self._sendto(datagram)
                datagram = bytearray()
            datagram += buf
        self._sendto(datagram)

    def _sendto(self, data: bytes | bytearray) -> None:
        if self.remote is None:
            return
        try:
            self.sock.sendto(data, self.remote)
        except OSError:  # nobody listening yet (ECONNREFUSED) or buffer full: UDP semantics
            pass

    def _drop(self, direction: str, msg_id: int) -> bool:
        """Loss injection. ``"random"``: each datagram is dropped with probability
        ``loss_fraction``, drawn from a seeded stream per (direction, message id), so the drops a
        protocol exchange sees do not depend on how the unrelated telemetry interleaves with it
        (reproducible under any thread timing). ``"even"``: exactly that fraction of all
        datagrams, evenly spread."""
        if self.loss_fraction <= 0.0:
            return False
        if self.loss_model == "even":
            self._credit[direction] += self.loss_fraction
            if self._credit[direction] >= 1.0:
                self._credit[direction] -= 1.0
                return True
            return False
        key = (direction, msg_id)
        stream = self._streams.get(key)
        if stream is None:
            stream = self._streams[key] = random.Random(
                f"{self._seed}:{self.name}:{direction}:{msg_id}")
        return stream.random() < self.loss_fraction

    def _count_drop(self, direction: str, msg_id: int) -> None:
        key = (direction, msg_id)
        self.stats.dropped_by_message[key] = self.stats.dropped_by_message.get(key, 0) + 1

    def close(self) -> None:
        self.sock.close()


def _datagram_msgid(data: bytes) -> int:
    """Message id of the first MAVLink frame of a datagram (-1 if none)."""
    if len(data) >= 10 and data[0] == 0xFD:
        return data[7] | (data[8] << 8) | (data[9] << 16)
    if len(data) >= 6 and data[0] == 0xFE:
        return data[5]
    return -1
