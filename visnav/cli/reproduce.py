"""``visnav reproduce``: run the experiment notebooks into HTML reports."""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

from visnav.cli import CommandError

__all__ = [
    "Progress",
    "add_parser",
    "run",
]


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "reproduce",
        help="run the experiment notebooks into reports/ (HTML, JSON, index.html)",
        description="Run notebooks with papermill into reports/<name>.ipynb, .html and .json, "
        "and rebuild reports/index.html. A notebook given -p overrides goes to its own folder "
        "reports/runs/<name>-<hash of its parameters>/ (unless --out names the folder), so it "
        "never replaces the reference report.",
    )
    p.add_argument("names", nargs="*", metavar="NAME",
                   help="notebooks to run: full name, number (01) or topic (default: all)")
    p.add_argument("-p", "--parameter", nargs=2, action="append", default=[],
                   metavar=("KEY", "VALUE"), help="override a notebook parameter (repeatable)")
    p.add_argument("--out", default=None,
                   help="put every report in this folder (default: reports/, variant runs in "
                   "reports/runs/<name>-<hash>/)")
    p.add_argument("-j", "--jobs", type=int, default=None,
                   help="notebooks run at the same time (default: the number of cores)")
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
        overrides[key] = value  # text: checked against each notebook's declared type
    jobs = args.jobs if args.jobs is not None else (os.cpu_count() or 1)
    if jobs < 1:
        raise ValueError(f"--jobs must be >= 1, got {args.jobs}")

    progress = Progress(sys.stderr)
    try:
        results = rp.reproduce(args.names, args.out, overrides, fast=args.fast,
                               show_code=args.show_code, cell_timeout=args.timeout,
                               progress=progress, jobs=jobs)
    finally:
        progress.close()
    for r in results:
        where = f"{r.folder}/" if r.folder else ""
        print(f"{r.status:8s} {r.seconds:7.1f} s  {where}{r.name}" + (f"  ({r.error})" if r.error else ""))
    print(f"index: {args.out or rp.DEFAULT_OUT}/index.html")
    failed = [r.name for r in results if not r.ok]
    if failed:
        raise CommandError(f"{len(failed)} notebook(s) did not finish: {', '.join(failed)}", 1)
    return 0


class Progress:
    """One progress bar that redraws in place on a terminal; plain lines otherwise.

    Called as ``progress(name, done, total)`` by :func:`visnav.reproduce.reproduce`.
    """

    def __init__(self, stream):
        self.stream = stream
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self.bar = None
        self.t0 = time.perf_counter()

    def __call__(self, name: str, done: int, total: int) -> None:
        if self.tty:
            if self.bar is None:
                from tqdm import tqdm

                self.bar = tqdm(total=total, unit="notebook", file=self.stream, dynamic_ncols=True,
                                desc="running", leave=True)
            if done:
                self.bar.set_postfix_str(f"last: {name}", refresh=False)
                self.bar.update(done - self.bar.n)
        elif done == 0:
            print(f"running {total} notebook(s)", file=self.stream, flush=True)
        else:
            print(f"[{done}/{total}] {name} finished ({time.perf_counter() - self.t0:.0f} s elapsed)",
                  file=self.stream, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
