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
