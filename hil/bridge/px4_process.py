"""Starting and stopping PX4 SITL (``flatuav hil --px4``, the real-PX4 tests, the demo): ``bin/px4 -w
WORKDIR -i N -d etc`` as PX4's ``Tools/simulation/sitl_multiple_run.sh``, with ``PX4_SYS_AUTOSTART``
(10016 none_iris: simulator_mavlink on TCP 4560 + N; 10040 SIH); every port on 127.0.0.1, + N."""

from __future__ import annotations

import contextlib
import ctypes
import fcntl
import os
import re
import signal
import socket
import struct
import subprocess
import tempfile
import time
from collections.abc import Collection
from pathlib import Path

from flatuav.errors import InputError, VehicleError

BUILD = Path("build") / "px4_sitl_default"
#: Environment variable naming a ``px4_sitl_default`` build folder (tests, ``make demo-px4``).
PX4_BUILD_ENV = "FLATUAV_PX4_BUILD"
API_PORT = 14540  # + N: PX4's onboard/API link sends here (etc/init.d-posix/px4-rc.mavlink)
GCS_PORT = 14550  # PX4's GCS link sends here (mavlink_main.cpp's default remote port): QGroundControl
READY_TEXT = "Ready for takeoff!"  # commander's health report once it may arm
MAVLINK_SCRIPT = "px4-rc.mavlink"  # etc/init.d-posix: rcS sources it from PATH ("user defined ... can be in PATH")
#: ``name=$((BASE+px4_instance))`` port assignments of px4-rc.mavlink (PX4 v1.14)
_PORT_LINE = re.compile(r"^(\s*)(udp_\w+_port_\w+)=\$\(\((\d+)\+px4_instance\)\)\s*$")
#: the override that sends every instance above 9 to the same UDP 14549
_SHARED_PORT_LINE = re.compile(r"^\s*\[ \"\$px4_instance\" -gt 9 \] && udp_\w+=\d+")
_GCS_START = re.compile(r"^(mavlink start -x -u \$udp_gcs_port_local\b)(?!.*\s-o\s)")
#: a ``mavlink start`` / ``mavlink stream`` line and the port variable it names with ``-u``
_MAVLINK_LINE = re.compile(r"^\s*mavlink \w+ .*-u\s+\$(udp_\w+_port_local)\b")
PR_SET_PDEATHSIG = 1
#: PX4 SITL's MAVLink links (etc/init.d-posix/px4-rc.mavlink, v1.14) by flatuav's name for each, and
#: the prefix of its port variables (``<prefix>_local`` is the UDP port PX4 listens on, ``-u``):
#: ``gcs`` normal mode with the script's 50 Hz streams, sending to UDP 14550 (QGroundControl);
#: ``api`` onboard mode, the API/offboard link MAVSDK uses; ``payload`` onboard mode at 4000 B/s
#: for a camera; ``gimbal`` gimbal mode; ``sih`` only with PX4's own SIH simulator (its display).
MAVLINK_LINKS: dict[str, str] = {
    "gcs": "udp_gcs_port",
    "api": "udp_offboard_port",
    "payload": "udp_onboard_payload_port",
    "gimbal": "udp_onboard_gimbal_port",
    "sih": "udp_sihsim_port",
}
#: The links a flight flatuav drives itself starts (a campaign run, ``make demo-px4``, the
#: benchmarks, the tests): only the API link its MAVSDK pilot uses. A MAVLink link encodes and
#: sends its streams on PX4's clock whether or not anyone listens (see :func:`write_mavlink_script`),
#: so each link nobody uses costs CPU on every simulated second. ``flatuav hil --px4`` started by
#: hand keeps PX4's own four links and ports, so that QGroundControl finds PX4 as it always does.
FLIGHT_LINKS: tuple[str, ...] = ("api",)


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
    """True when ``port`` (UDP or TCP) can be bound on 127.0.0.1 as its user binds it: a TCP port
    with SO_REUSEADDR, as the bridge's listener (hil/bridge/server.py), so that the connections a
    finished run left in TIME_WAIT (60 s) do not take its instance, while a port someone listens
    on still does."""
    with socket.socket(socket.AF_INET, kind) as s:
        if kind == socket.SOCK_STREAM:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def api_link_ports(instance: int, mavlink_ports: dict[str, int] | None = None) -> tuple[int, int]:
    """(the UDP port PX4's API link listens on, the UDP port it sends to) for PX4 instance
    ``instance``: ``udp_offboard_port_local`` and ``udp_offboard_port_remote`` of
    ``px4-rc.mavlink``, from the run's own port map (:func:`mavlink_port_map`) when it has one,
    else PX4's 14580 + N and 14540 + N (14549 for every instance above 9)."""
    if mavlink_ports:
        return mavlink_ports["udp_offboard_port_local"], mavlink_ports["udp_offboard_port_remote"]
    return 14580 + instance, API_PORT + min(instance, 9)


