"""Helpers shared by the test modules."""

from __future__ import annotations

import inspect
from pathlib import Path

import nbformat
import pytest


def write_notebook(path: Path, body: str, params: str = "fast = False\nfigures_path = ''\n") -> Path:
    """A two-cell notebook: a ``parameters`` cell and ``body``."""
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    cell = nbformat.v4.new_code_cell(params)
    cell.metadata["tags"] = ["parameters"]
    nb.cells = [cell, nbformat.v4.new_code_cell(body)]
    nbformat.write(nb, str(path))
    return path


@pytest.fixture
def make_notebook():
    """:func:`write_notebook`, for tests that run tiny notebooks."""
    return write_notebook


def pytest_collection_modifyitems(config, items):
    """Mark ``train`` every test that needs PyTorch (it calls ``importorskip("torch")``).

    ``make test`` runs without PyTorch, where these tests skip; ``make test-train``
    installs the ``train`` extra and runs ``pytest -m train``.
    """
    for item in items:
        fn = getattr(item, "function", None)
        if fn is None:
            continue
        try:
            src = inspect.getsource(fn)
        except (OSError, TypeError):
            continue
        if 'importorskip("torch")' in src or "importorskip('torch')" in src:
            item.add_marker(pytest.mark.train)
