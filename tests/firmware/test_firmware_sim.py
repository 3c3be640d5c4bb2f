"""Firmware in the loop: the real ELF in simavr, the host library over a real pseudo-terminal.

Checks on the recorded pin edges: pulse widths follow the streamed schedule to +-2 us on all three
channels with a 20.000 ms period; the link watchdog moves to the safe pose 250 ms after the last
valid frame (also when the host dies mid-stream); corrupt and out-of-range frames are NAKed and
change nothing; seeded random corrupt bytes never wedge or reset the MCU.
"""

from __future__ import annotations

import random
import time

import numpy as np
import pytest

from flatuav.errors import InputError  # noqa: E402
from flatuav.firmware_bridge.mcu_sim import (  # noqa: E402
    CYCLES_PER_US,
    PINS,
    SimMcu,
    build,
    periods_us,
    widths_us,
)
from flatuav.firmware_bridge.protocol import cobs_decode, cobs_encode, encode_frame, error_name  # noqa: E402
from flatuav.firmware_bridge.serial_link import LinkError, NakError, ServoLink  # noqa: E402

pytestmark = pytest.mark.realtime  # on the wall clock: see tests/conftest.py

SAFE = (1500, 1500, 2000)
#: 1091 us -> 2243 us is OCR1x 0x0885 -> 0x1185: only the high byte changes
LOW_BYTE_TWINS = [(1091, 1091, 1000), (2243, 2243, 2000)]


@pytest.fixture(scope="module")
def fw():
    return build()


def _align(widths: np.ndarray, expected: np.ndarray, tol: float) -> int | None:
    """Index k with |widths[k:k+N] - expected| <= tol everywhere, or None."""
    n = len(expected)
    for k in range(len(widths) - n + 1):
        if np.all(np.abs(widths[k : k + n] - expected) <= tol):
            return k
    return None


def test_firmware_builds_clean_with_werror(fw) -> None:
    assert fw.elf.stat().st_size > 0 and fw.hex.read_text().startswith(":")
    assert "-Werror" in fw.firmware_log and "warning" not in fw.firmware_log.lower()


def test_streamed_schedule_on_the_pins(fw, tmp_path) -> None:
    rng = np.random.default_rng(7)
    n = 60
    sched = np.column_stack([
        rng.integers(500, 2501, n), rng.integers(500, 2501, n), np.where(rng.random(n) > 0.5, 2000, 1000),
    ]).astype(int)  # fmt: skip
    sched[0] = (500, 2500, 1000)  # the range ends
    sched[1] = (2500, 500, 2000)
    sched[2:4] = LOW_BYTE_TWINS  # OCR changes that keep the low byte (simavr 1.6 bug, patched)
    with SimMcu(tmp_path) as mcu, ServoLink(mcu.pty) as link:
        link.hello()
        link.set_safe_pose(SAFE)
        rep = link.stream_schedule(sched.tolist())
        trace = mcu.stop()
    assert rep.late_frames == 0 and rep.mcu.underruns == 0 and not rep.naks, rep
    assert rep.mcu.play_index == n and rep.mcu.schedule_done
    tilt, yaw, grip = (trace.pulses(PINS[c]) for c in ("tilt", "yaw", "gripper"))
    k = _align(widths_us(tilt), sched[:, 0], 2.0)
    assert k is not None, "tilt pulses never follow the schedule"
    rises = tilt[k : k + n, 0]
    yaw_w = {r: w for r, w in yaw}
    assert all(r in yaw_w for r in rises), "OC1A and OC1B rise together"
    err_yaw = np.array([yaw_w[r] for r in rises]) / CYCLES_PER_US - sched[:, 1]
    # the gripper pulse starts in the same interrupt, 16 us after the hardware channels
    g_idx = np.searchsorted(grip[:, 0], rises)
    assert np.all(np.abs(grip[g_idx, 0] - rises - 16 * CYCLES_PER_US) <= 2 * CYCLES_PER_US)
    err_grip = widths_us(grip[g_idx]) - sched[:, 2]
    err_tilt = widths_us(tilt[k : k + n]) - sched[:, 0]
    for err in (err_tilt, err_yaw, err_grip):
        assert np.max(np.abs(err)) <= 2.0
    print(f"max |pulse error| us: tilt {np.max(np.abs(err_tilt)):.3f} yaw {np.max(np.abs(err_yaw)):.3f} "
          f"gripper {np.max(np.abs(err_grip)):.3f}")  # fmt: skip
    per = periods_us(tilt[1:])  # skip the boot period, started by the Timer1 setup itself
    assert np.all(np.abs(per - 20000.0) <= 2.0)
    assert np.all(np.abs(periods_us(grip) - 20000.0) <= 2.0)
    # after the schedule the MCU holds the last frame
    assert abs(widths_us(tilt[-1:])[0] - sched[-1, 0]) <= 2.0


