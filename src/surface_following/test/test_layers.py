"""The package's layering is one-way, and no two modules import each other in a circle.

Read from the sources' import statements (at any depth, lazy imports included), so that a
new import that goes back up fails here before it tangles the package.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "surface_following"

# Higher layers may import lower ones, never the other way; one layer's subpackages may not
# import each other. The core (surface_following_core) lies below every layer.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("bench",),
    ("cli",),
    ("run",),
    ("analysis", "nodes"),
    ("bags", "params"),
    ("graph", "sim"),
)
RANK = {sub: len(LAYERS) - i for i, subs in enumerate(LAYERS) for sub in subs}


def _modules() -> dict[str, Path]:
    """Dotted module name → file, for every module of the package."""
    found = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        found[".".join(parts)] = path
    return found


MODULES = _modules()


def _imports(path: Path, module: str = "") -> set[str]:
    """The package's modules that the file imports (``from X import name`` counts X.name
    when that is a module, else X)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    targets: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            for alias in node.names:
                dotted = f"{node.module}.{alias.name}"
                targets.add(dotted if dotted in MODULES else node.module)
    return {target for target in targets if target in MODULES and target != module}


GRAPH = {module: _imports(path, module) for module, path in MODULES.items()}


def _subpackage(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 2 and parts[1] in RANK else None


def test_every_subpackage_has_a_layer() -> None:
    subpackages = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").exists()}
    assert subpackages == set(RANK)


def test_no_module_lives_outside_a_subpackage() -> None:
    loose = [p.name for p in PACKAGE.glob("*.py") if p.name != "__init__.py"]
    assert loose == []


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_go_down_the_layers_only(module: str) -> None:
    here = _subpackage(module)
    if here is None:
        return
    upward = [
        target
        for target in sorted(GRAPH[module])
        if (there := _subpackage(target)) is not None
        and there != here
        and RANK[there] >= RANK[here]
    ]
    assert upward == [], f"{module} imports a layer at or above its own"


def test_the_module_graph_has_no_cycle() -> None:
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(module: str) -> list[str] | None:
        state[module] = 1
        path.append(module)
        for target in sorted(GRAPH[module]):
            if state.get(target) == 1:
                return [*path[path.index(target) :], target]
            if target not in state and (cycle := visit(target)):
                return cycle
        state[module] = 2
        path.pop()
        return None

    for module in sorted(MODULES):
        if module not in state:
            cycle = visit(module)
            assert cycle is None, " -> ".join(cycle)


def test_the_checker_sees_an_upward_import(tmp_path: Path) -> None:
    """The reader of imports finds a lazy one inside a function (what a cycle hides in)."""
    source = tmp_path / "probe.py"
    source.write_text("def f():\n    from surface_following.run import bringup\n")
    assert _imports(source) == {"surface_following.run.bringup"}
