"""Drop stale numba caches of the compiled plant/controller before they compile."""

from __future__ import annotations

from pathlib import Path

from flatuav import frames
from flatuav.numba_cache import drop_stale_numba_cache

HIL_DIR = Path(__file__).resolve().parent
COMPILED_SOURCES = (
    "model_generated.py", "fast_dynamics.py", "fast_loop.py", "controllers/core.py",
    "bridge/step_kernel.py",
)  # fmt: skip
#: Sources outside this package that compiled functions inline (the bridge's kernel compiles the
#: plain-float rotations of :mod:`flatuav.frames`).
COMPILED_DEPENDENCIES = (Path(frames.__file__).resolve(),)


def invalidate_if_stale() -> bool:
    """Delete stale numba cache files of the compiled modules; True when something was removed.

    Notes
    -----
    The closed loop (:mod:`flatuav.hil.fast_loop`) inlines the controller and the generated model, so
    each compiled module's cache depends on all of :data:`COMPILED_SOURCES`.
    """
    package = __name__.rpartition(".")[0]
    sources = [*(HIL_DIR / rel for rel in COMPILED_SOURCES), *COMPILED_DEPENDENCIES]
    removed = False
    for rel in COMPILED_SOURCES:
        name = f"{package}.{rel.removesuffix('.py').replace('/', '.')}"
        removed |= drop_stale_numba_cache(str(HIL_DIR / rel), name, sources)
    return removed


invalidate_if_stale()
