"""The house rules of docs/architecture.md, checked on the source: no import cycles (those
under ``TYPE_CHECKING`` included), SQLAlchemy only in the layers that own storage or a
transaction, and tokens compared in one module."""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("app", "sim_client")

# The modules that may import SQLAlchemy: storage, models and migrations, the engine and pool
# set-up, the error mapping (pool timeouts), and the CLI (it owns `db rebuild`'s transaction).
SQLALCHEMY_ALLOWED = {
    "app.cli",
    "app.db",
    "app.errors",
    "app.migrate",
    "app.models",
    "app.store._driver",
    "app.store.log",
    "app.store.sql",
}


def _modules() -> dict[str, Path]:
    out = {}
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


MODULES = _modules()


def _imports(module: str) -> set[str]:
    """Every module `module` imports, anywhere in its body (functions and TYPE_CHECKING too)."""
    path = MODULES[module]
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*parts, base] if base else parts)
            found.add(base)
            found.update(f"{base}.{a.name}" for a in node.names)
    return found


def _internal(name: str) -> str | None:
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = defaultdict(set)
    for module in MODULES:
        for name in _imports(module):
            target = _internal(name)
            if target is not None and target != module:
                graph[module].add(target)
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
        for w in graph.get(v, ()):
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

    for v in sorted(set(graph) | {w for ws in graph.values() for w in ws}):
        if v not in index:
            visit(v)
    return out


def _package(module: str) -> str:
    return module if MODULES[module].name == "__init__.py" else module.rpartition(".")[0]


def test_the_cycle_finder_finds_a_cycle() -> None:
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_module_imports_back() -> None:
    assert _cycles(_graph()) == []


def test_no_package_imports_back() -> None:
    graph: dict[str, set[str]] = defaultdict(set)
    for module, targets in _graph().items():
        for target in targets:
            a, b = _package(module), _package(target)
            if a != b and not a.startswith(b + ".") and not b.startswith(a + "."):
                graph[a].add(b)
    assert _cycles(graph) == []


@pytest.mark.parametrize("module", sorted(MODULES))
def test_sqlalchemy_stays_in_storage(module: str) -> None:
    uses = any(name.split(".")[0] == "sqlalchemy" for name in _imports(module))
    allowed = module in SQLALCHEMY_ALLOWED or module.startswith("app.models")
    assert not uses or allowed, f"{module} imports SQLAlchemy"


def test_tokens_are_compared_in_one_module() -> None:
    comparing = {
        module
        for module, path in MODULES.items()
        if module.startswith("app.")
        and any(s in path.read_text() for s in ("compare_digest", "def hash_token"))
    }
    assert comparing == {"app.auth"}
