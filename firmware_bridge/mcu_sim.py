"""Firmware in the loop: the real arm-MCU firmware (ATmega328P ELF) built and run in simavr.

Clock: 16 MHz simulated cycles (16 per µs).
"""

from __future__ import annotations

import fcntl
import functools
import hashlib
import os
import select
import shutil
import signal
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

PACKAGE_DIR = Path(__file__).resolve().parent
FIRMWARE_DIR = PACKAGE_DIR / "firmware"
HARNESS_DIR = PACKAGE_DIR / "simavr_harness"
F_CPU_HZ = 16_000_000
CYCLES_PER_US = 16
PINS = {"tilt": "B1", "yaw": "B2", "gripper": "D7", "safe": "D4"}
#: Simulated time runs this many times slower than the wall clock (FLATUAV_SIM_SLOWDOWN): the
#: firmware's 250 ms link watchdog then tolerates a host starved of CPU for up to
#: 250 ms x SLOWDOWN, as happens on a loaded shared machine. Timing results are measured in
#: simulated cycles, so they do not depend on it.
SLOWDOWN = float(os.environ.get("FLATUAV_SIM_SLOWDOWN", "2"))
_FIRMWARE_SOURCES = ("Makefile", "main.c", "link.c", "link.h", "servo_pwm.c", "servo_pwm.h", "protocol_gen.h")
_HARNESS_SOURCES = ("Makefile", "harness.c")


class McuSimUnavailable(RuntimeError):
    """The AVR tool chain or simavr is missing here (the message says what)."""


@dataclass(frozen=True)
class Build:
    """Paths of a firmware build (ELF, HEX), the harness binary and the firmware's build log."""

    elf: Path
    hex: Path
    harness: Path
    firmware_log: str


def _run(cmd: list[str], timeout: float = 20.0) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, input="")


@functools.lru_cache(maxsize=1)
def tools_available() -> tuple[bool, str]:
    """Whether the firmware can be built and run in simavr on this machine.

    Checks avr-gcc and avr-objcopy, the avr-libc headers (``<avr/io.h>`` for the ATmega328P),
    make, a host C compiler, pkg-config, libsimavr with the simavr parts (``sim_avr.h``,
    ``uart_pty.h``) and libelf.

    Returns
    -------
    (bool, str)
        ``(True, "")``, or ``(False, reason)`` naming what is missing and the Debian packages.
    """
    hint = " (Debian: apt-get install --no-install-recommends gcc-avr avr-libc binutils-avr simavr " \
        "libsimavr-dev libsimavrparts1 libelf-dev pkg-config)"  # fmt: skip
    for tool in ("avr-gcc", "avr-objcopy", "make", "cc", "pkg-config"):
        if shutil.which(tool) is None:
            return False, f"{tool} not found{hint}"
    try:
        libc = subprocess.run(["avr-gcc", "-mmcu=atmega328p", "-E", "-x", "c", "-", "-o", os.devnull],
                              input="#include <avr/io.h>\n", capture_output=True, text=True, timeout=20)  # fmt: skip
        if libc.returncode != 0:
            return False, f"avr-libc headers missing (avr/io.h for the ATmega328P){hint}"
        pc = _run(["pkg-config", "--cflags-only-I", "simavr", "simavrparts"])
        if pc.returncode != 0:
            return False, f"libsimavr / simavr parts not known to pkg-config{hint}"
        dirs = [Path(f[2:]) for f in pc.stdout.split() if f.startswith("-I")] or [Path("/usr/include")]
        for header in ("sim_avr.h", "avr_uart.h", "uart_pty.h"):
            if not any((d / header).is_file() for d in dirs):
                return False, f"simavr header {header} not found in {', '.join(map(str, dirs))}{hint}"
        if _run(["pkg-config", "--exists", "libelf"]).returncode != 0 and not any(
            Path(p).exists() for p in ("/usr/include/libelf.h", "/usr/include/libelf/libelf.h")
        ):
            return False, f"libelf not found{hint}"
    except (OSError, subprocess.TimeoutExpired) as exc:
        return False, f"tool check failed: {exc}"
    return True, ""