def gcs_link_ports(instance: int, mavlink_ports: dict[str, int] | None = None) -> tuple[int, int]:
    """(the UDP port PX4's GCS link listens on, the UDP port it sends to) for PX4 instance
    ``instance``: ``udp_gcs_port_local`` of ``px4-rc.mavlink`` (18570 + N) and 14550, PX4's default
    remote port where QGroundControl listens (``mavlink start -u ... -o`` absent: mavlink_main.cpp),
    or the ports of the run's own map. A ground station elsewhere connects by sending to the first:
    PX4's receiver answers where a GCS link's first datagram came from (mavlink_receiver.cpp)."""
    if mavlink_ports and "udp_gcs_port_local" in mavlink_ports:
        return mavlink_ports["udp_gcs_port_local"], mavlink_ports["udp_gcs_port_remote"]
    return 18570 + instance, GCS_PORT


def free_udp_ports(count: int) -> list[int]:
    """``count`` distinct UDP ports on 127.0.0.1 that were free a moment ago (the kernel's choice:
    bound together at port 0, then released)."""
    socks = []
    try:
        for _ in range(count):
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            socks.append(sock)
            sock.bind(("127.0.0.1", 0))
        return [sock.getsockname()[1] for sock in socks]
    finally:
        for sock in socks:
            sock.close()


def link_of(variable: str) -> str | None:
    """The link (a key of :data:`MAVLINK_LINKS`) a port variable of ``px4-rc.mavlink`` belongs to
    (``udp_gcs_port_local`` -> ``"gcs"``); None for a variable of no known link."""
    for name, prefix in MAVLINK_LINKS.items():
        if variable.startswith(prefix + "_"):
            return name
    return None


def check_links(links: Collection[str]) -> tuple[str, ...]:
    """``links`` as a tuple in :data:`MAVLINK_LINKS` order; InputError naming an unknown one."""
    unknown = sorted(set(links) - set(MAVLINK_LINKS))
    if unknown:
        raise InputError(f"unknown PX4 MAVLink link(s) {', '.join(unknown)} "
                         f"(known: {', '.join(MAVLINK_LINKS)})")
    return tuple(name for name in MAVLINK_LINKS if name in set(links))


