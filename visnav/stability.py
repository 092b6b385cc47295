"""Are the key figures the same on every machine? The reproduce run under two BLAS set-ups.

The last bits of a float64 result depend on the BLAS kernel that a processor selects
(OpenBLAS picks it from the CPU, and ``OPENBLAS_CORETYPE`` forces one) and on how many
threads split a reduction. :func:`check` runs ``visnav reproduce`` once per configuration,
each into its own folder, and compares every notebook's key figures figure by figure,
each against the tolerance of the first rule in :data:`TOLERANCES` that names it.

Command line (``make stability`` writes ``docs/stability.md``)::

    python -m visnav.stability [NAME ...] [--fast] [--out docs/stability.md] [--keep DIR]

A figure that moves beyond its tolerance is listed first in the table, with the rule's
reason; the command exits 1 when any does, so a change that makes a figure depend on the
machine is seen before it is committed.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping

__all__ = [
    "CONFIGURATIONS",
    "TOLERANCES",
    "Comparison",
    "Configuration",
    "Tolerance",
    "check",
    "compare_figures",
    "markdown_table",
    "tolerance_for",
]


@dataclass(frozen=True)
class Configuration:
    """One BLAS set-up: environment variables to set (value) or unset (``None``)."""

    name: str
    description: str
    env: Mapping[str, str | None]

    def environment(self, base: Mapping[str, str] | None = None) -> dict[str, str]:
        """``base`` (default: this process's environment) with this set-up applied."""
        env = dict(os.environ if base is None else base)
        for k, v in self.env.items():
            if v is None:
                env.pop(k, None)
            else:
                env[k] = v
        return env


#: The two set-ups compared: the variables these machines set on some processors (an
#: older OpenBLAS kernel forced, a small L2 size) with one BLAS thread, against OpenBLAS's
#: own choice for the processor with two threads.
CONFIGURATIONS: tuple[Configuration, ...] = (
    Configuration(
        "A", "OPENBLAS_CORETYPE=Haswell, OPENBLAS_L2_SIZE=512, 1 BLAS thread",
        {"OPENBLAS_CORETYPE": "Haswell", "OPENBLAS_L2_SIZE": "512", "OPENBLAS_NUM_THREADS": "1",
         "OMP_NUM_THREADS": "1"},
    ),
    Configuration(
        "B", "OPENBLAS_CORETYPE and OPENBLAS_L2_SIZE unset, 2 BLAS threads",
        {"OPENBLAS_CORETYPE": None, "OPENBLAS_L2_SIZE": None, "OPENBLAS_NUM_THREADS": "2",
         "OMP_NUM_THREADS": "2"},
    ),
)


@dataclass(frozen=True)
class Tolerance:
    """How far a figure may move between set-ups: ``|a - b| <= abs + rel * max(|a|, |b|)``.

    ``compare=False`` lists the figure without judging it (run times, which depend on the
    machine's load rather than on its arithmetic).
    """

    pattern: str
    rel: float
    abs: float
    why: str
    compare: bool = True


#: First match wins (``re.search`` on the figure's name, ``notebook/figure``).
TOLERANCES: tuple[Tolerance, ...] = (
    Tolerance(r"(^|/|_)(ms|s|seconds|time|fps|hz)(_|$)|speedup|per_s(_|$)", 0.0, 0.0,
              "wall time: depends on the machine's load, not on its arithmetic", compare=False),
    Tolerance(r"^02_path_detection/sad_", 0.0, 2.0,
              "Table 1's reference masks come from scikit-learn k-means, whose point-to-centre "
              "distances go through BLAS: a pixel on a cluster boundary can change cluster, "
              "one pixel of SAD"),
    Tolerance(r"^08_closed_loop/", 0.0, 0.15,
              "closed loop: a decision (turn, replan, stop) can flip on the last bits of a pose, "
              "so a run's outcome is chaotic; rates may move by up to the width of their "
              "95 % interval (notebook 08 reports their spread under 1e-9 odometry jitter)"),
    Tolerance(r"^0[456]_", 1e-4, 1e-9,
              "odometry and filter figures integrate many small steps of SVD / least-squares "
              "solutions (LAPACK through BLAS), so rounding accumulates over a drive"),
    Tolerance(r"", 1e-6, 1e-12,
              "float64 arithmetic through BLAS reductions: the last bits depend on the kernel "
              "and on the thread count"),
)


def tolerance_for(key: str, rules: Iterable[Tolerance] = TOLERANCES) -> Tolerance:
    """The first rule whose pattern is found in ``key`` (``notebook/figure``)."""
    for rule in rules:
        if re.search(rule.pattern, key):
            return rule
    raise ValueError(f"no tolerance rule matches {key!r} (the rules must end with a catch-all)")


@dataclass(frozen=True)
class Comparison:
    """One figure under both set-ups."""

    key: str
    a: Any
    b: Any
    rule: Tolerance
    status: str  # "identical", "within", "beyond", "missing", "not compared"

    @property
    def difference(self) -> float | None:
        if _is_number(self.a) and _is_number(self.b):
            return abs(float(self.a) - float(self.b))
        return None


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(float(v))


def compare_figures(a: Mapping[str, Any], b: Mapping[str, Any],
                    rules: Iterable[Tolerance] = TOLERANCES) -> list[Comparison]:
    """Compare two ``{key: value}`` maps figure by figure.

    Parameters
    ----------
    a, b : mapping of str to scalar
        Figure values under the two set-ups, keyed ``notebook/figure``.
    rules : iterable of Tolerance
        Tried in order; the last must match everything.

    Returns
    -------
    list of Comparison
        Sorted with the figures beyond their tolerance (or missing from one run) first,
        then by key.
    """
    rules = tuple(rules)
    out = []
    for key in sorted(set(a) | set(b)):
        rule = tolerance_for(key, rules)
        va, vb = a.get(key), b.get(key)
        if key not in a or key not in b:
            status = "missing"
        elif not rule.compare:
            status = "not compared"
        elif va == vb or (isinstance(va, float) and isinstance(vb, float) and math.isnan(va) and math.isnan(vb)):
            status = "identical"
        elif _is_number(va) and _is_number(vb):
            lim = rule.abs + rule.rel * max(abs(float(va)), abs(float(vb)))
            status = "within" if abs(float(va) - float(vb)) <= lim else "beyond"
        else:
            status = "beyond"  # strings, bools and nulls must agree exactly
        out.append(Comparison(key, va, vb, rule, status))
    order = {"beyond": 0, "missing": 1, "within": 2, "identical": 3, "not compared": 4}
    return sorted(out, key=lambda c: (order[c.status], c.key))


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.10g}"
    return "" if v is None else str(v)


