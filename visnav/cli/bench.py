"""``visnav bench``: median time per call of each stage beside a same-run baseline."""

from __future__ import annotations

import argparse
import os
import sys

from visnav import bench
from visnav._io import write_json

__all__ = [
    "add_parser",
    "run",
    "with_pd_opts",
]


def _groups_epilog() -> str:
    """One line per benchmark group, from the first line of its module docstring (read
    without importing the module, so ``--help`` stays fast)."""
    import ast
    import importlib.util

    from visnav.benchmarks import SUITES

    lines = ["groups:"]
    for g in SUITES:
        spec = importlib.util.find_spec(f"visnav.benchmarks.{g}")
        first: list[str] = []
        if spec and spec.origin:
            with open(spec.origin, encoding="utf-8") as fh:
                first = (ast.get_docstring(ast.parse(fh.read())) or "").strip().splitlines()[:1]
        doc = first[0] if first else ""
        lines.append(f"  {g:<10} {doc}".rstrip())
    return "\n".join(lines)


def add_parser(sub) -> argparse.ArgumentParser:
    from visnav.benchmarks import SUITES

    p = sub.add_parser("bench", help="time each stage against a same-run baseline",
                       description="Median time per call of each stage beside a same-run baseline.",
                       epilog=_groups_epilog(), formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("groups", nargs="*", metavar="GROUP",
                   help=f"suites to run: {', '.join(SUITES)} (default: all)")
    p.add_argument("--json", metavar="FILE", help="also write the table as JSON")
    p.add_argument("--repeats", type=int, default=7, help="timed runs per case (median taken)")
    p.add_argument("--quick", action="store_true", help="fewer, smaller cases (for tests)")
    return p


def run(args) -> int:
    if args.repeats < 1:
        raise ValueError(f"--repeats must be >= 1, got {args.repeats}")
    if args.json:
        from visnav._io import check_writable

        check_writable(args.json)  # before the benchmarks run, not after
    bench.single_thread()
    cases = bench.collect(args.groups or None, quick=args.quick)
    load = [round(x, 2) for x in os.getloadavg()]
    table = bench.run_cases(cases, repeats=args.repeats,
                            progress=lambda s: print(f"  timing {s}", file=sys.stderr))
    # wall times on a loaded machine are inflated; cpu_ms (this process only) is not
    print(f"load average before the run (1, 5, 15 min): {load[0]}, {load[1]}, {load[2]}")
    with_pd_opts(lambda: print(table.to_string(index=False)))
    if args.json:
        write_json(args.json, {"repeats": args.repeats, "load_average": load,
                               "cases": table.to_dict(orient="records")})
        print(f"wrote {args.json}")
    return 0


def with_pd_opts(fn):
    import pandas as pd

    with pd.option_context("display.width", 200, "display.max_columns", 20):
        fn()