def mavlink_port_map(px4_dir: Path, links: Collection[str] | None = None) -> dict[str, int]:
    """A fresh port for every UDP port variable of the build's ``px4-rc.mavlink`` (PX4 v1.14:
    ``udp_offboard_port_local/remote``, ``udp_onboard_payload_port_*``, ``udp_onboard_gimbal_port_*``,
    ``udp_gcs_port_local``, ``udp_sihsim_port_*``) plus ``udp_gcs_port_remote`` (PX4 sends its GCS
    link to UDP 14550 unless told). ``udp_offboard_port_remote`` is where PX4 sends the API link: the
    MAVSDK side listens there.

    ``links`` (names of :data:`MAVLINK_LINKS`; None: every link): only the variables of these
    links get a port (the API link's always do: every flatuav client talks to PX4 through it)."""
    wanted = set(MAVLINK_LINKS) if links is None else set(check_links(links)) | {"api"}
    text = (px4_build_dir(px4_dir) / "etc" / "init.d-posix" / MAVLINK_SCRIPT).read_text()
    names = [m.group(2) for line in text.splitlines() if (m := _PORT_LINE.match(line))]
    if "udp_offboard_port_remote" not in names:
        raise InputError(f"{px4_dir}: its {MAVLINK_SCRIPT} sets no udp_offboard_port_remote "
                         f"(not PX4 v1.14's): cannot give PX4 a port map of its own")
    names.append("udp_gcs_port_remote")
    names = [name for name in names if link_of(name) in wanted]
    return dict(zip(names, free_udp_ports(len(names)), strict=True))


def write_mavlink_script(px4_dir: Path, bin_dir: Path, ports: dict[str, int] | None,
                         links: Collection[str] | None = None) -> Path:
    """The build's ``px4-rc.mavlink`` with the ports of ``ports`` (:func:`mavlink_port_map`) and
    only the links ``links``, in ``bin_dir``.

    PX4 puts its binary's folder first on PATH and rcS sources ``px4-rc.mavlink`` from PATH
    (``etc/init.d-posix/rcS``: "user defined mavlink streams for instances can be in PATH"), so
    this copy replaces the build's for one instance.

    Parameters
    ----------
    px4_dir:
        The PX4 build (its script is the template).
    bin_dir:
        The run's private ``bin/`` (:func:`link_commands`).
    ports:
        The run's own UDP ports; the instance > 9 rule that sends every API link to UDP 14549 is
        then dropped. None: PX4's own ports (``BASE + px4_instance``), lines as they are.
    links:
        Names of :data:`MAVLINK_LINKS` to start (None: every link of the script). The
        ``mavlink start`` and ``mavlink stream`` lines of the others (found by the port variable
        their ``-u`` names) are left out; the streams and modes of the links kept stay PX4's,
        line for line (MAVSDK sets its own rates on the API link).

    Notes
    -----
    Why a link nobody listens to costs CPU (``src/modules/mavlink/mavlink_main.cpp``, v1.14):
    each link is a thread whose ``task_main`` loop sleeps ``_main_loop_delay`` (``MAIN_LOOP_DELAY *
    1000 / datarate``, clamped to ``MAVLINK_MIN_INTERVAL``: about 1 kHz for the script's 4 MB/s
    and 400 kB/s links) with ``px4_usleep``, on the lockstep clock in SITL, and on every pass
    updates every stream of its mode (``configure_streams_to_default``: some 50 streams in
    onboard mode, ATTITUDE at 100 Hz, HIGHRES_IMU and GLOBAL_POSITION_INT at 50 Hz ...). On UDP
    ``get_free_tx_buf`` always answers 15000 bytes and ``send_finish`` calls ``sendto`` to the remote
    port (``init_udp`` sets it to 127.0.0.1 and ``-o``) whether a partner is there or not: no
    partner saves no encoding, so the work per simulated second is the same with or without a
    client, and a link nobody can reach (fresh ports) is pure cost.
    """
    keep = set(MAVLINK_LINKS) if links is None else set(check_links(links))
    lines = []
    source = px4_build_dir(px4_dir) / "etc" / "init.d-posix" / MAVLINK_SCRIPT
    for line in source.read_text().splitlines():
        if ports and _SHARED_PORT_LINE.match(line):
            continue
        if (m := _PORT_LINE.match(line)) is not None:
            if link_of(m.group(2)) not in keep:
                line = _left_out(line, link_of(m.group(2)))
            elif ports:
                line = f"{m.group(1)}{m.group(2)}={ports[m.group(2)]}"
        elif (m := _MAVLINK_LINE.match(line)) is not None:
            if link_of(m.group(1)) not in keep:
                line = _left_out(line, link_of(m.group(1)))
            if ports and (g := _GCS_START.match(line)) is not None:
                line = line.replace(g.group(1), f"{g.group(1)} -o {ports['udp_gcs_port_remote']}", 1)
        lines.append(line)
    what = "this run's own UDP ports" if ports else "PX4's own UDP ports"
    lines.insert(1, f"# flatuav: {source} with {what}, links: {', '.join(sorted(keep, key=list(MAVLINK_LINKS).index))}")
    out = bin_dir / MAVLINK_SCRIPT
    out.write_text("\n".join(lines) + "\n")
    return out


