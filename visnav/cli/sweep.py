"""``visnav sweep``: run a notebook or experiment function over a parameter grid on Dask."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from visnav.cli import EXIT_STATUSES, CommandError


def _limits() -> str:
    from visnav.sweep import MAX_GRID_VALUES, MAX_POINTS, MAX_STRING_CHARS, MAX_VALUE_DEPTH, MAX_WORKERS_PER_CORE

    return (f"size limits: at most {MAX_POINTS:,} points and {MAX_GRID_VALUES:,} values a grid (YAML\n"
            f"aliases count once per use), strings of {MAX_STRING_CHARS:,} characters, values nested\n"
            f"{MAX_VALUE_DEPTH} deep; --workers at most {MAX_WORKERS_PER_CORE} per core, and never "
            "more than the points to run.")

__all__ = [
    "add_parser",
    "run",
]


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "sweep",
        help="run a notebook or module:function at every point of a YAML grid, on Dask",
        description="Run TARGET (a notebook name or path, or module:function) at every point "
        "of GRID (YAML: parameters / fixed / points) on a Dask cluster, then write "
        "<out>/sweep.csv and <out>/sweep.html. Points already done in <out> are skipped.",
        epilog=_limits() + "\n\n" + EXIT_STATUSES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("target", metavar="TARGET",
                   help="notebook (01, color_invariance, path.ipynb) or module:function")
    p.add_argument("grid", metavar="GRID.yaml", help="the grid file")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="address of a running Dask scheduler (default: a local cluster)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="worker processes of the local cluster (default: one per core, "
                   "at most one per point to run)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="output folder (default: reports/sweeps/<grid name>)")
    p.add_argument("--fast", action="store_true", help="pass fast=True to a target that takes it")
    p.add_argument("--retry-failed", action=argparse.BooleanOptionalAction, default=True,
                   help="run again the points a previous run left failed (default: yes)")
    p.add_argument("--timeout", type=float, default=None, metavar="SECONDS",
                   help="seconds a notebook cell may run before the point is marked timed out")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    return p


def run(args) -> int:
    from visnav import sweep

    if str(args.target).lower().endswith((".yaml", ".yml")):
        raise ValueError(f"TARGET {args.target} is a YAML file; give the notebook or module:function "
                         "first and the grid second")
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    if args.timeout is not None and not (args.timeout > 0 and math.isfinite(args.timeout)):
        raise ValueError(f"--timeout must be a finite number of seconds > 0, got {args.timeout}")
    if args.scheduler is not None and args.workers is not None:
        raise ValueError("--workers applies to the local cluster only; drop it or --scheduler")
    out = Path(args.out) if args.out else Path("reports") / "sweeps" / Path(args.grid).stem
    try:
        table = sweep.run_sweep(args.target, args.grid, out, scheduler=args.scheduler,
                                workers=args.workers, fast=args.fast,
                                progress=not args.no_progress, retry_failed=args.retry_failed,
                                cell_timeout=args.timeout)
    except ImportError as exc:
        raise CommandError(str(exc), 1) from None
    n = len(table)
    counts = table["status"].value_counts().to_dict()
    print(f"table: {out / 'sweep.csv'} (and sweep.html)")
    print(f"{n} point(s): " + ", ".join(f"{v} {k}" for k, v in sorted(counts.items())))
    bad = table[table["status"] != "ok"]
    for r in bad.head(5).itertuples(index=False):
        print(f"  {r.status:8s} {r.id}  {r.error}")
    if len(bad) > 5:
        print(f"  ... and {len(bad) - 5} more (see the table)")
    if len(bad):
        raise CommandError(f"{len(bad)} of {n} point(s) did not finish", 1)
    return 0
