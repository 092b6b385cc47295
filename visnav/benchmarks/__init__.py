"""Benchmark suites for ``visnav bench``; each module defines ``cases(quick)``."""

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