def _left_out(line: str, link: str | None) -> str:
    """What stands for a line of a link not started: a no-op ``:`` with its indent, so that a
    block left with nothing else (``if [ "$PX4_SIMULATOR" = "sihsim" ]; then ... fi``) stays
    valid shell."""
    indent = line[:len(line) - len(line.lstrip())]
    return f"{indent}: # flatuav: {link} link not started: {line.strip()}"


def link_commands(binary: Path, workdir: Path) -> Path:
    """A private ``bin/`` of symlinks in ``workdir``; returns its ``px4``.

    PX4's startup script runs module commands (``px4-param`` ...) that must be symlinks to ``px4``
    (platforms/posix/src/px4/common/main.cpp picks client mode from argv[0] and puts argv[0]'s
    folder first on PATH); a build copied without symlinks has them as small text files, so they
    are made here, next to a link to the binary. Being first on PATH, this folder is also where a
    run's own ``px4-rc.mavlink`` goes (:func:`write_mavlink_script`)."""
    bin_dir = workdir / "bin"
    bin_dir.mkdir(parents=True, exist_ok=True)
    link = bin_dir / "px4"
    if not link.exists():
        link.symlink_to(binary.resolve())
    for cmd in binary.parent.glob("px4-*"):
        target = bin_dir / cmd.name
        if not target.exists():
            target.symlink_to(cmd.resolve() if cmd.suffix == ".sh" else Path("px4"))
    return link


#: Where processes asking PX4 for its parameter list take turns (:func:`list_parameters`).
PARAMS_LOCK_PATH = Path("/tmp/flatuav-px4-params.lock")  # beside PX4's own /tmp/px4_lock-N
#: What PX4 prints when its instance belongs to another PX4 (platforms/posix/src/px4/common/main.cpp,
#: px4_daemon/server.cpp).
_INSTANCE_TAKEN = ("already running", "failed to set lock")
_SHOW_LINE = re.compile(r"^\s*[x+* ]*\s*([A-Za-z0-9_]+) \[-?\d+,\d+\] : (\S+)\s*$", re.M)


