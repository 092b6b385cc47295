"""The key-figures record every notebook writes as ``<name>.json``.

Layout (read by ``visnav.reproduce`` for ``reports/index.html``)::

    {"name": "01_color_invariance",
     "parameters": {...},
     "figures": {"<key>": {"value": 0.12, "unit": "ms", "thesis": 15.6, "note": "..."}}}
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

from visnav._io import write_json

__all__ = [
    "figure",
    "write_figures",
]


def figure(value: Any, unit: str = "", thesis: Any = None, note: str = "") -> dict:
    """One key figure: the measured ``value``, its ``unit``, the thesis's number or None."""
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"figure value must be finite, got {value!r} (note: {note!r})")
    if hasattr(value, "item"):
        value = value.item()
    if hasattr(thesis, "item"):
        thesis = thesis.item()
    return {"value": value, "unit": unit, "thesis": thesis, "note": note}


def write_figures(
    name: str,
    parameters: dict,
    figures: dict[str, dict],
    path: str | os.PathLike | None = None,
) -> Path:
    """Write the key-figures JSON atomically.

    Parameters
    ----------
    name : str
        Notebook name, e.g. ``"01_color_invariance"``.
    parameters : dict
        The notebook's parameters as run.
    figures : dict of str to dict
        Each value made by :func:`figure`.
    path : path-like, optional
        Where to write; defaults to ``<name>.json`` in the current folder.
    """
    for key, fig in figures.items():
        if not isinstance(fig, dict) or "value" not in fig:
            raise ValueError(f"figure {key!r} must be made by figure(), got {fig!r}")
    target = Path(path) if path else Path(f"{name}.json")
    return write_json(target, {"name": name, "parameters": parameters, "figures": figures})
