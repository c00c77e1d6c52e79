"""Imports inside the dbhl package point one way: no module of dbhl imports itself back through
others, and no sub-package does. The graph comes from the source (AST), so imports inside
functions count as much as those at the top of a module, and so do `if TYPE_CHECKING:` ones."""

from __future__ import annotations

import ast
from pathlib import Path

import dbhl

PACKAGE = Path(dbhl.__file__).resolve().parent
ROOT = PACKAGE.parent


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _owner(name: str, modules: set[str]) -> str | None:
    """The dbhl module that defines `name` (a module, or a name inside one)."""
    while name and name not in modules:
        name = name.rpartition(".")[0]
    return name or None


def _targets(path: Path, modules: set[str]) -> dict[str, list[int]]:
    """dbhl modules `path` imports (anywhere in it) -> the lines that import them."""
    me = _module_name(path)
    package = me.split(".") if path.name == "__init__.py" else me.split(".")[:-1]
    out: dict[str, list[int]] = {}
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1]
                source = ".".join([*base, *([node.module] if node.module else [])])
            else:
                source = node.module or ""
            names = [f"{source}.{a.name}" if f"{source}.{a.name}" in modules else source
                     for a in node.names]
        for name in names:
            target = _owner(name, modules) if name.split(".")[0] == "dbhl" else None
            if target and target != me and node.lineno not in out.setdefault(target, []):
                out[target].append(node.lineno)
    return out


def import_graph() -> dict[str, dict[str, list[int]]]:
    """Every module of dbhl -> the dbhl modules it imports, with the importing lines."""
    files = sorted(PACKAGE.rglob("*.py"))
    modules = {_module_name(f) for f in files}
    return {_module_name(f): _targets(f, modules) for f in files}


def cycles(graph: dict[str, dict[str, list]]) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph.get(root, ()))))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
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
                component = []
                while True:
                    top = stack.pop()
                    on_stack.discard(top)
                    component.append(top)
                    if top == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


def _describe(graph: dict[str, dict[str, list]], components: list[list[str]]) -> str:
    lines = []
    for component in components:
        lines.append(" <-> ".join(component))
        for a in component:
            for b, at in sorted(graph[a].items()):
                if b in component:
                    lines.append(f"    {a} -> {b} (at {', '.join(map(str, at))})")
    return "\n".join(lines)


def _package(module: str) -> str:
    return ".".join(module.split(".")[:2])


def test_graph_sees_imports_inside_functions() -> None:
    # the registry imports the URG baseline only inside the function that builds its config
    assert "dbhl.task.urg" in import_graph()["dbhl.task.registry"]


def test_cycles_finds_a_cycle() -> None:
    graph = {"a": {"b": [1]}, "b": {"c": [1]}, "c": {"a": [1]}, "d": {"a": [1]}}
    assert cycles(graph) == [["a", "b", "c"]]


def test_no_module_import_cycles() -> None:
    graph = import_graph()
    found = cycles(graph)
    assert not found, "import cycles among dbhl modules:\n" + _describe(graph, found)


def test_no_package_import_cycles() -> None:
    graph: dict[str, dict[str, list]] = {}
    for a, targets in import_graph().items():
        for b, at in targets.items():
            if _package(a) != _package(b):
                graph.setdefault(_package(a), {}).setdefault(_package(b), []).extend(
                    f"{a} line {n}" for n in at)
    found = cycles(graph)
    assert not found, "import cycles among dbhl's packages:\n" + _describe(graph, found)
