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
        body = module.run()
        body = f"## {name}\n\nMachine: {machine_line()}\n\n{body.strip()}"
        print(body, flush=True)
        text = _replace_section(text, name, body)
    if args.write:
        args.write.write_text(text)
        print(f"wrote {args.write}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
