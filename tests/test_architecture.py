"""The layer order of docs/architecture.md, checked on the source: imports go downward only.

Every module of ``src/dexroll`` is parsed (not imported). A module may import from its own
package or from a package in a lower layer; package cycles and module cycles fail, and so do
project imports placed inside functions, ``except ImportError`` around project imports, and
private (``_name``) names imported from another module.
"""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"

#: Bottom to top, as docs/architecture.md draws them.
LAYERS = ("errors", "geometry", "metrics", "kinematics", "planning", "datasets", "hardware",
          "estimation", "explore", "viz", "evaluate", "app")
TOP_LEVEL = {"__init__", "__main__"}  # the package itself: a version string and the entry


def _modules() -> dict[str, ast.Module]:
    out = {}
    for f in sorted((SRC / "dexroll").rglob("*.py")):
        parts = f.relative_to(SRC).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = ast.parse(f.read_text(), filename=str(f))
    return out


MODULES = _modules()


def _layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _project_imports(tree: ast.Module, top_only: bool):
    nodes = tree.body if top_only else ast.walk(tree)
    for node in nodes:
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module == "dexroll" or node.module.startswith("dexroll."):
                yield node, node.module, [a.name for a in node.names]
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("dexroll"):
                    yield node, a.name, []


def _resolve(module: str, names: list[str]) -> list[str]:
    """The modules an import statement loads (``from pkg import mod`` loads ``pkg.mod``)."""
    return [f"{module}.{n}" if f"{module}.{n}" in MODULES else module for n in names] or [module]


def test_every_package_has_a_layer():
    packages = {_layer(m) for m in MODULES} - TOP_LEVEL
    assert packages <= set(LAYERS), f"packages without a layer: {packages - set(LAYERS)}"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_go_downward(module):
    here = _layer(module)
    if here in TOP_LEVEL:
        return
    for node, target, names in _project_imports(MODULES[module], top_only=False):
        there = _layer(target)
        if target == "dexroll" and names == ["__version__"]:
            continue
        assert there in LAYERS, f"{module}:{node.lineno} imports {target}"
        assert LAYERS.index(there) <= LAYERS.index(here), (
            f"{module}:{node.lineno} imports {target}: {there} is above {here}")


@pytest.mark.parametrize("module", sorted(MODULES))
def test_project_imports_are_at_module_top(module):
    tree = MODULES[module]
    top = {id(n) for n, _, _ in _project_imports(tree, top_only=True)}
    inner = [(n.lineno, t) for n, t, _ in _project_imports(tree, top_only=False)
             if id(n) not in top]
    assert not inner, f"{module}: project imports inside functions at {inner}"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_import_error_fallbacks(module):
    for node in ast.walk(MODULES[module]):
        if isinstance(node, ast.Try):
            caught = {ast.unparse(h.type) for h in node.handlers if h.type is not None}
            if caught & {"ImportError", "ModuleNotFoundError"}:
                guarded = [t for stmt in node.body for _, t, _ in
                           _project_imports(ast.Module(body=[stmt], type_ignores=[]), False)]
                assert not guarded, f"{module}:{node.lineno} guards {guarded} by except ImportError"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_private_names_across_modules(module):
    for node, target, names in _project_imports(MODULES[module], top_only=False):
        private = [n for n in names if n.startswith("_") and not n.startswith("__")]
        private += [p for p in target.split(".") if p.startswith("_") and p != "__init__"]
        assert not private, f"{module}:{node.lineno} imports private {private} from {target}"


def test_no_module_cycles():
    graph = {m: set() for m in MODULES}
    for m, tree in MODULES.items():
        for _, target, names in _project_imports(tree, top_only=False):
            for dep in _resolve(target, names):
                if dep in MODULES and dep != m:
                    graph[m].add(dep)
    # a package's __init__ re-exports its modules; its modules importing one another through
    # the package is what makes a cycle, so an edge into a package __init__ from inside it counts
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                cycle = stack[stack.index(d):] + [d]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.mark.parametrize("script", sorted(p.relative_to(BENCHMARKS).as_posix()
                                          for p in BENCHMARKS.rglob("*.py")))
def test_benchmarks_import_public_names_that_exist(script):
    # CI does not run the benchmarks: a renamed function would only show at the end of a long run
    tree = ast.parse((BENCHMARKS / script).read_text())
    for node, target, names in _project_imports(tree, top_only=False):
        private = [n for n in names if n.startswith("_") and not n.startswith("__")]
        assert not private, f"{script}:{node.lineno} imports private {private} from {target}"
        module = importlib.import_module(target)
        for n in names:
            assert hasattr(module, n) or f"{target}.{n}" in MODULES, \
                f"{script}:{node.lineno}: {target} has no {n}"
