"""Path planning on a traversability grid: A*, D* Lite and a tilted potential field.

Thesis 4.6 turns the per-pixel path mask into a workspace in two ways: the binary mask
itself (every path pixel is free, every other pixel blocked) or a *pixel-density* cost
map (the mask blurred and inverted, so a cell's cost grows with the non-path pixels
around it). Section 5.5 plans from the bottom centre of the frame to a goal with D*.
This module plans on either kind of map.

Grid and cost convention
------------------------
A :class:`Grid` holds one traversal cost per cell, a float64 array of shape (H, W):
a finite cost > 0 for a free cell, ``inf`` for a blocked one. Cells are addressed as
``(row, col)``. Each cell is joined to its 8 neighbours, and **a step from cell a to
a neighbour b costs**

    ``length(a, b) * (cost[a] + cost[b]) / 2``,

where ``length`` is 1 for a horizontal or vertical step and sqrt(2) for a diagonal one
(the mean of the two cells' costs times the distance between their centres, as in
scikit-image's ``MCP_Geometric``). A step into a blocked cell costs ``inf``, and so
does a diagonal step that cuts the corner of a blocked cell (either of the two cells it
passes between is blocked): a robot cannot squeeze between two diagonally touching
obstacles. (``MCP_Geometric`` does allow such steps, so on grids with blocked cells its
costs can be slightly lower.) Every function here (:func:`astar`, :class:`DStarLite`,
:func:`potential_field`, :func:`path_cost`, :func:`is_valid_path`) uses this one
convention, so a path's cost means the same thing whichever planner found it. The cost
of a path is the sum of its steps; a single-cell path costs 0.

:func:`astar` also offers other move models, for comparison with other planners:
4-connected moves, another diagonal length (1: a diagonal as long as a straight step),
a step costing ``length * cost[b]`` (the cell entered) and diagonals past blocked
corners (:data:`PYASTAR2D_MOVES` are pyastar2d's); :func:`path_cost` and
:func:`is_valid_path` take the same arguments.

Grids are built from a mask (:func:`grid_from_mask`: free cells cost 1) or from a cost
image (:func:`grid_from_cost`: cost per cell ``1 + gain * c`` for ``c`` in [0, 1],
blocked where ``c >= threshold``). Either can *inflate* obstacles by a radius in cells,
blocking every cell whose centre lies within that Euclidean distance of a blocked cell.

Planning queries and outcomes
-----------------------------
Every planner returns a :class:`PlanResult`. Start and goal are ``(row, col)`` integer
pairs; a malformed pair raises ``ValueError``, while a well-formed pair that lies
outside the grid is a planning outcome, ``reason="out_of_bounds"`` (a goal projected
beyond a local map is a normal event in a robot's loop). A blocked start or goal gives
``"start_blocked"`` / ``"goal_blocked"``; a goal in another connected component gives
``"unreachable"``; a potential field stuck in a local minimum gives
``"local_minimum"``.

References
----------
.. [1] P. E. Hart, N. J. Nilsson, B. Raphael, "A formal basis for the heuristic
   determination of minimum cost paths", IEEE Trans. SSC 4(2), 1968.
.. [2] S. Koenig, M. Likhachev, "D* Lite", AAAI 2002 (the optimised version, Fig. 4).
.. [3] O. Khatib, "Real-time obstacle avoidance for manipulators and mobile robots",
   IJRR 5(1), 1986.

Examples
--------
>>> import numpy as np
>>> mask = np.ones((5, 7), bool); mask[1:4, 3] = False
>>> res = astar(grid_from_mask(mask), (2, 0), (2, 6))
>>> res.reached, round(res.cost, 3), res.path[0].tolist(), res.path[-1].tolist()
(True, 7.657, [2, 0], [2, 6])
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Sequence

import numpy as np

from visnav._arrays import unique_sorted
from visnav._checks import check_gray, check_int, check_mask, check_positive

__all__ = [
    "ASTAR_BYTES_PER_CELL",
    "REASONS",
    "Grid",
    "PlanResult",
    "grid_from_mask",
    "grid_from_cost",
    "inflate",
    "astar",
    "STEP_COSTS",
    "PYASTAR2D_MOVES",
    "DStarLite",
    "REPAIR_FRESH_SHARE",
    "dstar_lite",
    "TILTS",
    "tilted_potential",
    "steepest_descent",
    "potential_field",
    "path_cost",
    "is_valid_path",
    "octile_distance",
    "reachable",
    "auto_goal",
]

#: Every value :attr:`PlanResult.reason` may take besides ``None``.
REASONS = ("start_blocked", "goal_blocked", "unreachable", "out_of_bounds", "local_minimum")

INF = math.inf

#: Largest ``gain`` of :func:`grid_from_cost` and ``slope`` of :func:`tilted_potential`:
#: beyond it, cell costs and path sums lose precision and then overflow to ``inf``.
MAX_COST_FACTOR = 1e6

#: Bytes of search state :func:`astar` keeps per grid cell beside the grid's padded
#: costs: g (float64), heap position (int32) and one byte (parent step and a closed
#: flag). The open list (a heap of the search front) grows with the front, not the grid.
ASTAR_BYTES_PER_CELL = 8 + 4 + 1
SQRT2 = math.sqrt(2.0)

# The 8 neighbour steps (drow, dcol): 4 straight ones first, then the diagonals.
_STEPS = ((-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1))
_LENGTHS = (1.0, 1.0, 1.0, 1.0, SQRT2, SQRT2, SQRT2, SQRT2)


# --------------------------------------------------------------------------- grids


@dataclass(frozen=True, eq=False)
class Grid:
    """A traversal-cost grid, 8-connected (see the module docstring for step costs).

    Attributes
    ----------
    cost : (H, W) float64 ndarray, read-only
        Cost of each cell: finite and > 0 where free, ``inf`` where blocked.

    Raises
    ------
    ValueError
        If ``cost`` is not a non-empty 2-D array of numbers > 0 (``inf`` allowed).
    """

    cost: np.ndarray

    def __post_init__(self) -> None:
        arr = check_gray(self.cost, "cost")
        if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
            raise ValueError(f"cost must hold numbers, got dtype {arr.dtype}")
        # The private copy is the padded array the searches read (a one-cell blocked
        # border); ``cost`` is a read-only view of its interior, so a grid holds its
        # costs once.
        h, w = arr.shape
        cp = np.empty((h + 2, w + 2))
        cp[0], cp[-1], cp[:, 0], cp[:, -1] = np.inf, np.inf, np.inf, np.inf
        inner = cp[1:-1, 1:-1]
        inner[...] = arr
        lowest = inner.min()  # one pass: NaN if any cell is NaN, else the least cost
        if np.isnan(lowest):
            raise ValueError("cost must not contain NaN (use inf for blocked cells)")
        if lowest <= 0:
            raise ValueError(f"cost must be > 0 in every cell (inf = blocked), got minimum {lowest!r}")
        object.__setattr__(self, "_lowest", float(lowest))
        object.__setattr__(self, "_no_buckets", set())  # move models whose f values are not whole
        cp.setflags(write=False)
        inner.setflags(write=False)
        object.__setattr__(self, "cost", inner)
        object.__setattr__(self, "_cp", cp)

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) of the grid."""
        return self.cost.shape  # type: ignore[return-value]

    @property
    def blocked(self) -> np.ndarray:
        """(H, W) bool, True where the cell cannot be entered."""
        return np.isinf(self.cost)

    @property
    def free(self) -> np.ndarray:
        """(H, W) bool, True where the cell can be entered."""
        return np.isfinite(self.cost)

    @cached_property
    def min_cost(self) -> float:
        """Least cost of a free cell (1.0 if every cell is blocked); scales the heuristic."""
        lowest = self._lowest  # type: ignore[attr-defined]
        return lowest if math.isfinite(lowest) else 1.0

    def contains(self, cell: tuple[int, int]) -> bool:
        """True if ``cell`` = (row, col) lies inside the grid."""
        r, c = cell
        return 0 <= r < self.cost.shape[0] and 0 <= c < self.cost.shape[1]

    @cached_property
    def _padded(self) -> "_Padded":
        return _Padded(self._cp)  # type: ignore[attr-defined]


