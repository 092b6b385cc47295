"""The package's public surface: every module says what it exports."""

from __future__ import annotations

import ast
import importlib
import inspect
import pkgutil

import pytest

import visnav

MODULES = [m.name for m in pkgutil.walk_packages(visnav.__path__, "visnav.") if not m.name.endswith("__main__")]


@pytest.mark.parametrize("name", MODULES)
def test_module_lists_its_public_functions_and_classes(name):
    mod = importlib.import_module(name)
    assert isinstance(getattr(mod, "__all__", None), list), f"{name} has no __all__"
    missing = [n for n in mod.__all__ if not hasattr(mod, n)]
    assert not missing, f"{name}.__all__ names what it does not define: {missing}"
    tree = ast.parse(inspect.getsource(mod))
    public = [n.name for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef)) and not n.name.startswith("_")]
    unlisted = [n for n in public if n not in mod.__all__]
    assert not unlisted, f"{name} defines public {unlisted} outside __all__"


def test_metrics_package_exports_every_score():
    from visnav import metrics

    for sub in (metrics.masks, metrics.matches, metrics.trajectory):
        assert set(sub.__all__) <= set(metrics.__all__)
        assert all(getattr(metrics, n) is getattr(sub, n) for n in sub.__all__)


def test_experiments_do_not_import_benchmarks():
    for name in MODULES:
        if name.startswith("visnav.experiments"):
            src = inspect.getsource(importlib.import_module(name))
            assert "visnav.benchmarks" not in src, f"{name} imports visnav.benchmarks"


def _private_uses(tree: ast.AST) -> list[str]:
    """Private visnav names a module imports, and private attributes it reads off other objects."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "visnav":
            parts = node.module.split(".") + [a.name for a in node.names]
            found += [f"from {node.module} import {a.name}" for a in node.names
                      if any(p.startswith("_") for p in parts)]
        elif isinstance(node, ast.Import):
            found += [f"import {a.name}" for a in node.names
                      if a.name.split(".")[0] == "visnav" and any(p.startswith("_") for p in a.name.split("."))]
        elif isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
            if not (isinstance(node.value, ast.Name) and node.value.id in ("self", "cls")):
                found.append(f"{ast.unparse(node)}")
    return found


@pytest.mark.parametrize("name", [m for m in MODULES if m.startswith("visnav.benchmarks")])
def test_benchmarks_use_only_public_names(name):
    tree = ast.parse(inspect.getsource(importlib.import_module(name)))
    assert not _private_uses(tree), f"{name} reaches into private names: {_private_uses(tree)}"


@pytest.mark.parametrize("name", [m for m in MODULES if m.startswith("visnav.experiments")])
def test_experiments_read_no_private_attributes(name):
    """Experiments drive the library through its public methods (they may import the
    package's private helper modules, such as ``_report`` and ``_checks``)."""
    tree = ast.parse(inspect.getsource(importlib.import_module(name)))
    reads = [u for u in _private_uses(tree) if not u.startswith(("from ", "import "))]
    assert not reads, f"{name} reads private attributes: {reads}"


def test_private_use_check_catches_each_form():
    src = ("from visnav import _planning_kernels\nfrom visnav._planning_kernels import X\n"
           "from visnav.motion import _Held\nimport visnav._io\nvo._key = 1\nself._ok = 2\n"
           "from visnav import motion\nfrom os import _exit\n")
    assert _private_uses(ast.parse(src)) == [
        "from visnav import _planning_kernels", "from visnav._planning_kernels import X",
        "from visnav.motion import _Held", "import visnav._io", "vo._key"]
