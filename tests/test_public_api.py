"""Each package's public API (``__all__``) resolves, and importing a package stays light: the heavy
modules load only when a name is used (``flatuav --help`` as a whole: ``benchmarks/bench_cli.py``)."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

PACKAGES = ("flatuav", "flatuav.planning", "flatuav.hil", "flatuav.hil.vehicle", "flatuav.hil.bridge",
            "flatuav.hil.controllers", "flatuav.firmware_bridge", "flatuav.analysis",
            "flatuav.campaign", "flatuav.examples")
HEAVY = ("numpy", "pandas", "numba", "scipy", "matplotlib", "mavsdk", "pymavlink", "dask",
         "distributed", "pyarrow")


@pytest.mark.parametrize("package", PACKAGES)
def test_all_names_resolve(package: str) -> None:
    module = importlib.import_module(package)
    assert module.__all__, package
    for name in module.__all__:
        assert getattr(module, name) is not None, f"{package}.{name}"
        assert name in dir(module)
    with pytest.raises(AttributeError, match="no attribute 'no_such_name'"):
        module.no_such_name  # noqa: B018


def test_packages_import_nothing_heavy() -> None:
    code = ("import sys, importlib\n"
            f"for p in {PACKAGES!r}:\n    importlib.import_module(p)\n"
            f"print(' '.join(m for m in {HEAVY!r} if m in sys.modules))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == [], f"imported at start-up: {proc.stdout}"