class _Padded:
    """Flat-index view of a grid with a one-cell blocked border, for the search loops.

    Cell (r, c) has flat index ``(r + 1) * wp + (c + 1)``; neighbour k of index i is
    ``i + offsets[k]`` and never falls off the array, because the border is blocked.
    ``cost`` is the flat padded cost array the compiled searches read;
    ``weights[k][i]`` (built on first use, 64 bytes per cell) is the cost of the step
    from i in direction k (inf if forbidden), for the potential-field descent.
    """

    def __init__(self, cp: np.ndarray) -> None:
        self.wp = cp.shape[1]
        self.offsets = tuple(dr * self.wp + dc for dr, dc in _STEPS)
        self._cp = cp
        self.cost = cp.reshape(-1)  # a view: the padded array is contiguous and read-only

    @cached_property
    def weights(self) -> tuple[memoryview, ...]:
        w8 = _step_weights(self._cp)
        w8.setflags(write=False)
        # memoryviews index like lists (a Python float per item) at no conversion cost
        return tuple(memoryview(w8[k]) for k in range(8))

    def index(self, cell: tuple[int, int]) -> int:
        return (cell[0] + 1) * self.wp + cell[1] + 1

    def cell(self, i: int) -> tuple[int, int]:
        r, c = divmod(i, self.wp)
        return r - 1, c - 1

    def cells(self, flat: np.ndarray) -> np.ndarray:
        """(N, 2) int64 (row, col) of flat indices."""
        r, c = np.divmod(np.asarray(flat, dtype=np.int64), self.wp)
        return np.stack([r - 1, c - 1], axis=1)


def _step_weights(cp: np.ndarray) -> np.ndarray:
    """Per-direction step costs over a padded cost array, shape (8, hp * wp)."""
    hp, wp = cp.shape
    inner = cp[1:-1, 1:-1]
    blocked = np.isinf(cp)
    out = np.full((8, hp, wp), np.inf)
    for k, ((dr, dc), length) in enumerate(zip(_STEPS, _LENGTHS)):
        step = out[k, 1:-1, 1:-1]
        np.add(inner, cp[1 + dr : hp - 1 + dr, 1 + dc : wp - 1 + dc], out=step)
        step *= 0.5 * length
        if dr and dc:  # a diagonal may not cut the corner of a blocked cell
            corner = blocked[1 + dr : hp - 1 + dr, 1:-1] | blocked[1:-1, 1 + dc : wp - 1 + dc]
            step[corner] = np.inf
    return out.reshape(8, hp * wp)


def _cost_of_cell_image(cost: Any) -> np.ndarray:
    """A cost image (uint8 0..255, bool, or float in [0, 1]) as float64 in [0, 1]."""
    arr = check_gray(cost, "cost")
    if arr.dtype == np.uint8:
        return arr.astype(np.float64) / 255.0
    if arr.dtype == bool:
        return arr.astype(np.float64)
    if np.issubdtype(arr.dtype, np.floating):
        arr = arr.astype(np.float64)
        if not np.isfinite(arr).all():
            raise ValueError("cost must be finite everywhere, got NaN or inf")
        lo, hi = float(arr.min()), float(arr.max())
        # a blurred mask may overshoot [0, 1] by rounding error; more than that is a mistake
        if lo < -1e-6 or hi > 1.0 + 1e-6:
            raise ValueError(f"cost must lie in [0, 1] when floating point, got range {lo:.6g} to {hi:.6g}")
        return np.clip(arr, 0.0, 1.0)
    raise ValueError(f"cost must be uint8 (0..255) or float in [0, 1], got dtype {arr.dtype}")


def inflate(blocked: np.ndarray, radius: float) -> np.ndarray:
    """Grow blocked cells by ``radius`` cells.

    Parameters
    ----------
    blocked : (H, W) array_like of bool
        True where a cell is blocked.
    radius : float
        Inflation radius in cells, >= 0. Every cell whose centre lies within this
        Euclidean distance of a blocked cell's centre becomes blocked; 0 changes nothing.
        The edge of the grid is not an obstacle.

    Returns
    -------
    (H, W) ndarray of bool
    """
    from scipy import ndimage

    b = check_mask(blocked, name="blocked")
    r = check_positive(radius, "radius", allow_zero=True)
    if r == 0 or not b.any():
        return b.copy()
    if b.all():
        return b.copy()
    dist = ndimage.distance_transform_edt(~b)
    return dist <= r + 1e-9


def grid_from_mask(mask: Any, inflate_radius: float = 0) -> Grid:
    """A grid from a traversability mask: free cells cost 1, the rest are blocked.

    Parameters
    ----------
    mask : (H, W) array_like
        True (or non-zero) where a cell is traversable, e.g. ``detect_path(rgb).mask``.
    inflate_radius : float, optional
        Obstacle inflation radius in cells (>= 0); see :func:`inflate`.

    Returns
    -------
    Grid
    """
    free = check_mask(mask)
    if free.shape[0] == 0 or free.shape[1] == 0:
        raise ValueError(f"mask must not be empty, got shape {free.shape}")
    blocked = inflate(~free, inflate_radius)
    return Grid(np.where(blocked, np.inf, 1.0))


def grid_from_cost(
    cost: Any, gain: float = 10.0, threshold: float = 0.5, inflate_radius: float = 0
) -> Grid:
    """A grid from a pixel-density cost image (thesis 4.6).

    Parameters
    ----------
    cost : (H, W) array_like
        Traversal cost image: float in [0, 1], or uint8 where 0 = free and 255 = worst
        (scaled by 1/255), e.g. ``cost_map(mask)``.
    gain : float, optional
        Cell cost is ``1 + gain * cost``, so a free cell costs between 1 and ``1 + gain``.
        >= 0; 0 makes every unblocked cell cost 1.
    threshold : float, optional
        Cells with ``cost >= threshold`` are blocked; > 0. The default 0.5 blocks what a
        blurred mask calls mostly not-path while isolated noise pixels stay passable;
        a threshold above 1 blocks nothing.
    inflate_radius : float, optional
        Obstacle inflation radius in cells (>= 0); see :func:`inflate`.

    Returns
    -------
    Grid
    """
    c = _cost_of_cell_image(cost)
    g = check_positive(gain, "gain", allow_zero=True)
    if g > MAX_COST_FACTOR:
        raise ValueError(f"gain must be at most {MAX_COST_FACTOR:g} (larger costs overflow), got {gain!r}")
    t = check_positive(threshold, "threshold")
    blocked = inflate(c >= t, inflate_radius)
    return Grid(np.where(blocked, np.inf, 1.0 + g * c))