def list_parameters(px4_dir: Path, timeout_s: float = 60.0) -> dict[str, str]:
    """Every parameter of the build's firmware and its type (``"INT32"`` / ``"FLOAT"``), asked of
    the firmware itself.

    A PX4 started with a startup script of ``param show -a`` and ``shutdown`` (``-s``; no
    simulator, no airframe, about 0.05 s), in a temporary working folder, on a free instance from
    100 up; its ``param show`` prints the whole compiled parameter table, INT32 values as integers
    and FLOAT ones with ``%4.4f`` (src/systemcmds/param/param.cpp). The lock files a PX4 leaves
    after ``shutdown`` (``/tmp/px4-sock-N``, ``/tmp/px4_lock-N``) are removed when it made them.

    Several processes may ask at once (a campaign's workers do, each the first time): they take
    turns on :data:`PARAMS_LOCK_PATH` (``flock``), so two never pick the same free instance; a PX4
    of someone else's that took the instance meanwhile ("already running", "failed to set lock")
    makes it try the next one, and its lock files are left alone.
    """
    import fcntl

    binary = px4_binary(px4_dir)
    etc = Path(os.path.abspath(binary.parent.parent / "etc"))
    last = ""
    with tempfile.TemporaryDirectory(prefix="flatuav-px4-params-") as tmp, \
            open(PARAMS_LOCK_PATH, "a") as turn:
        work = Path(tmp)
        script = work / "params.sh"
        script.write_text("#!/bin/sh\n. px4-alias.sh\nparam show -a\nshutdown\n")
        run_binary = link_commands(binary, work)
        fcntl.flock(turn, fcntl.LOCK_EX)  # released when the file closes
        first = 100
        for _attempt in range(5):
            instance = free_instance(first, 250)
            first = instance + 1
            locks = [Path(f"/tmp/px4-sock-{instance}"), Path(f"/tmp/px4_lock-{instance}")]
            existed = {p for p in locks if p.exists()}
            taken = False
            try:
                done = subprocess.run(
                    [str(run_binary), "-d", "-w", str(work), "-s", str(script), "-i", str(instance), str(etc)],
                    cwd=work, env={**os.environ, "HOME": str(work)}, stdin=subprocess.DEVNULL,
                    capture_output=True, text=True, timeout=timeout_s, check=False)
                taken = any(text in done.stdout + done.stderr for text in _INSTANCE_TAKEN)
            finally:
                for p in locks:
                    if p not in existed and not taken:
                        p.unlink(missing_ok=True)
            names = {m.group(1): "FLOAT" if "." in m.group(2) else "INT32"
                     for m in _SHOW_LINE.finditer(done.stdout)}
            if names:
                return names
            last = (done.stdout + done.stderr).strip().splitlines()[-1:] or [f"exit {done.returncode}"]
            last = last[0]
            if not taken:
                break
    raise VehicleError(f"{px4_dir}: PX4 listed no parameters ({last})")


def sensor_fault_after_arming(px4_output: str) -> bool:
    """PX4 v1.14 SITL's own fault (seen in 1 of 2 fresh-clone CI runs): soon after arming, every
    interval-scheduled simulated sensor (baro, mag, GPS, battery; src/modules/simulation/
    sensor_*_sim, ScheduleOnInterval) stops publishing while the IMU and the estimator run on, so
    PX4 fails over to a blind landing ("Preflight Fail: No valid data from Baro 0"). Judged on
    PX4's console output: that line after "Armed by external command"."""
    after_arming = px4_output.partition("Armed by external command")[2]
    return "Preflight Fail: No valid data from" in after_arming


def _die_with_parent_thread() -> None:  # runs in the child between fork and exec
    libc = _LIBC
    if libc is not None:
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() == 1:  # the parent died before prctl: nobody will stop us
        os._exit(1)


_LIBC = None
with contextlib.suppress(OSError):
    _LIBC = ctypes.CDLL(None, use_errno=True)  # resolved before any fork


def instance_in_use(instance: int) -> bool:
    """True while a PX4 server runs as instance N.

    PX4's POSIX main (platforms/posix/src/px4/common/main.cpp, ``is_server_running``) takes an
    fcntl write lock on ``/tmp/px4_lock-N`` for as long as the server lives; the kernel drops it
    when the process dies, however it dies. The lock socket ``/tmp/px4-sock-N`` is no such proof:
    a killed PX4 leaves it behind and the next server on N replaces it. So the lock is asked
    (``F_GETLK``: nothing is taken, a PX4 starting at the same moment is not disturbed)."""
    path = Path(f"/tmp/px4_lock-{int(instance)}")
    try:
        fd = os.open(path, os.O_RDONLY)
    except FileNotFoundError:
        return False
    try:
        query = struct.pack(_FLOCK_FORMAT, fcntl.F_WRLCK, os.SEEK_SET, 0, 0, 0)
        answer = fcntl.fcntl(fd, fcntl.F_GETLK, query)
        return struct.unpack(_FLOCK_FORMAT, answer)[0] != fcntl.F_UNLCK
    finally:
        os.close(fd)


_FLOCK_FORMAT = "hh4xqqi4x"  # struct flock on Linux x86-64 and aarch64: type, whence, start, len, pid


