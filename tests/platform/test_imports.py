"""The package's imports point one way: no cycle among its modules, function-level imports and the
packages' ``__init__`` that an import runs included."""

from __future__ import annotations

import ast
from pathlib import Path

from conftest import ROOT

PACKAGE = ROOT / "rhf_opt"


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _exists(name: str) -> bool:
    path = ROOT.joinpath(*name.split("."))
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def import_graph() -> dict[str, set[str]]:
    """Every rhf_opt module's imports of other rhf_opt modules, wherever in the module they stand."""
    graph = {}
    for path in PACKAGE.rglob("*.py"):
        name = _module_name(path)
        package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        edges = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                edges |= {a.name for a in node.names if a.name.startswith("rhf_opt")}
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                    target = f"{base}.{node.module}" if node.module else base
                else:
                    target = node.module or ""
                if not target.startswith("rhf_opt"):
                    continue
                for alias in node.names:  # `from . import x` imports a module x when there is one
                    edges.add(f"{target}.{alias.name}" if _exists(f"{target}.{alias.name}") else target)
        graph[name] = {e for t in edges if _exists(t) for e in _runs(name, t) if e != name}
    return graph


def _ancestors(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


def _runs(importer: str, target: str) -> set[str]:
    """What importing ``target`` from ``importer`` runs: the target and the ``__init__`` of each of
    its packages that is not already being imported (an ancestor of the importer is: Python
    imports a module's packages before the module)."""
    return {target} | (set(_ancestors(target)) - set(_ancestors(importer)) - {importer})


def cycles(graph: dict[str, set[str]]) -> list[set[str]]:
    """The graph's strongly connected components of more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[set[str]] = []

    def visit(u):
        index[u] = low[u] = len(index)
        stack.append(u)
        on.add(u)
        for v in sorted(graph.get(u, ())):
            if v not in index:
                visit(v)
                low[u] = min(low[u], low[v])
            elif v in on:
                low[u] = min(low[u], index[v])
        if low[u] == index[u]:
            part = set()
            while True:
                w = stack.pop()
                on.discard(w)
                part.add(w)
                if w == u:
                    break
            if len(part) > 1:
                out.append(part)

    for u in sorted(graph):
        if u not in index:
            visit(u)
    return out


def test_the_finder_finds_cycles():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [{"a", "b", "c"}]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_importing_a_module_runs_its_packages_it_is_not_inside():
    assert _runs("rhf_opt.a._x", "rhf_opt.b._y") == {"rhf_opt.b._y", "rhf_opt.b"}
    assert _runs("rhf_opt.a._x", "rhf_opt.a._z") == {"rhf_opt.a._z"}


def test_no_import_cycle_in_the_package():
    graph = import_graph()
    assert {"rhf_opt._sweep_worker", "rhf_opt.interop"} <= graph["rhf_opt.sweeps._sweep"]
    assert cycles(graph) == []