# --------------------------------------------------------------------------- results


@dataclass(frozen=True, eq=False)
class PlanResult:
    """Outcome of one planning query.

    Attributes
    ----------
    path : (N, 2) int64 ndarray
        (row, col) of each cell from start to goal inclusive; shape (0, 2) when no path.
    cost : float
        Cost of ``path`` (module convention); ``inf`` when there is no path.
    expanded : int
        Search effort: cells expanded (A*, D* Lite: in this call) or descent steps (field).
    reached : bool
        True only when ``path`` ends at the goal.
    reason : str or None
        None on success, else one of :data:`REASONS`.
    algorithm : str
        ``"astar"``, ``"dstar-lite"``, ``"field"`` or ``"field+astar"`` (field with fallback).
    """

    path: np.ndarray
    cost: float
    expanded: int
    reached: bool
    reason: str | None
    algorithm: str

    def __post_init__(self) -> None:
        p = np.asarray(self.path, dtype=np.int64).reshape(-1, 2)
        p.setflags(write=False)
        object.__setattr__(self, "path", p)
        if self.reason is not None and self.reason not in REASONS:
            raise ValueError(f"reason must be None or one of {REASONS}, got {self.reason!r}")
        if self.reached != (self.reason is None):
            raise ValueError(f"reached={self.reached} contradicts reason={self.reason!r}")


def _failure(reason: str, algorithm: str, expanded: int = 0) -> PlanResult:
    return PlanResult(np.zeros((0, 2), np.int64), INF, expanded, False, reason, algorithm)


def _check_cell(cell: Any, name: str) -> tuple[int, int]:
    """A (row, col) pair of integers, or ValueError."""
    try:
        arr = np.asarray(cell)
    except Exception:  # pragma: no cover - asarray rarely fails
        raise ValueError(f"{name} must be a (row, col) pair of integers, got {cell!r}") from None
    if arr.shape != (2,) or not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
        raise ValueError(f"{name} must be a (row, col) pair of integers, got {cell!r}")
    if np.issubdtype(arr.dtype, np.floating) and not (np.isfinite(arr).all() and (arr == np.round(arr)).all()):
        raise ValueError(f"{name} must be a (row, col) pair of integers, got {cell!r}")
    return int(arr[0]), int(arr[1])


def _check_slope(slope: Any) -> float:
    k = check_positive(slope, "slope")
    if k > MAX_COST_FACTOR:
        raise ValueError(f"slope must be at most {MAX_COST_FACTOR:g} (larger tilts overflow), got {slope!r}")
    return k


def _check_grid(grid: Any) -> Grid:
    if not isinstance(grid, Grid):
        raise ValueError(f"grid must be a visnav.planning.Grid (see grid_from_mask), got {type(grid).__name__}")
    return grid


def _endpoint_problem(grid: Grid, start: tuple[int, int], goal: tuple[int, int]) -> str | None:
    if not grid.contains(start) or not grid.contains(goal):
        return "out_of_bounds"
    if np.isinf(grid.cost[start]):
        return "start_blocked"
    if np.isinf(grid.cost[goal]):
        return "goal_blocked"
    return None


def octile_distance(a: tuple[int, int], b: tuple[int, int]) -> float:
    """Length of the shortest 8-connected move sequence from cell ``a`` to ``b``, in cells."""
    dr, dc = abs(a[0] - b[0]), abs(a[1] - b[1])
    return max(dr, dc) + (SQRT2 - 1.0) * min(dr, dc)


# --------------------------------------------------------------------------- A*


#: Step costs :func:`astar` and :func:`path_cost` offer: ``"mean"`` (the module's
#: convention, length times the mean of the two cells' costs) and ``"enter"`` (length
#: times the cost of the cell entered, as pyastar2d and many grid planners count).
STEP_COSTS = ("mean", "enter")

#: The move model of pyastar2d (``astar_path(..., allow_diagonal=True)``), as keyword
#: arguments of :func:`astar` and :func:`path_cost`: 8-connected, a diagonal step as
#: long as a straight one, a step costs the cell entered, diagonals may pass a blocked
#: corner.
PYASTAR2D_MOVES = {"connectivity": 8, "diagonal": 1.0, "step_cost": "enter", "cut_corners": True}

@dataclass(frozen=True)
class _Moves:
    connectivity: int
    diagonal: float
    enter: bool
    cut: bool

    @property
    def default(self) -> bool:
        return self == _DEFAULT_MOVES

    @property
    def lengths_equal(self) -> bool:
        """Every step has length 1 (no diagonals, or diagonals as long as straight steps)."""
        return self.connectivity == 4 or self.diagonal == 1.0


def _check_moves(connectivity: Any, diagonal: Any, step_cost: Any, cut_corners: Any) -> _Moves:
    if isinstance(connectivity, bool) or connectivity not in (4, 8):
        raise ValueError(f"connectivity must be 4 or 8, got {connectivity!r}")
    try:
        d = float(diagonal)
    except (TypeError, ValueError):
        raise ValueError(f"diagonal must be a step length between 1 and 2, got {diagonal!r}") from None
    if not 1.0 <= d <= 2.0:
        raise ValueError(f"diagonal must be a step length between 1 and 2, got {diagonal!r}")
    if step_cost not in STEP_COSTS:
        raise ValueError(f"step_cost must be one of {', '.join(STEP_COSTS)}, got {step_cost!r}")
    if not isinstance(cut_corners, (bool, np.bool_)):
        raise ValueError(f"cut_corners must be True or False, got {cut_corners!r}")
    return _Moves(int(connectivity), d, step_cost == "enter", bool(cut_corners))


_DEFAULT_MOVES = _Moves(8, SQRT2, False, False)


