"""Starting and stopping PX4 SITL (``flatuav hil --px4``, the real-PX4 tests, the demo): ``bin/px4 -w
WORKDIR -i N -d etc`` as PX4's ``Tools/simulation/sitl_multiple_run.sh``, with ``PX4_SYS_AUTOSTART``
(10016 none_iris: simulator_mavlink on TCP 4560 + N; 10040 SIH); every port on 127.0.0.1, + N."""

from __future__ import annotations

import contextlib
import os
import re
import signal
import socket
import subprocess
import tempfile
import time
from pathlib import Path

from flatuav.errors import InputError, VehicleError

BUILD = Path("build") / "px4_sitl_default"
#: Environment variable naming a ``px4_sitl_default`` build folder (tests, ``make demo-px4``).
PX4_BUILD_ENV = "FLATUAV_PX4_BUILD"
API_PORT = 14540  # + N: PX4's onboard/API link sends here (etc/init.d-posix/px4-rc.mavlink)
READY_TEXT = "Ready for takeoff!"  # commander's health report once it may arm


def px4_build_dir(px4_dir: Path) -> Path:
    """The ``px4_sitl_default`` folder (holding ``bin/px4`` and ``etc``) of a PX4-Autopilot tree
    or of a build folder itself; InputError naming what is missing."""
    root = Path(px4_dir).expanduser()
    if not root.is_dir():
        raise InputError(f"{root}: PX4 not found (no such directory; pass a px4_sitl_default "
                         f"build folder or the PX4-Autopilot source tree)")
    if (root / "bin" / "px4").is_file():
        return root
    if not (root / BUILD / "bin" / "px4").is_file():
        raise InputError(f"{root}: PX4 not found: {root / BUILD / 'bin' / 'px4'} is missing (build "
                         f"it with 'make px4_sitl_default' in {root})")
    return root / BUILD


def px4_binary(px4_dir: Path) -> Path:
    """The SITL binary of a PX4 build folder or PX4-Autopilot tree; InputError when missing."""
    binary = px4_build_dir(px4_dir) / "bin" / "px4"
    if not os.access(binary, os.X_OK):
        raise InputError(f"{binary}: PX4 binary is not executable")
    return binary


