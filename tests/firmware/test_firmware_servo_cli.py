"""`flatuav servo` end to end against the firmware in simavr, and its one-line input errors."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest

from flatuav.cli import main  # noqa: E402
from flatuav.firmware_bridge.mcu_sim import CYCLES_PER_US, PINS, SimMcu, build, widths_us  # noqa: E402
from flatuav.firmware_bridge.serial_link import LinkError, ServoLink  # noqa: E402
from flatuav.firmware_bridge.servo import load_calibration, servo_schedule  # noqa: E402
from flatuav.planning.plan_io import REQUIRED_COLUMNS, Plan, save_plan  # noqa: E402

pytestmark = pytest.mark.realtime  # on the wall clock: see tests/conftest.py


@pytest.fixture(scope="module")
def fw():
    return build()


def _plan_file(tmp_path: Path, duration_s: float = 1.0) -> Path:
    t = np.arange(0.0, duration_s + 1e-9, 0.02)
    samples = {c: np.zeros_like(t) for c in REQUIRED_COLUMNS}
    samples["t"] = t
    samples["arm_angle"] = 0.8 * np.sin(2 * np.pi * t / duration_s)
    samples["arm_rate"] = np.gradient(samples["arm_angle"], t)
    samples["gripper"] = (t >= duration_s / 2).astype(float)
    return save_plan(Plan(samples=samples), tmp_path / "PLAN.json")


def test_servo_streams_a_plan_and_reports(fw, tmp_path, capsys) -> None:
    plan_path = _plan_file(tmp_path)
    from flatuav.planning.plan_io import load_plan

    expected = servo_schedule(load_plan(plan_path), load_calibration(None)).pulses_us
    with SimMcu(tmp_path) as mcu:
        code = main(["servo", str(plan_path), "--port", mcu.pty])
        trace = mcu.stop()
    out, err = capsys.readouterr()
    assert code == 0, out + err
    assert "late (skipped)" in out and "MCU underruns (held)" in out and "limited by the calibration" in out
    tilt = widths_us(trace.pulses(PINS["tilt"]))
    n = len(expected)
    hits = [k for k in range(len(tilt) - n + 1) if np.all(np.abs(tilt[k : k + n] - expected[:, 0]) <= 2)]
    assert hits, "the plan's tilt pulses appear on OC1A"


def _frames_on_pins(trace) -> tuple[np.ndarray, np.ndarray]:
    """What the pins played, one row per 20 ms PWM period: the tilt pulse's rise (cycles) and the
    (tilt, yaw, gripper) widths in us. OC1A (tilt) and OC1B (yaw) rise together; the gripper's
    software pulse on D7 rises 16 us later in the same interrupt (NaN where a channel has none)."""
    tilt, yaw, grip = (trace.pulses(PINS[c]) for c in ("tilt", "yaw", "gripper"))
    yaw_by_rise = dict(zip(yaw[:, 0].tolist(), yaw[:, 1].tolist(), strict=True))
    rises = tilt[:, 0]
    widths = np.full((len(rises), 3), np.nan)
    widths[:, 0] = tilt[:, 1] / CYCLES_PER_US
    widths[:, 1] = [yaw_by_rise.get(r, np.nan) / CYCLES_PER_US for r in rises.tolist()]
    g = np.minimum(np.searchsorted(grip[:, 0], rises), len(grip) - 1)
    paired = np.abs(grip[g, 0] - rises - 16 * CYCLES_PER_US) <= 2 * CYCLES_PER_US
    widths[paired, 2] = grip[g[paired], 1] / CYCLES_PER_US
    return rises, widths


def test_servo_streams_a_schedule_csv(fw, tmp_path, capsys) -> None:
    """A schedule CSV (written here with the csv module, seeded pulses over the whole range on all
    three channels) streamed twice with ``flatuav servo``: the MCU's pins play every row of it, in
    order, to +-2 us at 20.000 ms, once per stream (the second starts from frame 0 again); between
    the streams they hold the last row (or, once the link watchdog's 250 ms are up, the calibration's
    safe pose), nothing else."""
    import csv

    rng = np.random.default_rng(23)
    n = 20  # 0.4 s at 50 Hz
    rows = np.column_stack([rng.integers(500, 2501, n), rng.integers(500, 2501, n),
                            np.where(rng.random(n) > 0.5, 2000, 1000)])  # fmt: skip
    csv_path = tmp_path / "s.csv"
    with csv_path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["t_s", "arm_tilt_us", "arm_yaw_us", "gripper_us"])  # `flatuav export --servo`'s
        writer.writerows([f"{0.02 * k:.3f}", *map(int, row)] for k, row in enumerate(rows))
    with SimMcu(tmp_path) as mcu:
        code = main(["servo", str(csv_path), "--port", mcu.pty, "--status"])
        out = capsys.readouterr().out
        code2 = main(["servo", str(csv_path), "--port", mcu.pty, "--status"])
        out2 = capsys.readouterr().out
        trace = mcu.stop()
    assert code == 0, out  # exit 0: no frame late, lost or NAKed (the pins are checked below)
    assert code2 == 0, out2
    assert "schedule done" in out and "schedule done" in out2
    rises, played = _frames_on_pins(trace)
    starts = [k for k in range(len(played) - n + 1) if np.all(np.abs(played[k : k + n] - rows) <= 2.0)]
    assert len(starts) == 2, (f"the CSV's {n} rows play {len(starts)} time(s) on the pins, expected once per "
                              f"stream; the first {n + 5} PWM periods on the pins (tilt, yaw, gripper us): "
                              f"{played[:n + 5].round(1).tolist()}")  # fmt: skip
    first, second = starts
    assert second >= first + n
    for k in starts:
        err = np.abs(played[k : k + n] - rows)
        print(f"stream at period {k}: max |pulse - CSV| us: tilt {err[:, 0].max():.3f} yaw {err[:, 1].max():.3f} "
              f"gripper {err[:, 2].max():.3f}")  # fmt: skip
        assert np.all(np.abs(np.diff(rises[k : k + n]) / CYCLES_PER_US - 20000.0) <= 2.0)
    safe = np.asarray(load_calibration(None).safe_pose_us, dtype=float)
    between = played[first + n : second]
    held = np.all(np.abs(between - rows[-1]) <= 2.0, axis=1)
    at_safe = np.all(np.abs(between - safe) <= 2.0, axis=1)
    assert np.all(held | at_safe), f"between the streams the pins played {between[~(held | at_safe)][:3].tolist()}"
    print(f"between the streams: {held.sum()} periods hold the last row, then {at_safe.sum()} the safe pose")


def test_servo_set_holds_then_safe_pose(fw, tmp_path, capsys) -> None:
    with SimMcu(tmp_path) as mcu:
        code = main(["servo", "--set", "1200,1800,1000", "--port", mcu.pty, "--hold", f"{mcu.wall(0.3):g}"])
        with ServoLink(mcu.pty) as link:
            for _ in range(10):  # silent: the watchdog trips 250 ms (MCU clock) after the last frame
                link.read_frames(mcu.wall(0.4))  # a loaded host may run simavr slower than the wall:
                st = link.status()  # then the status feeds the watchdog and the next silence trips it
                if st.watchdog_trips:
                    break
        trace = mcu.stop()
    assert code == 0
    assert "holding 1200, 1800, 1000 us" in capsys.readouterr().out
    tilt = trace.pulses(PINS["tilt"])
    w = widths_us(tilt)
    assert np.sum(np.abs(w - 1200) <= 2) >= 15  # held through --hold 0.3 s
    safe = load_calibration(None).safe_pose_us
    assert st.safe_pose and st.pulses_us == safe and st.watchdog_trips == 1


def test_link_lost_mid_stream_is_a_clear_error(fw, tmp_path) -> None:
    with SimMcu(tmp_path) as mcu:
        link = ServoLink(mcu.pty)
        link.hello()
        killer = threading.Timer(0.4, mcu.stop)
        killer.start()
        try:
            with pytest.raises(LinkError, match="link lost|no reply"):
                link.stream_schedule([(1500, 1500, 1000)] * 200)
        finally:
            killer.join()
            link.close()


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["servo", "--set", "1500,1500,2600", "--port", "/dev/ttyNOSUCH0"], "gripper 2600.0 us outside [500, 2500]"),
        (["servo", "--set", "1500,abc", "--port", "/dev/ttyNOSUCH0"], "expected three pulse widths"),
        (["servo", "--set", "1500,1500", "--port", "/dev/ttyNOSUCH0"], "need 3 pulse widths"),
        (["servo", "--port", "/dev/ttyNOSUCH0"], "give either"),
        (["servo", "nothere.json", "--port", "/dev/ttyNOSUCH0"], "no such plan file"),
    ],
)
def test_bad_input_is_one_line_exit_2(args, fragment, capsys) -> None:
    assert main(args) == 2
    err = capsys.readouterr().err
    assert fragment in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_a_missing_or_silent_mcu_is_a_link_failure_exit_3(capsys) -> None:
    # the values are fine, the MCU is not there: a run-time failure of the link (exit 3), not bad
    # input (exit 2), as the exit-code table (docs/reference/exit-codes.md) says
    import os

    assert main(["servo", "--set", "1500,1500,1000", "--port", "/dev/ttyNOSUCH0"]) == 3
    err = capsys.readouterr().err
    assert "cannot open (No such file or directory)" in err and len(err.strip().splitlines()) == 1
    master, slave = os.openpty()  # a real pseudo-terminal on which nothing ever answers
    try:
        assert main(["servo", "--set", "1500,1500,1000", "--port", os.ttyname(slave), "--boot-wait", "0.2"]) == 3
    finally:
        os.close(master)
        os.close(slave)
    err = capsys.readouterr().err
    assert "no reply from the MCU" in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