def markdown_table(rows: list[Comparison], configs: tuple[Configuration, Configuration],
                   kernels: Mapping[str, str] | None = None, header: str = "") -> str:
    """The comparison as Markdown: a summary, then one row per figure that is not identical,
    then the count of identical figures per notebook."""
    counts: dict[str, int] = {}
    for r in rows:
        counts[r.status] = counts.get(r.status, 0) + 1
    lines = [header] if header else []
    for c in configs:
        k = f" (OpenBLAS kernel: {kernels[c.name]})" if kernels and c.name in kernels else ""
        lines.append(f"- configuration {c.name}: {c.description}{k}")
    lines.append("")
    lines.append(f"{len(rows)} key figures: " + ", ".join(
        f"{counts[s]} {s}" for s in ("identical", "within", "beyond", "missing", "not compared") if s in counts) + ".")
    lines.append("")
    moved = [r for r in rows if r.status in ("beyond", "missing", "within")]
    if moved:
        lines += [f"| figure | {configs[0].name} | {configs[1].name} | difference | tolerance | status | why it may move |",
                  "|---|---|---|---|---|---|---|"]
        for r in moved:
            d = r.difference
            tol = f"abs {r.rule.abs:g}, rel {r.rule.rel:g}"
            lines.append(f"| `{r.key}` | {_fmt(r.a)} | {_fmt(r.b)} | {'' if d is None else f'{d:.3g}'} | "
                         f"{tol} | {r.status} | {r.rule.why} |")
        lines.append("")
    per_nb: dict[str, list[int]] = {}
    for r in rows:
        nb = r.key.split("/", 1)[0]
        slot = per_nb.setdefault(nb, [0, 0, 0])
        slot[0 if r.status == "identical" else 1 if r.status == "not compared" else 2] += 1
    lines += ["| notebook | identical | not compared (timing) | moved |", "|---|---|---|---|"]
    for nb, (same, nc, moved_n) in sorted(per_nb.items()):
        lines.append(f"| {nb} | {same} | {nc} | {moved_n} |")
    return "\n".join(lines) + "\n"


