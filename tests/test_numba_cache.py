"""numba's cached objects are dropped when a compiled module's sources or its name change."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

from flatuav.numba_cache import drop_stale_numba_cache


def _cached(cache: Path) -> list[str]:
    return sorted(p.name for p in cache.glob("kern.*.nb[ic]"))


def test_cache_survives_a_rename_of_the_module(tmp_path: Path) -> None:
    """The real failure: a cache written under one module name, loaded under another."""
    for pkg in ("old_name", "new_name"):
        (tmp_path / pkg).mkdir()
        (tmp_path / pkg / "__init__.py").write_text("")
    body = textwrap.dedent('''
        import numba
        from flatuav.numba_cache import drop_stale_numba_cache
        drop_stale_numba_cache(__file__, __name__)

        @numba.njit(cache=True)
        def twice(x):
            return 2 * x
    ''')
    # one file on disk, imported as old_name.kern first, then (after a "rename") as new_name.kern
    (tmp_path / "old_name" / "kern.py").write_text(body)
    run = [sys.executable, "-c", "import {0}.kern as k; print(k.twice(21))"]
    first = subprocess.run([*run[:2], run[2].format("old_name")], cwd=tmp_path, capture_output=True,
                           text=True, timeout=120)
    assert first.stdout.strip() == "42", first.stderr
    (tmp_path / "old_name" / "kern.py").rename(tmp_path / "new_name" / "kern.py")
    (tmp_path / "old_name" / "__pycache__").rename(tmp_path / "new_name" / "__pycache__")
    second = subprocess.run([*run[:2], run[2].format("new_name")], cwd=tmp_path,
                            capture_output=True, text=True, timeout=120)
    assert second.returncode == 0 and second.stdout.strip() == "42", second.stderr[-500:]


def test_stamp_tracks_sources_name_and_dependencies(tmp_path: Path) -> None:
    module, dep = tmp_path / "kern.py", tmp_path / "dep.py"
    module.write_text("x = 1\n")
    dep.write_text("y = 1\n")
    cache = tmp_path / "__pycache__"
    cache.mkdir()

    def fake_objects() -> None:
        (cache / "kern.f-1.py311.nbi").write_bytes(b"index")
        (cache / "kern.f-1.py311.1.nbc").write_bytes(b"code")

    fake_objects()
    assert drop_stale_numba_cache(str(module), "pkg.kern", [dep])  # no stamp yet: dropped
    assert _cached(cache) == []
    fake_objects()
    assert not drop_stale_numba_cache(str(module), "pkg.kern", [dep])  # unchanged: kept
    assert len(_cached(cache)) == 2
    dep.write_text("y = 2\n")
    assert drop_stale_numba_cache(str(module), "pkg.kern", [dep])  # an inlined dependency changed
    fake_objects()
    assert drop_stale_numba_cache(str(module), "flatuav.pkg.kern", [dep])  # renamed
    assert _cached(cache) == []
