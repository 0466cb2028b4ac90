"""The architecture, checked: each package imports only the packages below it, and no module imports
itself back through others (imports inside functions count too: a lazy import is still a dependency)."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

ALLOWED = {
    "protocol": set(),
    "registry": {"protocol"},
    "scene": {"protocol"},
    "search": {"protocol", "scene"},
    "planning": {"scene"},
    "casebase": {"scene"},
    "agents": {"protocol", "registry", "scene", "search", "casebase"},
    "viewer": {"protocol", "scene", "search"},
    "launch": {"protocol", "registry", "scene", "search", "planning", "casebase", "agents", "viewer"},
}
"""What each package may import (the README's layout table, bottom to top)."""


def _modules() -> dict[str, Path]:
    modules = {"launcher": ROOT / "launcher.py"}
    for package in ALLOWED:
        for path in sorted((ROOT / package).glob("*.py")):
            modules[f"{package}.{path.stem}" if path.stem != "__init__" else package] = path
    return modules


def _imports(path: Path, modules: dict[str, Path]) -> set[str]:
    """The project modules ``path`` imports, wherever in the file."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{alias.name}" for alias in node.names]
        else:
            continue
        found |= {name for name in names if name in modules}
    return found


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: _imports(path, modules) - {name} for name, path in modules.items()}


def test_every_package_imports_only_those_below_it():
    wrong = sorted((name, target) for name, targets in _graph().items() if name != "launcher"
                   for target in targets
                   if (source := name.split(".")[0]) != (dest := target.split(".")[0]) and dest not in ALLOWED[source])
    assert not wrong, f"imports against the layering: {wrong}"


def test_every_package_of_the_tree_is_placed():
    packages = {path.parent.name for path in ROOT.glob("*/__init__.py")} - {"tests"}
    assert packages == set(ALLOWED)


def test_no_import_cycles():
    graph = _graph()
    index, low, stack, on_stack, cycles, counter = {}, {}, [], set(), [], [0]

    def visit(node: str) -> None:  # Tarjan's strongly connected components
        index[node] = low[node] = counter[0]
        counter[0] += 1
        stack.append(node)
        on_stack.add(node)
        for successor in graph[node]:
            if successor not in index:
                visit(successor)
                low[node] = min(low[node], low[successor])
            elif successor in on_stack:
                low[node] = min(low[node], index[successor])
        if low[node] == index[node]:
            component = set()
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.add(member)
                if member == node:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for node in graph:
        if node not in index:
            visit(node)
    assert not cycles, f"modules importing each other: {cycles}"
