"""``flatuav servo``: stream a plan's servo schedule to the arm MCU, or set pulses for bench tests."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from flatuav.commandline import App, Argument, Option
from flatuav.errors import InputError

if TYPE_CHECKING:
    from rich.console import Console
    from rich.table import Table

    from .mcu_playback import McuPlayback
    from .serial_link import StreamReport
    from .servo import ServoSchedule


def _parse_set(text: str) -> tuple[int, int, int]:
    from .serial_link import check_pulses

    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise InputError(f"--set: expected three pulse widths in us like 1500,1500,1000, got {text!r}") from None
    return check_pulses(values, "--set")


def _load_schedule(path: Path, calibration: Path | None) -> ServoSchedule:
    from .servo import load_calibration, read_schedule_csv, servo_schedule

    if path.suffix.lower() == ".csv":
        return read_schedule_csv(path)
    from flatuav.planning.plan_io import load_plan

    return servo_schedule(load_plan(path), load_calibration(calibration))


def _report_table(rep: StreamReport, source: str) -> Table:
    from rich.table import Table

    table = Table(title=f"servo schedule {source}", show_header=False)
    table.add_row("frames", f"{rep.n_frames} ({rep.n_frames * 0.02:.2f} s at 50 Hz), {rep.frames_sent} sent in {rep.chunks_sent} chunks")
    table.add_row("late (skipped)", str(rep.late_frames))
    table.add_row("lost / corrupted requests (retried)", f"{rep.lost_requests} / {rep.corrupted_requests}")
    table.add_row("NAKs", ", ".join(f"{k} {v}" for k, v in rep.naks.items()) or "none")
    if rep.min_lead_ms != float("inf"):
        table.add_row("smallest lead before play time", f"{rep.min_lead_ms:.0f} ms")
    if rep.mcu is not None:
        m = rep.mcu
        table.add_row("MCU underruns (held)", str(m.underruns))
        table.add_row("MCU frames ok / dropped / seq gaps", f"{m.frames_ok} / {m.frames_dropped} / {m.seq_gaps}")
        table.add_row("MCU watchdog trips", str(m.watchdog_trips))
        table.add_row("MCU pulses now", ", ".join(f"{p} us" for p in m.pulses_us))
    return table


def servo(
    schedule: Path | None = Argument(None, help="PLAN.json (or a schedule CSV from `flatuav export --servo`) to stream."),
    port: str | None = Option(None, "--port", help="Serial port of the arm MCU, e.g. /dev/ttyUSB0."),
    baud: int = Option(115200, "--baud", help="Baud rate (the firmware is built for 115200)."),
    boot_wait: float = Option(2.5, "--boot-wait", help="Seconds to keep saying hello while the MCU boots (an Arduino resets when the port opens)."),
    calibration: Path | None = Option(None, "--calibration", help="Servo calibration TOML (default: packaged)."),
    set_pulses: str | None = Option(None, "--set", help="Bench test: hold tilt,yaw,gripper pulses in us, e.g. 1500,1500,1000."),
    hold: float = Option(0.0, "--hold", help="Keep the link alive this many seconds after --set or the schedule (else the MCU's watchdog moves to the safe pose 250 ms after we stop)."),
    status: bool = Option(False, "--status", help="Print the MCU's status and counters."),
    simulate: bool = Option(False, "--simulate", help="No hardware: play the schedule on the firmware running in simavr and print the measured pulse accuracy."),
) -> None:
    """Stream a plan's servo schedule to the arm MCU on time, or set pulses for bench tests."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
    from rich.table import Table

    from .serial_link import ServoLink
    from .servo import load_calibration

    out = Console(highlight=False)
    if simulate:
        _simulate(out, schedule, port, set_pulses, status, hold, calibration)
        return
    if port is None:
        raise InputError("servo: --port is required (the arm MCU's serial port), or --simulate to use the firmware in simavr")
    if (schedule is None) == (set_pulses is None) and not status:
        raise InputError("servo: give either a PLAN.json / schedule CSV to stream or --set T,Y,G")
    if schedule is not None and set_pulses is not None:
        raise InputError("servo: give either a schedule or --set, not both")
    from flatuav import validate

    validate.in_range(hold, "--hold", 0.0, 86_400.0, "s")
    validate.in_range(boot_wait, "--boot-wait", 0.0, 600.0, "s")
    validate.integer(baud, "--baud", 50, 4_000_000)  # termios' range; the firmware is built for 115200
    cal = load_calibration(calibration)
    pulses = _parse_set(set_pulses) if set_pulses is not None else None
    sched = _load_schedule(schedule, calibration) if schedule is not None else None

    with ServoLink(port, baud) as link:
        info = link.hello(boot_wait_s=boot_wait)
        out.print(f"MCU on {port}: protocol v{info.protocol}, firmware {info.firmware[0]}.{info.firmware[1]}"
                  + (" (last reset by the AVR watchdog)" if info.watchdog_reset else ""))  # fmt: skip
        link.set_safe_pose(cal.safe_pose_us)
        exit_code = 0
        if pulses is not None:
            link.set_pulses(pulses)
            out.print(f"holding {pulses[0]}, {pulses[1]}, {pulses[2]} us (tilt, yaw, gripper)")
        if sched is not None:
            with Progress(TextColumn("streaming"), BarColumn(), TextColumn("{task.completed}/{task.total} frames"),
                          TimeRemainingColumn(), console=out, transient=True) as progress:  # fmt: skip
                task = progress.add_task("stream", total=len(sched))
                rep = link.stream_schedule(
                    sched.pulses_us.tolist(),
                    on_progress=lambda done, total: progress.update(task, completed=done),
                )
            table = _report_table(rep, str(schedule))
            if sched.limited:
                table.add_row("samples limited by the calibration",
                              ", ".join(f"{k} {v}" for k, v in sched.limited.items()))  # fmt: skip
            out.print(table)
            if not rep.clean:
                exit_code = 1
                out.print("[yellow]some frames did not play as scheduled (see above)[/]")
        if hold > 0:
            link.hold(hold)
        if status:
            st = link.status()
            table = Table(title=f"MCU status on {port}", show_header=False)
            table.add_row("pulses", ", ".join(f"{p} us" for p in st.pulses_us))
            table.add_row("state", ", ".join(n for n, on in (("playing", st.playing), ("safe pose", st.safe_pose),
                                                                 ("schedule done", st.schedule_done)) if on) or "holding")  # fmt: skip
            table.add_row("frames ok / dropped / seq gaps", f"{st.frames_ok} / {st.frames_dropped} / {st.seq_gaps}")
            table.add_row("underruns / watchdog trips", f"{st.underruns} / {st.watchdog_trips}")
            table.add_row("uptime", f"{st.uptime_ms / 1000:.1f} s")
            out.print(table)
    out.print("link closed: the MCU moves to the safe pose "
              f"{', '.join(str(p) for p in cal.safe_pose_us)} us 250 ms after the last frame")  # fmt: skip
    if exit_code:
        raise SystemExit(exit_code)


