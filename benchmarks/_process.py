"""Whole-process timing shared by the start-up benchmarks (``bench_cli``, ``bench_info``)."""

from __future__ import annotations

import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def script(name: str, fallback: list[str]) -> list[str]:
    """The console script ``name`` beside this interpreter, else the equivalent ``python ...``."""
    path = Path(sys.executable).parent / name
    return [str(path)] if path.exists() else [sys.executable, *fallback]


def ulog_info(*args: str) -> list[str]:
    """argv of pyulog's ``ulog_info`` (the reference tool) with ``args``."""
    return [*script("ulog_info", ["-c", "import sys; from pyulog.info import main; "
                                        "sys.argv[0] = 'ulog_info'; sys.exit(main())"]), *args]


def time_once(argv: list[str], timeout_s: float = 300.0) -> tuple[float, float]:
    """Run ``argv`` once from a neutral folder (output discarded); (wall s, child CPU s)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    proc = subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                          timeout=timeout_s, cwd=tempfile.gettempdir())
    wall = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} failed: {proc.stderr.decode()[-1000:]}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def interleaved_medians(cmds: dict[str, list[str]], runs: int) -> dict[str, tuple[float, float]]:
    """Median (wall s, CPU s) of ``runs`` interleaved runs of each command (after one warm-up),
    so load changes hit every command alike."""
    for argv in cmds.values():  # warm the file cache and .pyc files
        time_once(argv)
    samples: dict[str, list[tuple[float, float]]] = {label: [] for label in cmds}
    for _ in range(runs):
        for label, argv in cmds.items():
            samples[label].append(time_once(argv))
    return {label: (statistics.median(w for w, _ in got), statistics.median(c for _, c in got))
            for label, got in samples.items()}


def heavy_imports(cli_args: list[str], heavy: tuple[str, ...]) -> list[str]:
    """Which of ``heavy`` a whole ``flatuav <cli_args>`` loads (run in a subprocess, output
    discarded)."""
    code = ("import contextlib, io, sys\nfrom flatuav.cli import main\n"
            f"with contextlib.redirect_stdout(io.StringIO()):\n    main({cli_args!r})\n"
            f"print(' '.join(m for m in {heavy!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300, cwd=tempfile.gettempdir())
    if out.returncode != 0:
        raise RuntimeError(out.stderr[-1000:])
    return out.stdout.split()
