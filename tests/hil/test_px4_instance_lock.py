"""Which PX4 instance numbers are taken: by a live server's lock, not by the socket a killed one left.

A PX4 killed with SIGKILL cannot remove ``/tmp/px4-sock-N``; the fresh-clone CI machine kept
those across runs until every instance 1..9 looked taken and the PX4 flights failed to start
("no free PX4 instance in 1..9"). A real PX4 server is started here, asked about, killed, and
asked about again.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from flatuav.errors import VehicleError
from flatuav.hil.bridge.px4_process import free_instance, instance_in_use, link_commands, px4_binary

pytestmark = pytest.mark.realtime  # a real PX4 process on the wall clock: see tests/conftest.py


def test_a_killed_px4_leaves_its_socket_but_frees_its_instance(px4_build, tmp_path):
    binary = px4_binary(px4_build)
    etc = Path(os.path.abspath(binary.parent.parent / "etc"))
    script = tmp_path / "idle.sh"
    script.write_text("#!/bin/sh\n. px4-alias.sh\n")  # the server stays up after its script
    run_binary = link_commands(binary, tmp_path)
    instance = free_instance(150, 250)
    sock, lock = Path(f"/tmp/px4-sock-{instance}"), Path(f"/tmp/px4_lock-{instance}")
    px4 = subprocess.Popen([str(run_binary), "-d", "-w", str(tmp_path), "-s", str(script), "-i", str(instance),
                            str(etc)], cwd=tmp_path, env={**os.environ, "HOME": str(tmp_path)},
                           stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                           start_new_session=True)  # fmt: skip
    try:
        deadline = time.monotonic() + 30
        while not instance_in_use(instance):
            assert px4.poll() is None, f"PX4 exited {px4.returncode}"
            assert time.monotonic() < deadline, "PX4 never took its lock"
            time.sleep(0.05)
        assert sock.exists()
        with pytest.raises(VehicleError, match=f"no free PX4 instance number in {instance}..{instance}"):
            free_instance(instance, instance)
        assert free_instance(instance, instance + 1) == instance + 1 or instance_in_use(instance + 1)

        os.killpg(px4.pid, signal.SIGKILL)
        px4.wait(10)
        assert sock.exists()  # what a killed PX4 leaves behind ...
        assert not instance_in_use(instance)  # ... does not hold its instance
        assert free_instance(instance, instance) == instance
    finally:
        if px4.poll() is None:
            os.killpg(px4.pid, signal.SIGKILL)
            px4.wait(10)
        sock.unlink(missing_ok=True)
        lock.unlink(missing_ok=True)