def _figures_of(folder: Path) -> dict[str, Any]:
    from visnav.reproduce import read_figures

    out: dict[str, Any] = {}
    for p in sorted(folder.glob("*.json")):
        if p.name.endswith(".run.json") or p.name == "runs.json":
            continue
        try:
            figs = read_figures(p)
        except ValueError:
            continue
        for k, fig in figs.items():
            out[f"{p.stem}/{k}"] = fig.get("value")
    return out


def _kernel(env: Mapping[str, str]) -> str:
    code = ("import numpy, threadpoolctl; i = [x for x in threadpoolctl.threadpool_info() "
            "if x.get('user_api') == 'blas']; print(i[0].get('architecture', '?') if i else '?', "
            "i[0].get('num_threads', '?') if i else '?')")
    r = subprocess.run([sys.executable, "-c", code], env=dict(env), capture_output=True, text=True, check=False)
    arch = r.stdout.split()
    return f"{arch[0]}, {arch[1]} thread(s)" if len(arch) == 2 else "unknown"


def check(names: Iterable[str] = (), *, fast: bool = False, keep: str | os.PathLike | None = None,
          configs: tuple[Configuration, Configuration] = CONFIGURATIONS[:2],
          jobs: int = 2) -> tuple[list[Comparison], dict[str, str], dict[str, float]]:
    """Run the notebooks under both set-ups and compare their key figures.

    Returns
    -------
    rows : list of Comparison
    kernels : dict
        The OpenBLAS kernel and thread count each set-up ran with.
    seconds : dict
        Wall time of each set-up's run.
    """
    names = list(names)
    root = Path(keep) if keep is not None else Path(tempfile.mkdtemp(prefix="visnav-stability-"))
    root.mkdir(parents=True, exist_ok=True)
    values, kernels, seconds = {}, {}, {}
    for c in configs:
        env = c.environment()
        kernels[c.name] = _kernel(env)
        out = root / c.name
        cmd = [sys.executable, "-m", "visnav.cli", "reproduce", *names, "--out", str(out), "--jobs", str(jobs)]
        if fast:
            cmd.append("--fast")
        t0 = time.perf_counter()
        r = subprocess.run(cmd, env=env, check=False)
        seconds[c.name] = time.perf_counter() - t0
        if r.returncode not in (0, 1):  # 1: a notebook failed; its figures are then missing
            raise RuntimeError(f"visnav reproduce under configuration {c.name} exited {r.returncode}")
        values[c.name] = _figures_of(out)
    rows = compare_figures(values[configs[0].name], values[configs[1].name])
    return rows, kernels, seconds


def _main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m visnav.stability", description=__doc__.split("\n\n")[0])
    p.add_argument("names", nargs="*", metavar="NAME", help="notebooks (default: all)")
    p.add_argument("--fast", action="store_true", help="each notebook's small setting")
    p.add_argument("--out", default=None, help="write the Markdown table here (default: print it)")
    p.add_argument("--keep", default=None, help="keep both runs' reports in this folder")
    p.add_argument("--jobs", type=int, default=2, help="notebooks run at the same time")
    a = p.parse_args(argv)
    if a.jobs < 1:
        print(f"error: --jobs must be >= 1, got {a.jobs}", file=sys.stderr)
        return 1
    try:
        rows, kernels, seconds = check(a.names, fast=a.fast, keep=a.keep, jobs=a.jobs)
    except (RuntimeError, ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            check=False, cwd=Path(__file__).resolve().parents[1]).stdout.strip() or "unknown"
    header = (f"# Key figures under two BLAS configurations\n\n"
              f"`python -m visnav.stability{' --fast' if a.fast else ''}{' ' + ' '.join(a.names) if a.names else ''}`"
              f" at commit {commit}, {'fast' if a.fast else 'full'} setting; run times "
              + ", ".join(f"{k} {v / 60:.1f} min" for k, v in seconds.items()) + ".\n")
    text = markdown_table(rows, CONFIGURATIONS[:2], kernels, header)
    if a.out:
        from visnav._io import write_text

        write_text(a.out, text)
    else:
        print(text)
    return 1 if any(r.status in ("beyond", "missing") for r in rows) else 0


if __name__ == "__main__":
    sys.exit(_main())
