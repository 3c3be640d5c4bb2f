"""Every subcommand that writes, walked through a file system that fills up (issue 21, part 4).

The writers are discovered: every subcommand of the ``flatuav`` app whose fault profile
(``faultkit.PROFILES``; ``test_faults_coverage`` makes every subcommand have one) names an output.
A new one (``campaign``) is walked as soon as it has its profile. Each case runs the command
in-process (``faultkit.run_in_process``) with every output it can write placed on a real tmpfs
mounted inside the test (and unmounted after it), or in a folder removed while it runs:

- ``full``: 0 bytes free (the first write fails: ENOSPC at write, or at the temporary's close);
- ``partial``: a few KiB free (some writes land, then ENOSPC: a streamed log is cut mid-run);
- ``late``: a loop-mounted ext4 image on a 4 MiB tmpfs (``write`` succeeds into the page cache,
  the device fails under it: ENOSPC first reported by ``fsync``, before the rename);
- ``folder-removed``: the output folder (on the ordinary disk) is removed as the command renames
  its first finished output into place (ENOENT at rename), or, for a streamed log, once it is
  published and being written (the writer is left with an unlinked file).

Asserted for each, beyond everything ``faultkit.problems`` checks (no traceback, one ``error:``
line and it is the last, inputs byte-identical, no ``.partial`` file, no output left that the
line does not name): exit 4, the line names the output and the system's reason; a streamed log
kept on a full disk (``sim``, ``hil``) is named as kept and reads back with ``flatuav info`` as an
incomplete recording closed by its recorder.

CI runs ``full`` for every writer and the other kinds for the commands in :data:`CI_DEEP`;
``FLATUAV_FAULT_SWEEP=1`` runs every kind for every writer. Mounting needs root (CI runs as root);
where ``mount`` is refused the cases skip, saying so.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

import faultkit  # noqa: E402

from flatuav.cli import app  # noqa: E402

COMMANDS = app.commands


@dataclass(frozen=True)
class FullFs:
    """How a writer is driven on a full disk, where its fault profile's good run does not fit."""

    #: the command line (faultkit tokens); None: the profile's, with every optional output added
    argv: list | None = None
    #: bytes free in the ``partial`` case: enough for the first writes, not for the whole
    partial_free: int = 24 << 10
    #: seconds the in-process run may take
    watchdog_s: float = 90.0
    #: outputs of the profile left out here (a headless viewer or Chromium costs seconds; the
    #: pipe they write through is tested by the replay and report cases that write it)
    skip_outputs: tuple[str, ...] = ()
    #: a peer the command needs to reach its writes: "standin" (PX4 stand-in for hil),
    #: "vehicle" (a built-in vehicle for upload)
    peer: str = ""
    #: outputs that are streamed recordings, kept (closed, marked incomplete) once published
    streamed: tuple[str, ...] = ()


_TCP = faultkit.Port("tcp")
FULLFS: dict[str, FullFs] = {
    "sim": FullFs(argv=["sim", "--lockstep", "--duration", "40", "--no-gcs", "--api-port", faultkit.Port("udp"),
                        "--api-remote", faultkit.Port("udp", remote=True), "--gcs-port", faultkit.Port("udp"),
                        "-o", faultkit.Out("sim.mcap")], partial_free=160 << 10, streamed=("sim.mcap",)),
    "hil": FullFs(argv=["hil", "--connect-timeout", "20", "--duration", "30", "--speed", "0", "--port", _TCP,
                        "-o", faultkit.Out("hil.mcap")], partial_free=160 << 10, peer="standin",
                  streamed=("hil.mcap",)),
    "upload": FullFs(argv=["upload", faultkit.In("plan", "PLAN.json"), "--connect", faultkit.Port("udp"),
                           "--timeout", "20", "--anchor", "vehicle", "--anchored-plan", faultkit.Out("anchored.json")],
                     peer="vehicle"),
    "replay": FullFs(skip_outputs=("--screenshot-to",), partial_free=200 << 10),
    "report": FullFs(skip_outputs=("--pdf",), partial_free=200 << 10),
    "paper-sim": FullFs(argv=["paper-sim", "--out", faultkit.Out("papersim", folder=True), "--no-logs",
                              "--plan", faultkit.In("plan", "PLAN.json")]),
    "demo": FullFs(argv=["demo", "--out", faultkit.Out("demo", folder=True), "--spec", faultkit.In("spec", "spec.toml"),
                         "--speed", "8"], partial_free=400 << 10, watchdog_s=240.0),
    "convert": FullFs(partial_free=64 << 10),
}

