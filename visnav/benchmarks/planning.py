"""Planning benchmarks at 240x320: A* and D* Lite first plans, D* Lite local repairs.

The scene (:func:`scene`) is a seeded, detected-path-like mask: a winding free band
that widens toward the bottom of the frame as a path does in perspective, with rocks
on it, speckle noise from the segmentation and a few false path blobs beside it. The
robot starts at the bottom centre and the goal is :func:`visnav.planning.auto_goal`.

Cases, each on the binary grid (``grid_from_mask``) and the pixel-density grid
(``grid_from_cost(segment.cost_map(mask))``):

- first plans by A* and D* Lite, grid set-up included, beside scikit-image's compiled
  ``MCP_Geometric`` (same mean-of-two-cells step cost; it does allow a diagonal to cut
  a blocked corner, so its costs on the binary grid can be a little lower), and A* on
  pyastar2d's move model beside pyastar2d. Target 100 ms.
- a D* Lite repair after a 5x5 block appears on the current path 25 cells ahead of the
  robot, beside A* from scratch on the changed grid (and, in a second row, beside
  ``MCP_Geometric`` from scratch). Target 10 ms. Every call toggles the block (appears,
  then clears), so the time is the mean of both kinds of local change.

Then a 200x200 grid with two walls (:func:`two_walls`: the path must wind round both,
so A* expands most of the grid) and random grids with 25 % of the cells blocked
(:func:`random_grid`), 1000x1000, 2000x2000 and 4000x4000 (one timed run at 4000x4000):
A* first plans beside ``MCP_Geometric`` (target 2x faster; not at 2000x2000), the bytes
of search state per cell in the case names, and beside pyastar2d (a compiled C++ A*,
when installed; the 240x320 scenes have these rows too) on one metric, pyastar2d's own
move model (:data:`visnav.planning.PYASTAR2D_MOVES`: a diagonal as long as a straight
step, a step costs the cell entered, diagonals may pass blocked corners), 8- and
4-connected, target 1x. pyastar2d is an optimal A* on that model (an admissible
heuristic, weights of at least 1): the case names give both paths' costs under it
(:func:`pyastar_agreement`). The bundled mazes (:func:`visnav.datasets.load_maze`) are
planned 4-connected beside pyastar2d, and the case fails unless the path has the
published number of cells (:func:`maze_case`). At 1000x1000 come the D* Lite first plan
and its repairs for a 5x5 block ahead of the robot, half way along the path and near
the goal, each beside A* from scratch and beside a fresh D* Lite plan (target 1x: near
the goal, where the backward search must redo most of its tree, the planner starts
afresh, see :data:`visnav.planning.REPAIR_FRESH_SHARE` and :func:`repair_profile`), and
after the robot moves 10 cells with no change. Last, :func:`large_plan` plans on a
5000x5000 random grid in a fresh process and reports its CPU seconds and peak memory
(target under 1 GB): ``python -m visnav.benchmarks.planning 5000``.

Timing: every first plan builds its :class:`~visnav.planning.Grid` (a padded float64
copy of the costs) inside the timed call; pyastar2d copies its float32 weights inside
its own call. Memory the allocator hands out afresh costs page faults on first touch
(A*'s search state is allocated unfilled, so only the part a search reaches is faulted
in); the ``cpu_ms`` column counts them, as it counts all of this process's time.
"""

from __future__ import annotations

import numpy as np

from visnav import planning
from visnav.bench import Case

