"""The logs package's shape: readers depend on the FlightLog leaf, never on the open_log factory;
``flatuav info`` of a small ULog loads no pandas/numba; the plain-Python and numba-compiled ULog
kernels find the same messages, events and bytes."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flatuav.logs import ulog_scan
from flatuav.logs.ulog_file import UlogFile

LOGS_DIR = Path(__file__).resolve().parents[2] / "logs"
READERS = ("ulog_log", "mcap_log", "tlog")


def _local_imports(module: str) -> set[str]:
    """Modules of flatuav.logs that ``logs/<module>.py`` imports (relative or absolute)."""
    tree = ast.parse((LOGS_DIR / f"{module}.py").read_text(encoding="utf-8"))
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level == 1:
                names = [node.module] if node.module else [a.name for a in node.names]
                found.update(n.split(".")[0] for n in names)
            elif node.module and node.module.startswith("flatuav.logs."):
                found.add(node.module.split(".")[2])
            elif node.module == "flatuav.logs":
                found.add("__init__")
        elif isinstance(node, ast.Import):
            found.update(a.name.split(".")[2] for a in node.names
                         if a.name.startswith("flatuav.logs."))
    return {m for m in found if (LOGS_DIR / f"{m}.py").exists()}


def test_readers_reach_the_leaf_not_the_factory() -> None:
    for reader in READERS:
        seen, todo = set(), [reader]
        while todo:
            module = todo.pop()
            if module not in seen:
                seen.add(module)
                todo.extend(_local_imports(module))
        assert "flight_log" in seen, reader
        assert not {"reader", "__init__"} & seen, f"{reader} imports the factory: {sorted(seen)}"
    assert set(READERS) <= _local_imports("reader")  # the factory imports the readers


def test_info_of_a_small_ulog_loads_no_pandas_or_numba(sample_data) -> None:
    log = sample_data / "ulog" / "foxmcap__test_ulog.ulg"
    code = ("import contextlib, io, sys\nfrom pathlib import Path\n"
            "from flatuav.logs.info_cli import info\n"
            "with contextlib.redirect_stdout(io.StringIO()) as out:\n"
            f"    info(Path({str(log)!r}))\n"
            "assert 'vehicle_attitude' in out.getvalue()\n"
            "print(' '.join(m for m in ('pandas', 'numba', 'scipy', 'matplotlib') "
            "if m in sys.modules))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == []


def _index(path: Path, salvage: bool = True) -> tuple:
    log = UlogFile(path, salvage=salvage)
    return ([(d.name, d.multi_id, d.offsets.tolist(), d.timestamps.tolist()) for d in log.datasets],
            [str(p) for p in log.problems], log.ulog.changed_parameters)


@pytest.mark.parametrize("name", ["foxmcap__test_ulog.ulg", "pyulog__sample_2016_orig.ulg",
                                  "pyulog__sample_appended_multiple.ulg",
                                  # a 711 kB run of corrupt headers after the sync searches ended
                                  "pxrs__corrupt_actuator_armed_wrong_size.ulg",
                                  "pxrs__corrupt_format_not_utf8.ulg"])
@pytest.mark.parametrize("salvage", [False, True])
def test_plain_and_compiled_kernels_index_alike(sample_data, monkeypatch, name, salvage) -> None:
    path = sample_data / "ulog" / name
    plain = _index(path, salvage)
    monkeypatch.setattr(ulog_scan, "RESUME_STEPS", 2)  # the clean walk takes over after each header
    assert _index(path, salvage) == plain
    monkeypatch.setattr(ulog_scan, "PLAIN_MAX_STEPS", 0)  # the compiled walk does it all
    assert _index(path, salvage) == plain
    monkeypatch.setattr(ulog_scan, "PLAIN_MAX_STEPS", 2)  # the plain walk gives up at once
    assert _index(path, salvage) == plain


@pytest.mark.parametrize("name", ["pyulog__sample_2016_orig.ulg", "px4sih__mission_offboard.ulg",
                                  "pxrs__corrupt_actuator_armed_wrong_size.ulg",
                                  # long chains of false candidates: the chunk walked in Python
                                  "pxrs__corrupt_format_not_utf8.ulg"])
def test_python_and_numpy_clean_walks_index_alike(sample_data, monkeypatch, name) -> None:
    path = sample_data / "ulog" / name
    monkeypatch.setattr(ulog_scan, "CLEAN_PYTHON_HEADERS", 1 << 40)  # plain Python only
    python = _index(path)
    monkeypatch.setattr(ulog_scan, "CLEAN_PYTHON_HEADERS", 0)  # numpy only, in small chunks
    monkeypatch.setattr(ulog_scan, "CLEAN_CHUNK_BYTES", 4096)
    monkeypatch.setattr(ulog_scan, "CLEAN_CHUNK_MAX_BYTES", 16384)
    assert _index(path) == python


def _clean_headers(buf: np.ndarray, pos: int, end_of_data: int) -> tuple[list[int], int]:
    """The clean run from ``pos``, one header at a time: known type, payload ending by
    ``end_of_data``, a ``D`` of at least 2 bytes."""
    found = []
    while pos + 3 <= end_of_data:
        size, kind = int(buf[pos]) | (int(buf[pos + 1]) << 8), int(buf[pos + 2])
        if (not ulog_scan.KNOWN_DATA_TYPES[kind] or pos + 3 + size > end_of_data
                or (kind == ord("D") and size < 2)):
            break
        found.append(pos)
        pos += 3 + size
    return found, pos


@pytest.mark.parametrize(("chunk", "rounds"), [(4096, 64), (1 << 18, 64), (1 << 18, 1)])
def test_numpy_clean_run_stops_where_one_header_at_a_time_does(monkeypatch, chunk, rounds) -> None:
    """Random bytes with runs of messages written in (types A..S, sizes 0..300): the vectorised
    run, from good and bad starts, to the file's end or an earlier one, finds the same headers
    and stops at the same offset as the one-header-at-a-time walk."""
    monkeypatch.setattr(ulog_scan, "CLEAN_CHUNK_BYTES", chunk)
    monkeypatch.setattr(ulog_scan, "CLEAN_CHUNK_MAX_BYTES", 4 * chunk)
    monkeypatch.setattr(ulog_scan, "CLEAN_MAX_ROUNDS", rounds)  # 1: chunks fall back to Python
    rng = np.random.default_rng(3)
    buf = rng.integers(0, 256, 300_000, dtype=np.uint8)
    pos, starts = 1000, []
    while pos < 299_000:  # runs of messages, with random bytes between them
        starts.append(pos)
        for _ in range(int(rng.integers(1, 800))):
            size = int(rng.integers(0, 300))
            if pos + 3 + size > 299_000:
                break
            buf[pos:pos + 3] = [size & 0xFF, size >> 8, int(rng.choice(list(b"DDDDDAILOPS")))]
            pos += 3 + size
        pos += int(rng.integers(1, 50))
    for start in [*starts[:20], *rng.integers(0, 300_000, 20).tolist()]:
        for end_of_data in (300_000, int(rng.integers(start + 1, 300_001))):
            want, want_stop = _clean_headers(buf, start, end_of_data)
            got, got_stop = ulog_scan.clean_run(buf, start, end_of_data)
            assert (got.tolist(), got_stop) == (want, want_stop), (start, end_of_data)
    assert max(len(_clean_headers(buf, s, 300_000)[0]) for s in starts) > 200  # long runs too


def test_plain_and_compiled_gathers_agree(monkeypatch) -> None:
    rng = np.random.default_rng(7)
    buf = rng.integers(0, 256, 10_000, dtype=np.uint8)
    starts = np.sort(rng.integers(0, 9_000, 300)).astype(np.int64)
    sizes = rng.integers(0, 40, 300).astype(np.int64)
    total = int(sizes.sum())

    def gathers() -> list[np.ndarray]:
        return [ulog_scan.gather_rows(buf, starts, 24), ulog_scan.gather_u16(buf, starts),
                ulog_scan.gather_u64(buf, starts),
                ulog_scan.gather_segments(buf, starts, sizes, total)]

    plain = gathers()
    monkeypatch.setattr(ulog_scan, "JIT_MIN_BYTES", 0)
    for got, want in zip(gathers(), plain, strict=True):
        assert got.dtype == want.dtype and np.array_equal(got, want)
