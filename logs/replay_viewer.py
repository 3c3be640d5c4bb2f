"""The real Rerun viewer, headless: Xvfb + Mesa's software Vulkan (lavapipe), driven over gRPC."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from flatuav.errors import FlatuavError

LAVAPIPE_ICD = "/usr/share/vulkan/icd.d/lvp_icd.x86_64.json"


def viewer_executable() -> Path:
    """The viewer binary inside rerun-sdk (``bin/rerun`` is a wrapper that forks it)."""
    import rerun_cli

    return Path(rerun_cli.__file__).with_name("rerun")


def free_port() -> int:
    """A free TCP port on 127.0.0.1."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _stop(process: subprocess.Popen | None) -> None:
    if process is None or process.poll() is not None:
        return
    process.terminate()
    try:
        process.wait(timeout=10)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait(timeout=10)


def _start_xvfb(width: int, height: int) -> tuple[subprocess.Popen, str]:
    if shutil.which("Xvfb") is None:
        raise FlatuavError("Xvfb not found: install it (apt-get install xvfb mesa-vulkan-drivers)")
    if not Path(LAVAPIPE_ICD).exists():
        raise FlatuavError(f"{LAVAPIPE_ICD} not found: install mesa-vulkan-drivers")
    read_fd, write_fd = os.pipe()
    process = subprocess.Popen(["Xvfb", "-displayfd", str(write_fd), "-screen", "0",
                                f"{width}x{height}x24", "-nolisten", "tcp"],
                               pass_fds=(write_fd,), stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
    os.close(write_fd)
    with os.fdopen(read_fd) as pipe:
        number = pipe.readline().strip()
    if not number:
        _stop(process)
        raise FlatuavError("Xvfb did not start")
    return process, f":{number}"


@contextmanager
def headless_viewer(rrd: Path | None, width: int = 1600, height: int = 1000,
                    timeout_s: float = 90.0) -> Iterator:
    """A viewer showing ``rrd`` on a virtual display; yields a connected ``ViewerClient`` once the
    recording has loaded (``rrd`` None: once the viewer answers, waiting for a live stream to
    ``client.url``). The viewer and Xvfb are stopped when the block exits.

    Notes
    -----
    Starts the ``rerun`` binary rerun-sdk ships (``rerun_cli/rerun``) on 127.0.0.1 with an ``.rrd``,
    connects :class:`rerun.experimental.ViewerClient` and always stops both processes on exit. Used by
    ``flatuav replay --screenshot-to`` and the viewer tests.
    """
    from rerun.experimental import ViewerClient

    xvfb, display = _start_xvfb(width, height)
    viewer = None
    log = tempfile.TemporaryFile()
    try:
        port = free_port()
        env = dict(os.environ, DISPLAY=display, WGPU_BACKEND="vulkan",
                   VK_ICD_FILENAMES=LAVAPIPE_ICD)
        env.pop("WAYLAND_DISPLAY", None)
        viewer = subprocess.Popen([str(viewer_executable()), "--bind", "127.0.0.1", "--port",
                                   str(port), *([str(rrd)] if rrd is not None else [])],
                                  env=env, stdout=log, stderr=subprocess.STDOUT)
        client = _wait_loaded(ViewerClient, port, viewer, timeout_s, log, rrd is not None)
        yield client
    finally:
        _stop(viewer)
        _stop(xvfb)
        log.close()


def _wait_loaded(client_class, port: int, viewer: subprocess.Popen, timeout_s: float, log,
                 want_recording: bool = True):
    deadline = time.monotonic() + timeout_s
    last_error: Exception | None = None
    client = None
    while time.monotonic() < deadline:
        if viewer.poll() is not None:
            log.seek(0)
            tail = log.read().decode(errors="replace").strip().splitlines()[-3:]
            raise FlatuavError(f"rerun viewer exited ({viewer.returncode}): {' | '.join(tail)}")
        try:
            client = client or client_class(f"rerun+http://127.0.0.1:{port}/proxy")
            state = client.get_state()
            if not want_recording:
                return client
            if (state.recordings and not state.loading and state.views
                    and all(r.timelines for r in state.recordings)):
                return client
        except Exception as exc:  # the viewer is still starting  # noqa: BLE001
            last_error = exc
        time.sleep(0.5)
    raise FlatuavError(f"rerun viewer did not load within {timeout_s:.0f} s ({last_error})")


def vehicle_transform(client, entity: str = "/world/vehicle",
                      timeout_s: float = 20.0) -> np.ndarray | None:
    """The 4x4 parent-from-entity transform the viewer resolves at its time cursor, or None if it
    resolves none within ``timeout_s`` (the viewer builds its transform cache lazily, so the first
    query after loading may come back without it)."""
    deadline = time.monotonic() + timeout_s
    while True:
        graph = client.get_transform_graph(include_transforms=True)
        for edge in graph.get("edges", []):
            source = edge.get("source", {})
            if source.get("entity_path") == entity and "parent_from_child" in source:
                return np.asarray(source["parent_from_child"], dtype=np.float64)
        if time.monotonic() > deadline:
            return None
        time.sleep(0.5)


def viewer_state(client, tries: int = 4):
    """``client.get_state()`` with retries (a busy software-rendered viewer can miss the client's
    15 s deadline)."""
    for attempt in range(tries):
        try:
            return client.get_state()
        except TimeoutError:
            if attempt == tries - 1:
                raise
    return None


def save_screenshot(client, path: Path, view_id: str | None = None, tries: int = 3) -> None:
    """``client.save_screenshot`` with retries: a software-rendered frame on a loaded machine can
    outlast the client's 15 s deadline."""
    from flatuav.outputs import native_write_error

    for attempt in range(tries):
        try:
            client.save_screenshot(str(Path(path).resolve()), view_id=view_id)
            return
        except TimeoutError:
            if attempt == tries - 1:
                raise
        except ConnectionError as exc:  # the viewer could not write it: "... (os error 28)"
            raise native_write_error(exc, path) or exc from None


def screenshot(rrd: Path, out: Path, at_s: float | None = None, width: int = 1600,
               height: int = 1000) -> None:
    """Save the viewer's window showing ``rrd`` (time cursor at ``at_s`` s if given) as a PNG."""
    with headless_viewer(rrd, width, height) as client:
        if at_s is not None:
            client.set_time("time", duration=float(at_s), play_state="paused")
        vehicle_transform(client)  # the scene is drawn once the viewer resolves the pose
        save_screenshot(client, out)
