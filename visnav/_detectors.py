"""The path detectors of :mod:`visnav.segment` by name: one table for the library and the CLI.

This module imports nothing (``visnav detect --help`` lists the names without loading
OpenCV or numba); :func:`visnav.segment.detect` looks each function up here.
"""

from __future__ import annotations

__all__ = [
    "ALIASES",
    "BEST_METHOD",
    "DETECTORS",
    "METHODS",
    "THETA_METHODS",
    "resolve",
]

#: Each detector's name -> (the :mod:`visnav.segment` function that runs it, whether it
#: takes the log-chromaticity angle ``theta_deg``). ``invariant`` is the thesis's detector.
DETECTORS: dict[str, tuple[str, bool]] = {
    "learned": ("detect_path_learned", False),
    "cnn": ("detect_path_cnn", False),
    "geometric": ("detect_path_geometric", False),
    "invariant": ("detect_path", True),
    "color": ("detect_path_color", False),
    "kmeans": ("detect_path_kmeans", True),
    "likelihood": ("detect_path_likelihood", True),
    "trapezoid": ("detect_path_trapezoid", False),
    "random_walker": ("detect_path_random_walker", False),
}

#: The project's recommended detector, which the name ``best`` runs.
BEST_METHOD = "cnn"

#: Other names of a detector: ``best`` (the recommendation) and ``thesis`` (the thesis's
#: detector, whose name ``invariant`` is the colour-invariant procedure, not an image).
ALIASES: dict[str, str] = {"best": BEST_METHOD, "thesis": "invariant"}

#: Names accepted by :func:`visnav.segment.detect` and ``visnav detect --method``.
METHODS: tuple[str, ...] = ("best",) + tuple(DETECTORS) + ("thesis",)

#: The detectors that take ``theta_deg`` (``visnav detect --theta``), by their own names.
THETA_METHODS: tuple[str, ...] = tuple(m for m, (_, theta) in DETECTORS.items() if theta)


def resolve(method: str) -> str:
    """The detector a name runs: an alias replaced by its detector, any other name itself."""
    return ALIASES.get(method, method)