#: Writers whose partial / late / folder-removed cases run in CI too (each kind of output: a
#: streamed log, a library's file through a pipe, a multi-file set, an MCAP written whole).
CI_DEEP = frozenset({"sim", "convert", "replay", "export"})
KINDS = ("full", "partial", "late", "folder-removed")


def writers() -> list[str]:
    """Subcommands whose profile writes at least one output file or folder."""
    return sorted(name for name in COMMANDS
                  if any(isinstance(t, faultkit.Out) for t in faultkit.path_params(faultkit.PROFILES[name]).values()))


def fullfs_argv(name: str) -> list:
    """The command line of ``name`` with every output it can write (see :class:`FullFs`)."""
    spec = FULLFS.get(name, FullFs())
    if spec.argv is not None:
        return list(spec.argv)
    profile = faultkit.PROFILES[name]
    argv = list(profile.argv)
    for opt, tok in profile.extra_paths.items():
        if isinstance(tok, faultkit.Out) and opt not in spec.skip_outputs and opt not in argv:
            argv += [opt, tok]
    return argv


def cases() -> list[tuple[str, str]]:
    found = []
    for name in writers():
        for kind in KINDS:
            if kind == "full" or faultkit.SWEEP or name in CI_DEEP:
                found.append((name, kind))
    return found


CASES = cases()


# ----------------------------------------------------------------------------------------------
# file systems that fill up
# ----------------------------------------------------------------------------------------------

def _run(*cmd: str) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, check=False)


def _unmount(path: Path) -> None:
    if _run("umount", str(path)).returncode != 0:
        _run("umount", "-l", str(path))


