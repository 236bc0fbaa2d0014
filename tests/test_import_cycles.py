"""The layers of ``edge`` import each other in one direction only: no import cycle.

Every ``import`` and ``from ... import`` in ``edge/`` counts, also those
inside functions (a lazy import still ties two modules together).  Cycles
are looked for between modules and between the subpackages of ``edge``
(``edge.capture``, ``edge.synth``, ...); a module importing its own package
(``from edge.passes import codec`` inside ``edge.passes``) is not a cycle.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

EDGE = Path(__file__).resolve().parent.parent / "edge"


def _modules() -> dict[str, Path]:
    out = {}
    for path in EDGE.rglob("*.py"):
        parts = path.relative_to(EDGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """Modules of ``edge`` that module ``name`` (file ``path``) imports."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(parent + ([base] if base else []))
            targets = [base] + [f"{base}.{a.name}" for a in node.names]
        for target in targets:
            while target and target not in known:
                target = target.rpartition(".")[0]
            if target.startswith("edge") and target != name:
                found.add(target)
    return found


def _graph(level: str) -> dict[str, set[str]]:
    modules = _modules()
    known = set(modules)
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        for target in _imports(name, path, known):
            if name.startswith(target + "."):
                continue  # a module importing its own package
            a, b = name, target
            if level == "package":
                a, b = ".".join(a.split(".")[:2]), ".".join(b.split(".")[:2])
                if a == b or a == "edge" or b == "edge":
                    continue
            graph.setdefault(a, set()).add(b)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one member (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def _example_edges(graph, component) -> str:
    members = set(component)
    return "; ".join(f"{a} -> {b}" for a in component for b in sorted(graph.get(a, ()))
                     if b in members)


@pytest.mark.parametrize("level", ["module", "package"])
def test_no_import_cycle(level):
    graph = _graph(level)
    cycles = _cycles(graph)
    assert not cycles, "import cycles: " + " | ".join(_example_edges(graph, c) for c in cycles)


def test_the_walk_sees_a_cycle_when_there_is_one():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []
    graph = _graph("module")
    assert "edge.index.store" in graph["edge.index.build"]  # a top-level import
    assert "edge.passes" in graph["edge.index.build"]  # an import inside a function
    assert len(graph) > 50
