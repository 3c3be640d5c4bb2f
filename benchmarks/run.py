"""Run the benchmarks and (re)write BENCHMARKS.md.

Each ``benchmarks/bench_<name>.py`` exposes ``run() -> str`` returning a Markdown section (a table
comparing flatuav with the reference tool measured in the same run). This runner calls them and
writes the sections between ``<!-- bench:<name> -->`` markers, so ``--only`` refreshes one section
and leaves the others as they were.

Usage: ``python -m benchmarks.run [--only NAME ...] [--write BENCHMARKS.md]``
"""

from __future__ import annotations

import argparse
import importlib
import os
import platform
import re
import time
from pathlib import Path

BENCH_DIR = Path(__file__).resolve().parent


def available() -> list[str]:
    """Names of the benchmark modules (``bench_<name>.py``)."""
    return sorted(p.stem.removeprefix("bench_") for p in BENCH_DIR.glob("bench_*.py"))


def machine_line() -> str:
    """One line saying what machine the numbers came from."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (
        f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"{platform.system()} {platform.release()}, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}"
    )


def load_line(before: tuple[float, float, float], after: tuple[float, float, float]) -> str:
    """The load average (1 and 5 min) at the start and the end of a section, and whether the
    machine was busy: its figures are comparable to a quiet machine's only when it was not."""
    cores = os.cpu_count() or 1
    busy = max(before[0], after[0], before[1], after[1]) > 0.5 * cores
    return (f"load average {before[0]:.1f} (5 min {before[1]:.1f}) at the start, {after[0]:.1f} "
            f"(5 min {after[1]:.1f}) at the end on {cores} cores"
            + (": **measured under load** (other jobs on the cores; each figure's reference ran "
               "in the same run, so the ratios hold better than the absolute times)" if busy
               else ": quiet"))


def _replace_section(text: str, name: str, body: str) -> str:
    start, end = f"<!-- bench:{name} -->", f"<!-- /bench:{name} -->"
    block = f"{start}\n{body.strip()}\n{end}"
    pattern = re.compile(re.escape(start) + ".*?" + re.escape(end), re.S)
    if pattern.search(text):
        return pattern.sub(lambda _m: block, text)
    return text.rstrip() + "\n\n" + block + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", default=None, help="benchmark names to run")
    parser.add_argument("--write", type=Path, default=None, help="Markdown file to update")
    args = parser.parse_args(argv)
    names = args.only or available()
    header = (
        "# Benchmarks\n\nWritten by `make bench` (`python -m benchmarks.run`). Each section is one "
        "benchmark module in `benchmarks/`, with the reference tool measured in the same run.\n"
    )
    text = args.write.read_text() if args.write and args.write.exists() else header
    for name in names:
        module = importlib.import_module(f"benchmarks.bench_{name}")
        print(f"== bench {name}", flush=True)
        load_before = os.getloadavg()
        body = module.run()
        load = load_line(load_before, os.getloadavg())
        body = f"## {name}\n\nMachine: {machine_line()}; {load}\n\n{body.strip()}"
        print(body, flush=True)
        text = _replace_section(text, name, body)
    if args.write:
        args.write.write_text(text)
        print(f"wrote {args.write}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
