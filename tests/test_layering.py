"""The layers of docs/architecture.md, enforced.

Two kinds of check:

- on the syntax tree of every source file, each import (at the top of a module or inside a
  function: a late import is a dependency all the same) against the rule of the importing layer;
- in a fresh interpreter (this one has imported everything already), what importing a module
  really loads: the offline paths load no zenoh, no rerun and no simulator, and no monitor path
  loads the simulator.

The recording layer's own rules (mcap's private API in one file) are tests/test_recording_layers.py.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROJECT = ("gearmodel", "diagnostics", "schemas", "services", "study", "bench", "tests")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path) -> set[str]:
    """Every project module ``path`` imports, as dotted names (``from services import logs`` is
    ``services.logs``); relative imports resolved against the module's package."""
    module = module_name(path)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            found.add(base)
            found.update(f"{base}.{alias.name}" for alias in node.names)  # a submodule, or a name in it
    return {name for name in found if name.split(".")[0] in PROJECT}


def sources(*tops: str) -> list[Path]:
    return sorted(p for top in tops for p in (ROOT / top).rglob("*.py"))


def under(name: str, *prefixes: str) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def broken(tops: tuple[str, ...], rule) -> list[str]:
    """``module -> import`` for every import of a module under ``tops`` that ``rule(module, name)`` refuses."""
    return [f"{module_name(p)} -> {name}" for p in sources(*tops) for name in sorted(imports_of(p))
            if name.split(".")[0] in PROJECT and not rule(module_name(p), name)]


def test_the_scan_sees_imports_at_the_top_inside_functions_and_by_name():
    probe = ROOT / "services" / "nodes" / "sim.py"  # imports gearmodel inside functions only
    assert "gearmodel.gearbox" in imports_of(probe) and "services.settings" in imports_of(probe)
    assert "services.logs" in imports_of(ROOT / "services" / "nodes" / "session.py")  # `from services import logs`


# ----------------------------------------------------------------------------------- the pure core


def test_gearmodel_and_diagnostics_import_only_themselves_and_the_default_geometry():
    # schemas.geometry is the paper rig's geometry, pydantic only: the one thing of schemas/ the
    # pure core reads (its defaults), so that the rig is named once.
    def rule(module: str, name: str) -> bool:
        own = module.split(".")[0]
        return under(name, own, "schemas.geometry")

    assert broken(("gearmodel", "diagnostics"), rule) == []


def test_diagnostics_never_imports_the_model():
    assert broken(("diagnostics",), lambda m, name: not under(name, "gearmodel")) == []


def test_the_default_geometry_imports_nothing_of_the_project():
    assert {n for n in imports_of(ROOT / "schemas" / "geometry.py") if n != "schemas"} == set()


def test_formats_import_no_service_study_or_model():
    # schemas/ may use the pure core's vocabulary (a detector preset's chart specs) but nothing above it.
    assert broken(("schemas",), lambda m, name: not under(name, "services", "study", "gearmodel", "bench")) == []


def test_the_study_imports_no_service():
    assert broken(("study",), lambda m, name: not under(name, "services", "bench")) == []


# ------------------------------------------------------------------------------- services/ layers

# Bottom to top. A module imports only from its own layer or those below it; nodes and tools are
# two sides of one layer and never import each other; only the CLI knows every command. The
# settings are one layer with the libraries: a library takes its settings model (the viewer its
# ViewConfig, a measurement file its FileSource) and a settings model may take a library's defaults
# (the recorder's chunk size is the writer's).
SERVICE_LAYERS = [
    ("infrastructure", ("services.errors", "services.logs")),
    ("libraries", ("services.settings", "services.measurements", "services.recording", "services.viewer",
                   "services.monitoring", "services.group")),
    ("nodes", ("services.nodes",)),
    ("tools", ("services.tools",)),
    ("cli", ("services.cli",)),
]
_RANK = {"infrastructure": 0, "libraries": 1, "nodes": 2, "tools": 2, "cli": 3}


def layer_of(name: str) -> str | None:
    if name == "services":  # the package itself: gearmon_version, imported by any layer
        return None
    for layer, prefixes in SERVICE_LAYERS:
        if under(name, *prefixes):
            return layer
    return None


def test_every_services_module_is_in_a_layer():
    assert [module_name(p) for p in sources("services") if layer_of(module_name(p)) is None
            and module_name(p) != "services"] == []