def test_set_pulses_out_of_range_and_corrupt_frames_change_nothing(fw, tmp_path) -> None:
    with SimMcu(tmp_path) as mcu, ServoLink(mcu.pty) as link:
        assert link.status().safe_pose  # boots into the safe pose
        link.set_safe_pose(SAFE)  # while it is held, the servos move to the new safe pose
        assert link.wait_pwm_periods(2).pulses_us == SAFE
        link.set_pulses((1100, 1900, 1000))
        link.wait_pwm_periods(2)  # the next PWM period outputs it
        with pytest.raises(InputError, match="outside"):
            link.set_pulses((1100, 1900, 2600))  # refused on the host, nothing sent
        with pytest.raises(NakError) as nak:
            link.request("SET_PULSES", pulses_us=(400, 1500, 1500))  # sent raw: the MCU refuses
        assert nak.value.error == "RANGE"
        before = link.status()
        good = encode_frame("SET_PULSES", 77, pulses_us=(2400, 600, 2000))
        body = cobs_decode(good[:-1])
        flipped = bytearray(body)
        flipped[4] ^= 0x01
        wrong_len = body[:3] + b"\x01\x02" + body[-2:]
        from flatuav.firmware_bridge.protocol import crc16_ccitt_false

        wrong_len = wrong_len[:-2] + crc16_ccitt_false(wrong_len[:-2]).to_bytes(2, "big")
        unknown = bytes((1, 0x42, 78)) + b""
        unknown += crc16_ccitt_false(unknown).to_bytes(2, "big")
        cases = {
            "CRC": cobs_encode(bytes(flipped)) + b"\x00",
            "FRAMING": good[:5] + b"\x00",  # truncated: COBS block runs past the end
            "LENGTH": cobs_encode(wrong_len) + b"\x00",
            "UNKNOWN_TYPE": cobs_encode(unknown) + b"\x00",
            "VERSION": encode_frame("SET_PULSES", 79, version=9, pulses_us=(2400, 600, 2000)),
        }
        got = []
        for wire in cases.values():
            link.send_raw(wire)
            naks = [f for f in link.read_frames(mcu.wall(0.08)) if f.type == "NAK"]
            got.append([error_name(f["error"]) for f in naks])
            link.heartbeat()  # keep the link watchdog fed between the cases
        after = link.status()
        trace = mcu.stop()
    assert got == [[k] for k in cases]
    assert after.pulses_us == before.pulses_us == (1100, 1900, 1000)
    assert after.frames_dropped - before.frames_dropped == len(cases)
    tilt = trace.pulses(PINS["tilt"])
    last = widths_us(tilt[-10:])
    assert np.all(np.abs(last - 1100) <= 2.0), "pins kept the pulses set before the corrupt frames"


def test_link_watchdog_moves_to_safe_pose_when_host_dies_mid_stream(fw, tmp_path) -> None:
    sched = [(1000 + 10 * i, 2000 - 10 * i, 1000) for i in range(100)]  # 2 s, aborted at ~0.5 s

    class HostDied(Exception):
        pass

    def die(done: int, total: int) -> None:
        if done >= 25:
            raise HostDied

    with SimMcu(tmp_path) as mcu:
        with ServoLink(mcu.pty) as link:
            link.hello()
            link.set_safe_pose(SAFE)
            with pytest.raises(HostDied):
                link.stream_schedule(sched, on_progress=die)
        # the host is gone (port closed): wait past the watchdog time, then ask again
        time.sleep(mcu.wall(0.6))
        with ServoLink(mcu.pty) as link2:
            st = link2.status()
        trace = mcu.stop()
    assert st.safe_pose and st.watchdog_trips == 1 and not st.playing
    trip = trace.first_rise(PINS["safe"], after=trace.rx[0][0])
    assert trip is not None
    last_rx = max(c for c, _ in trace.rx if c < trip)
    # the last valid frame was accepted when the MCU started its reply: the first TX byte after
    # the previous reply's 0x00 delimiter (RX bytes are logged when simavr queues them, up to a
    # frame's worth of byte times before the firmware reads them)
    tx = [(c, b) for c, b in trace.tx if c < trip]
    delims = [i for i, (_, b) in enumerate(tx) if b == 0]
    accepted = tx[delims[-2] + 1][0]
    latency_ms = (trip - accepted) / CYCLES_PER_US / 1000
    print(f"link watchdog latency {latency_ms:.3f} ms after the last frame was accepted")
    assert 249.5 <= latency_ms <= 251.0
    # the frames already buffered kept playing until the trip, then the safe pose from the next period
    tilt = trace.pulses(PINS["tilt"])
    after = tilt[(tilt[:, 0] > trip + 20000 * CYCLES_PER_US) & (tilt[:, 0] < trip + 200000 * CYCLES_PER_US)]
    assert len(after) >= 5 and np.all(np.abs(widths_us(after) - SAFE[0]) <= 2.0)
    grip = trace.pulses(PINS["gripper"])
    g_after = grip[(grip[:, 0] > trip + 20000 * CYCLES_PER_US) & (grip[:, 0] < trip + 200000 * CYCLES_PER_US)]
    assert np.all(np.abs(widths_us(g_after) - SAFE[2]) <= 2.0)
    before = tilt[(tilt[:, 0] < last_rx) & (tilt[:, 0] > last_rx - 100000 * CYCLES_PER_US)]
    assert np.all(widths_us(before) < 1500), "the schedule was playing before the link dropped"


