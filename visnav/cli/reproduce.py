"""``visnav reproduce``: run the experiment notebooks into HTML reports."""

from __future__ import annotations

import argparse
import math
import sys

from visnav.cli import CommandError

__all__ = [
    "add_parser",
    "run",
]


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "reproduce",
        help="run the experiment notebooks into reports/ (HTML, JSON, index.html)",
        description="Run notebooks with papermill into <out>/<name>.ipynb, .html and .json, "
        "and rebuild <out>/index.html.",
    )
    p.add_argument("names", nargs="*", metavar="NAME",
                   help="notebooks to run: full name, number (01) or topic (default: all)")
    p.add_argument("-p", "--parameter", nargs=2, action="append", default=[],
                   metavar=("KEY", "VALUE"), help="override a notebook parameter (repeatable)")
    p.add_argument("--out", default="reports", help="output folder (default: reports)")
    p.add_argument("--fast", action="store_true", help="run each notebook in its small setting")
    p.add_argument("--show-code", action="store_true", help="keep code cells in the HTML")
    p.add_argument("--timeout", type=float, default=1200.0,
                   help="seconds a cell may run before the notebook is marked timed out")
    p.add_argument("--list", action="store_true", help="list the notebooks and their parameters")
    return p


def run(args) -> int:
    from visnav import reproduce as rp

    if not (args.timeout > 0 and math.isfinite(args.timeout)):  # NaN fails every comparison
        raise ValueError(f"--timeout must be a finite number of seconds > 0, got {args.timeout}")
    if args.list:
        for nb in rp.find_notebooks(args.names):
            print(nb.stem)
            for k, v in rp.notebook_parameters(nb).items():
                if k != "figures_path":
                    print(f"  {k} = {v.get('default')}  {v.get('help') or ''}".rstrip())
        return 0
    overrides = {}
    for key, value in args.parameter:
        if key in overrides:
            raise ValueError(f"parameter {key!r} is given twice")
        overrides[key] = rp.parse_value(value)

    from tqdm import tqdm

    bar = None

    def progress(name: str, i: int, n: int) -> None:
        nonlocal bar
        if bar is None:
            bar = tqdm(total=n, unit="notebook", file=sys.stderr, dynamic_ncols=True)
        bar.n = i
        bar.set_description(name or "done")
        bar.refresh()

    try:
        results = rp.reproduce(args.names, args.out, overrides, fast=args.fast,
                               show_code=args.show_code, cell_timeout=args.timeout,
                               progress=progress)
    finally:
        if bar is not None:
            bar.close()
    for r in results:
        print(f"{r.status:8s} {r.seconds:7.1f} s  {r.name}" + (f"  ({r.error})" if r.error else ""))
    print(f"index: {args.out}/index.html")
    failed = [r.name for r in results if not r.ok]
    if failed:
        raise CommandError(f"{len(failed)} notebook(s) did not finish: {', '.join(failed)}", 1)
    return 0