def free_instance(first: int = 1, last: int = 60) -> int:
    """An instance number N no PX4 server holds (:func:`instance_in_use`) whose main ports
    (UDP 14540+N, 14580+N, 18570+N; TCP 4560+N) are free on 127.0.0.1, so that several PX4s (and
    several test runs) can share a machine. A lock socket ``/tmp/px4-sock-N`` a killed PX4 left
    behind does not take N."""
    for n in range(first, last + 1):
        if instance_in_use(n):
            continue
        if all(_port_free(p, socket.SOCK_DGRAM) for p in (API_PORT + n, 14580 + n, 18570 + n)) \
                and _port_free(4560 + n, socket.SOCK_STREAM):
            return n
    raise VehicleError(f"no free PX4 instance number in {first}..{last} (ports taken or a PX4 runs as N)")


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
    mavlink_ports:
        This instance's own UDP ports (:func:`mavlink_port_map`), written into its own copy of
        ``px4-rc.mavlink`` (:func:`write_mavlink_script`); None: PX4's (14540 + N ...; every
        instance above 9 sends its API link to 14549).
    mavlink_links:
        The MAVLink links PX4 starts (names of :data:`MAVLINK_LINKS`, e.g. :data:`FLIGHT_LINKS`),
        in a ``px4-rc.mavlink`` of its own; None: every link of the build's script.
    die_with_thread:
        PR_SET_PDEATHSIG(SIGKILL): the kernel kills PX4 when the thread that started it ends (with
        its process: a worker that dies takes its PX4 along). Start it from a thread that lives as
        long as the run.
    """

    def __init__(self, px4_dir: Path, instance: int, hil_port: int | None = None, autostart: int = 10016,
                 extra_env: dict[str, str] | None = None, workdir: Path | None = None,
                 mavlink_ports: dict[str, int] | None = None, die_with_thread: bool = False,
                 mavlink_links: Collection[str] | None = None) -> None:  # fmt: skip
        self.binary = px4_binary(px4_dir)
        self.instance = int(instance)
        self.etc = Path(os.path.abspath(self.binary.parent.parent / "etc"))  # PX4 chdirs to -w first
        if workdir is None:
            self.workdir = Path(tempfile.mkdtemp(prefix=f"flatuav-px4-{instance}-"))
        else:
            self.workdir = Path(workdir)
            self.workdir.mkdir(parents=True, exist_ok=True)
        run_binary = self._link_commands()
        self.mavlink_ports = dict(mavlink_ports) if mavlink_ports else None
        #: the links PX4 starts (every link of the build's script when None was asked for)
        self.mavlink_links = check_links(mavlink_links) if mavlink_links is not None else None
        if self.mavlink_ports or self.mavlink_links is not None:
            write_mavlink_script(px4_dir, run_binary.parent, self.mavlink_ports, self.mavlink_links)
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
            stdin=subprocess.DEVNULL, start_new_session=True,
            preexec_fn=_die_with_parent_thread if die_with_thread else None)  # fmt: skip

    def _link_commands(self) -> Path:
        return link_commands(self.binary, self.workdir)

    @property
    def api_port(self) -> int:
        """The UDP port PX4 sends its API link to (where MAVSDK listens)."""
        return api_link_ports(self.instance, self.mavlink_ports)[1]

    @property
    def gcs_link_ports(self) -> tuple[int, int] | None:
        """(the UDP port PX4's GCS link listens on, the UDP port it sends to), or None when this
        PX4 starts no GCS link: ``udp_gcs_port_local`` (18570 + N) and 14550 (PX4's default
        remote, where QGroundControl listens), or the ports of the run's own map."""
        if self.mavlink_links is not None and "gcs" not in self.mavlink_links:
            return None
        return gcs_link_ports(self.instance, self.mavlink_ports)

    @property
    def mavsdk_url(self) -> str:
        """MAVSDK URL of PX4's API link (loopback): ``udpin://127.0.0.1:14540+N`` (or its own)."""
        return f"udpin://127.0.0.1:{self.api_port}"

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