def astar(grid: Grid, start: Sequence[int], goal: Sequence[int], connectivity: int = 8,
          diagonal: float = SQRT2, step_cost: str = "mean", cut_corners: bool = False) -> PlanResult:
    """Least-cost path by A* with an octile heuristic.

    Parameters
    ----------
    grid : Grid
        Costs and blocked cells.
    start, goal : (row, col) pair of int
        Cells to join.
    connectivity : {8, 4}, optional
        Moves to the 8 neighbours, or to the 4 straight ones only.
    diagonal : float, optional
        Length of a diagonal step, 1 to 2 (default sqrt(2); 1 makes a diagonal as long
        as a straight step).
    step_cost : {"mean", "enter"}, optional
        A step from a to b costs ``length * (cost[a] + cost[b]) / 2`` (the module
        convention) or ``length * cost[b]`` (the cell entered).
    cut_corners : bool, optional
        Allow a diagonal step past a blocked corner (never into a blocked cell).

    The defaults are the module convention; :data:`PYASTAR2D_MOVES` are pyastar2d's.

    Returns
    -------
    PlanResult
        ``algorithm="astar"``; ``expanded`` counts cells taken off the open list;
        ``cost`` is the path's cost under the chosen moves (:func:`path_cost` with
        the same arguments).

    Notes
    -----
    The heuristic is the octile distance (for the chosen diagonal length; Manhattan
    when 4-connected) times the grid's least cell cost, which is a lower bound of
    every step's cost, so it is admissible and consistent and the path is optimal.
    Ties in f are broken toward the smaller heuristic (deeper nodes), which on uniform
    grids avoids expanding whole plateaus.
    When every step is as long as a straight one and the costs are whole numbers, f
    takes whole (or half) values only, and the open list is a ring of buckets, one per
    value of f, each last in first out (an O(1) queue in place of a heap, and the same
    deep-first tie-breaking); otherwise it is an indexed binary heap of the search
    front.
    Step costs are symmetric (``"mean"``; ``"enter"`` with steps of one length, where
    the two directions' path costs differ by a constant, the start's and the goal's
    costs), so the search may run from either end; it starts from the
    less open one (the less cheap free space around it), which on a camera frame's map
    is the far, narrow end: the search then avoids flooding the wide ground at the
    robot's feet. The path is returned from ``start`` either way; among equally cheap
    paths, the two directions may pick different ones.
    The search is a compiled loop (:mod:`visnav._planning_kernels`) over the 8-step
    neighbour table, on flat indices of the padded grid; step costs and the heuristic
    are computed as they are needed, so it keeps :data:`ASTAR_BYTES_PER_CELL` (13)
    bytes per cell (g, heap position, parent direction and flags) beside the grid's
    padded costs, and only for the cells it reaches (the arrays are allocated
    unfilled, so the memory of cells it never reaches is never touched).
    """
    grid = _check_grid(grid)
    start = _check_cell(start, "start")
    goal = _check_cell(goal, "goal")
    moves = _check_moves(connectivity, diagonal, step_cost, cut_corners)
    problem = _endpoint_problem(grid, start, goal)
    if problem:
        return _failure(problem, "astar")
    if start == goal:
        return PlanResult(np.array([start]), 0.0, 0, True, None, "astar")
    from visnav import _planning_kernels as K

    pad = grid._padded
    s, t = pad.index(start), pad.index(goal)
    backward = (not moves.enter or moves.lengths_equal) and _search_from_goal(grid, start, goal)
    if backward:
        s, t = t, s
    # A zeroed flag byte per cell marks it unreached: its calloc'd pages stay untouched
    # until the search reaches them, and so do those of the state the kernels allocate.
    par = np.zeros(K.state_size(pad.cost.size // pad.wp, pad.wp), np.uint8)
    args = (pad.cost, pad.wp, s, t, grid.min_cost, moves.connectivity, moves.enter, moves.cut, moves.diagonal)
    ok = False
    if moves.lengths_equal and moves not in grid._no_buckets and par.size < 2**31:  # type: ignore[attr-defined]
        ok, cost, expanded, path = K.astar_buckets(*args, 1.0 if moves.enter else 0.5, par)
        if not ok:  # some f is not a whole number of units: the heap, from scratch
            grid._no_buckets.add(moves)  # type: ignore[attr-defined]
            par[:] = 0
    if not ok:
        cost, expanded, path = K.astar(*args, par)
    if not path.size:
        return _failure("unreachable", "astar", int(expanded))
    cells = pad.cells(path[::-1] if backward else path)
    if backward and moves.enter:
        cost = path_cost(grid, cells, moves.connectivity, moves.diagonal, "enter", moves.cut)
    return PlanResult(cells, float(cost), int(expanded), True, None, "astar")


def _openness(grid: Grid, cell: tuple[int, int], radius: int) -> float:
    """Sum of 1 / cost over the free cells within ``radius`` (Chebyshev) of ``cell``."""
    r, c = cell
    window = grid.cost[max(r - radius, 0) : r + radius + 1, max(c - radius, 0) : c + radius + 1]
    return float(np.reciprocal(window).sum())  # blocked cells add 1 / inf = 0


def _search_from_goal(grid: Grid, start: tuple[int, int], goal: tuple[int, int]) -> bool:
    """Whether A* should search from the goal back to the start (step costs are symmetric,
    so either way finds an optimal path): from whichever end is the less open, measured
    as the cheap free space around it (:func:`_openness` within an eighth of their octile
    distance, 8 to 256 cells). A search that starts in a narrow place stays narrow for
    longer; one that starts in a wide, cheap place (the bottom of a camera frame, where a
    path is widest) floods it before the heuristic pulls it on.
    """
    radius = int(min(max(8.0, octile_distance(start, goal) / 8.0), 256.0))
    return _openness(grid, goal, radius) < _openness(grid, start, radius)


# --------------------------------------------------------------------------- D* Lite

#: :meth:`DStarLite.plan` searches afresh instead of repairing when a changed cell's cost
#: to the goal is below this share of the start's: on 1000 x 1000 random grids (25 %
#: blocked) a 5 x 5 block that far along the path from the goal costs a repair about as
#: much as a fresh D* Lite plan (``python -m visnav.benchmarks.planning repair``
#: measures the ratio against the share).
REPAIR_FRESH_SHARE = 0.15


class DStarLite:
    """Incremental least-cost planning by D* Lite (optimised version of [2]_).

    The search runs backward from the goal and keeps its g / rhs values between calls,
    so after a few cells change (:meth:`update_cells`) or the robot moves
    (:meth:`move_start`), :meth:`plan` repairs only the part of the search the change
    affects. Costs are those of :func:`astar` on the same grid (the paths may differ
    where several are equally cheap).

    Parameters
    ----------
    grid : Grid
        Initial costs; the planner keeps its own copy.
    start, goal : (row, col) pair of int
        Robot cell and target cell. The goal is fixed for the planner's life.
    fresh_share : float, optional
        :meth:`plan` searches afresh instead of repairing when a cell changed since the
        last plan has a cost to the goal below this share of the start's (a change near
        the goal end of the backward search, which a repair would redo most of); 0
        always repairs. Default :data:`REPAIR_FRESH_SHARE`.

    Notes
    -----
    Keys are ``[min(g, rhs) + h(start, s) + km, min(g, rhs)]`` with the octile
    heuristic scaled by the least cell cost, computed when a key is made, so a start
    move costs O(1): it is folded into the key modifier ``km`` (lazily, at the next
    repair), never by recomputing heuristics. A changed cell alters the steps out of
    every cell of its 3 x 3 block (into the cell, or diagonally past its corner); their
    rhs values are recomputed from their neighbours before the repair. If a cell becomes
    cheaper than the heuristic's scale, the scale drops and every queued key is
    recomputed. The search loops are compiled (:mod:`visnav._planning_kernels`); the
    queue is an indexed binary heap over the open cells, and the per-cell state is g,
    rhs and a heap position (20 bytes) beside the padded costs (8 bytes).

    Examples
    --------
    >>> import numpy as np
    >>> planner = DStarLite(grid_from_mask(np.ones((20, 20), bool)), (19, 10), (0, 10))
    >>> planner.plan().cost
    19.0
    >>> planner.update_cells([(10, 10)], np.inf)
    >>> round(planner.plan().cost, 3)
    19.828
    """

    def __init__(self, grid: Grid, start: Sequence[int], goal: Sequence[int],
                 fresh_share: float = REPAIR_FRESH_SHARE) -> None:
        grid = _check_grid(grid)
        self._fresh_share = check_positive(fresh_share, "fresh_share", allow_zero=True)
        self._shape = grid.shape
        self._start = _check_cell(start, "start")
        self._goal = _check_cell(goal, "goal")
        pad = grid._padded
        self._wp = pad.wp
        self._pc = pad.cost.copy()  # padded flat costs, written by update_cells
        self._hscale = grid.min_cost
        self._initialised = False
        self._nearest_change = INF  # least g (cost to the goal) of a cell changed since the last plan

    # -- state -------------------------------------------------------------------
    def cost_to_goal(self, cell: Sequence[int]) -> float:
        """The search's current cost from ``cell`` (row, col) to the goal: ``inf`` where it
        has not reached (or before the first :meth:`plan`); exact where the last plan
        settled it."""
        cell = _check_cell(cell, "cell")
        if not self._inside(cell):
            raise ValueError(f"cell must lie inside the {self._shape[0]}x{self._shape[1]} grid, got {cell}")
        if not self._initialised:
            return INF
        i = self._idx(cell)
        return float(min(self._g[i], self._rhs[i]))

    @property
    def start(self) -> tuple[int, int]:
        """Current robot cell (row, col)."""
        return self._start

    @property
    def goal(self) -> tuple[int, int]:
        """Target cell (row, col)."""
        return self._goal

    @property
    def grid(self) -> Grid:
        """The planner's current costs as a new :class:`Grid`."""
        h, w = self._shape
        return Grid(self._pc.reshape(h + 2, w + 2)[1:-1, 1:-1])

    @property
    def bytes_per_cell(self) -> float:
        """Bytes of per-cell state the planner holds (g, rhs, heap position, padded cost)."""
        arrays = [self._pc] + ([self._g, self._rhs, self._pos] if self._initialised else [])
        return sum(a.nbytes for a in arrays) / (self._shape[0] * self._shape[1])

    def _idx(self, cell: tuple[int, int]) -> int:
        return (cell[0] + 1) * self._wp + cell[1] + 1

    def _cell(self, i: int) -> tuple[int, int]:
        r, c = divmod(i, self._wp)
        return r - 1, c - 1

    def _inside(self, cell: tuple[int, int]) -> bool:
        return 0 <= cell[0] < self._shape[0] and 0 <= cell[1] < self._shape[1]

    def _initialise(self) -> None:
        n = len(self._pc)
        self._g = np.full(n, INF)
        self._rhs = np.full(n, INF)
        self._pos = np.full(n, -1, np.int32)
        self._hv = np.empty(1024, np.int64)
        self._k1 = np.empty(1024)
        self._k2 = np.empty(1024)
        self._km = 0.0
        self._t = self._idx(self._goal)
        self._s = self._idx(self._start)
        self._rhs[self._t] = 0.0
        self._hv[0], self._k1[0], self._k2[0] = self._t, self._hscale * octile_distance(self._start, self._goal), 0.0
        self._pos[self._t] = 0
        self._size = 1
        self._initialised = True

    def _sync_start(self) -> None:
        """Fold a start move into km, lazily, as the optimised version does."""
        s = self._idx(self._start)
        if s != self._s:
            self._km += self._hscale * octile_distance(self._cell(self._s), self._start)
            self._s = s

    # -- public API --------------------------------------------------------------
    def move_start(self, cell: Sequence[int]) -> None:
        """Move the robot to ``cell`` (row, col); the next :meth:`plan` starts there.

        Raises
        ------
        ValueError
            If ``cell`` is not a (row, col) pair inside the grid.
        """
        cell = _check_cell(cell, "cell")
        if not self._inside(cell):
            raise ValueError(f"cell must lie inside the {self._shape[0]}x{self._shape[1]} grid, got {cell}")
        self._start = cell

    def update_cells(self, cells: Any, new_costs: Any) -> None:
        """Change the cost of some cells (``inf`` blocks them); the next plan repairs the search.

        Parameters
        ----------
        cells : (K, 2) array_like of int
            (row, col) of each changed cell, inside the grid.
        new_costs : float or (K,) array_like of float
            New cost of each cell: > 0, or ``inf`` for blocked.

        Raises
        ------
        ValueError
            If a cell is outside the grid or a cost is NaN or <= 0.
        """
        cells_arr = np.asarray(cells)
        if cells_arr.size == 0:
            return
        if cells_arr.ndim != 2 or cells_arr.shape[1] != 2 or not np.issubdtype(cells_arr.dtype, np.integer):
            raise ValueError(f"cells must be a (K, 2) array of integer (row, col), got shape {cells_arr.shape} "
                             f"and dtype {cells_arr.dtype}")
        h, w = self._shape
        rows, cols = cells_arr[:, 0], cells_arr[:, 1]
        if (rows < 0).any() or (rows >= h).any() or (cols < 0).any() or (cols >= w).any():
            raise ValueError(f"cells must lie inside the {h}x{w} grid, got rows {rows.min()}..{rows.max()} "
                             f"and cols {cols.min()}..{cols.max()}")
        try:
            costs = np.broadcast_to(np.asarray(new_costs, dtype=np.float64), (len(cells_arr),))
        except ValueError:
            raise ValueError(f"new_costs must be one number or one per cell ({len(cells_arr)}), "
                             f"got shape {np.shape(new_costs)}") from None
        if np.isnan(costs).any() or (costs <= 0).any():
            raise ValueError("new_costs must be > 0 or inf (blocked), got NaN or a value <= 0")
        wp = self._wp
        flat = (rows + 1) * wp + cols + 1
        self._pc[flat] = costs
        cheapest = float(costs.min())
        if not self._initialised:
            self._hscale = min(self._hscale, cheapest)
            return
        # Every cell of the 3x3 block around a changed cell has a changed outgoing step
        # (into the cell, or diagonally past its corner).
        before = np.minimum(self._g[flat], self._rhs[flat]).min()
        self._nearest_change = min(self._nearest_change, float(before))
        ring = np.array([-wp - 1, -wp, -wp + 1, -1, 0, 1, wp - 1, wp, wp + 1])
        near = unique_sorted(flat[:, None] + ring[None, :])
        r, c = np.divmod(near, wp)
        self._requeue(near[(r >= 1) & (r <= h) & (c >= 1) & (c <= w)], cheapest)

    def _requeue(self, flat: np.ndarray, cheapest: float) -> None:
        """Re-derive the rhs of cells whose outgoing steps changed (flat indices) and
        requeue them; first, if a cell now costs less than the heuristic's scale
        (``cheapest``), lower the scale and recompute every queued key."""
        from visnav import _planning_kernels as K

        self._sync_start()
        if cheapest < self._hscale:
            self._hscale = cheapest
            self._km = 0.0
            K.dstar_rekey(self._wp, self._g, self._rhs, self._pos, self._hv, self._k1, self._k2, self._size,
                          self._s, self._hscale)
        self._hv, self._k1, self._k2, self._size = K.dstar_cells_changed(
            self._pc, self._wp, self._g, self._rhs, self._pos, self._hv, self._k1, self._k2, self._size,
            flat, self._t, self._s, self._hscale, self._km)

    def grow(self, top: int = 0, bottom: int = 0, left: int = 0, right: int = 0, cost: Any = 1.0) -> None:
        """Extend the grid by rows and columns on its sides, keeping the search state.

        Cell ``(r, c)`` becomes ``(r + top, c + left)`` (so do :attr:`start` and
        :attr:`goal`); the new cells start unsearched, and the next :meth:`plan` carries
        the search into them only as far as they can offer a cheaper path. The plan is
        then the one a planner built on the grown grid would find (same cost; the same
        path unless several are equally cheap). The arrays are copied once per call
        (O(cells)), the search is not redone.

        Parameters
        ----------
        top, bottom, left, right : int
            Rows added above and below, columns added left and right (>= 0).
        cost : float or (H', W') array_like
            Cost of the new cells: one number, or the whole grown grid's costs of which
            only the new cells are read (> 0, or ``inf`` for blocked).

        Raises
        ------
        ValueError
            If a count is negative or not an integer, or a new cost is NaN or <= 0, or
            the array has not the grown shape.
        """
        top, bottom = check_int(top, "top", minimum=0), check_int(bottom, "bottom", minimum=0)
        left, right = check_int(left, "left", minimum=0), check_int(right, "right", minimum=0)
        h, w = self._shape
        hn, wn = h + top + bottom, w + left + right
        if (hn, wn) == (h, w):
            return
        arr = np.asarray(cost, dtype=np.float64)
        if arr.ndim != 0 and arr.shape != (hn, wn):
            raise ValueError(f"cost must be one number or the grown grid's {hn}x{wn} costs, got shape {arr.shape}")
        # the new cells: strips above, below, left and right of the old block
        strips = [(slice(0, top), slice(0, wn)), (slice(top + h, hn), slice(0, wn)),
                  (slice(top, top + h), slice(0, left)), (slice(top, top + h), slice(left + w, wn))]
        wp, wpn = self._wp, wn + 2
        pc = np.full((hn + 2, wpn), np.inf)
        cheapest = INF
        for rows, cols in strips:
            part = arr if arr.ndim == 0 else arr[rows, cols]
            if np.size(part) == 0:
                continue
            if np.isnan(part).any() or (part <= 0).any():
                raise ValueError("cost of the new cells must be > 0 or inf (blocked), got NaN or a value <= 0")
            pc[1 + rows.start : 1 + rows.stop, 1 + cols.start : 1 + cols.stop] = part
            cheapest = min(cheapest, float(np.min(part)))
        old = (slice(1 + top, 1 + top + h), slice(1 + left, 1 + left + w))

        def embed(flat: np.ndarray, fill: float, dtype=np.float64) -> np.ndarray:
            out = np.full((hn + 2, wpn), fill, dtype)
            out[old] = flat.reshape(h + 2, wp)[1:-1, 1:-1]
            return out.reshape(-1)

        pc[old] = self._pc.reshape(h + 2, wp)[1:-1, 1:-1]
        self._pc = pc.reshape(-1)
        self._shape, self._wp = (hn, wn), wpn
        self._start = (self._start[0] + top, self._start[1] + left)
        self._goal = (self._goal[0] + top, self._goal[1] + left)
        if not self._initialised:
            self._hscale = min(self._hscale, cheapest)
            return

        def remap(i):
            r, c = np.divmod(i, wp)
            return (r + top) * wpn + c + left

        self._g, self._rhs = embed(self._g, np.inf), embed(self._rhs, np.inf)
        self._pos = embed(self._pos, -1, np.int32)
        self._hv[: self._size] = remap(self._hv[: self._size])
        self._t, self._s = int(remap(self._t)), int(remap(self._s))
        # Only the new cells next to the old grid can have a finite rhs (the rest see
        # nothing but unsearched cells), and no old cell's rhs changes (its new
        # neighbours have g = inf).
        r0, r1, c0, c1 = top - 1, top + h, left - 1, left + w  # the ring just outside the old block
        ring = [(np.full(w + 2, r), np.arange(c0, c1 + 1)) for r, grew in ((r0, top), (r1, bottom)) if grew]
        ring += [(np.arange(r0, r1 + 1), np.full(h + 2, c)) for c, grew in ((c0, left), (c1, right)) if grew]
        rr, cc = np.concatenate([r for r, _ in ring]), np.concatenate([c for _, c in ring])
        keep = (rr >= 0) & (rr < hn) & (cc >= 0) & (cc < wn)
        self._requeue(unique_sorted((rr[keep] + 1) * wpn + cc[keep] + 1), cheapest)

    def _compute(self, full: bool = False) -> int:
        from visnav import _planning_kernels as K

        self._hv, self._k1, self._k2, self._size, expanded = K.dstar_compute(
            self._pc, self._wp, self._g, self._rhs, self._pos, self._hv, self._k1, self._k2, self._size,
            self._s, self._t, self._hscale, self._km, full)
        return int(expanded)

    def plan(self, max_cells: int | None = None) -> PlanResult:
        """Plan (or repair the last plan) from the current start to the goal.

        Parameters
        ----------
        max_cells : int, optional
            Extract only the first ``max_cells`` steps of the path (what a controller
            follows before the next replan): the repair is the same, and ``cost`` is
            still the whole path's optimal cost, but ``path`` ends early (it is the
            whole path when shorter). By default the whole path.

        Returns
        -------
        PlanResult
            ``algorithm="dstar-lite"``; ``expanded`` counts vertex expansions in this call.
        """
        limit = None if max_cells is None else check_int(max_cells, "max_cells", minimum=1)
        if not (self._inside(self._start) and self._inside(self._goal)):
            return _failure("out_of_bounds", "dstar-lite")
        if not self._initialised:
            self._initialise()
        else:
            self._sync_start()
            if self._repair_dearer_than_fresh():
                self._initialise()
        self._nearest_change = INF
        if self._pc[self._s] == INF:
            return _failure("start_blocked", "dstar-lite")
        if self._pc[self._t] == INF:
            return _failure("goal_blocked", "dstar-lite")
        if self._start == self._goal:
            return PlanResult(np.array([self._start]), 0.0, 0, True, None, "dstar-lite")
        expanded = self._compute()
        if self._rhs[self._s] == INF:
            return _failure("unreachable", "dstar-lite", expanded)
        extracted = self._extract(limit)
        if extracted is None:
            # Safety net: were a stale g (a tie lost to rounding beyond the tolerance of
            # the stopping test) to send the greedy walk astray, settling the whole
            # queue makes every g exact.
            expanded += self._compute(full=True)
            if self._rhs[self._s] == INF:
                return _failure("unreachable", "dstar-lite", expanded)
            extracted = self._extract(limit)
            if extracted is None:  # pragma: no cover - would be a bug in the repair itself
                raise RuntimeError("D* Lite path extraction failed: the search state is inconsistent")
        path, total = extracted
        if limit is not None and path[-1] != self._t:
            total = float(self._rhs[self._s])
        r, c = np.divmod(path, self._wp)
        return PlanResult(np.stack([r - 1, c - 1], axis=1), total, expanded, True, None, "dstar-lite")

    def _repair_dearer_than_fresh(self) -> bool:
        """Whether repairing the search for the cells changed since the last plan is
        expected to cost more than searching afresh.

        The search runs backward from the goal, so a change invalidates the part of the
        search tree beyond it, seen from the goal: near the start, little; near the goal,
        most of the tree, which the repair must first raise and then lower again (about
        twice a fresh search's work). The estimate is the changed cell's share of the
        start's cost to the goal, ``g(change) / g(start)``: below ``fresh_share`` the
        planner starts afresh.
        """
        near = self._nearest_change
        if not math.isfinite(near):
            return False
        gs = min(float(self._g[self._s]), float(self._rhs[self._s]))
        return math.isfinite(gs) and gs > 0 and near < self._fresh_share * gs

    def _extract(self, limit: int | None) -> tuple[np.ndarray, float] | None:
        """Walk from the start by least step cost + g; None when g does not fall strictly."""
        from visnav import _planning_kernels as K

        steps = len(self._pc) if limit is None else limit
        path, total, ok = K.dstar_extract(self._pc, self._wp, self._g, self._s, self._t, steps)
        return (path, float(total)) if ok else None


def dstar_lite(grid: Grid, start: Sequence[int], goal: Sequence[int]) -> PlanResult:
    """One D* Lite plan from scratch (``DStarLite(grid, start, goal).plan()``)."""
    return DStarLite(grid, start, goal).plan()


# --------------------------------------------------------------------------- field


#: The two tilts of thesis 4.6: toward the target, or a linear rise from top to bottom.
TILTS = ("goal", "linear")


def tilted_potential(grid: Grid, goal: Sequence[int], slope: float = 1.0, tilt: str = "goal") -> np.ndarray:
    """The cost map tilted into a potential field (thesis 4.6).

    ``tilt="goal"``: ``cost + slope * distance to the goal`` ("tilting towards the target
    location"). ``tilt="linear"``: ``cost + slope * row``, the map tilted "by raising the
    bottom ... according to a linear function", so the descent runs up the frame whatever
    the goal's column.

    Parameters
    ----------
    grid : Grid
    goal : (row, col) pair of int, inside the grid
    slope : float, optional
        Rise of the potential per cell (of distance from the goal, or of rows), > 0.
    tilt : {"goal", "linear"}

    Returns
    -------
    (H, W) float64 ndarray
        The potential; ``inf`` on blocked cells. The goal is set below every other
        cell, so it is the global minimum (the thesis's remedy for a goal that the
        tilt alone would not make lowest).
    """
    grid = _check_grid(grid)
    goal = _check_cell(goal, "goal")
    if not grid.contains(goal):
        raise ValueError(f"goal must lie inside the {grid.shape[0]}x{grid.shape[1]} grid, got {goal}")
    k = _check_slope(slope)
    if tilt not in TILTS:
        raise ValueError(f"tilt must be one of {', '.join(TILTS)}, got {tilt!r}")
    rr, cc = np.indices(grid.shape, dtype=np.float64)
    u = grid.cost + k * (np.hypot(rr - goal[0], cc - goal[1]) if tilt == "goal" else rr)
    finite = np.isfinite(u)
    low = float(u[finite].min()) if finite.any() else 0.0
    u[goal] = low - k
    return u


def steepest_descent(
    grid: Grid, potential: np.ndarray, start: Sequence[int], goal: Sequence[int]
) -> tuple[np.ndarray, bool]:
    """Follow the potential downhill cell by cell from ``start``.

    At each cell, step to the allowed neighbour (module convention: not blocked, no
    corner cutting) with the steepest descent, ``(U[here] - U[next]) / step length``,
    and stop at the goal or where no neighbour is lower (a local minimum). The
    potential strictly falls at every step, so the walk cannot loop; a revisit is
    still checked and treated as a local minimum.

    Returns
    -------
    trace : (N, 2) int64 ndarray
        The cells visited, from ``start``.
    reached : bool
        True when the last cell is the goal.
    """
    grid = _check_grid(grid)
    u = np.asarray(potential, dtype=np.float64)
    if u.shape != grid.shape:
        raise ValueError(f"potential must have the grid's shape {grid.shape}, got {u.shape}")
    start = _check_cell(start, "start")
    goal = _check_cell(goal, "goal")
    pad = grid._padded
    up = np.full((grid.shape[0] + 2, pad.wp), np.inf)
    up[1:-1, 1:-1] = u
    ul = up.ravel().tolist()
    i, t = pad.index(start), pad.index(goal)
    trace = [i]
    seen = {i}
    inv_len = [1.0 / x for x in _LENGTHS]
    while i != t:
        here = ul[i]
        best, nxt = 0.0, -1
        for k in range(8):
            if pad.weights[k][i] == INF:
                continue
            j = i + pad.offsets[k]
            drop = (here - ul[j]) * inv_len[k]
            if drop > best:
                best, nxt = drop, j
        if nxt < 0 or nxt in seen:
            break
        trace.append(nxt)
        seen.add(nxt)
        i = nxt
    return np.array([pad.cell(j) for j in trace], dtype=np.int64), i == t


def potential_field(
    grid: Grid,
    start: Sequence[int],
    goal: Sequence[int],
    slope: float = 1.0,
    fallback: bool = False,
    tilt: str = "goal",
) -> PlanResult:
    """Plan by steepest descent on the tilted cost map (thesis 4.6).

    Parameters
    ----------
    grid : Grid
    start, goal : (row, col) pair of int
    slope : float, optional
        Tilt per cell of distance to the goal, > 0 (see :func:`tilted_potential`).
    fallback : bool, optional
        If the descent stops in a local minimum, finish with A* from the cell where it
        stopped; the result then has ``algorithm="field+astar"``.
    tilt : {"goal", "linear"}, optional
        How the cost map is tilted (see :func:`tilted_potential`).

    Returns
    -------
    PlanResult
        ``algorithm="field"``; ``expanded`` is the number of descent steps (plus A*'s
        expansions after a fallback). Stuck without fallback: ``reached=False``,
        ``reason="local_minimum"``, an empty path and infinite cost; the walk itself is
        available from :func:`steepest_descent`.
    """
    grid = _check_grid(grid)
    start = _check_cell(start, "start")
    goal = _check_cell(goal, "goal")
    k = _check_slope(slope)
    problem = _endpoint_problem(grid, start, goal)
    if problem:
        return _failure(problem, "field")
    trace, reached = steepest_descent(grid, tilted_potential(grid, goal, k, tilt), start, goal)
    steps = len(trace) - 1
    if reached:
        return PlanResult(trace, path_cost(grid, trace), steps, True, None, "field")
    if not reachable(grid, start)[goal]:
        return _failure("unreachable", "field", steps)  # no descent could have got there
    if not fallback:
        return _failure("local_minimum", "field", steps)
    rest = astar(grid, tuple(trace[-1]), goal)
    if not rest.reached:
        return _failure(rest.reason or "unreachable", "field+astar", steps + rest.expanded)
    path = np.concatenate([trace[:-1], rest.path])
    return PlanResult(path, path_cost(grid, path), steps + rest.expanded, True, None, "field+astar")


# --------------------------------------------------------------------------- paths


def _check_path(grid: Grid, path: Any) -> np.ndarray:
    p = np.asarray(path)
    if p.size == 0:
        return np.zeros((0, 2), np.int64)
    if p.ndim != 2 or p.shape[1] != 2 or not np.issubdtype(p.dtype, np.integer):
        raise ValueError(f"path must be an (N, 2) integer array of (row, col), got shape {p.shape} and dtype {p.dtype}")
    h, w = grid.shape
    if (p[:, 0] < 0).any() or (p[:, 0] >= h).any() or (p[:, 1] < 0).any() or (p[:, 1] >= w).any():
        raise ValueError(f"path must stay inside the {h}x{w} grid")
    return p.astype(np.int64)


def path_cost(grid: Grid, path: Any, connectivity: int = 8, diagonal: float = SQRT2, step_cost: str = "mean",
              cut_corners: bool = False) -> float:
    """Cost of a path under the module's step-cost convention (or the moves of :func:`astar`).

    Parameters
    ----------
    grid : Grid
    path : (N, 2) array_like of int
        (row, col) cells in order.
    connectivity, diagonal, step_cost, cut_corners : optional
        The move model, as in :func:`astar`; the defaults are the module convention.

    Returns
    -------
    float
        Sum of step costs; 0 for a single free cell; ``inf`` for an empty path or one
        that enters a blocked cell, cuts a blocked corner (unless ``cut_corners``) or
        steps diagonally when 4-connected (the cost of "no path").

    Raises
    ------
    ValueError
        If the path leaves the grid or two consecutive cells are not 8-neighbours.
    """
    grid = _check_grid(grid)
    moves = _check_moves(connectivity, diagonal, step_cost, cut_corners)
    p = _check_path(grid, path)
    if len(p) == 0:
        return INF
    d = np.diff(p, axis=0)
    if len(d) and (np.abs(d).max(axis=1) != 1).any():
        raise ValueError("path must move to an 8-neighbour at every step (no jumps, no repeated cells)")
    c = grid.cost
    if np.isinf(c[p[:, 0], p[:, 1]]).any():
        return INF
    if len(d) == 0:
        return 0.0
    a, b = p[:-1], p[1:]
    diag = (d[:, 0] != 0) & (d[:, 1] != 0)
    if moves.connectivity == 4 and diag.any():
        return INF
    if not moves.cut:
        corner = np.isinf(c[b[:, 0], a[:, 1]]) | np.isinf(c[a[:, 0], b[:, 1]])
        if (diag & corner).any():
            return INF
    if moves.enter:
        steps = np.where(diag, moves.diagonal, 1.0) * c[b[:, 0], b[:, 1]]
    else:
        length = np.where(diag, moves.diagonal, 1.0)
        steps = (0.5 * length) * (c[a[:, 0], a[:, 1]] + c[b[:, 0], b[:, 1]])
    return float(steps.sum())


def is_valid_path(
    grid: Grid, path: Any, start: Sequence[int] | None = None, goal: Sequence[int] | None = None,
    connectivity: int = 8, cut_corners: bool = False,
) -> bool:
    """True if ``path`` is a non-empty 8-connected walk over free cells with no cut corners.

    Optionally also checks that it begins at ``start`` and ends at ``goal``;
    ``connectivity=4`` also refuses diagonal steps, ``cut_corners=True`` accepts a
    diagonal past a blocked corner (the moves of :func:`astar`).
    """
    grid = _check_grid(grid)
    p = np.asarray(path)
    if p.size == 0 or p.ndim != 2 or p.shape[1] != 2 or not np.issubdtype(p.dtype, np.integer):
        return False
    h, w = grid.shape
    if (p[:, 0] < 0).any() or (p[:, 0] >= h).any() or (p[:, 1] < 0).any() or (p[:, 1] >= w).any():
        return False
    if start is not None and tuple(p[0]) != tuple(_check_cell(start, "start")):
        return False
    if goal is not None and tuple(p[-1]) != tuple(_check_cell(goal, "goal")):
        return False
    d = np.diff(p, axis=0)
    if len(d) and (np.abs(d).max(axis=1) != 1).any():
        return False
    return bool(np.isfinite(path_cost(grid, p, connectivity, cut_corners=cut_corners)))


# --------------------------------------------------------------------------- goals


def reachable(grid: Grid, start: Sequence[int]) -> np.ndarray:
    """Cells a path from ``start`` can reach.

    Because no diagonal step may cut a blocked corner, every allowed diagonal step has
    a free 4-connected detour, so reachability is plain 4-connectivity.

    Returns
    -------
    (H, W) ndarray of bool
        All False when ``start`` is blocked.

    Raises
    ------
    ValueError
        When ``start`` lies outside the grid.
    """
    from scipy import ndimage

    grid = _check_grid(grid)
    start = _check_cell(start, "start")
    if not grid.contains(start):
        raise ValueError(f"start must lie inside the {grid.shape[0]}x{grid.shape[1]} grid, got {start}")
    if np.isinf(grid.cost[start]):
        return np.zeros(grid.shape, bool)
    labels, _ = ndimage.label(grid.free)
    return labels == labels[start]


def auto_goal(grid: Grid, start: Sequence[int]) -> tuple[int, int] | None:
    """A goal far up the map: the demonstration rule of thesis 5.5 made automatic.

    The robot stands at the bottom of a camera frame, so the farthest point of the path
    ahead is the reachable cell with the smallest row. Rule: take the topmost row that
    holds a cell reachable from ``start``; within it, the reachable cell nearest to the
    middle of that row's reachable cells (so the goal sits mid-path, not on an edge).

    Returns
    -------
    (row, col) or None
        None when ``start`` reaches no cell other than itself.
    """
    reach = reachable(grid, start)
    if reach.sum() < 2:
        return None
    rows = np.flatnonzero(reach.any(axis=1))
    top = int(rows[0])
    cols = np.flatnonzero(reach[top])
    mid = 0.5 * (cols[0] + cols[-1])
    col = int(cols[np.argmin(np.abs(cols - mid))])
    return top, col

