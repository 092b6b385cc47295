"""``visnav plan``: a least-cost path across a traversability map or a cost map.

MAP is a grayscale image read with :func:`visnav.image.load_gray` (a color file is
converted to luma). Without ``--cost`` it is a mask: 0 = blocked, 255 = free, and any
value >= 128 counts as free. With ``--cost`` it is a cost image: 0 = free and cheapest,
255 = worst; a cell costs ``1 + gain * value / 255`` and is blocked where
``value / 255 >= threshold`` (see :func:`visnav.planning.grid_from_cost`).

Exit status: 0 with a path, 2 when there is none (one line on stderr saying why),
1 for bad input (unreadable map, malformed ``ROW,COL``, a point outside the map), 3 for
a map of more than :data:`MAX_PLAN_CELLS` cells (refused before planning starts).
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from visnav.cli import EXIT_STATUSES, CommandError

#: Largest map planned on, in cells (2048 x 2048): memory and time grow with the cells.
MAX_PLAN_CELLS = 2048 * 2048

__all__ = [
    "add_parser",
    "run",
]

_WHY = {
    "start_blocked": "the start cell is blocked",
    "goal_blocked": "the goal cell is blocked",
    "unreachable": "the goal cannot be reached from the start",
    "local_minimum": "the potential field stopped in a local minimum (try --fallback)",
}


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "plan", help="plan a path across a mask or cost-map image",
        description="Plan a least-cost 8-connected path across a traversability mask "
                    "(0 = blocked, 255 = free) or, with --cost, a cost image (0 = free, "
                    "255 = worst). Exit status 2 when there is no path.",
        epilog=f"size limit: maps of up to {MAX_PLAN_CELLS:,} cells (pixels).\n\n{EXIT_STATUSES}",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("map", metavar="MAP", help="grayscale map image (PNG, ...)")
    p.add_argument("--start", required=True, metavar="ROW,COL", help="start cell, e.g. 239,160")
    p.add_argument("--goal", required=True, metavar="ROW,COL|auto",
                   help="goal cell, e.g. 0,160, or 'auto': the reachable cell farthest ahead "
                   "(the topmost row reachable from the start, mid-way across its reachable cells)")
    p.add_argument("--algo", choices=("astar", "dstar-lite", "field"), default="astar",
                   help="planner (default: astar)")
    p.add_argument("--cost", action="store_true",
                   help="read MAP as a cost image (0 = free, 255 = worst) instead of a mask")
    p.add_argument("--gain", default="10", metavar="G",
                   help="with --cost: a cell costs 1 + G * value/255 (default: 10)")
    p.add_argument("--threshold", default="0.5", metavar="T",
                   help="with --cost: cells with value/255 >= T are blocked (default: 0.5)")
    p.add_argument("--inflate", default="0", metavar="R",
                   help="grow obstacles by R cells (default: 0)")
    p.add_argument("--slope", default="1", metavar="K",
                   help="with --algo field: tilt per cell of distance to the goal (default: 1)")
    p.add_argument("--fallback", action="store_true",
                   help="with --algo field: finish with A* from a local minimum")
    p.add_argument("--json", action="store_true",
                   help='print {"cost": .., "path": [[row, col], ...], "expanded": ..}')
    p.add_argument("--out", metavar="PNG", help="draw the path onto the map and save it as PNG")
    return p


def _cell(text: str, name: str, shape: tuple[int, int]) -> tuple[int, int]:
    parts = text.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        row, col = int(parts[0].strip()), int(parts[1].strip())
    except ValueError:
        raise ValueError(f"{name} must be ROW,COL with two integers, got {text!r}") from None
    if not (0 <= row < shape[0] and 0 <= col < shape[1]):
        raise ValueError(f"{name} {row},{col} lies outside the {shape[0]}x{shape[1]} map")
    return row, col


def _number(text: str, name: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"{name} must be a number, got {text!r}") from None
    if not np.isfinite(v):
        raise ValueError(f"{name} must be a finite number, got {text!r}")
    return v


def _draw(gray: np.ndarray, path: np.ndarray) -> np.ndarray:
    """The map as RGB with the path in red, the start in green and the goal in blue."""
    rgb = np.repeat(gray[:, :, None], 3, axis=2)
    rgb[path[:, 0], path[:, 1]] = (255, 0, 0)
    h, w = gray.shape
    for (r, c), color in ((path[0], (0, 200, 0)), (path[-1], (0, 80, 255))):
        rgb[max(r - 2, 0) : min(r + 3, h), max(c - 2, 0) : min(c + 3, w)] = color
    return rgb


def run(args) -> int:
    from visnav import planning
    from visnav.image import load_gray, save_png

    from visnav._checks import check_cells

    if args.out and not args.out.lower().endswith(".png"):
        raise ValueError(f"--out writes a PNG image, so its name must end in .png, got {args.out!r}")
    if args.out:
        from visnav._io import check_writable

        check_writable(args.out)
    gray = load_gray(args.map)
    check_cells(*gray.shape, MAX_PLAN_CELLS, f"map {args.map}")
    start = _cell(args.start, "--start", gray.shape)
    auto = args.goal.strip().lower() == "auto"
    goal = None if auto else _cell(args.goal, "--goal", gray.shape)
    inflate = _number(args.inflate, "--inflate")
    if inflate < 0:
        raise ValueError(f"--inflate must be >= 0 cells, got {args.inflate}")
    if args.cost:
        grid = planning.grid_from_cost(gray, gain=_number(args.gain, "--gain"),
                                       threshold=_number(args.threshold, "--threshold"),
                                       inflate_radius=inflate)
    else:
        grid = planning.grid_from_mask(gray >= 128, inflate_radius=inflate)
    if auto:
        if grid.blocked[start]:
            raise CommandError(f"no path from {start[0]},{start[1]}: {_WHY['start_blocked']}", 2)
        goal = planning.auto_goal(grid, start)
        if goal is None:
            raise CommandError(f"no goal ahead of {start[0]},{start[1]}: the start reaches no other cell", 2)
        if not args.json:
            print(f"goal (auto): {goal[0]},{goal[1]}")
    if args.algo == "astar":
        res = planning.astar(grid, start, goal)
    elif args.algo == "dstar-lite":
        res = planning.dstar_lite(grid, start, goal)
    else:
        res = planning.potential_field(grid, start, goal, slope=_number(args.slope, "--slope"),
                                       fallback=args.fallback)
    if not res.reached:
        why = _WHY.get(res.reason or "", res.reason)
        raise CommandError(f"no path from {start[0]},{start[1]} to {goal[0]},{goal[1]}: {why}", 2)
    if args.out:
        save_png(args.out, _draw(gray, res.path))
    if args.json:
        print(json.dumps({"cost": res.cost, "path": res.path.tolist(), "expanded": res.expanded,
                          "goal": list(goal)}))
    else:
        print(f"{res.algorithm}: cost {res.cost:.3f} over {len(res.path)} cells "
              f"({res.expanded} expanded)")
        if args.out:
            print(f"wrote {args.out}")
    return 0
