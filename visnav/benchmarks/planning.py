"""Planning benchmarks at 240x320: A* and D* Lite first plans, D* Lite local repairs.

The scene (:func:`scene`) is a seeded, detected-path-like mask: a winding free band
that widens toward the bottom of the frame as a path does in perspective, with rocks
on it, speckle noise from the segmentation and a few false path blobs beside it. The
robot starts at the bottom centre and the goal is :func:`visnav.planning.auto_goal`.

Cases, each on the binary grid (``grid_from_mask``) and the pixel-density grid
(``grid_from_cost(segment.cost_map(mask))``):

- first plans by A* and D* Lite, grid set-up included, beside scikit-image's compiled
  ``MCP_Geometric`` (same mean-of-two-cells step cost; it does allow a diagonal to cut
  a blocked corner, so its costs on the binary grid can be a little lower). Target
  100 ms.
- a D* Lite repair after a 5x5 block appears on the current path 25 cells ahead of the
  robot, beside A* from scratch on the changed grid (and, in a second row, beside
  ``MCP_Geometric`` from scratch). Target 10 ms. Every call toggles the block (appears,
  then clears), so the time is the mean of both kinds of local change.

Then a 200x200 grid with two walls (:func:`two_walls`: the path must wind round both,
so A* expands most of the grid) and random grids with 25 % of the cells blocked
(:func:`random_grid`), 1000x1000 and 4000x4000 (one timed run at 4000x4000): A* first
plans beside ``MCP_Geometric`` (target 2x faster at every size), beside pyastar2d (a
compiled C++ A*, when installed; the 240x320 scenes have this row too: it has its own
cost convention, a step costs the entered cell's weight and diagonals may cut blocked
corners, and its search is not optimal, so the case name gives how much dearer its path
is than the corner-cutting optimum and whether it cuts corners), the bytes of search
state per cell in the case names, and at 1000x1000 the D* Lite first plan and its repairs for a 5x5 block ahead of
the robot, half way along the path and near the goal (the backward search must redo
most of its tree for a change near the goal), and after the robot moves 10 cells with
no change. Last, :func:`large_plan` plans on a 5000x5000 random grid in a fresh
process and reports its CPU seconds and peak memory (target under 1 GB):
``python -m visnav.benchmarks.planning 5000``.
"""

from __future__ import annotations

import numpy as np

from visnav import planning
from visnav.bench import Case

__all__ = [
    "BLOCK_AHEAD",
    "scene",
    "random_grid",
    "two_walls",
    "large_plan",
    "cases",
]

#: Steps along the current path at which the benchmark's 5x5 block appears.
BLOCK_AHEAD = 25


