"""The package's import structure: no cycles between modules, and the layers import only downwards.

Every ``import`` counts, also those inside functions (a lazy import is still a dependency). Layers, top to bottom:
entry points (``quickstart``, ``viz``, ``real``) > the suites (``sim``, ``metaworld``, which never import each other)
> the shared env layer (``envs``) > the policies (``policy``, ``baselines``) and ``pointcloud``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "lerobot_hep"


def module_files() -> dict[str, Path]:
    files = {}
    for path in PACKAGE.rglob("*.py"):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        files[".".join(parts)] = path
    return files


def import_graph() -> dict[str, set[str]]:
    """``module -> {lerobot_hep modules it imports}``: ``from pkg import name`` points at ``pkg.name`` when that is
    a module, else at ``pkg`` (its ``__init__``)."""
    files = module_files()
    graph: dict[str, set[str]] = {name: set() for name in files}
    for name, path in files.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[: len(package.split(".")) - node.level + 1]
                    source = ".".join(base + ([node.module] if node.module else []))
                else:
                    source = node.module or ""
                targets = [f"{source}.{a.name}" if f"{source}.{a.name}" in files else source for a in node.names]
            else:
                continue
            for target in targets:
                while target and target not in files:  # ``import lerobot_hep.sim.env`` -> that module
                    target = target.rpartition(".")[0]
                if target and target != name:
                    graph[name].add(target)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while (w := stack.pop()) != v:
                on_stack.discard(w)
                component.append(w)
            on_stack.discard(v)
            if component:
                found.append(sorted([v, *component]))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_graph_sees_lazy_and_relative_imports():
    graph = import_graph()
    assert "lerobot_hep.metaworld.expert" in graph["lerobot_hep.metaworld.env"]  # inside make_expert()
    assert "lerobot_hep.version" in graph["lerobot_hep.policy.modeling_hep"]  # ``from ..version import``
    assert "lerobot_hep.envs.suites" in graph["lerobot_hep.sim.registration"]
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_cycles():
    assert cycles(import_graph()) == []


def subpackage(module: str) -> str:
    return module.split(".")[1] if module.count(".") else ""


# What each layer must never import (by subpackage of lerobot_hep).
FORBIDDEN = {
    "policy": {"envs", "sim", "metaworld", "real", "viz", "baselines", "quickstart", "commands"},
    "baselines": {"envs", "sim", "metaworld", "real", "viz", "quickstart", "commands"},
    "pointcloud": {"policy", "baselines", "envs", "sim", "metaworld", "real", "viz"},
    "envs": {"sim", "metaworld", "real", "viz", "quickstart"},
    "sim": {"metaworld", "real", "viz", "quickstart"},
    "metaworld": {"sim", "real", "viz", "quickstart"},
}


@pytest.mark.parametrize("layer", sorted(FORBIDDEN))
def test_layers_import_only_downwards(layer):
    wrong = sorted((m, t) for m, targets in import_graph().items() if subpackage(m) == layer
                   for t in targets if subpackage(t) in FORBIDDEN[layer])
    assert wrong == [], f"{layer} imports from a layer above it or beside it: {wrong}"
