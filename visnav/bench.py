"""Benchmark runner behind ``visnav bench``.

A benchmark :class:`Case` times one function against a same-run baseline (a plain
numpy version, a from-scratch run, a compiled library), so every figure is also a
ratio that does not depend on how fast the machine is. Timing is the median of
``repeats`` runs of ``number`` calls each, on one thread for OpenCV.

Suites live in ``visnav.benchmarks.<group>``; each module defines
``cases(quick: bool) -> list[Case]`` and is listed in ``visnav.benchmarks.SUITES``.
"""

from __future__ import annotations

import importlib
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

__all__ = [
    "Case",
    "rss_mb",
    "time_call",
    "time_call_cpu",
    "run_cases",
    "collect",
    "single_thread",
]


@dataclass(frozen=True)
class Case:
    """One timed function, optionally beside a baseline timed in the same run.

    Attributes
    ----------
    group, name : str
        Where the case appears in the table (``group`` is the suite, e.g. ``"color"``).
    func : callable
        Called with no arguments; its set-up is done before the case is made.
    baseline : callable, optional
        The same work done the reference way, timed in the same run.
    baseline_name : str
        What the baseline is, for the table.
    target_ms : float, optional
        Budget for the median time per call, in milliseconds.
    target_speedup : float, optional
        Least acceptable ``baseline_ms / median_ms``.
    measure : callable, optional
        Called once after the timing; returns further figures of the case (e.g. peak
        memory growth, ``{"rss_growth_mb": 1.2}``), which join its row of the table.
    limits : dict, optional
        Greatest acceptable value of some of those figures (``{"rss_growth_mb": 16.0}``).
    repeats : int, optional
        Timed runs for this case (default: the run's); a case with its own count runs
        no warm-up call (for cases that take seconds, after smaller ones warmed up).
    """

    group: str
    name: str
    func: Callable[[], Any]
    baseline: Callable[[], Any] | None = None
    baseline_name: str = ""
    target_ms: float | None = None
    target_speedup: float | None = None
    measure: Callable[[], dict[str, float]] | None = None
    limits: dict[str, float] | None = None
    repeats: int | None = None


def rss_mb() -> float:
    """Resident memory of this process now, in MB (peak so far where /proc is missing)."""
    try:
        with open("/proc/self/statm") as f:
            pages = int(f.read().split()[1])
        import os

        return pages * os.sysconf("SC_PAGE_SIZE") / 1e6
    except (OSError, ValueError, IndexError):  # pragma: no cover - not Linux
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3


def time_call(func: Callable[[], Any], repeats: int = 7, number: int | None = None,
              warmup: bool = True) -> float:
    """Median wall time of one call of ``func``, in milliseconds.

    ``number`` calls are timed together in each of ``repeats`` runs; by default
    ``number`` is chosen so one run lasts about 20 ms (1 without a warm-up call).
    """
    return time_call_cpu(func, repeats, number, warmup)[0]


def time_call_cpu(func: Callable[[], Any], repeats: int = 7, number: int | None = None,
                  warmup: bool = True) -> tuple[float, float]:
    """Median wall time and median CPU time (this process) of one call, in milliseconds.

    As :func:`time_call`; the CPU time is what other processes on a shared machine do
    not inflate (it counts every thread of this process, so it can exceed the wall time
    of a multi-threaded call).
    """
    if warmup:
        func()  # warm-up: caches, lazy imports, JIT-free first-call costs
    if number is None and not warmup:
        number = 1
    if number is None:
        t0 = time.perf_counter()
        func()
        one = max(time.perf_counter() - t0, 1e-7)
        number = int(min(max(1, 0.02 / one), 10_000))
    runs, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(number):
            func()
        cpu.append((time.process_time() - c0) / number)
        runs.append((time.perf_counter() - t0) / number)
    return float(np.median(runs) * 1e3), float(np.median(cpu) * 1e3)


def run_cases(cases: list[Case], repeats: int = 7, progress: Callable[[str], None] | None = None):
    """Time every case and return a pandas table, one row per case."""
    import pandas as pd

    rows = []
    for case in cases:
        if progress:
            progress(f"{case.group}/{case.name}")
        reps, warm = (repeats, True) if case.repeats is None else (case.repeats, False)
        ms, cpu_ms = time_call_cpu(case.func, repeats=reps, warmup=warm)
        base_ms, base_cpu = (time_call_cpu(case.baseline, repeats=reps, warmup=warm) if case.baseline
                             else (None, None))
        speedup = (base_ms / ms) if base_ms else None
        ok = True
        if case.target_ms is not None and ms > case.target_ms:
            ok = False
        if case.target_speedup is not None and (speedup is None or speedup < case.target_speedup):
            ok = False
        figures = case.measure() if case.measure else {}
        for key, limit in (case.limits or {}).items():
            if not figures.get(key, float("inf")) <= limit:
                ok = False
        has_target = case.target_ms is not None or case.target_speedup is not None or bool(case.limits)
        rows.append(
            {
                "group": case.group,
                "case": case.name,
                "median_ms": round(ms, 4),
                "baseline": case.baseline_name or None,
                "baseline_ms": None if base_ms is None else round(base_ms, 4),
                "speedup": None if speedup is None else round(speedup, 2),
                "cpu_ms": round(cpu_ms, 4),
                "cpu_speedup": round(base_cpu / cpu_ms, 2) if base_cpu and cpu_ms > 0 else None,
                "target_ms": case.target_ms,
                "target_speedup": case.target_speedup,
                "meets_target": ok if has_target else None,
                **{k: round(float(v), 2) for k, v in figures.items()},
            }
        )
    return pd.DataFrame(rows)


def collect(groups: list[str] | None = None, quick: bool = False) -> list[Case]:
    """Gather the cases of the named suites (all suites when ``groups`` is None)."""
    from visnav.benchmarks import SUITES

    names = SUITES if not groups else groups
    unknown = [g for g in names if g not in SUITES]
    if unknown:
        raise ValueError(f"unknown benchmark group {unknown[0]!r}; choose from {', '.join(SUITES)}")
    cases: list[Case] = []
    for g in names:
        cases.extend(importlib.import_module(f"visnav.benchmarks.{g}").cases(quick=quick))
    return cases


def single_thread() -> None:
    """Pin OpenCV to one thread so figures are per core."""
    import cv2

    cv2.setNumThreads(1)
