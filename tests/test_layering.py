"""The layering of the packages, read from the code's own imports (docs/architecture.md,
"Layers"). Imports inside functions count; tests and benchmarks are not part of it.

A unit is a top-level package or a first-level subpackage (`agents/robot`,
`coordinator/session`); a module directly inside a top-level package belongs to that
package's unit (`coordinator/jisac.py` is in `coordinator`).
"""

from __future__ import annotations

import ast
import tomllib
from collections.abc import Iterable
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("agents", "bus_schema", "coordinator", "recorder", "viewer")

#: What each layer must never import (prefixes of module names). The core is
#: `bus_schema`, `agents/*` and the coordinator proper; above it the recorder and the
#: viewer, then the sessions, then the entrypoints.
NEVER: dict[str, tuple[str, ...]] = {
    "bus_schema": ("agents", "coordinator", "recorder", "viewer"),
    "agents": ("coordinator", "recorder", "viewer"),
    "agents.runtime": ("agents.",),
    "agents.grid": ("agents.",),
    # Among the agents: the filter and the solver stand alone; the simulator feeds the
    # robot; the headset and the supervisors stand on those.
    "agents.robot": ("agents.sim", "agents.arhmd", "agents.supervisor", "agents.puzzle",
                     "agents.load"),
    "agents.puzzle": ("agents.robot", "agents.sim", "agents.arhmd", "agents.supervisor",
                      "agents.load"),
    "agents.sim": ("agents.arhmd", "agents.supervisor", "agents.puzzle", "agents.load"),
    "coordinator.jisac": ("coordinator.session", "coordinator.cli", "recorder", "viewer"),
    "coordinator.sc_handler": ("coordinator.session", "coordinator.cli", "recorder", "viewer"),
    "coordinator.sa_handler": ("coordinator.session", "coordinator.cli", "recorder", "viewer"),
    "coordinator.slam_coordinator": ("coordinator.session", "coordinator.cli", "recorder",
                                     "viewer"),
    "coordinator.map_merger": ("coordinator.session", "coordinator.cli", "recorder", "viewer"),
    "recorder": ("coordinator.session", "coordinator.cli", "viewer"),
    "viewer": ("coordinator.session", "coordinator.cli"),
    "coordinator.session": ("coordinator.cli",),
}
#: Exceptions to NEVER, (importer, imported): the reason (none today).
ALLOWED: dict[tuple[str, str], str] = {}


def _modules() -> dict[str, Path]:
    mods: dict[str, Path] = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            mods[".".join(parts)] = path
    return mods


MODULES = _modules()


def _imports(name: str, path: Path) -> set[str]:
    """Our modules that `name` imports (anywhere in the file), resolved to modules."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                pkg = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
                pkg = pkg[: len(pkg) - node.level + 1]
                base = ".".join([*pkg, base] if base else pkg)
            names = [base, *(f"{base}.{a.name}" for a in node.names)]
        found.update(n for n in names if n in MODULES and n != name)
    return found


GRAPH = {m: _imports(m, p) for m, p in MODULES.items()}


def _unit(module: str) -> str:
    parts = module.split(".")
    if len(parts) >= 2 and ".".join(parts[:2]) in MODULES and \
            MODULES[".".join(parts[:2])].name == "__init__.py":
        return ".".join(parts[:2])
    return parts[0]


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one node (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def _describe(cycles: Iterable[list[str]]) -> str:
    return "; ".join(" <-> ".join(c) for c in cycles)


def test_no_module_cycle() -> None:
    cycles = _cycles(GRAPH)
    assert not cycles, f"modules that import each other: {_describe(cycles)}"


def test_no_unit_cycle() -> None:
    units: dict[str, set[str]] = {}
    for m, deps in GRAPH.items():
        units.setdefault(_unit(m), set()).update(_unit(d) for d in deps if _unit(d) != _unit(m))
    cycles = _cycles(units)
    assert not cycles, f"units that import each other: {_describe(cycles)}"


def test_nothing_imports_the_cli_entry_module() -> None:
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    entry = scripts["jisa"].partition(":")[0]
    assert entry in MODULES, f"the entry module {entry} does not exist"
    importers = sorted(m for m, deps in GRAPH.items() if entry in deps)
    assert not importers, f"{', '.join(importers)} import the CLI entry module {entry}"


def _under(module: str, prefix: str) -> bool:
    """`module` is `prefix` or inside it (`prefix` may end with a dot: inside only)."""
    if prefix.endswith("."):
        return module.startswith(prefix)
    return module == prefix or module.startswith(prefix + ".")


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_import_runs_back_up(module: str) -> None:
    wrong = set()
    for layer in (k for k in NEVER if _under(module, k)):
        for dep in GRAPH[module]:
            if _under(dep, layer) or (module, dep) in ALLOWED:
                continue
            for bad in NEVER[layer]:
                if _under(dep, bad):
                    wrong.add(f"{dep} (the {layer} layer never imports {bad.rstrip('.')})")
    assert not wrong, f"{module} imports {'; '.join(sorted(wrong))}"


def test_the_check_sees_imports() -> None:
    """The walk finds imports at module level, inside functions and relative ones: a
    check that found no edges would pass everything."""
    assert "bus_schema" in GRAPH["agents.runtime.shell"]
    assert "coordinator.session.launcher" in GRAPH["coordinator.cli.session"]  # in a function
    assert "recorder.mcap_store" in GRAPH["recorder.node"]  # relative
    assert _cycles({"a": {"b"}, "b": {"a"}, "c": {"a"}}) == [["a", "b"]]