def cache_root() -> Path:
    """Where builds are cached: ``$FLATUAV_CACHE_DIR/mcu-sim`` (or XDG / ~/.cache), else a tmp dir."""
    base = os.environ.get("FLATUAV_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "flatuav"
    )
    root = Path(base) / "mcu-sim"
    try:
        root.mkdir(parents=True, exist_ok=True)
        probe = tempfile.NamedTemporaryFile(dir=root, prefix=".probe-")
        probe.close()
    except OSError:
        root = Path(tempfile.gettempdir()) / f"flatuav-mcu-sim-{os.getuid()}"
        root.mkdir(parents=True, exist_ok=True)
    return root


def _sources_hash(src_dir: Path, names: tuple[str, ...], variant: str) -> str:
    h = hashlib.sha256(variant.encode())
    for name in names:
        h.update(name.encode() + b"\0" + (src_dir / name).read_bytes() + b"\0")
    return h.hexdigest()[:16]


def _cached_make(src_dir: Path, names: tuple[str, ...], variant: str, extra: list[str]) -> tuple[Path, str]:
    """``make -C src_dir BUILD=<cache>/<variant>-<hash>`` unless that build exists; (dir, log)."""
    root = cache_root()
    out = root / f"{variant}-{_sources_hash(src_dir, names, variant + ' '.join(extra))}"
    stamp = out / "build.log"
    with open(root / f"{out.name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # parallel test processes build each variant once
        if stamp.is_file():
            return out, stamp.read_text()
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}-", dir=root))
        res = subprocess.run(["make", "-C", str(src_dir), f"BUILD={tmp}", *extra],
                             capture_output=True, text=True, timeout=180)  # fmt: skip
        log = res.stdout + res.stderr
        if res.returncode != 0:
            shutil.rmtree(tmp, ignore_errors=True)
            raise RuntimeError(f"{variant} build failed (make -C {src_dir}):\n{log}")
        (tmp / "build.log").write_text(log)
        shutil.rmtree(out, ignore_errors=True)
        os.replace(tmp, out)
    return out, log


@functools.lru_cache(maxsize=2)
def build(test_hooks: bool = False) -> Build:
    """Build firmware and harness into the cache (skipped when up to date; once per process).

    ``test_hooks`` builds the firmware with ``-DFUAV_TEST_HOOKS`` (message type 0x7E stalls the
    main loop, to check the AVR hardware watchdog; never flash that one).

    Raises
    ------
    McuSimUnavailable
        The tools are missing (see :func:`tools_available`).
    RuntimeError
        A build failed (the message carries make's output).
    """
    ok, why = tools_available()
    if not ok:
        raise McuSimUnavailable(why)
    extra = ["EXTRA_CFLAGS=-DFUAV_TEST_HOOKS"] if test_hooks else []
    fw_dir, fw_log = _cached_make(FIRMWARE_DIR, _FIRMWARE_SOURCES, "fw-test" if test_hooks else "fw", extra)
    hs_dir, _ = _cached_make(HARNESS_DIR, _HARNESS_SOURCES, "harness", [])
    return Build(fw_dir / "flatuav_servo.elf", fw_dir / "flatuav_servo.hex", hs_dir / "fuav_harness", fw_log)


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
        """Cycle of the first rising edge of ``pin`` at or after ``after``, or None."""
        for cyc, level in self.edges.get(pin, []):
            if level == 1 and cyc >= after:
                return cyc
        return None

    @property
    def last_cycle(self) -> int:
        """Largest cycle stamp in the trace (0 when empty)."""
        last = [ev[-1][0] for ev in self.edges.values() if ev] + [v[-1][0] for v in (self.rx, self.tx) if v]
        return max(last, default=0)


