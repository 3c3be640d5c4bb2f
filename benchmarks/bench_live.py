"""Benchmark the live replay's overhead: ``flatuav sim --lockstep`` real-time factor with and without
``--rerun --connect`` (streaming every recorder batch to a Rerun gRPC server).

The sim runs in a fresh process for ``DURATION_S`` simulated seconds, as fast as the CPU allows
(lockstep, no MAVLink client); the receiving end is ``rerun --serve-grpc`` (the viewer's server
without the window, so its rendering does not compete for the same 2 cores). Real-time factor =
simulated s / CPU s of the sim process (user + system, best of ``REPEATS``).

Run: ``.venv/bin/python -m benchmarks.run --only live --write BENCHMARKS.md``
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

DURATION_S = 30.0
REPEATS = 2
FLATUAV = str(Path(sys.executable).with_name("flatuav"))


def _free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _sim_cpu_s(out: Path, extra: list[str]) -> float:
    args = [FLATUAV, "sim", "--lockstep", "--duration", str(DURATION_S), "--no-gcs",
            "--api-port", "0", "--api-remote", f"127.0.0.1:{_free_port(socket.SOCK_DGRAM)}",
            "-o", str(out), *extra]
    process = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _pid, status, usage = os.wait4(process.pid, 0)
    process.returncode = os.waitstatus_to_exitcode(status)
    if process.returncode != 0:
        raise RuntimeError(f"flatuav sim exited {process.returncode}: {' '.join(args)}")
    return usage.ru_utime + usage.ru_stime


def run() -> str:
    from flatuav.logs.replay_viewer import viewer_executable

    port = _free_port()
    server = subprocess.Popen([str(viewer_executable()), "--serve-grpc", "--bind", "127.0.0.1",
                               "--port", str(port)], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    try:
        time.sleep(2.0)
        with tempfile.TemporaryDirectory() as tmp:
            plain = min(_sim_cpu_s(Path(tmp) / f"a{i}.mcap", []) for i in range(REPEATS))
            live = min(_sim_cpu_s(Path(tmp) / f"b{i}.mcap",
                                  ["--rerun", "--connect",
                                   f"rerun+http://127.0.0.1:{port}/proxy"])
                       for i in range(REPEATS))
    finally:
        server.terminate()
        try:
            server.wait(timeout=10)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()
    rows = [("`flatuav sim --lockstep`", plain), ("`flatuav sim --lockstep --rerun --connect URL`",
                                                  live)]
    lines = [
        f"`flatuav sim`, {DURATION_S:g} s simulated in lockstep (1 kHz physics, 50 Hz control and "
        "recording), CPU s of the sim process (best of "
        f"{REPEATS}); the live stream goes to `rerun --serve-grpc` on 127.0.0.1 (recorder batches "
        "every 0.5 s wall).",
        "",
        "| run | CPU s | real-time factor |",
        "|---|---:|---:|",
        *[f"| {name} | {cpu:.2f} | {DURATION_S / cpu:.1f}x |" for name, cpu in rows],
        "",
        f"Live-stream overhead: {100 * (live / plain - 1):+.0f} % CPU.",
    ]
    return "\n".join(lines)
