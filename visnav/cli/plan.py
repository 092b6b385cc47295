"""``visnav plan``: a least-cost path across a traversability map or a cost map.

MAP is a grayscale image read with :func:`visnav.image.load_gray` (a color file is
converted to luma). Without ``--cost`` it is a mask: 0 = blocked, 255 = free, and any
value >= 128 counts as free. With ``--cost`` it is a cost image: 0 = free and cheapest,
255 = worst; a cell costs ``1 + gain * value / 255`` and is blocked where
``value / 255 >= threshold`` (see :func:`visnav.planning.grid_from_cost`).

``--start-from POSES`` takes the start from the last pose of a pose file that
``visnav odometry --out`` wrote (CSV ``frame,x,y,theta``, or its TUM / KITTI formats),
on a map that ``visnav odometry --map-cells MAP.png`` wrote: beside the map,
``MAP.png.json`` gives the world position of cell (0, 0) and the metres per cell.

The drawing (``--out``) shows the map in gray, the path in red, the start as a green disc
and the goal as a blue one, each outlined in black and white; the line and discs grow
with the map so that they stay visible when the image is shown scaled down.

Exit status: 0 with a path, 2 when there is none (one line on stderr saying why),
1 for bad input (unreadable map, malformed ``ROW,COL``, a point outside the map), 3 for
a map of more than :data:`MAX_PLAN_CELLS` cells (refused before planning starts).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from visnav.cli import EXIT_STATUSES, CommandError

#: Largest map planned on, in cells (2048 x 2048): memory and time grow with the cells.
MAX_PLAN_CELLS = 2048 * 2048

__all__ = [
    "add_parser",
    "marker_sizes",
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
    start = p.add_mutually_exclusive_group(required=True)
    start.add_argument("--start", metavar="ROW,COL", help="start cell, e.g. 239,160")
    start.add_argument("--start-from", metavar="POSES",
                       help="start at the last pose of this pose file (visnav odometry --out) on a map "
                            "written by visnav odometry --map-cells (its MAP.png.json places the cells)")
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


#: Colours of the drawing: path, start and goal (RGB).
PATH_COLOR, START_COLOR, GOAL_COLOR = (255, 0, 0), (0, 200, 0), (0, 80, 255)


def marker_sizes(shape: tuple[int, int]) -> tuple[int, int]:
    """(path line width, marker disc radius) in pixels for a map of ``shape`` (rows, cols).

    About 1/150 and 1/30 of the shorter side, at least 1 and 4 pixels: a map shown at a
    third of its size still shows a line one pixel wide and discs of several pixels.
    """
    side = min(shape)
    return max(1, round(side / 150)), max(4, round(side / 30))


def _draw(gray: np.ndarray, path: np.ndarray) -> np.ndarray:
    """The map as RGB with the path in red, the start in green and the goal in blue."""
    import cv2

    rgb = np.ascontiguousarray(np.repeat(gray[:, :, None], 3, axis=2))
    width, radius = marker_sizes(gray.shape)
    pts = np.ascontiguousarray(path[:, ::-1], dtype=np.int32).reshape(-1, 1, 2)  # (x, y) = (col, row)
    if width == 1:
        rgb[path[:, 0], path[:, 1]] = PATH_COLOR
    else:
        cv2.polylines(rgb, [pts], False, PATH_COLOR, thickness=width, lineType=cv2.LINE_8)
    for (r, c), color in ((path[0], START_COLOR), (path[-1], GOAL_COLOR)):
        centre = (int(c), int(r))
        cv2.circle(rgb, centre, radius + 2, (0, 0, 0), thickness=-1)  # dark ring on light maps
        cv2.circle(rgb, centre, radius + 1, (255, 255, 255), thickness=-1)  # light ring on dark ones
        cv2.circle(rgb, centre, radius, color, thickness=-1)
    return rgb


def _start_from(poses_file: str, map_file: str, shape: tuple[int, int]) -> tuple[int, int]:
    """The map cell of the last pose in ``poses_file``, placed by ``map_file``'s ``.json``."""
    import json
    import math

    from visnav._io import check_input
    from visnav.io import read_trajectory

    check_input(poses_file, "--start-from")
    meta_file = Path(f"{map_file}.json")
    if not meta_file.exists():
        raise ValueError(f"--start-from needs {meta_file}, which visnav odometry --map-cells writes beside "
                         f"the map, to place the pose on {map_file}; give --start ROW,COL instead")
    check_input(meta_file, "map placement")
    try:
        meta = json.loads(meta_file.read_text(encoding="utf-8"))
        ox, oy = (float(v) for v in meta["origin_xy_m"])
        m = float(meta["m_per_cell"])
        rows, cols = (int(v) for v in meta["shape"])
    except (ValueError, KeyError, TypeError, UnicodeDecodeError):
        raise ValueError(f"{meta_file} must be JSON with origin_xy_m [x, y], m_per_cell and shape "
                         "[rows, cols], as visnav odometry --map-cells writes it") from None
    if not (math.isfinite(ox) and math.isfinite(oy) and math.isfinite(m) and m > 0):
        raise ValueError(f"{meta_file} holds a non-finite origin or a cell size <= 0")
    if (rows, cols) != tuple(shape):
        raise ValueError(f"{meta_file} describes a {rows}x{cols} map but {map_file} is {shape[0]}x{shape[1]}; "
                         "they are not from one run")
    x, y, _ = read_trajectory(poses_file).poses[-1]
    row, col = round((oy - y) / m), round((x - ox) / m)
    if not (0 <= row < shape[0] and 0 <= col < shape[1]):
        raise ValueError(f"the last pose of {poses_file} ({x:.2f}, {y:.2f} m) lies at cell {row},{col}, "
                         f"outside the {shape[0]}x{shape[1]} map {map_file}")
    return row, col


def run(args) -> int:
    from visnav import planning
    from visnav.image import load_gray, save_png

    from visnav._checks import check_cells

    if args.out and not args.out.lower().endswith(".png"):
        raise ValueError(f"--out writes a PNG image, so its name must end in .png, got {args.out!r}")
    from visnav._io import check_input, check_outputs

    check_input(args.map, "map")
    check_outputs({"--out": args.out}, {"MAP": args.map, "--start-from": args.start_from})
    gray = load_gray(args.map)
    check_cells(*gray.shape, MAX_PLAN_CELLS, f"map {args.map}")
    if args.start_from is not None:
        start = _start_from(args.start_from, args.map, gray.shape)
        if not args.json:
            print(f"start (last pose of {args.start_from}): {start[0]},{start[1]}")
    else:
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
