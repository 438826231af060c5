"""The package's structure: no module imports another that imports it back (at any depth, lazily
or for type checking alike)."""

from __future__ import annotations

import ast
from pathlib import Path

import avctl

ROOT = Path(avctl.__file__).parent


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> dict[str, set[str]]:
    """Each avctl module -> the avctl modules it imports anywhere in its body."""
    modules = {module_name(p): p for p in ROOT.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        targets: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("avctl"):
                # ``from avctl.pkg import sub`` imports the submodule when there is one.
                for alias in node.names:
                    sub = f"{node.module}.{alias.name}"
                    targets.add(sub if sub in modules else node.module)
            elif isinstance(node, ast.Import):
                targets |= {a.name for a in node.names if a.name.startswith("avctl")}
        graph[name] = {t for t in targets if t in modules and t != name}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every strongly connected component with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_module_imports_one_that_imports_it_back():
    graph = import_graph()
    assert "avctl.control.coordinator" in graph and graph["avctl.sim.loop"]  # the walk saw the package
    assert cycles(graph) == []


def reachable(graph: dict[str, set[str]], start: str) -> set[str]:
    """Every module ``start`` imports, directly or through others."""
    seen: set[str] = set()
    todo = [start]
    while todo:
        for nxt in graph[todo.pop()] - seen:
            seen.add(nxt)
            todo.append(nxt)
    return seen


LAYERS = {
    # package: the packages it must never reach, at any depth
    "avctl.settings": ("avctl.control", "avctl.planning", "avctl.sim", "avctl.traffic", "avctl.report"),
    "avctl.planning": ("avctl.control", "avctl.sim", "avctl.report", "avctl.campaign", "avctl.tuning"),
    "avctl.traffic": ("avctl.control", "avctl.sim", "avctl.report", "avctl.campaign", "avctl.tuning"),
    "avctl.control": ("avctl.sim", "avctl.report", "avctl.campaign", "avctl.tuning"),
    "avctl.road": ("avctl.control", "avctl.planning", "avctl.sim", "avctl.report"),
    "avctl.vehicle": ("avctl.control", "avctl.planning", "avctl.sim", "avctl.report", "avctl.road"),
    "avctl.report": ("avctl.campaign", "avctl.tuning", "avctl.cli", "avctl.api", "avctl.sim.loop"),
}
"""The layers: the schema below everything that reads it, roads and vehicles below planning,
planning below control, control below the loop, the reports below the campaigns and the commands
that call them (DESIGN.md)."""


def test_the_layers_hold():
    graph = import_graph()
    broken = []
    for package, forbidden in LAYERS.items():
        members = [m for m in graph if m == package or m.startswith(package + ".")]
        assert members, package
        for m in members:
            for target in sorted(reachable(graph, m)):
                if any(target == f or target.startswith(f + ".") for f in forbidden):
                    broken.append(f"{m} -> {target}")
    assert broken == []


def test_the_layer_check_sees_an_import_through_another_module():
    graph = {"a.x": {"b.y"}, "b.y": {"c.z"}, "c.z": set()}
    assert reachable(graph, "a.x") == {"b.y", "c.z"}


def private_imports(source: str) -> list[str]:
    """The underscore names a module's source imports from another avctl module."""
    return [
        f"{node.module}.{alias.name}"
        for node in ast.walk(ast.parse(source))
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("avctl")
        for alias in node.names
        if alias.name.startswith("_") and not alias.name.startswith("__")
    ]


def test_each_modules_underscore_names_are_its_own():
    """What a sibling uses has a public name in the module where it belongs."""
    found = {module_name(p): private_imports(p.read_text()) for p in ROOT.rglob("*.py")}
    assert {m: names for m, names in found.items() if names} == {}


def test_the_private_import_check_sees_one_in_parentheses():
    source = "from avctl.road.commonroad.reading import (\n    LOG,\n    _quiet,\n)\nfrom avctl import __version__\n"
    assert private_imports(source) == ["avctl.road.commonroad.reading._quiet"]
