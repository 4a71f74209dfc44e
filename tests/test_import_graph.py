"""The package's import graph: no cycles, and no library module imports a command-line module."""

from __future__ import annotations

import ast
import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGES = ("stack", "perception", "planner", "learned")


def _package_root() -> Path:
    return Path(importlib.util.find_spec("stack").origin).resolve().parents[1]


def _modules() -> dict[str, Path]:
    root = _package_root()
    modules = {}
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            modules[name] = path
    return modules


def _imports(path: Path, modules: dict[str, Path]) -> set[str]:
    """The package modules `path` imports anywhere in its body (top level or in a function)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{alias.name}" for alias in node.names]
        for name in names:
            if name in modules:
                found.add(name)
    return found


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: _imports(path, modules) for name, path in modules.items()}


def test_the_graph_covers_the_packages(graph):
    assert len(graph) > 60
    assert "learned.predictors.registry" in graph and "stack.sim.station" in graph


def test_no_import_cycle(graph):
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node):
        state[node] = 1
        stack.append(node)
        for child in sorted(graph[node]):
            if state.get(child) == 1:
                cycle = stack[stack.index(child):] + [child]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if child not in state:
                visit(child)
        stack.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node)


def _is_cli(module: str) -> bool:
    return ".cli." in f"{module}." or module.endswith(".cli")


def test_no_library_module_imports_a_cli_module(graph):
    offenders = [(module, imported) for module, imports in graph.items() if not _is_cli(module)
                 for imported in imports if _is_cli(imported)]
    assert offenders == []


def test_layers(graph):
    """learned imports neither stack nor Drake; perception and planner never import stack."""
    for module, imports in graph.items():
        package = module.split(".")[0]
        if package in ("learned", "perception", "planner"):
            assert not any(i.startswith("stack") for i in imports), module
        if package == "perception":
            assert not any(i.startswith(("planner", "learned")) for i in imports), module
    for module, path in _modules().items():
        if module.startswith("learned"):
            assert "pydrake" not in path.read_text(), module


def test_the_registries_work_from_a_plain_import():
    """A fresh interpreter: listing names imports no model code, and every built-in resolves."""
    code = (
        "import sys\n"
        "from learned.predictors.registry import available_goal_predictors, goal_predictor_factory, make_goal_predictor\n"
        "from learned.methods.registry import method_entry, method_names\n"
        "names = available_goal_predictors()\n"
        "assert 'torch' not in sys.modules, 'listing predictors imported torch'\n"
        "assert not any(m.startswith(('stack', 'learned.cli')) for m in sys.modules)\n"
        "make_goal_predictor('color-match')\n"
        "for name in names: goal_predictor_factory(name)\n"
        "for name in method_names(): method_entry(name)\n"
        "print(len(names))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd="/")
    assert result.returncode == 0, result.stderr
    assert int(result.stdout) >= 17
