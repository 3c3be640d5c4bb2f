"""Firmware in the loop: build the real firmware ELF and the simavr harness once per test session,
run the ELF in simavr behind a pseudo-terminal and parse the recorded pin edges.

Trace lines from the harness are ``<cycle> <what> <value>`` (16 cycles = 1 µs): pins B1 (OC1A,
arm tilt), B2 (OC1B, arm yaw), D7 (gripper), D4 (safe-pose indicator) with levels 0/1, and RX/TX
bytes on the UART. Tests run the harness in real-time mode so the host's 250 ms link watchdog
timing and the schedule streaming see the same clock as the MCU; durations are then measured in
simulated cycles from the trace.
"""

from __future__ import annotations

import functools
import os
import select
import signal
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
FIRMWARE_DIR = REPO / "firmware_bridge" / "firmware"
HARNESS_DIR = Path(__file__).resolve().parent / "simavr_harness"
CYCLES_PER_US = 16
PINS = {"tilt": "B1", "yaw": "B2", "gripper": "D7", "safe": "D4"}
#: Simulated time runs this many times slower than the wall clock (FLATUAV_SIM_SLOWDOWN): the
#: firmware's 250 ms link watchdog then tolerates a test host starved of CPU for up to
#: 250 ms x SLOWDOWN, as happens on a loaded shared machine. Timing results are measured in
#: simulated cycles, so they do not depend on it.
SLOWDOWN = float(os.environ.get("FLATUAV_SIM_SLOWDOWN", "2"))


@dataclass(frozen=True)
class Build:
    elf: Path
    hex: Path
    harness: Path
    firmware_log: str


_BUILD_ROOT: list[Path] = []


@functools.lru_cache(maxsize=2)
def build(test_hooks: bool = False) -> Build:
    """Build firmware and harness into a temporary directory (once per process and variant).

    ``test_hooks`` builds the firmware with ``-DFUAV_TEST_HOOKS`` (message type 0x7E stalls the
    main loop, to check the AVR hardware watchdog).
    """
    if not _BUILD_ROOT:
        _BUILD_ROOT.append(Path(tempfile.mkdtemp(prefix="flatuav-fil-")))
    out = _BUILD_ROOT[0]
    fw_dir = out / ("fw-test" if test_hooks else "fw")
    cmd = ["make", "-C", str(FIRMWARE_DIR), f"BUILD={fw_dir}"]
    if test_hooks:
        cmd.append("EXTRA_CFLAGS=-DFUAV_TEST_HOOKS")
    fw = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    if fw.returncode != 0:
        raise RuntimeError(f"firmware build failed:\n{fw.stdout}\n{fw.stderr}")
    hs = subprocess.run(["make", "-C", str(HARNESS_DIR), f"BUILD={out / 'harness'}"],
                        capture_output=True, text=True, timeout=120)  # fmt: skip
    if hs.returncode != 0:
        raise RuntimeError(f"harness build failed:\n{hs.stdout}\n{hs.stderr}")
    return Build(fw_dir / "flatuav_servo.elf", fw_dir / "flatuav_servo.hex",
                 out / "harness" / "fuav_harness", fw.stdout + fw.stderr)  # fmt: skip


@dataclass
class Trace:
    """Parsed harness trace."""

    edges: dict[str, list[tuple[int, int]]] = field(default_factory=dict)
    rx: list[tuple[int, int]] = field(default_factory=list)
    tx: list[tuple[int, int]] = field(default_factory=list)

    def pulses(self, pin: str) -> np.ndarray:
        """(K, 2) int64: rising-edge cycle and high time (cycles) of each complete pulse."""
        ev = self.edges.get(pin, [])
        out = []
        rise = None
        for cyc, level in ev:
            if level == 1:
                rise = cyc
            elif rise is not None:
                out.append((rise, cyc - rise))
                rise = None
        return np.asarray(out, dtype=np.int64).reshape(-1, 2)

    def first_rise(self, pin: str, after: int = 0) -> int | None:
        for cyc, level in self.edges.get(pin, []):
            if level == 1 and cyc >= after:
                return cyc
        return None


def parse_trace(path: Path) -> Trace:
    tr = Trace()
    for line in path.read_text().splitlines():
        parts = line.split()
        if len(parts) != 3:
            continue
        cyc, what, value = int(parts[0]), parts[1], parts[2]
        if what == "RX":
            tr.rx.append((cyc, int(value, 16)))
        elif what == "TX":
            tr.tx.append((cyc, int(value, 16)))
        else:
            tr.edges.setdefault(what, []).append((cyc, int(value)))
    return tr


class SimMcu:
    """The firmware running in simavr; ``pty`` is the serial device to open with pyserial."""

    def __init__(self, workdir: Path, *, realtime: bool = True, timer_patch: bool = True,
                 ocr_patch: bool = True, test_hooks: bool = False) -> None:
        b = build(test_hooks)
        self.trace_path = workdir / f"trace-{os.getpid()}-{id(self)}.txt"
        args = [str(b.harness), str(b.elf), str(self.trace_path)]
        self.slowdown = SLOWDOWN if realtime else 1.0
        if realtime:
            args += ["--slowdown", f"{SLOWDOWN:g}"]
        if not timer_patch:
            args.append("--no-timer-patch")
        if not ocr_patch:
            args.append("--no-ocr-patch")
        self.proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        ready, _, _ = select.select([self.proc.stdout], [], [], 10.0)
        line = self.proc.stdout.readline() if ready else ""
        if not line.startswith("PTY "):
            self.kill()
            raise RuntimeError(f"harness did not print its pty: {line!r} {self.proc.stderr.read()}")
        self.pty = line.split()[1]
        self.trace: Trace | None = None

    def wall(self, sim_seconds: float) -> float:
        """Wall-clock seconds that ``sim_seconds`` of simulated time take."""
        return sim_seconds * self.slowdown

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=5)

    def stop(self) -> Trace:
        """SIGTERM (hard kill after 5 s: uart_pty's thread can hang in simavr 1.6), parse trace."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.kill()
        self.trace = parse_trace(self.trace_path)
        return self.trace

    def __enter__(self) -> SimMcu:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.proc.poll() is None:
            self.stop()


def periods_us(pulses: np.ndarray) -> np.ndarray:
    """Rising-edge to rising-edge intervals, µs."""
    return np.diff(pulses[:, 0]) / CYCLES_PER_US


def widths_us(pulses: np.ndarray) -> np.ndarray:
    """High times, µs."""
    return pulses[:, 1] / CYCLES_PER_US
