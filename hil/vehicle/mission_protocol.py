"""The MAVLink mission protocol, vehicle side (upload, download, clear, set current)."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink2

from . import mission_items as mi

M = mavlink2
SendFn = Callable[[object, mavlink2.MAVLink_message], None]  # (link, message)

PROTOCOL_TIMEOUT_S = 5.0  # MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT
RETRY_TIMEOUT_S = 0.25  # MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT (v1.14; 0.5 s before)


@dataclass
class _Transfer:
    kind: str  # "upload" | "download"
    link: object
    partner: tuple[int, int]
    mission_type: int
    count: int
    next_seq: int = 0
    items: list[mi.StoredItem] = field(default_factory=list)
    last_recv: float = 0.0
    last_sent: float = 0.0
    retries: int = 0


@dataclass
class MissionStats:
    uploads_completed: int = 0
    uploads_failed: int = 0
    uploads_timed_out: int = 0
    request_retries: int = 0
    downloads_completed: int = 0


class MissionServer:
    """Holds the mission, fence and rally lists and runs the protocol on any link.

    Parameters
    ----------
    send:
        ``send(link, message)`` puts a reply on a link (encoded with its sequence numbers).
    on_mission_changed:
        Called with the new mission list after an upload or clear of the MISSION type.

    Notes
    -----
    Behaviour follows PX4's ``MavlinkMissionManager`` (``src/modules/mavlink/mavlink_mission.cpp`` and
    ``mavlink_mission.h``): one transfer at a time; an upload is driven by the vehicle sending
    MISSION_REQUEST_INT for each seq (re-sent after the retry timeout, 250 ms in v1.14) and is dropped after the
    protocol timeout (5 s) without traffic from the partner; a bad item ends the transfer with a
    MISSION_ACK carrying the MAV_MISSION_* error and keeps the old mission; a repeated last item after
    the final ACK (the ACK was lost) is answered with the ACK again. Protocol timing is in wall-clock
    seconds (it paces a conversation with a client, not the simulated flight).
    """

    def __init__(
        self,
        send: SendFn,
        mav_for: Callable[[object], mavlink2.MAVLink],
        on_mission_changed: Callable[[list[mi.StoredItem]], None] | None = None,
        *,
        protocol_timeout_s: float = PROTOCOL_TIMEOUT_S,
        retry_timeout_s: float = RETRY_TIMEOUT_S,
        clock: Callable[[], float] = time.monotonic,
        statustext: Callable[[str, int], None] | None = None,
    ) -> None:
        self._send = send
        self._mav_for = mav_for
        self._on_changed = on_mission_changed
        self._statustext = statustext
        self.protocol_timeout_s = protocol_timeout_s
        self.retry_timeout_s = retry_timeout_s
        self._clock = clock
        self.lists: dict[int, list[mi.StoredItem]] = {t: [] for t in mi.MISSION_TYPES}
        self.current_seq = 0
        self.transfer: _Transfer | None = None
        self._last_done: tuple[int, int, tuple[int, int]] | None = None  # (type, count, partner)
        self.stats = MissionStats()
        self.on_current_set: Callable[[int], None] | None = None

    # -- helpers -----------------------------------------------------------------------------
    def _ack(self, link, partner, result: int, mission_type: int) -> None:
        mav = self._mav_for(link)
        self._send(link, mav.mission_ack_encode(partner[0], partner[1], result, mission_type))

    def _request(self, tr: _Transfer) -> None:
        mav = self._mav_for(tr.link)
        self._send(
            tr.link,
            mav.mission_request_int_encode(tr.partner[0], tr.partner[1], tr.next_seq,
                                           tr.mission_type),
        )
        tr.last_sent = self._clock()

    def send_current(self, link) -> None:
        mav = self._mav_for(link)
        total = len(self.lists[M.MAV_MISSION_TYPE_MISSION])
        self._send(link, mav.mission_current_encode(self.current_seq, total, 0, 0))

    # -- protocol ----------------------------------------------------------------------------
    def handle(self, msg: mavlink2.MAVLink_message, link) -> bool:
        """Handle a mission-protocol message; return False if it is not one."""
        kind = msg.get_type()
        handler = {
            "MISSION_COUNT": self._on_count,
            "MISSION_ITEM_INT": self._on_item,
            "MISSION_ITEM": self._on_item,
            "MISSION_REQUEST_LIST": self._on_request_list,
            "MISSION_REQUEST_INT": self._on_request,
            "MISSION_REQUEST": self._on_request,
            "MISSION_ACK": self._on_ack,
            "MISSION_CLEAR_ALL": self._on_clear,
            "MISSION_SET_CURRENT": self._on_set_current,
        }.get(kind)
        if handler is None:
            return False
        if getattr(msg, "target_system", 1) not in (0, 1):
            return True  # addressed to another system
        handler(msg, link, (msg.get_srcSystem(), msg.get_srcComponent()))
        return True

    def _on_count(self, msg, link, partner) -> None:
        mtype = int(getattr(msg, "mission_type", 0))
        if mtype not in mi.MISSION_TYPES:
            self._ack(link, partner, M.MAV_MISSION_INVALID, mtype)
            return
        tr = self.transfer
        now = self._clock()
        if (tr is not None and tr.kind == "upload" and tr.partner == partner
                and tr.mission_type == mtype and tr.count == msg.count):
            tr.last_recv = now  # a repeated MISSION_COUNT: ask again for what we need
            self._request(tr)
            return
        if msg.count == 0:
            self.transfer = None
            self._replace(mtype, [])
            self._ack(link, partner, M.MAV_MISSION_ACCEPTED, mtype)
            return
        if msg.count > mi.MAX_ITEMS[mtype]:
            self.transfer = None
            self._ack(link, partner, M.MAV_MISSION_NO_SPACE, mtype)
            return
        self.transfer = _Transfer("upload", link, partner, mtype, int(msg.count), last_recv=now)
        self._request(self.transfer)

    def _on_item(self, msg, link, partner) -> None:
        mtype = int(getattr(msg, "mission_type", 0))
        tr = self.transfer
        if tr is None or tr.kind != "upload" or tr.partner != partner:
            done = self._last_done
            if done is not None and done[0] == mtype and done[2] == partner and (
                msg.seq == done[1] - 1
            ):
                self._ack(link, partner, M.MAV_MISSION_ACCEPTED, mtype)  # our ACK was lost
            return
        tr.last_recv = self._clock()
        if mtype != tr.mission_type:
            self._fail(tr, M.MAV_MISSION_INVALID)
            return
        if msg.seq != tr.next_seq:
            if msg.seq >= tr.count:
                self._fail(tr, M.MAV_MISSION_INVALID_SEQUENCE)
            elif msg.seq > tr.next_seq:
                self._request(tr)  # out of order: ask again for the one we need
            return  # older duplicates are ignored
        item, err = mi.from_message(msg)
        if item is None:
            self._fail(tr, err)
            return
        err = mi.validate(item, tr.mission_type)
        if err != M.MAV_MISSION_ACCEPTED:
            self._fail(tr, err)
            return
        tr.items.append(item)
        tr.next_seq += 1
        tr.retries = 0
        if tr.next_seq < tr.count:
            self._request(tr)
            return
        self.transfer = None
        self._replace(tr.mission_type, tr.items)
        self._last_done = (tr.mission_type, tr.count, partner)
        self.stats.uploads_completed += 1
        self._ack(link, partner, M.MAV_MISSION_ACCEPTED, tr.mission_type)

    def _fail(self, tr: _Transfer, error: int) -> None:
        self.transfer = None
        self.stats.uploads_failed += 1
        self._ack(tr.link, tr.partner, error, tr.mission_type)

    def _replace(self, mtype: int, items: list[mi.StoredItem]) -> None:
        if mtype == M.MAV_MISSION_TYPE_MISSION:
            flagged = [i for i, it in enumerate(items) if it.current]
            self.current_seq = flagged[0] if flagged else 0
        self.lists[mtype] = [it.with_seq(i, 0) for i, it in enumerate(items)]
        if mtype == M.MAV_MISSION_TYPE_MISSION and self._on_changed is not None:
            self._on_changed(self.lists[mtype])

    def _on_request_list(self, msg, link, partner) -> None:
        mtype = int(getattr(msg, "mission_type", 0))
        if mtype not in mi.MISSION_TYPES:
            self._ack(link, partner, M.MAV_MISSION_INVALID, mtype)
            return
        count = len(self.lists[mtype])
        now = self._clock()
        self.transfer = (
            _Transfer("download", link, partner, mtype, count, last_recv=now) if count else None
        )
        mav = self._mav_for(link)
        self._send(link, mav.mission_count_encode(partner[0], partner[1], count, mtype))

    def _on_request(self, msg, link, partner) -> None:
        mtype = int(getattr(msg, "mission_type", 0))
        if mtype not in mi.MISSION_TYPES:
            self._ack(link, partner, M.MAV_MISSION_INVALID, mtype)
            return
        items = self.lists[mtype]
        if not 0 <= msg.seq < len(items):
            self._ack(link, partner, M.MAV_MISSION_INVALID_SEQUENCE, mtype)
            return
        if self.transfer is not None and self.transfer.kind == "download":
            self.transfer.last_recv = self._clock()
        item = items[msg.seq]
        current = int(mtype == M.MAV_MISSION_TYPE_MISSION and msg.seq == self.current_seq)
        item = item.with_seq(item.seq, current)
        mav = self._mav_for(link)
        if msg.get_type() == "MISSION_REQUEST_INT":
            self._send(link, mi.to_int_message(mav, item, partner))
        else:
            self._send(link, mi.to_float_message(mav, item, partner))

    def _on_ack(self, msg, link, partner) -> None:
        tr = self.transfer
        if tr is not None and tr.kind == "download" and tr.partner == partner:
            self.transfer = None
            self.stats.downloads_completed += 1

    def _on_clear(self, msg, link, partner) -> None:
        mtype = int(getattr(msg, "mission_type", 0))
        if mtype == M.MAV_MISSION_TYPE_ALL:
            for t in mi.MISSION_TYPES:
                self._replace(t, [])
        elif mtype in mi.MISSION_TYPES:
            self._replace(mtype, [])
        else:
            self._ack(link, partner, M.MAV_MISSION_INVALID, mtype)
            return
        self.transfer = None
        self._ack(link, partner, M.MAV_MISSION_ACCEPTED, mtype)
        self.send_current(link)

    def _on_set_current(self, msg, link, partner) -> None:
        if self.set_current(int(msg.seq)) and self.on_current_set is not None:
            self.on_current_set(int(msg.seq))
        self.send_current(link)

    def set_current(self, seq: int) -> bool:
        """Make ``seq`` the current mission item; False (unchanged) if out of range."""
        if 0 <= seq < len(self.lists[M.MAV_MISSION_TYPE_MISSION]):
            self.current_seq = seq
            return True
        if self._statustext is not None:
            self._statustext(f"Mission: item {seq} out of range", M.MAV_SEVERITY_WARNING)
        return False

    def poll(self) -> None:
        """Retries and timeouts; call often (each vehicle tick)."""
        tr = self.transfer
        if tr is None:
            return
        now = self._clock()
        if now - tr.last_recv > self.protocol_timeout_s:
            self.transfer = None
            if tr.kind == "upload":
                self.stats.uploads_timed_out += 1
            if self._statustext is not None:
                self._statustext("Mission: operation timeout", M.MAV_SEVERITY_CRITICAL)
            return
        if tr.kind == "upload" and now - tr.last_sent > self.retry_timeout_s:
            tr.retries += 1
            self.stats.request_retries += 1
            self._request(tr)
