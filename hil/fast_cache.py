"""Keep numba's on-disk cache of the compiled plant/controller consistent with the sources.

numba's ``cache=True`` checks only the timestamp of the file defining each function, so a cached
:func:`flatuav.hil.fast_loop.run_closed_loop` would keep an inlined, stale copy of the controller after
``hil/controllers/core.py`` changed. :func:`invalidate_if_stale` hashes all the compiled sources
and removes the cached objects of these modules when the hash differs from the last one seen.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

HIL_DIR = Path(__file__).resolve().parent
COMPILED_SOURCES = (
    "model_generated.py", "fast_dynamics.py", "fast_loop.py", "controllers/core.py",
)  # fmt: skip


def sources_digest() -> str:
    """SHA-256 over the compiled modules' sources."""
    digest = hashlib.sha256()
    for rel in COMPILED_SOURCES:
        digest.update((HIL_DIR / rel).read_bytes())
    return digest.hexdigest()


def invalidate_if_stale() -> bool:
    """Delete stale numba cache files (``*.nbi``/``*.nbc``) of the compiled modules.

    Returns True when something was removed. Errors (read-only install) are ignored: numba then
    recompiles in memory.
    """
    removed = False
    try:
        digest = sources_digest()
        for rel in COMPILED_SOURCES:
            cache_dir = (HIL_DIR / rel).parent / "__pycache__"
            stamp = cache_dir / "flatuav_numba_sources.sha256"
            if stamp.exists() and stamp.read_text().strip() == digest:
                continue
            stem = Path(rel).stem
            if cache_dir.is_dir():
                for path in cache_dir.glob(f"{stem}.*.nb[ic]"):
                    path.unlink(missing_ok=True)
                    removed = True
        for rel in COMPILED_SOURCES:
            cache_dir = (HIL_DIR / rel).parent / "__pycache__"
            cache_dir.mkdir(exist_ok=True)
            (cache_dir / "flatuav_numba_sources.sha256").write_text(digest)
    except OSError:
        pass
    return removed


invalidate_if_stale()