def test_no_services_module_imports_upward_and_nodes_and_tools_stay_apart():
    def rule(module: str, name: str) -> bool:
        if not under(name, "services"):
            return True
        mine, theirs = layer_of(module), layer_of(name)
        if theirs is None:
            return True
        if {mine, theirs} == {"nodes", "tools"}:
            return False
        return _RANK[theirs] <= _RANK[mine]

    assert broken(("services",), rule) == []


def test_below_the_command_shells_nothing_reads_arguments_or_prints():
    # The settings and the libraries take values and return results; parsing flags and writing to
    # stdout are the shells' (a settings module adds flags: it does not parse them).
    below = [p for p in sources("services") if layer_of(module_name(p)) in ("libraries",)]
    offenders = []
    for path in below:
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "parse_args":
                offenders.append(f"{module_name(path)}: parse_args")
            if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "print":
                if not any(k.arg == "file" for k in node.keywords):
                    offenders.append(f"{module_name(path)}:{node.lineno} print to stdout")
    assert offenders == []


def test_no_import_cycles_between_modules():
    # The top-level imports (those run at import time) of every module, as a graph; a cycle is a
    # strongly connected set of two or more modules.
    graph: dict[str, set[str]] = {}
    for path in sources("gearmodel", "diagnostics", "schemas", "services", "study"):
        top = set()
        for node in ast.parse(path.read_text(encoding="utf-8")).body:
            if isinstance(node, ast.Import):
                top.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                top.add(node.module)
                top.update(f"{node.module}.{a.name}" for a in node.names)
        graph[module_name(path)] = top
    graph = {m: {n for n in targets if n in graph and n != m} for m, targets in graph.items()}
    assert [sorted(c) for c in strongly_connected(graph) if len(c) > 1] == []


def strongly_connected(graph: dict[str, set[str]]) -> list[set[str]]:
    """Tarjan's strongly connected components, iteratively (no recursion limit)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[set[str]] = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, edges = work[-1]
            nxt = next(edges, None)
            if nxt is not None:
                if nxt not in index:
                    index[nxt] = low[nxt] = len(index)
                    stack.append(nxt)
                    on_stack.add(nxt)
                    work.append((nxt, iter(sorted(graph[nxt]))))
                elif nxt in on_stack:
                    low[node] = min(low[node], index[nxt])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = set()
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.add(member)
                    if member == node:
                        break
                components.append(component)
    return components


# -------------------------------------------------------------------- what importing really loads


def loaded_packages(module: str) -> set[str]:
    """The top-level packages (and services/gearmodel modules) loaded by importing ``module`` in a
    fresh interpreter."""
    code = (
        "import importlib, json, sys; importlib.import_module(sys.argv[1]); "
        "print(json.dumps(sorted(sys.modules)))"
    )
    out = subprocess.run([sys.executable, "-c", code, module], cwd=ROOT, capture_output=True, text=True, check=True)
    names = json.loads(out.stdout)
    return {n.split(".")[0] for n in names} | {n for n in names if n.startswith(("services.", "gearmodel."))}


OFFLINE = [
    "services.settings",  # reading any command's settings
    "services.errors",
    "services.logs",
    "services.cli",  # the command line loads only the command it runs
    "services.monitoring.stream",  # the per-gearbox core the monitor node and analyze share
    "services.group.handover",  # a monitor group's pure parts: ownership, takeover
    "services.group.rendezvous",
    "services.tools.analysis",
    "services.tools.analyze",
    "services.tools.inspect",
    "services.recording.reader",
    "services.measurements.source",
]


@pytest.mark.parametrize("module", OFFLINE)
def test_offline_paths_load_no_zenoh_rerun_or_simulator(module):
    loaded = loaded_packages(module)
    assert module in loaded  # the check sees what the import really loaded
    assert not loaded & {"zenoh", "rerun", "gearmodel"}, sorted(loaded & {"zenoh", "rerun", "gearmodel"})


@pytest.mark.parametrize("module", ["services.nodes.monitor", "services.monitoring.stream", "services.tools.analyze"])
def test_no_monitor_path_loads_the_simulator(module):
    loaded = loaded_packages(module)
    assert "gearmodel" not in loaded and "services.nodes.sim" not in loaded, sorted(
        n for n in loaded if n.startswith(("gearmodel", "services.nodes.sim")))


def test_the_viewer_library_loads_rerun_but_no_zenoh():
    loaded = loaded_packages("services.viewer.rerun_view")
    assert "rerun" in loaded and "zenoh" not in loaded and "gearmodel" not in loaded