class FillingFs:
    """A file system mounted at ``path`` for one case, unmounted by :meth:`close`."""

    def __init__(self, path: Path, kind: str, free_bytes: int) -> None:
        self.path, self.kind, self.mounts, self.loop = path, kind, [], None
        path.mkdir()
        if kind == "late":
            backing = path.parent.with_name(path.parent.name + "-backing")  # outside the case folder
            backing.mkdir()
            self._mount(backing, "size=4m")
            image = backing / "disk.img"
            _run("truncate", "-s", "64M", str(image))
            # no journal: its commit would fail on the full device first and turn the file
            # system read-only, where no temporary can be removed any more
            made = _run("mkfs.ext4", "-q", "-F", "-O", "^has_journal", str(image))
            if made.returncode != 0:
                self.close()
                pytest.skip(f"mkfs.ext4 failed: {made.stderr.strip()}")
            room = os.statvfs(backing)
            left = room.f_bavail * room.f_frsize - free_bytes  # the device can take free_bytes more
            (backing / "filler").write_bytes(b"\0" * max(0, left))
            loop = _run("losetup", "-f", "--show", str(image))
            if loop.returncode != 0:
                self.close()
                pytest.skip(f"no loop device for the late-failure case: {loop.stderr.strip()}")
            self.loop = loop.stdout.strip()
            self._mount(path, "errors=continue", fstype="ext4", source=self.loop)
        else:
            pages = max(1, -(-free_bytes // 4096))
            self._mount(path, f"size={pages * 4096 if free_bytes else 4096}")
            if not free_bytes:  # one page, taken: nothing free
                (path / "filler").write_bytes(b"\0" * 4096)

    def _mount(self, where: Path, options: str, fstype: str = "tmpfs", source: str = "tmpfs") -> None:
        done = _run("mount", "-t", fstype, "-o", options, source, str(where))
        if done.returncode != 0:
            self.close()
            pytest.skip(f"cannot mount a {fstype} here ({done.stderr.strip() or 'mount refused'}): "
                        "the full-disk cases need root and mount(2)")
        self.mounts.append(where)

    def close(self) -> None:
        for where in reversed(self.mounts):
            _unmount(where)
        self.mounts = []
        if self.loop:
            _run("losetup", "-d", self.loop)
            self.loop = None


class FolderRemover:
    """Removes ``folder`` while the command runs; :attr:`removed` says whether it did.

    ``at="rename"``: at the moment the command renames its first finished temporary in it into
    place (``os.replace`` raises the ``os.rename`` audit event before the system call; a hook of
    this test process removes the folder there): ENOENT at rename, deterministic however fast the
    command is. ``at="published"``: a thread removes it once ``published`` exists (a streamed log
    renamed into place, still being written: the writer is left with an unlinked file).
    """

    _active: list[FolderRemover] = []
    _hooked = False

    def __init__(self, folder: Path, at: str = "rename", published: Path | None = None) -> None:
        self.folder, self.at, self.published, self.removed = folder, at, published, False
        self._stop = threading.Event()
        self._thread = None
        if at == "rename":
            if not FolderRemover._hooked:
                sys.addaudithook(FolderRemover._on_audit)
                FolderRemover._hooked = True
            FolderRemover._active.append(self)
        else:
            self._thread = threading.Thread(target=self._watch, daemon=True)
            self._thread.start()

    @staticmethod
    def _on_audit(event: str, args: tuple) -> None:
        if event != "os.rename" or not FolderRemover._active:
            return
        remover = FolderRemover._active[0]
        source = os.fsdecode(args[0]) if isinstance(args[0], str | bytes | os.PathLike) else ""
        if ".partial" in source and remover.folder in Path(os.path.abspath(source)).parents:
            FolderRemover._active.clear()
            shutil.rmtree(remover.folder, ignore_errors=True)
            remover.removed = True

    def _watch(self) -> None:
        while not self._stop.is_set():
            if self.published is not None and self.published.exists():
                time.sleep(0.3)  # a few flushes in
                shutil.rmtree(self.folder, ignore_errors=True)
                self.removed = True
                return
            time.sleep(0.005)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5)
        if self in FolderRemover._active:
            FolderRemover._active.remove(self)


# ----------------------------------------------------------------------------------------------
# peers
# ----------------------------------------------------------------------------------------------

def _port_after(argv: list[str], flag: str) -> int:
    value = argv[argv.index(flag) + 1]
    return int(value.rsplit(":", 1)[-1])


def start_peer(kind: str, argv: list[str]):
    """What the command talks to, started before it; returns a closer."""
    if kind == "standin":
        from flatuav.hil.bridge.standin import Px4StandIn

        port = _port_after(argv, "--port")
        standin = Px4StandIn("127.0.0.1", port)
        done = threading.Event()

        def fly() -> None:
            try:
                while not faultkit.port_in_use("tcp", port):  # the bridge listens once its log is open
                    if done.wait(0.02):
                        return
                standin.connect(timeout_s=5.0)
                standin.run(60.0)
            except Exception:  # noqa: BLE001 - the bridge stopping mid-run ends the stand-in
                pass
            finally:
                if standin.sock is not None:
                    standin.sock.close()

        thread = threading.Thread(target=fly, daemon=True)
        thread.start()

        def stop() -> None:
            done.set()
            thread.join(10)
        return stop
    if kind == "vehicle":
        from flatuav.hil.vehicle.testing import start_vehicle

        vehicle = start_vehicle(_port_after(argv, "--connect"))
        return vehicle.stop
    return lambda: None


# ----------------------------------------------------------------------------------------------
# the cases
# ----------------------------------------------------------------------------------------------

REASONS = re.compile(r"No space left on device|Disk quota exceeded|Input/output error|Read-only file system|"
                     r"was removed while")


@pytest.mark.parametrize(("command", "kind"), CASES, ids=[f"{c}:{k}" for c, k in CASES])
def test_a_full_disk_is_exit_4_naming_the_output(command: str, kind: str, goods, tmp_path, capfd,
                                                 monkeypatch) -> None:
    spec = FULLFS.get(command, FullFs())
    place = "gone" if kind == "folder-removed" else "fs"
    argv = [faultkit.Out(f"{place}/{t.name}", t.folder) if isinstance(t, faultkit.Out) else t
            for t in fullfs_argv(command)]
    case = faultkit.Case(id=f"{command}:fullfs:{kind}", command=command, family="output", argv=argv,
                         expect="error", may_run_long=False)
    monkeypatch.chdir(tmp_path)
    fs = remover = None
    if kind != "folder-removed":
        fs = FillingFs(tmp_path / place, kind, spec.partial_free if kind == "partial" else 0)
    try:
        prep = faultkit.prepare(case, goods, tmp_path)
        stop_peer = start_peer(spec.peer, prep.argv)
        if kind == "folder-removed":  # made after the snapshot of what exists before the run
            (tmp_path / place).mkdir()
            remover = (FolderRemover(tmp_path / place, "published", tmp_path / place / spec.streamed[0])
                       if spec.streamed else FolderRemover(tmp_path / place))
        try:
            outcome = faultkit.run_in_process(prep.argv, capfd, spec.watchdog_s)
        finally:
            stop_peer()
            for held in prep.keep_open:
                held.close() if hasattr(held, "close") else os.close(held)
            if remover is not None:
                remover.close()
        found = faultkit.problems(case, prep, outcome)
        line = faultkit.error_line(outcome.err)
        if outcome.code != 4:
            found.append(f"exit {outcome.code}, expected 4 (an output could not be written): {line[:200]}")
        outputs = [Path(str(t.name)).name for t in argv if isinstance(t, faultkit.Out)]
        if outcome.code == 4 and not REASONS.search(line):
            found.append(f"the error line does not give the system's reason: {line[:200]}")
        if outcome.code == 4 and not any(name in line for name in outputs):
            found.append(f"the error line names none of the outputs {outputs}: {line[:200]}")
        if kind == "folder-removed" and remover is not None and not remover.removed:
            found.append("the command created no temporary in its output folder (nothing to remove)")
        kept = [tmp_path / place / n for n in spec.streamed if (tmp_path / place / n).is_file()]
        for log in kept:
            found += _kept_log_problems(log, line, capfd)
        faultkit.record(case.id, case.family, prep.argv, outcome.code, outcome.seconds, line, found)
        assert not found, (f"flatuav {' '.join(prep.argv)}\n  exit {outcome.code} in {outcome.seconds:.1f} s; "
                           f"stderr: {line[:300]}\n  " + "\n  ".join(found))
    finally:
        if fs is not None:
            fs.close()


def _kept_log_problems(log: Path, line: str, capfd) -> list[str]:
    """A streamed log left on a full disk: named as kept, and a reader sees it incomplete."""
    found = []
    if "kept " not in line or log.name not in line[line.index("kept "):] or "marked incomplete" not in line:
        found.append(f"{log.name} is left but the error line does not say it was kept, marked incomplete")
    seen = faultkit.run_in_process(["info", str(log)], capfd, 30.0)
    text = " ".join(seen.out.split())
    if seen.code != 0:
        found.append(f"'flatuav info {log.name}' exits {seen.code}: {faultkit.error_line(seen.err)[:160]}")
    elif "incomplete recording (stopped by a write error" not in text or "closed by the recorder" not in text:
        found.append(f"'flatuav info {log.name}' does not show a recording closed after a write error: "
                     f"{text[:200]}")
    return found


def test_every_writer_is_walked_through_a_full_disk() -> None:
    """The discovery finds the commands the issue names (a new writer joins by its profile)."""
    assert {"plan", "export", "upload", "sim", "hil", "paper-sim", "convert", "replay", "report",
            "demo", "campaign"} <= set(writers())
    assert {c for c, k in CASES if k == "full"} == set(writers())
    assert "info" not in writers() and "servo" not in writers()  # they write no file