def test_seeded_fuzz_never_wedges_or_resets_the_mcu(fw, tmp_path) -> None:
    rng = random.Random(20221)
    templates = [
        encode_frame("SET_PULSES", 5, pulses_us=(2500, 500, 2000)),
        encode_frame("SCHED_CHUNK", 6, first_frame=0, count=2, entries=[(700, 700, 700)] * 2),
        encode_frame("SCHED_START", 7, n_frames=4),
        encode_frame("SET_SAFE_POSE", 8, pulses_us=(600, 600, 600)),
    ]
    n_cases = 400
    with SimMcu(tmp_path) as mcu, ServoLink(mcu.pty, reply_timeout_s=0.15, retries=4) as link:
        info0 = link.hello()
        # the safe pose equals the held pose: should a loaded test host pause past the 250 ms link
        # watchdog, the trip must not be mistaken for garbage changing the pulses
        link.set_safe_pose((1234, 1765, 1000))
        link.set_pulses((1234, 1765, 1000))
        st0 = link.wait_pwm_periods(2)  # the next PWM period outputs it
        for case in range(n_cases):
            kind = rng.randrange(4)
            if kind == 0:  # random bytes, random delimiters
                data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 90)))
            elif kind == 1:  # a valid request with 1-3 flipped bits (CRC must catch it)
                data = bytearray(rng.choice(templates))
                for _ in range(rng.randrange(1, 4)):
                    i = rng.randrange(len(data) - 1)
                    data[i] ^= 1 << rng.randrange(8)
                    data[i] = data[i] or 1
                data = bytes(data)
            elif kind == 2:  # truncated request
                t = rng.choice(templates)
                data = t[: rng.randrange(1, len(t) - 1)] + b"\x00"
            else:  # an over-long run without a delimiter
                data = bytes(rng.randrange(1, 256) for _ in range(rng.randrange(60, 300))) + b"\x00"
            link.send_raw(data)
            time.sleep(mcu.wall(len(data) * 10 / 115200))  # no faster than the wire (simavr paces the UART)
            if case % 4 == 3:  # a valid frame every ~100 ms keeps the link watchdog fed
                link.send_raw(b"\x00")  # end whatever frame the garbage left open
                link.read_frames(mcu.wall(0.005))
                link.heartbeat()  # must be answered: the MCU still listens
        link.send_raw(b"\x00")
        link.read_frames(mcu.wall(0.05))
        st1 = link.wait_pwm_periods(2)
        info1 = link.hello()
        trace = mcu.stop()
    print(f"fuzz: {n_cases} cases, {len(trace.rx)} bytes, dropped {st1.frames_dropped - st0.frames_dropped}, "
          f"link watchdog trips {st1.watchdog_trips}")  # fmt: skip
    assert st1.pulses_us == st0.pulses_us == (1234, 1765, 1000), (st0, st1)
    assert st1.frames_dropped > st0.frames_dropped + n_cases // 2
    assert st1.uptime_ms > st0.uptime_ms and st1.frames_ok > st0.frames_ok  # no reset in between
    assert info1.reset_flags == info0.reset_flags and not info1.watchdog_reset
    tilt = trace.pulses(PINS["tilt"])
    assert np.all(np.abs(widths_us(tilt[-20:]) - 1234) <= 2.0)


