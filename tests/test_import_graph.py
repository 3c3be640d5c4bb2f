"""The real import graph of ``flatuav`` (grimp): no import cycle between modules, and the layers hold.

Layers, lowest first (a module may import its own layer and the ones it lists):

- core: every module of ``flatuav/`` but the app (``flatuav``, ``flatuav.errors``, ``flatuav.frames``,
  ``flatuav.geodesy``, ``flatuav.config``, ``flatuav.lazy``, ...) and ``flatuav.examples`` (the
  example finder) — imports no flatuav package;
- planning: core;
- logs: core, planning (logs never import the vehicle or the uploader);
- firmware_bridge: core, planning (it talks to any vehicle over MAVLink: never imports hil or logs);
- hil: core, planning, logs (the vehicle and the bridge record their flights with logs' writer);
- analysis: everything below;
- campaign: everything below (it flies, logs and reports runs on Dask; nothing below imports it);
- app: ``flatuav.cli``, ``flatuav.demo``, ``flatuav.demo_steps``, ``flatuav.demo_px4``,
  ``flatuav.__main__`` and the example scripts (``flatuav.examples.*``): anything.

Every import counts: module level, inside functions (the CLI's lazy imports) and under
``TYPE_CHECKING``. The graph is built from the wheel's layout (pyproject's package-dir) so it names
modules as users import them.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib
from collections import deque
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

MAY_IMPORT: dict[str, set[str]] = {
    "core": set(),
    "planning": {"core"},
    "logs": {"core", "planning"},
    "firmware_bridge": {"core", "planning"},
    "hil": {"core", "planning", "logs"},
    "analysis": {"core", "planning", "logs", "firmware_bridge", "hil"},
    "campaign": {"core", "planning", "logs", "firmware_bridge", "hil", "analysis"},
    "app": {"core", "planning", "logs", "firmware_bridge", "hil", "analysis", "campaign"},
}
APP_MODULES = {"flatuav.cli", "flatuav.demo", "flatuav.demo_steps", "flatuav.demo_px4",
               "flatuav.__main__"}
PACKAGES = ("planning", "logs", "firmware_bridge", "hil", "analysis", "campaign")

_GRIMP = """
import json, grimp
graph = grimp.build_graph("flatuav", cache_dir=None)
print(json.dumps({m: sorted(graph.find_modules_directly_imported_by(m)) for m in graph.modules}))
"""


def layer_of(module: str) -> str:
    """The layer of a ``flatuav`` module (see the module docstring)."""
    if module in APP_MODULES or module.startswith("flatuav.examples."):
        return "app"
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in PACKAGES else "core"


def wheel_layout(root: Path) -> Path:
    """A tree of symlinks laid out as the wheel installs flatuav (``flatuav/planning``, ...)."""
    mapping = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
    top = root / "flatuav"
    top.mkdir(parents=True)
    for entry in (REPO / mapping["flatuav"]).iterdir():
        if entry.name != "__pycache__":
            (top / entry.name).symlink_to(entry)
    for package, folder in mapping.items():
        if package != "flatuav":
            (top / package.split(".", 1)[1]).symlink_to(REPO / folder)
    return root


@pytest.fixture(scope="module")
def imports(tmp_path_factory) -> dict[str, set[str]]:
    """module -> the flatuav modules it imports, from grimp on the wheel layout."""
    root = wheel_layout(tmp_path_factory.mktemp("layout"))
    env = {**os.environ, "PYTHONPATH": str(root)}
    proc = subprocess.run([sys.executable, "-c", _GRIMP], capture_output=True, text=True,
                          env=env, cwd=root, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return {m: set(deps) for m, deps in json.loads(proc.stdout).items()}


def strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    """Groups of modules that import each other, directly or through others (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    groups: list[list[str]] = []
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                group = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    group.append(member)
                    if member == node:
                        break
                if len(group) > 1:
                    groups.append(sorted(group))
    return sorted(groups)


def shortest_cycle(graph: dict[str, set[str]], start: str, within: set[str]) -> list[str]:
    """The shortest import chain ``start -> ... -> start`` inside ``within`` (breadth first)."""
    parent: dict[str, str] = {}
    queue = deque([start])
    while queue:
        node = queue.popleft()
        for child in sorted(graph.get(node, ())):
            if child == start:
                chain = [node]
                while chain[-1] != start:
                    chain.append(parent[chain[-1]])
                return [start, *reversed(chain[:-1]), start]
            if child in within and child not in parent:
                parent[child] = node
                queue.append(child)
    raise AssertionError(f"{start} is in no cycle")


def describe_cycles(graph: dict[str, set[str]]) -> list[str]:
    """One line per cycle group: a shortest cycle, then every module of the group."""
    lines = []
    for group in strongly_connected(graph):
        chain = " -> ".join(shortest_cycle(graph, group[0], set(group)))
        lines.append(f"{chain}   (group of {len(group)}: {', '.join(group)})")
    return lines


def test_cycle_report_names_the_modules() -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": set(), "e": {"e", "d"}}
    assert describe_cycles(graph) == ["a -> b -> c -> a   (group of 3: a, b, c)"]
    assert describe_cycles({"a": {"b"}, "b": set()}) == []


def test_graph_covers_every_package(imports) -> None:
    layers = {layer_of(m) for m in imports}
    assert layers == set(MAY_IMPORT), layers
    assert len(imports) > 100  # the whole tree, not only flatuav/
    assert "flatuav.planning.plan_io" in imports["flatuav.firmware_bridge.export_cli"]  # lazy import


def layer_violations(graph: dict[str, set[str]]) -> list[str]:
    """One line per import that goes up a layer or sideways to a layer not allowed."""
    return sorted(
        f"{module} ({layer_of(module)}) imports {dep} ({layer_of(dep)}); {layer_of(module)} may "
        f"import only {', '.join(sorted(MAY_IMPORT[layer_of(module)])) or 'no flatuav package'}"
        for module, deps in graph.items()
        for dep in deps
        if layer_of(dep) != layer_of(module) and layer_of(dep) not in MAY_IMPORT[layer_of(module)]
    )


def test_layer_report_names_the_import() -> None:
    graph = {"flatuav.logs.reader": {"flatuav.hil.plant", "flatuav.errors"},
             "flatuav.hil.plant": {"flatuav.logs.reader", "flatuav.planning.vehicle"}}
    assert layer_violations(graph) == [
        "flatuav.logs.reader (logs) imports flatuav.hil.plant (hil); logs may import only core, planning"
    ]


def test_no_import_cycles(imports) -> None:
    cycles = describe_cycles(imports)
    if cycles:
        pytest.fail(f"{len(cycles)} import cycle(s):\n" + "\n".join(cycles), pytrace=False)


def test_layers_hold(imports) -> None:
    broken = layer_violations(imports)
    if broken:
        pytest.fail(f"{len(broken)} import(s) break the layers:\n" + "\n".join(broken), pytrace=False)
