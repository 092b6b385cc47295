"""Benchmark suites for ``visnav bench``; each module defines ``cases(quick)``."""

__all__ = ["SUITES"]

# Suite modules, in the order the table lists them.
SUITES = [
    "color",
    "features",
    "motion",
    "slam",
    "segment",
    "planning",
    "loop",
    "synth",
    "io",
]