def _accuracy_table(pb: McuPlayback, source: str) -> Table:
    import numpy as np
    from rich.table import Table

    from .servo import CHANNEL_NAMES

    table = Table(title=f"pins of the simulated MCU, {source}")
    table.add_column("channel")
    table.add_column("scheduled range", justify="right")
    table.add_column("max |measured - scheduled|", justify="right")
    table.add_column("frames measured", justify="right")
    for c, name in enumerate(CHANNEL_NAMES):
        col = pb.scheduled_us[:, c]
        rng = f"{col.min():.0f}-{col.max():.0f} us" if len(col) else "-"
        table.add_row(name, rng, f"{pb.max_error_us[name]:.3f} us", f"{int(np.isfinite(pb.pulses_us[:, c]).sum())}/{len(col)}")
    table.caption = (f"period: max |T - 20 ms| {pb.max_period_error_us:.3f} us; {pb.sim_time_s:.2f} s simulated "
                     f"in {pb.wall_time_s:.1f} s wall clock")  # fmt: skip
    return table


def _simulate(out: Console, schedule: Path | None, port: str | None, set_pulses: str | None,
              status: bool, hold: float, calibration: Path | None) -> None:  # fmt: skip
    """``--simulate``: play the schedule on the firmware in simavr and print the accuracy."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    from . import mcu_playback, mcu_sim
    from .servo import load_calibration

    if port is not None:
        raise InputError("servo: --simulate runs its own simulated MCU; leave out --port")
    if set_pulses is not None or status or hold:
        raise InputError("servo: --simulate plays a schedule; --set, --status and --hold need --port")
    if schedule is None:
        raise InputError("servo: --simulate needs a PLAN.json or schedule CSV to play")
    cal = load_calibration(calibration)
    sched = _load_schedule(schedule, calibration)
    ok, why = mcu_sim.tools_available()
    if not ok:
        raise InputError(f"servo --simulate: cannot run the firmware in simavr: {why}")
    with Progress(TextColumn("building firmware, then playing in simavr"), BarColumn(),
                  TextColumn("{task.completed}/{task.total} frames"), TimeRemainingColumn(),
                  console=out, transient=True) as progress:  # fmt: skip
        task = progress.add_task("play", total=len(sched))
        try:
            pb = mcu_playback.play_schedule_on_simulated_mcu(
                sched, cal, progress=lambda done, total: progress.update(task, completed=done)
            )
        except RuntimeError as exc:  # build or start of the simulator failed (make's output follows)
            lines = str(exc).splitlines()
            raise InputError(f"servo --simulate: {lines[0]} {' | '.join(lines[1:])[-300:]}") from None
    out.print(f"simulated MCU: {pb.driver}")
    if pb.report is not None:
        table = _report_table(pb.report, str(schedule))
        if sched.limited:
            table.add_row("samples limited by the calibration", ", ".join(f"{k} {v}" for k, v in sched.limited.items()))
        out.print(table)
    out.print(_accuracy_table(pb, str(schedule)))
    if pb.error:
        out.print(f"[red]the stream stopped early: {pb.error}[/]")
    clean = pb.report is not None and pb.report.clean
    if not (clean and pb.matches_schedule(2.0)):
        out.print("[yellow]some frames did not come out of the pins as scheduled (see above)[/]")
        raise SystemExit(1)


def register(app: App) -> None:
    """Add ``flatuav servo``.

    Notes
    -----
    ::

        flatuav servo PLAN.json --port /dev/ttyUSB0 [--baud 115200] [--calibration CAL.toml]
        flatuav servo SCHEDULE.csv --port /dev/ttyUSB0          # a schedule from `flatuav export --servo`
        flatuav servo --set 1500,1500,1000 --port /dev/ttyUSB0 [--hold 5]
        flatuav servo --status --port /dev/ttyUSB0
        flatuav servo PLAN.json --simulate                      # no hardware: the firmware in simavr

    Exit codes: 0 the schedule played exactly (or the bench command succeeded), 1 it played but some
    frames were late, lost or NAKed (reported), 2 bad input or the link failed (one line on stderr).
    When the host stops talking, the MCU's link watchdog moves the servos to the calibration's safe pose
    250 ms after the last valid frame.

    ``--simulate`` plays the schedule on the real firmware ELF running in simavr (behind a
    pseudo-terminal, through the same serial link code) and prints how accurately each channel's
    pulses came out of the pins (exit 0 when every frame is within 2 µs and played on time, else 1;
    2 when the AVR tools are missing).
    """
    app.command("servo")(servo)