def test_avr_hardware_watchdog_resets_a_stalled_mcu_into_the_safe_pose(tmp_path) -> None:
    """Test build only: message 0x7E stalls the main loop; the AVR watchdog (120 ms) must reset
    the MCU, which boots into the configured safe pose (kept across the reset) and talks again."""
    with SimMcu(tmp_path, test_hooks=True) as mcu, ServoLink(mcu.pty) as link:
        assert not link.hello().watchdog_reset
        link.set_safe_pose((1600, 1400, 2000))
        link.set_pulses((1100, 1900, 1000))
        link.read_frames(mcu.wall(0.1))
        from flatuav.firmware_bridge.protocol import crc16_ccitt_false

        body = bytes((1, 0x7E, 42))
        link.send_raw(cobs_encode(body + crc16_ccitt_false(body).to_bytes(2, "big")) + b"\x00")
        link.read_frames(mcu.wall(0.3))
        info = link.hello()
        st = link.status()
        trace = mcu.stop()
    assert info.watchdog_reset
    assert st.pulses_us == (1600, 1400, 2000) and st.safe_pose
    stall, start = None, 0  # cycle at which the stall frame's delimiter reached the UART
    for i, (cyc, b) in enumerate(trace.rx):
        if b == 0:
            frame = bytes(x for _, x in trace.rx[start:i])
            start = i + 1
            if frame and cobs_decode(frame)[1:2] == b"\x7e":
                stall = cyc
                break
    assert stall is not None
    reboot = trace.first_rise(PINS["safe"], after=stall)
    reset_ms = (reboot - stall) / CYCLES_PER_US / 1000
    print(f"AVR watchdog reset {reset_ms:.1f} ms after the stall")
    assert 100.0 <= reset_ms <= 200.0
    tilt = trace.pulses(PINS["tilt"])
    assert np.all(np.abs(widths_us(tilt[tilt[:, 0] > reboot + 30000 * CYCLES_PER_US]) - 1600) <= 2.0)


def test_unpatched_simavr_mode14_ignores_ocr_writes(fw, tmp_path) -> None:
    """The simavr 1.6 trap the harness patches: without the patch OCR1A writes never take effect."""
    with SimMcu(tmp_path, timer_patch=False) as mcu, ServoLink(mcu.pty) as link:
        link.hello()
        link.set_pulses((1000, 2000, 1000))
        link.read_frames(mcu.wall(0.2))
        trace = mcu.stop()
    tilt = widths_us(trace.pulses(PINS["tilt"]))
    assert np.all(np.abs(tilt - 1500) <= 2.0), "simavr now honours mode 14: the harness patch can go"


def test_unpatched_simavr_ignores_ocr_changes_that_keep_the_low_byte(fw, tmp_path) -> None:
    """The second simavr 1.6 bug the harness works around (tests/firmware/simavr_harness)."""
    sched = [(1500, 1500, 1000)] * 3 + [LOW_BYTE_TWINS[0]] * 3 + [LOW_BYTE_TWINS[1]] * 3
    with SimMcu(tmp_path, ocr_patch=False) as mcu, ServoLink(mcu.pty) as link:
        link.hello()
        link.stream_schedule(sched)
        trace = mcu.stop()
    tilt = widths_us(trace.pulses(PINS["tilt"]))
    assert np.any(np.abs(tilt - 1091) <= 2.0)
    assert not np.any(np.abs(tilt - 2243) <= 2.0), "simavr now sees high-byte-only OCR changes"


def test_unplugged_port_is_one_clear_error(tmp_path) -> None:
    with pytest.raises(LinkError, match=r"cannot open \(No such file or directory\)"):
        ServoLink(str(tmp_path / "ttyUSB9"))


def test_silent_port_times_out_with_clear_error(fw, tmp_path) -> None:
    import os
    import pty

    master, slave = pty.openpty()
    try:
        with ServoLink(os.ttyname(slave), reply_timeout_s=0.05, retries=1) as link:
            with pytest.raises(LinkError, match="no reply from the MCU to HELLO after 2 attempts"):
                link.hello()
    finally:
        os.close(master)
        os.close(slave)


def test_host_stall_mid_stream_trips_the_watchdog_and_is_reported(fw, tmp_path) -> None:
    """A host that stalls longer than 250 ms: the MCU goes to the safe pose, the host says so."""
    stalled = []

    def stall_once(done: int, total: int) -> None:
        if done >= 10 and not stalled:
            stalled.append(done)
            time.sleep(mcu.wall(0.7))  # longer than the buffered frames + the 250 ms watchdog

    with SimMcu(tmp_path) as mcu, ServoLink(mcu.pty) as link:
        link.hello()
        link.set_safe_pose(SAFE)
        with pytest.raises(LinkError, match="link watchdog tripped: servos in the safe pose"):
            link.stream_schedule([(1000, 1000, 1000)] * 150, on_progress=stall_once)
        st = link.status()
        mcu.stop()
    assert st.safe_pose and st.pulses_us == SAFE and st.watchdog_trips == 1