__all__ = [
    "BLOCK_AHEAD",
    "maze_case",
    "pyastar_agreement",
    "repair_profile",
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
        at = min(max(at, 3), n - 4)
        r, c = first.path[at]
        self.share = self.planner.cost_to_goal((int(r), int(c))) / first.cost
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


def _pyastar(weights: np.ndarray, start, goal, diagonal: bool = True) -> np.ndarray:
    return _pyastar2d().astar_path(weights, start, goal, allow_diagonal=diagonal)


def _pyastar_moves(connectivity: int) -> dict:
    """pyastar2d's move model as :func:`visnav.planning.astar` arguments."""
    return dict(planning.PYASTAR2D_MOVES, connectivity=connectivity)


def pyastar_agreement(cost: np.ndarray, start, goal, connectivity: int = 8) -> str:
    """How pyastar2d's path compares with ours on its own move model: the two path costs,
    both under that model (:func:`visnav.planning.path_cost`), as a phrase for a case name."""
    moves = _pyastar_moves(connectivity)
    grid = planning.Grid(cost)
    theirs = np.asarray(_pyastar(cost.astype(np.float32), start, goal, connectivity == 8))
    their_cost = planning.path_cost(grid, theirs, **moves) if len(theirs) else float("inf")
    ours = planning.astar(grid, start, goal, **moves).cost
    if np.isclose(their_cost, ours, rtol=1e-9, atol=1e-9):
        return f"both paths cost {ours:.6g}"
    return f"its path costs {their_cost:.6g}, ours {ours:.6g}"


def _first_plans(what: str, cost: np.ndarray, start, goal, quick: bool, target_ms: float | None = None,
                 repeats: int | None = None) -> list[Case]:
    """A* first plans (grid set-up included) beside MCP_Geometric (target 2x) and, when
    installed, pyastar2d on its own move model, 8- and 4-connected."""
    ours = lambda: planning.astar(planning.Grid(cost), start, goal)  # noqa: E731
    out = [Case("planning", f"A* first plan, {what}", ours, lambda: _mcp(cost, start, goal),
                "skimage MCP_Geometric", target_ms=target_ms, target_speedup=None if quick else 2.0,
                repeats=repeats)]
    if _pyastar2d() is not None:
        out += _pyastar_cases(what.split(" (")[0], cost, start, goal, quick, repeats)
    return out


def _pyastar_cases(what: str, cost: np.ndarray, start, goal, quick: bool, repeats: int | None,
                   connectivities=(8, 4)) -> list[Case]:
    """A* on pyastar2d's move model (grid set-up included) beside pyastar2d (its float32
    weights made before the timing), target 1x."""
    w32 = cost.astype(np.float32)
    out = []
    for conn in connectivities:
        moves = _pyastar_moves(conn)
        out.append(Case(
            "planning", f"A* {conn}-connected, pyastar2d's moves (diagonal = straight, cost of the cell entered), "
            f"{what} ({pyastar_agreement(cost, start, goal, conn)})",
            lambda moves=moves: planning.astar(planning.Grid(cost), start, goal, **moves),
            lambda conn=conn: _pyastar(w32, start, goal, conn == 8), "pyastar2d (C++ A*)",
            target_speedup=None if quick else 1.0, repeats=repeats))
    return out


def maze_case(name: str, repeats: int | None = None) -> Case:
    """The shortest 4-connected path through a bundled maze (:func:`visnav.datasets.load_maze`),
    beside pyastar2d; raises when our path's length differs from the published one."""
    from visnav.datasets import load_maze

    maze = load_maze(name)
    cost = np.where(maze.free, 1.0, np.inf)
    moves = _pyastar_moves(4)

    def ours() -> planning.PlanResult:
        res = planning.astar(planning.Grid(cost), maze.start, maze.goal, **moves)
        if len(res.path) != maze.published_cells:
            raise AssertionError(f"maze {name}: path of {len(res.path)} cells, published {maze.published_cells}")
        return res

    cells = len(ours().path)
    w32 = cost.astype(np.float32)
    base = (lambda: _pyastar(w32, maze.start, maze.goal, False)) if _pyastar2d() is not None else None
    return Case("planning", f"A* through the {name} maze {maze.free.shape[0]}x{maze.free.shape[1]}, 4-connected "
                f"(path {cells} cells, published {maze.published_cells})", ours, base,
                "pyastar2d (C++ A*)" if base else "", target_speedup=1.0 if base else None, repeats=repeats)


def repair_profile(n: int = 1000, shares=(0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.5, 0.7, 0.9),
                   seed: int = 0, repeats: int = 3) -> list[dict[str, float]]:
    """CPU time of a D* Lite repair against a fresh D* Lite plan, by where the change lies.

    On a random n x n grid (25 % blocked), a 5 x 5 block appears on the planned path at
    each share of the path's cost from the goal; the repair runs with the fresh-plan
    fallback off. Returns per share the repair's and the fresh plan's CPU ms (medians of
    ``repeats`` runs) and their ratio: :data:`visnav.planning.REPAIR_FRESH_SHARE` is
    about where the ratio crosses 1.
    """
    import copy
    import time

    cost, start, goal = random_grid((n, n), seed=seed)
    grid = planning.Grid(cost)
    base = planning.DStarLite(grid, start, goal, fresh_share=0.0)  # the repair itself, however dear
    first = base.plan()
    def cpu(func) -> float:
        runs = []
        for _ in range(repeats):
            t0 = time.process_time()
            func()
            runs.append(time.process_time() - t0)
        return float(np.median(runs))

    fresh = cpu(lambda: planning.DStarLite(grid, start, goal).plan())
    out = []
    for share in shares:
        to_goal = np.array([base.cost_to_goal(tuple(c)) for c in first.path])
        k = int(np.argmin(np.abs(to_goal - share * first.cost)))
        r, c = first.path[min(max(k, 3), len(first.path) - 4)]
        block = np.argwhere(np.ones((5, 5), bool)) + (r - 2, c - 2)
        copies = [copy.deepcopy(base) for _ in range(repeats)]

        def repair_once() -> None:
            planner = copies.pop()
            planner.update_cells(block, np.inf)
            planner.plan()

        repair = cpu(repair_once)
        out.append({"share": share, "repair_ms": repair * 1e3, "fresh_ms": fresh * 1e3, "ratio": repair / fresh})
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
    sizes += [("random 25% blocked", n, random_grid((n, n))) for n in ((100,) if quick else (1000, 2000, 4000))]
    for what, n, (cost, start, goal) in sizes:
        big = n >= 4000
        rep = 1 if big else None
        if n == 2000:  # only against pyastar2d
            if _pyastar2d() is not None:
                out += _pyastar_cases(f"{what} {n}x{n}", cost, start, goal, quick, rep)
            continue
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
            out.append(Case(
                "planning", f"D* Lite replan (as above, {toggle.share:.2f} of the path's cost from the goal) "
                f"vs a fresh D* Lite plan, random {n}x{n}", toggle,
                lambda changed=changed, start=start, goal=goal: planning.DStarLite(
                    planning.Grid(changed), start, goal).plan(),
                "D* Lite planned afresh", target_speedup=None if quick else 1.0, repeats=rep,
            ))
        mover = _Mover(grid, start, goal)
        out.append(Case(
            "planning", f"D* Lite replan after the robot moves 10 cells, no change, random {n}x{n}", mover,
            lambda grid=grid, mover=mover, goal=goal: planning.astar(grid, mover.planner.start, goal),
            "A* from scratch", repeats=rep,
        ))
    out.append(maze_case("small"))
    if not quick:
        out.append(maze_case("large", repeats=1))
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
    if arg == "repair":  # python -m visnav.benchmarks.planning repair: repair_profile() as a table
        for row in repair_profile():
            print(f"share {row['share']:.2f}  repair {row['repair_ms']:8.1f} ms  fresh {row['fresh_ms']:8.1f} ms  "
                  f"ratio {row['ratio']:.2f}")
        sys.exit(0)
    if not arg.isdigit() or int(arg) < 2:
        sys.exit(f"grid size must be an integer >= 2, got {arg!r}")
    print(json.dumps(large_plan(int(arg))))