def _port_free(port: int, kind: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_instance(first: int = 1, last: int = 60) -> int:
    """An instance number N whose lock socket ``/tmp/px4-sock-N`` is absent and whose main ports
    (UDP 14540+N, 14580+N, 18570+N; TCP 4560+N) are free on 127.0.0.1, so that several PX4s (and
    several test runs) can share a machine."""
    for n in range(first, last + 1):
        if Path(f"/tmp/px4-sock-{n}").exists():
            continue
        if all(_port_free(p, socket.SOCK_DGRAM) for p in (API_PORT + n, 14580 + n, 18570 + n)) \
                and _port_free(4560 + n, socket.SOCK_STREAM):
            return n
    raise VehicleError(f"no free PX4 instance number in {first}..{last} (ports or /tmp/px4-sock-N taken)")


class Px4Process:
    """A PX4 SITL instance started in its own working folder; a context manager that always stops it.

    Parameters
    ----------
    px4_dir:
        A ``px4_sitl_default`` build folder or a PX4-Autopilot tree.
    instance:
        PX4's ``-i N``: every port shifted by N, lock socket ``/tmp/px4-sock-N``.
    hil_port:
        TCP port of our simulator (exported as ``FLATUAV_HIL_PORT`` for stand-ins).
    autostart:
        ``PX4_SYS_AUTOSTART`` airframe (10016 none_iris, 10040 SIH quadrotor).
    workdir:
        Working folder (PX4 writes ``eeprom/``, ``log/``, ``dataman`` there); default a fresh
        temporary folder ``flatuav-px4-N-*``.
    """

    def __init__(self, px4_dir: Path, instance: int, hil_port: int | None = None, autostart: int = 10016,
                 extra_env: dict[str, str] | None = None, workdir: Path | None = None) -> None:  # fmt: skip
        self.binary = px4_binary(px4_dir)
        self.instance = int(instance)
        self.etc = Path(os.path.abspath(self.binary.parent.parent / "etc"))  # PX4 chdirs to -w first
        if workdir is None:
            self.workdir = Path(tempfile.mkdtemp(prefix=f"flatuav-px4-{instance}-"))
        else:
            self.workdir = Path(workdir)
            self.workdir.mkdir(parents=True, exist_ok=True)
        run_binary = self._link_commands()
        env = dict(os.environ)
        env.update({"PX4_SYS_AUTOSTART": str(autostart), "HOME": str(self.workdir)})
        if autostart == 10016:
            env["PX4_SIM_MODEL"] = "none_iris"
        if hil_port is not None:
            env["FLATUAV_HIL_PORT"] = str(hil_port)
        env.update(extra_env or {})
        self.log_path = self.workdir / "out.log"
        self._log = self.log_path.open("wb")
        self.started_s = time.monotonic()
        self.proc = subprocess.Popen(
            [str(run_binary), "-w", str(self.workdir), "-i", str(self.instance), "-d", str(self.etc)],
            cwd=self.workdir, env=env, stdout=self._log, stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL, start_new_session=True)  # fmt: skip

    def _link_commands(self) -> Path:
        """A private ``bin/`` of symlinks: PX4's startup script runs module commands (``px4-param``
        ...) that must be symlinks to ``px4`` (platforms/posix/src/px4/common/main.cpp picks client
        mode from argv[0] and puts argv[0]'s folder on PATH); a build copied without symlinks has
        them as small text files, so they are made here, next to a link to the binary."""
        bin_dir = self.workdir / "bin"
        bin_dir.mkdir(exist_ok=True)
        link = bin_dir / "px4"
        if not link.exists():
            link.symlink_to(self.binary.resolve())
        for cmd in self.binary.parent.glob("px4-*"):
            target = bin_dir / cmd.name
            if not target.exists():
                target.symlink_to(cmd.resolve() if cmd.suffix == ".sh" else Path("px4"))
        return link

    @property
    def mavsdk_url(self) -> str:
        """MAVSDK URL of PX4's API link (loopback): ``udpin://127.0.0.1:14540+N``."""
        return f"udpin://127.0.0.1:{API_PORT + self.instance}"

    def poll(self) -> int | None:
        return self.proc.poll()

    def output(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def tail(self, lines: int = 8) -> str:
        return "\n".join(self.output().splitlines()[-lines:])

    def wait_for_output(self, text: str, timeout_s: float) -> None:
        """Wait until PX4 printed ``text``; VehicleError (with its last lines) when it exits or the
        time runs out."""
        deadline = time.monotonic() + timeout_s
        while text not in self.output():
            if self.poll() is not None:
                raise VehicleError(f"PX4 exited with code {self.poll()} before '{text}'; last output:\n{self.tail()}")
            if time.monotonic() > deadline:
                raise VehicleError(f"PX4 did not print '{text}' within {timeout_s:g} s; last output:\n{self.tail()}")
            time.sleep(0.2)

    def wait_ready(self, timeout_s: float = 60.0) -> float:
        """Wait for commander's "Ready for takeoff!" (SIH: ~8-10 s); returns seconds since start."""
        self.wait_for_output(READY_TEXT, timeout_s)
        return time.monotonic() - self.started_s

    def ulogs(self) -> list[Path]:
        """The ULogs PX4 wrote (``log/<date>/<time>.ulg`` in the working folder), oldest first."""
        return sorted((self.workdir / "log").glob("*/*.ulg"), key=lambda p: p.stat().st_mtime)

    def ulog_closed(self) -> bool:
        """True once the logger printed that it closed its file (at disarm, SDLOG_MODE 0)."""
        return bool(re.search(r"\[logger\] closed logfile", self.output()))

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """SIGINT (PX4's clean shutdown: main.cpp handles SIGINT and SIGTERM alike; stand-ins write
        their report on it), SIGKILL after ``timeout_s``, then
        remove the lock socket ``/tmp/px4-sock-N`` a killed PX4 leaves behind."""
        if self.proc.poll() is None:
            try:
                self.proc.send_signal(signal.SIGINT)
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.proc.pid, signal.SIGKILL)  # module clients started by its rcS
        with contextlib.suppress(FileNotFoundError):
            Path(f"/tmp/px4-sock-{self.instance}").unlink()
        if not self._log.closed:
            self._log.close()
        return self.proc.returncode

    def kill(self) -> None:
        """SIGKILL now (a vehicle that vanishes: fault tests); :meth:`stop` still cleans up."""
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()

    def __enter__(self) -> Px4Process:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