def test_flood_of_tiny_corrupt_frames_neither_resets_nor_loses_count(fw, tmp_path) -> None:
    """6000 two-byte corrupt frames at wire speed: each would earn an 11-byte NAK, more than the
    line can carry back. The firmware rate-limits those NAKs and bounds the bytes handled per main
    loop pass, so the AVR watchdog never fires and every frame is counted."""
    with SimMcu(tmp_path) as mcu, ServoLink(mcu.pty, reply_timeout_s=0.3) as link:
        link.hello()
        link.set_pulses((1234, 1765, 1000))
        st0 = link.wait_pwm_periods(2)
        for i in range(40):
            link.send_raw(b"\x01\x00" * 150)  # 300 bytes, 26 ms on the wire
            time.sleep(mcu.wall(300 * 10 / 115200))
            if i % 4 == 3:
                link.heartbeat()
        info = link.hello()
        st1 = link.status()
        mcu.stop()
    assert not info.watchdog_reset and st1.uptime_ms > st0.uptime_ms
    assert st1.frames_dropped - st0.frames_dropped == 6000
    assert st1.pulses_us == (1234, 1765, 1000) and st1.watchdog_trips == 0, (st0, st1)


def test_random_valid_and_refused_requests_match_a_model(fw, tmp_path) -> None:
    """Seeded random request sequence against a model of the firmware's state: every reply, the
    drop counter and the output pulses must be what the protocol says."""
    from flatuav.firmware_bridge.protocol import crc16_ccitt_false

    rng = random.Random(4711)
    model = {"hold": None, "safe": (1500, 1500, 1500), "safe_active": True, "dropped": 0}

    def pulses() -> tuple[int, int, int]:
        ok = rng.random() > 0.3
        lo, hi = (500, 2500) if ok else rng.choice([(0, 499), (2501, 65535)])
        p = [rng.randint(500, 2500) for _ in range(3)]
        p[rng.randrange(3)] = rng.randint(lo, hi)
        return tuple(p)  # type: ignore[return-value]

    def in_range(p) -> bool:
        return all(500 <= v <= 2500 for v in p)

    with SimMcu(tmp_path) as mcu, ServoLink(mcu.pty) as link:
        link.hello()
        for step in range(80):
            kind = rng.choice(["set", "safe", "heartbeat", "status", "hello", "stop", "badlen", "badtype"])
            if kind in ("set", "safe"):
                p = pulses()
                name = "SET_PULSES" if kind == "set" else "SET_SAFE_POSE"
                try:
                    reply = link.request(name, pulses_us=p)
                    assert in_range(p) and reply.type == "ACK" and reply["acked_type"] == (2 if kind == "set" else 8)
                    if kind == "set":
                        model["hold"], model["safe_active"] = p, False
                    else:
                        model["safe"] = p
                except NakError as nak:
                    assert not in_range(p) and nak.error == "RANGE", (step, p, nak)
            elif kind in ("badlen", "badtype"):
                body = bytes((1, 0x02, 200)) + b"\x01\x02\x03" if kind == "badlen" else bytes((1, 0x31, 201))
                link.send_raw(cobs_encode(body + crc16_ccitt_false(body).to_bytes(2, "big")) + b"\x00")
                model["dropped"] += 1
                link.read_frames(mcu.wall(0.005))
            else:
                name = {"heartbeat": "HEARTBEAT", "status": "GET_STATUS", "hello": "HELLO", "stop": "SCHED_STOP"}[kind]
                reply = link.request(name)
                assert reply.type == {"status": "STATUS", "hello": "VERSION"}.get(kind, "ACK")
            if step % 8 == 7:
                link.read_frames(mcu.wall(0.005))
                st = link.wait_pwm_periods(2)  # on the MCU's clock: simavr may lag the wall
                want = model["safe"] if model["safe_active"] else model["hold"]
                assert st.pulses_us == want and st.safe_pose == model["safe_active"], (step, st, model)
                assert st.frames_dropped == model["dropped"] and st.watchdog_trips == 0
        trace = mcu.stop()
    want = model["safe"] if model["safe_active"] else model["hold"]
    tilt, yaw = widths_us(trace.pulses(PINS["tilt"])[-3:]), widths_us(trace.pulses(PINS["yaw"])[-3:])
    assert np.all(np.abs(tilt - want[0]) <= 2.0) and np.all(np.abs(yaw - want[1]) <= 2.0)
