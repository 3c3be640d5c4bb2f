"""Starting PX4 SITL for the bridge (``flatuav hil --px4 PX4_AUTOPILOT_DIR``).

As PX4's ``Tools/simulation/sitl_multiple_run.sh`` does: ``build/px4_sitl_default/bin/px4 -i N -d
build/px4_sitl_default/etc`` run inside a fresh working folder, with ``PX4_SYS_AUTOSTART=10016``
(the ``none_iris`` airframe: simulator_mavlink connects over TCP to 4560 + N). ``FLATUAV_HIL_PORT``
is exported too (ignored by PX4; used by stand-ins that replace the binary in tests).
"""

from __future__ import annotations

import os
import signal
import subprocess
import tempfile
from pathlib import Path

from flatuav.errors import InputError

BUILD = Path("build") / "px4_sitl_default"


def px4_binary(px4_dir: Path) -> Path:
    """The SITL binary of a PX4-Autopilot tree; InputError naming what is missing."""
    root = Path(px4_dir)
    if not root.is_dir():
        raise InputError(f"{root}: PX4 not found (no such directory; pass the PX4-Autopilot "
                         f"source tree)")
    binary = root / BUILD / "bin" / "px4"
    if not binary.is_file():
        raise InputError(f"{root}: PX4 not found: {binary} is missing (build it with "
                         f"'make px4_sitl_default' in {root})")
    if not os.access(binary, os.X_OK):
        raise InputError(f"{binary}: PX4 binary is not executable")
    return binary


class Px4Process:
    """A PX4 SITL instance started in its own fresh working folder."""

    def __init__(self, px4_dir: Path, instance: int, hil_port: int, autostart: int = 10016,
                 extra_env: dict[str, str] | None = None) -> None:
        self.binary = px4_binary(px4_dir)
        self.etc = self.binary.parent.parent / "etc"
        self.workdir = Path(tempfile.mkdtemp(prefix=f"flatuav-px4-{instance}-"))
        env = dict(os.environ)
        env.update({"PX4_SYS_AUTOSTART": str(autostart), "PX4_SIM_MODEL": "none_iris",
                    "FLATUAV_HIL_PORT": str(hil_port)})
        env.update(extra_env or {})
        self.log_path = self.workdir / "out.log"
        self._log = self.log_path.open("wb")
        self.proc = subprocess.Popen(
            [str(self.binary), "-i", str(instance), "-d", str(self.etc)], cwd=self.workdir,
            env=env, stdout=self._log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            start_new_session=True)

    def poll(self) -> int | None:
        return self.proc.poll()

    def tail(self, lines: int = 8) -> str:
        try:
            text = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """SIGINT (PX4's clean shutdown), then SIGKILL after ``timeout_s``."""
        if self.proc.poll() is None:
            try:
                self.proc.send_signal(signal.SIGINT)
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()
        return self.proc.returncode