def parse_trace(path: Path) -> Trace:
    """Read a harness trace file (a line cut short by a hard kill is skipped)."""
    tr = Trace()
    for line in path.read_text(errors="replace").splitlines():
        parts = line.split()
        if len(parts) != 3:
            continue
        try:
            cyc, what, value = int(parts[0]), parts[1], parts[2]
            if what == "RX":
                tr.rx.append((cyc, int(value, 16)))
            elif what == "TX":
                tr.tx.append((cyc, int(value, 16)))
            else:
                tr.edges.setdefault(what, []).append((cyc, int(value)))
        except ValueError:
            continue
    return tr


class SimMcu:
    """The firmware running in simavr; ``pty`` is the serial device to open with pyserial.

    The firmware of ``firmware_bridge/firmware/`` and the small C harness of
    ``firmware_bridge/simavr_harness/`` are built with avr-gcc / cc into a cache directory outside the
    source tree (``$FLATUAV_CACHE_DIR``, else ``$XDG_CACHE_HOME/flatuav``, else ``~/.cache/flatuav``;
    ``mcu-sim/<variant>-<hash of the sources>``), skipped when that build exists. The harness runs the
    ELF on a simulated 16 MHz ATmega328P, bridges USART0 to a pseudo-terminal (simavr's ``uart_pty``)
    and records the servo pins' edges with cycle stamps; the host library
    (:class:`flatuav.firmware_bridge.serial_link.ServoLink`, pyserial) talks to it through the printed pty path
    exactly as it talks to a real MCU on ``/dev/ttyUSB0``.

    :func:`tools_available` says whether this machine can build and run it (and why not);
    :mod:`flatuav.firmware_bridge.mcu_playback` streams a schedule to it and measures the pins.

    Trace lines from the harness are ``<cycle> <what> <value>`` (16 cycles = 1 µs): pins B1 (OC1A,
    arm tilt), B2 (OC1B, arm yaw), D7 (gripper), D4 (safe-pose indicator) with levels 0/1, and RX/TX
    bytes on the UART. The harness runs in real-time mode (optionally slowed down) so the host's
    streaming and the firmware's 250 ms link watchdog see the same clock as the MCU; durations are
    measured in simulated cycles from the trace, so they do not depend on the slowdown.

    ``slowdown`` (>= 1, default :data:`SLOWDOWN`): simulated time runs that many times slower than
    the wall clock in real-time mode.
    """

    def __init__(self, workdir: Path, *, realtime: bool = True, timer_patch: bool = True,
                 ocr_patch: bool = True, test_hooks: bool = False, slowdown: float | None = None) -> None:
        b = build(test_hooks)
        self.trace_path = Path(workdir) / f"trace-{os.getpid()}-{id(self)}.txt"
        args = [str(b.harness), str(b.elf), str(self.trace_path)]
        slow = SLOWDOWN if slowdown is None else float(slowdown)
        self.slowdown = slow if realtime else 1.0
        if realtime:
            args += ["--slowdown", f"{max(1.0, slow):g}"]
        if not timer_patch:
            args.append("--no-timer-patch")
        if not ocr_patch:
            args.append("--no-ocr-patch")
        self.done_cycles: int | None = None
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
        """SIGKILL the harness now (the trace keeps what was flushed)."""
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
        try:
            for line in (self.proc.stdout.read() if self.proc.stdout else "").splitlines():
                if line.startswith("DONE cycles="):
                    self.done_cycles = int(line.split()[1].split("=")[1])
        except (OSError, ValueError):
            pass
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


__all__ = [
    "CYCLES_PER_US", "F_CPU_HZ", "PINS", "SLOWDOWN", "Build", "McuSimUnavailable", "SimMcu", "Trace", "build",
    "cache_root", "parse_trace", "periods_us", "tools_available", "widths_us",
]  # fmt: skip