def scene(shape: tuple[int, int] = (240, 320), seed: int = 0) -> np.ndarray:
    """A seeded detected-path-like traversability mask.

    Parameters
    ----------
    shape : (rows, cols)
    seed : int
        Seed of the generator (rocks, noise, the band's bends).

    Returns
    -------
    (rows, cols) ndarray of bool
        True where the "detector" says path. The bottom-centre cell is always free.
    """
    rng = np.random.default_rng(seed)
    h, w = shape
    rr, cc = np.indices(shape, dtype=np.float64)
    t = rr / max(h - 1, 1)  # 0 at the top (far), 1 at the bottom (near)
    phase = rng.uniform(0, 2 * np.pi)
    centre = w / 2 + 0.18 * w * np.sin(3.0 * (1 - t) + phase) * (1 - t) ** 0.5
    centre += (w / 2 - centre[-1:, :])  # the path passes under the robot
    half = w * (0.04 + 0.30 * t)
    edge = rng.normal(0, 0.01 * w, (h, 1))  # ragged borders
    mask = np.abs(cc - centre) < half + edge
    # rocks on the path, none right under the robot
    for _ in range(max(1, (h * w) // 6000)):
        r = rng.uniform(0.1, 0.8) * h
        c = centre[int(r), 0] + rng.uniform(-0.8, 0.8) * half[int(r), 0]
        rad = rng.uniform(0.01, 0.03) * w
        mask &= (rr - r) ** 2 + (cc - c) ** 2 > rad * rad
    # false path blobs off the path, and speckle noise everywhere
    for _ in range(4):
        r, c = rng.uniform(0, h), rng.uniform(0, w)
        rad = rng.uniform(0.02, 0.05) * w
        mask |= (rr - r) ** 2 + (cc - c) ** 2 < rad * rad
    mask ^= rng.random(shape) < 0.003
    mask[-3:, w // 2 - 2 : w // 2 + 3] = True
    return mask


def _setup(shape: tuple[int, int], kind: str):
    from visnav import segment

    mask = scene(shape, seed=0)
    if kind == "mask":
        cost = planning.grid_from_mask(mask).cost
    else:
        cost = planning.grid_from_cost(segment.cost_map(mask)).cost
    start = (shape[0] - 1, shape[1] // 2)
    goal = planning.auto_goal(planning.Grid(cost), start)
    return np.array(cost), start, goal


def _mcp(cost: np.ndarray, start, goal) -> float:
    from skimage.graph import MCP_Geometric

    mcp = MCP_Geometric(cost, fully_connected=True)
    cum, _ = mcp.find_costs([start], [goal])
    mcp.traceback(goal)
    return float(cum[goal])


class _Toggle:
    """A planned D* Lite whose every call flips a 5x5 block on its path and replans.

    ``where`` places the block: ``"ahead"`` (:data:`BLOCK_AHEAD` steps from the robot),
    ``"mid"`` (half way along the path) or ``"goal"`` (:data:`BLOCK_AHEAD` steps before
    the goal).
    """

    def __init__(self, cost: np.ndarray, start, goal, where: str = "ahead") -> None:
        self.planner = planning.DStarLite(planning.Grid(cost), start, goal)
        first = self.planner.plan()
        n = len(first.path)
        at = {"ahead": BLOCK_AHEAD, "mid": n // 2, "goal": n - 1 - BLOCK_AHEAD}[where]
        r, c = first.path[min(max(at, 3), n - 4)]
        h, w = cost.shape
        rows, cols = np.mgrid[r - 2 : r + 3, c - 2 : c + 3]
        keep = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
        self.cells = np.stack([rows[keep], cols[keep]], axis=1)
        self.before = cost[rows[keep], cols[keep]]
        self.changed = cost.copy()
        self.changed[rows[keep], cols[keep]] = np.inf
        self.blocked = False

    def __call__(self) -> planning.PlanResult:
        self.blocked = not self.blocked
        self.planner.update_cells(self.cells, np.inf if self.blocked else self.before)
        return self.planner.plan()


def _pyastar2d():
    """The pyastar2d module, or None when it is not installed."""
    try:
        import pyastar2d
    except ImportError:  # pragma: no cover - it is in the test extra
        return None
    return pyastar2d


def _pyastar(weights: np.ndarray, start, goal) -> np.ndarray:
    return _pyastar2d().astar_path(weights, start, goal, allow_diagonal=True)


def _pyastar_excess(cost: np.ndarray, start, goal) -> str:
    """How good pyastar2d's path is: its cost with corner cutting allowed against the
    corner-cutting optimum (MCP_Geometric's; the same mean-of-two-cells step costs), and
    whether it cuts a blocked corner (a path our planners may not take)."""
    path = np.asarray(_pyastar(cost.astype(np.float32), start, goal))
    a, b = path[:-1], path[1:]
    length = np.where((a != b).all(axis=1), np.sqrt(2.0), 1.0)
    theirs = float((0.5 * length * (cost[a[:, 0], a[:, 1]] + cost[b[:, 0], b[:, 1]])).sum())
    best = _mcp(cost, start, goal)
    cuts = not np.isfinite(planning.path_cost(planning.Grid(cost), path))
    return (f"its path {100 * (theirs / best - 1):.1f} % dearer than the corner-cutting optimum"
            + (", and cuts blocked corners" if cuts else ""))


def _first_plans(what: str, cost: np.ndarray, start, goal, quick: bool, target_ms: float | None = None,
                 repeats: int | None = None) -> list[Case]:
    """A* first plans (grid set-up included) beside MCP_Geometric (target 2x) and, when
    installed, pyastar2d."""
    ours = lambda: planning.astar(planning.Grid(cost), start, goal)  # noqa: E731
    out = [Case("planning", f"A* first plan, {what}", ours, lambda: _mcp(cost, start, goal),
                "skimage MCP_Geometric", target_ms=target_ms, target_speedup=None if quick else 2.0,
                repeats=repeats)]
    if _pyastar2d() is not None:
        w32 = cost.astype(np.float32)
        out.append(Case("planning", f"A* first plan vs pyastar2d, {what.split(' (')[0]} "
                        f"({_pyastar_excess(cost, start, goal)})", ours, lambda: _pyastar(w32, start, goal),
                        "pyastar2d (C++ A*, corner cutting)", repeats=repeats))
    return out


def two_walls(n: int = 200):
    """An n x n free grid (cost 1) with two walls the path must wind round: one from the
    left edge at a third of the height, one from the right edge at two thirds, each
    leaving a fifth of the width open; start bottom centre, goal top centre."""
    cost = np.ones((n, n))
    cost[n // 3, : n - n // 5] = np.inf
    cost[2 * n // 3, n // 5 :] = np.inf
    return cost, (n - 1, n // 2), (0, n // 2)


def large_plan(n: int = 5000, seed: int = 1) -> dict[str, float]:
    """A* on an n x n random grid (25 % blocked) in this process: CPU seconds of the plan
    (grid set-up included) and the process's peak resident memory, MB."""
    import time

    cost, start, goal = random_grid((n, n), seed=seed)
    t0 = time.process_time()
    res = planning.astar(planning.Grid(cost), start, goal)
    cpu = time.process_time() - t0
    return {"cpu_s": cpu, "peak_rss_mb": _peak_rss_mb(), "reached": float(res.reached),
            "expanded": float(res.expanded)}


def _peak_rss_mb() -> float:
    """Peak resident memory of this process, MB: ``VmHWM`` of /proc/self/status (reset by
    exec, unlike ``ru_maxrss``, which a process started from a large one inherits)."""
    import resource

    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1e3
    except OSError:  # pragma: no cover - not Linux
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3  # pragma: no cover


def _large_plan_subprocess(n: int) -> dict[str, float]:
    """:func:`large_plan` in a fresh interpreter, so its peak memory is its own."""
    import json
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "visnav.benchmarks.planning", str(n)], check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


class _Large:
    """Runs :func:`large_plan` in a subprocess per call; keeps the last figures."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.figures: dict[str, float] = {}

    def __call__(self) -> None:
        self.figures = _large_plan_subprocess(self.n)


def random_grid(shape: tuple[int, int], blocked: float = 0.25, seed: int = 0):
    """A seeded grid with a share of cells blocked at random (cost 1 elsewhere), and the
    bottom-centre start and top-centre goal (both free)."""
    rng = np.random.default_rng(seed)
    cost = np.where(rng.random(shape) < blocked, np.inf, 1.0)
    start, goal = (shape[0] - 1, shape[1] // 2), (0, shape[1] // 2)
    cost[start] = cost[goal] = 1.0
    return cost, start, goal


def cases(quick: bool = False) -> list[Case]:
    shape = (60, 80) if quick else (240, 320)
    size = f"{shape[0]}x{shape[1]}"
    out: list[Case] = []
    for kind in ("mask", "cost"):
        cost, start, goal = _setup(shape, kind)
        label = "binary mask" if kind == "mask" else "pixel-density cost map"
        mcp = lambda cost=cost, start=start, goal=goal: _mcp(cost, start, goal)  # noqa: E731
        out += _first_plans(f"{label} {size}", cost, start, goal, quick, target_ms=100.0)
        out.append(Case(
            "planning", f"D* Lite first plan, {label} {size}",
            lambda cost=cost, start=start, goal=goal: planning.DStarLite(planning.Grid(cost), start, goal).plan(),
            mcp, "skimage MCP_Geometric", target_ms=100.0,
        ))
        toggle = _Toggle(cost, start, goal)
        changed = toggle.changed
        out.append(Case(
            "planning", f"D* Lite replan, 5x5 block on path {BLOCK_AHEAD} cells ahead, {label}",
            toggle,
            lambda changed=changed, start=start, goal=goal: planning.astar(planning.Grid(changed), start, goal),
            "A* from scratch", target_ms=10.0,
        ))
        out.append(Case(
            "planning", f"D* Lite replan (as above) vs compiled, {label}",
            toggle,
            lambda changed=changed, start=start, goal=goal: _mcp(changed, start, goal),
            "skimage MCP_Geometric from scratch", target_ms=10.0,
        ))
    # A grid with two walls, and large random grids (25 % blocked): first plans against
    # MCP and pyastar2d, and D* Lite repairs for a block ahead of the robot, half way
    # along the path and near the goal.
    walls = (60,) if quick else (200,)
    sizes = [("two walls", w, two_walls(w)) for w in walls]
    sizes += [("random 25% blocked", n, random_grid((n, n))) for n in ((100,) if quick else (1000, 4000))]
    for what, n, (cost, start, goal) in sizes:
        big = n >= 4000
        rep = 1 if big else None
        grid = planning.Grid(cost)
        mcp = lambda cost=cost, start=start, goal=goal: _mcp(cost, start, goal)  # noqa: E731
        out += _first_plans(f"{what} {n}x{n} ({planning.ASTAR_BYTES_PER_CELL} B/cell search state + 8 B/cell "
                            f"padded costs)", cost, start, goal, quick, repeats=rep)
        if what == "two walls":
            continue
        if big:
            continue
        dstar = planning.DStarLite(grid, start, goal)
        dstar.plan()
        out.append(Case(
            "planning", f"D* Lite first plan, random 25% blocked {n}x{n} ({dstar.bytes_per_cell:.0f} B/cell)",
            lambda grid=grid, start=start, goal=goal: planning.DStarLite(grid, start, goal).plan(),
            mcp, "skimage MCP_Geometric", repeats=rep,
        ))
        for where, what in (("ahead", f"{BLOCK_AHEAD} cells ahead"), ("mid", "mid-path"),
                            ("goal", f"{BLOCK_AHEAD} cells before the goal")):
            toggle = _Toggle(cost, start, goal, where)
            changed = toggle.changed
            out.append(Case(
                "planning", f"D* Lite replan, 5x5 block {what}, random {n}x{n}", toggle,
                lambda changed=changed, start=start, goal=goal: planning.astar(planning.Grid(changed), start, goal),
                "A* from scratch", repeats=rep,
            ))
        mover = _Mover(grid, start, goal)
        out.append(Case(
            "planning", f"D* Lite replan after the robot moves 10 cells, no change, random {n}x{n}", mover,
            lambda grid=grid, mover=mover, goal=goal: planning.astar(grid, mover.planner.start, goal),
            "A* from scratch", repeats=rep,
        ))
    if not quick:
        large = _Large(5000)
        out.append(Case(
            "planning", "A* first plan, random 25% blocked 5000x5000, fresh process (CPU s, peak MB)", large,
            repeats=1, measure=lambda: dict(large.figures), limits={"peak_rss_mb": 1000.0},
        ))
    return out


class _Mover:
    """A planned D* Lite whose every call moves the start 10 cells along the path (and back)."""

    def __init__(self, grid: planning.Grid, start, goal) -> None:
        self.planner = planning.DStarLite(grid, start, goal)
        path = self.planner.plan().path
        self.cells = [tuple(int(v) for v in path[0]), tuple(int(v) for v in path[min(10, len(path) - 1)])]
        self.k = 0

    def __call__(self) -> planning.PlanResult:
        self.k ^= 1
        self.planner.move_start(self.cells[self.k])
        return self.planner.plan()


if __name__ == "__main__":  # python -m visnav.benchmarks.planning N: large_plan(N) as JSON
    import json
    import sys

    arg = sys.argv[1] if len(sys.argv) > 1 else "5000"
    if not arg.isdigit() or int(arg) < 2:
        sys.exit(f"grid size must be an integer >= 2, got {arg!r}")
    print(json.dumps(large_plan(int(arg))))
