"""Keep numba's on-disk caches (``cache=True``) consistent with the sources and the module names."""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from pathlib import Path

__all__ = ["drop_stale_numba_cache"]


def drop_stale_numba_cache(module_file: str, module_name: str,
                           depends_on: Iterable[str | Path] = ()) -> bool:
    """Delete the cached numba objects of one module when its sources or its name changed.

    Parameters
    ----------
    module_file:
        ``__file__`` of the compiled module.
    module_name:
        ``__name__`` of the compiled module (cached objects name it).
    depends_on:
        Other source files whose code numba inlines into this module's functions.

    Returns
    -------
    bool
        True when cached objects were removed. File errors (a read-only install) are ignored: numba
        then compiles in memory.

    Notes
    -----
    numba checks only the timestamp and size of the file defining a function, and its cached objects
    store the defining module's name: after an edit to an inlined dependency, or after a module was
    renamed (e.g. ``logs.ulog_scan`` became ``flatuav.logs.ulog_scan``), a cached object would be stale
    or fail to load (``No module named 'logs'``). Call :func:`drop_stale_numba_cache` at the top of each
    compiled module, before its ``@njit`` functions are defined.
    """
    source = Path(module_file).resolve()
    cache_dir = source.parent / "__pycache__"
    stamp = cache_dir / f"{source.stem}.flatuav-numba.sha256"
    removed = False
    try:
        digest = hashlib.sha256(module_name.encode())
        for path in (source, *(Path(p) for p in depends_on)):
            digest.update(Path(path).read_bytes())
        text = digest.hexdigest()
        if stamp.exists() and stamp.read_text().strip() == text:
            return False
        if cache_dir.is_dir():
            for cached in cache_dir.glob(f"{source.stem}.*.nb[ic]"):
                cached.unlink(missing_ok=True)
                removed = True
        cache_dir.mkdir(exist_ok=True)
        stamp.write_text(text)
    except OSError:
        pass
    return removed
