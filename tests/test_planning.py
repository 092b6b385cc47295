"""Tests for visnav.planning: optimality against a Dijkstra oracle, D* Lite repairs,
path validity, every no-path outcome, the potential field's honesty, bad input, and
the ``visnav plan`` command."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from visnav import planning as P

SQRT2 = math.sqrt(2.0)


# --------------------------------------------------------------------------- oracle


def oracle_cost(cost: np.ndarray, start, goal) -> float:
    """Least path cost by scipy's Dijkstra over the same 8-connected graph.

    Built independently of the module: step a->b costs length * (cost[a] + cost[b]) / 2,
    no step into a blocked (inf) cell, no diagonal past a blocked corner.
    """
    h, w = cost.shape
    idx = np.arange(h * w).reshape(h, w)
    free = np.isfinite(cost)
    rows, cols, data = [], [], []
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dr == 0 and dc == 0:
                continue
            r0, r1 = max(0, -dr), min(h, h - dr)
            c0, c1 = max(0, -dc), min(w, w - dc)
            a = (slice(r0, r1), slice(c0, c1))
            b = (slice(r0 + dr, r1 + dr), slice(c0 + dc, c1 + dc))
            ok = free[a] & free[b]
            if dr and dc:
                ok &= free[r0 + dr : r1 + dr, c0:c1] & free[r0:r1, c0 + dc : c1 + dc]
            length = SQRT2 if dr and dc else 1.0
            wts = length * (cost[a] + cost[b]) / 2
            rows.append(idx[a][ok])
            cols.append(idx[b][ok])
            data.append(wts[ok])
    graph = coo_matrix(
        (np.concatenate(data), (np.concatenate(rows), np.concatenate(cols))), shape=(h * w, h * w)
    ).tocsr()
    if not (free[start] and free[goal]):
        return math.inf
    return float(dijkstra(graph, indices=idx[start])[idx[goal]])


def random_cost(rng: np.random.Generator, shape, blocked_fraction: float) -> np.ndarray:
    cost = 1.0 + 4.0 * rng.random(shape)
    cost[rng.random(shape) < blocked_fraction] = np.inf
    return cost


def random_cell(rng, shape) -> tuple[int, int]:
    return int(rng.integers(shape[0])), int(rng.integers(shape[1]))


def same_cost(a: float, b: float) -> bool:
    return (math.isinf(a) and math.isinf(b)) or math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9)


def check_result(grid: P.Grid, res: P.PlanResult, start, goal) -> None:
    """Invariants every result must satisfy."""
    assert res.path.ndim == 2 and res.path.shape[1] == 2
    if res.reached:
        assert res.reason is None
        assert P.is_valid_path(grid, res.path, start, goal)
        assert same_cost(P.path_cost(grid, res.path), res.cost)
    else:
        assert res.reason in P.REASONS
        assert res.path.shape == (0, 2) and math.isinf(res.cost)


# --------------------------------------------------------------------------- grids


def test_grid_from_mask_free_cells_cost_one():
    mask = np.array([[1, 0, 1], [1, 1, 1]], bool)
    grid = P.grid_from_mask(mask)
    assert grid.shape == (2, 3)
    np.testing.assert_array_equal(grid.blocked, ~mask)
    assert (grid.cost[mask] == 1.0).all()
    assert not grid.cost.flags.writeable


def test_grid_from_cost_uint8_and_float_agree():
    c8 = np.array([[0, 51, 255], [102, 0, 200]], np.uint8)
    g8 = P.grid_from_cost(c8, gain=10.0, threshold=0.7)
    gf = P.grid_from_cost(c8 / 255.0, gain=10.0, threshold=0.7)
    np.testing.assert_allclose(g8.cost, gf.cost)
    assert g8.cost[0, 0] == 1.0
    assert g8.cost[0, 1] == pytest.approx(1.0 + 10.0 * 0.2)
    assert g8.blocked.tolist() == [[False, False, True], [False, False, True]]


def test_grid_from_cost_tolerates_blur_rounding():
    cost = np.array([[0.0, 1.0 + 1e-12]])
    grid = P.grid_from_cost(cost, threshold=2.0)
    assert grid.cost[0, 1] == pytest.approx(11.0)


def test_inflate_known_shapes():
    blocked = np.zeros((5, 5), bool)
    blocked[2, 2] = True
    plus = P.inflate(blocked, 1)
    assert plus.sum() == 5 and plus[1, 2] and not plus[1, 1]
    square = P.inflate(blocked, 1.5)
    assert square.sum() == 9
    assert P.grid_from_mask(~blocked, inflate_radius=2).blocked.sum() == 13
    np.testing.assert_array_equal(P.inflate(blocked, 0), blocked)


def test_octile_distance():
    assert P.octile_distance((0, 0), (3, 5)) == pytest.approx(5 + 3 * (SQRT2 - 1))


# --------------------------------------------------------------------------- known values


def test_astar_known_costs():
    grid = P.grid_from_mask(np.ones((10, 10), bool))
    assert P.astar(grid, (0, 0), (0, 9)).cost == pytest.approx(9.0)
    assert P.astar(grid, (0, 0), (9, 9)).cost == pytest.approx(9 * SQRT2)
    # mean of the two cells' costs per step: 1 -> 3 costs 2, 3 -> 1 costs 2 again
    line = P.Grid(np.array([[1.0, 3.0, 1.0]]))
    assert P.astar(line, (0, 0), (0, 2)).cost == pytest.approx(4.0)


def test_diagonal_may_not_cut_a_blocked_corner():
    cost = np.ones((2, 2))
    cost[0, 1] = np.inf
    grid = P.Grid(cost)
    assert math.isinf(P.path_cost(grid, [(0, 0), (1, 1)]))
    assert not P.is_valid_path(grid, np.array([(0, 0), (1, 1)]))
    res = P.astar(grid, (0, 0), (1, 1))
    assert res.path.tolist() == [[0, 0], [1, 0], [1, 1]] and res.cost == pytest.approx(2.0)
    # diagonal blocks touching at a corner separate the two free cells completely
    cost[1, 0] = np.inf
    assert P.astar(P.Grid(cost), (0, 0), (1, 1)).reason == "unreachable"


def test_path_cost_single_cell_and_empty():
    grid = P.grid_from_mask(np.ones((3, 3), bool))
    assert P.path_cost(grid, [(1, 1)]) == 0.0
    assert math.isinf(P.path_cost(grid, np.zeros((0, 2), int)))
    assert P.path_cost(grid, [(0, 0), (1, 1), (1, 2)]) == pytest.approx(SQRT2 + 1)


def test_start_equals_goal():
    grid = P.grid_from_mask(np.ones((3, 3), bool))
    for res in (P.astar(grid, (1, 1), (1, 1)), P.dstar_lite(grid, (1, 1), (1, 1)),
                P.potential_field(grid, (1, 1), (1, 1))):
        assert res.reached and res.cost == 0.0 and res.path.tolist() == [[1, 1]]


# --------------------------------------------------------------------------- optimality


@pytest.mark.parametrize("seed", range(40))
def test_astar_and_dstar_match_dijkstra(seed):
    rng = np.random.default_rng(seed)
    shape = tuple(int(x) for x in rng.integers(2, 24, 2))
    cost = random_cost(rng, shape, blocked_fraction=rng.uniform(0.0, 0.45))
    grid = P.Grid(cost)
    start, goal = random_cell(rng, shape), random_cell(rng, shape)
    want = oracle_cost(cost, start, goal)
    a = P.astar(grid, start, goal)
    d = P.DStarLite(grid, start, goal).plan()
    assert same_cost(a.cost, want)
    assert same_cost(d.cost, want)
    check_result(grid, a, start, goal)
    check_result(grid, d, start, goal)
    assert a.reached == math.isfinite(want)


def test_astar_searches_from_the_narrow_end_and_stays_optimal():
    # A wide open bottom and a narrow corridor to the goal: the search runs from the goal.
    cost = np.full((60, 80), np.inf)
    cost[30:, :] = 1.0
    cost[:31, 38:42] = 1.0
    cost[40:45, 10:70] = 3.0
    start, goal = (59, 40), (0, 40)
    grid = P.Grid(cost)
    assert P._search_from_goal(grid, start, goal) and not P._search_from_goal(grid, goal, start)
    there, back = P.astar(grid, start, goal), P.astar(grid, goal, start)
    want = oracle_cost(cost, start, goal)
    assert same_cost(there.cost, want) and same_cost(back.cost, want)
    check_result(grid, there, start, goal)
    check_result(grid, back, goal, start)


def test_astar_on_a_large_maze_matches_dijkstra():
    # Two walls make the search front large, so the open list and stack must grow.
    from visnav.benchmarks.planning import two_walls

    cost, start, goal = two_walls(150)
    cost[75:, 30] = np.inf
    res = P.astar(P.Grid(cost), start, goal)
    assert same_cost(res.cost, oracle_cost(cost, start, goal))
    check_result(P.Grid(cost), res, start, goal)
    assert res.expanded > 5000


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(
    st.integers(1, 9), st.integers(1, 9), st.integers(0, 2**32 - 1), st.floats(0.0, 0.6),
    st.booleans(),
)
def test_optimality_property(h, w, seed, blocked, uniform):
    rng = np.random.default_rng(seed)
    cost = np.ones((h, w)) if uniform else random_cost(rng, (h, w), 0.0)
    cost[rng.random((h, w)) < blocked] = np.inf
    grid = P.Grid(cost)
    start, goal = random_cell(rng, (h, w)), random_cell(rng, (h, w))
    want = oracle_cost(cost, start, goal)
    for res in (P.astar(grid, start, goal), P.dstar_lite(grid, start, goal)):
        assert same_cost(res.cost, want)
        check_result(grid, res, start, goal)


def oracle_cost_moves(cost: np.ndarray, start, goal, connectivity=8, diagonal=SQRT2, step_cost="mean",
                      cut_corners=False) -> float:
    """Least path cost by scipy's Dijkstra under any of astar's move models (built here,
    independently of the module): 4 or 8 neighbours, a diagonal of the given length,
    a step costing the mean of its two cells or the cell entered, times its length."""
    h, w = cost.shape
    idx = np.arange(h * w).reshape(h, w)
    free = np.isfinite(cost)
    rows, cols, data = [], [], []
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if (dr == 0 and dc == 0) or (connectivity == 4 and dr and dc):
                continue
            r0, r1 = max(0, -dr), min(h, h - dr)
            c0, c1 = max(0, -dc), min(w, w - dc)
            a = (slice(r0, r1), slice(c0, c1))
            b = (slice(r0 + dr, r1 + dr), slice(c0 + dc, c1 + dc))
            ok = free[a] & free[b]
            if dr and dc and not cut_corners:
                ok &= free[r0 + dr : r1 + dr, c0:c1] & free[r0:r1, c0 + dc : c1 + dc]
            length = diagonal if dr and dc else 1.0
            wts = length * (cost[b] if step_cost == "enter" else (cost[a] + cost[b]) / 2)
            rows.append(idx[a][ok])
            cols.append(idx[b][ok])
            data.append(wts[ok])
    graph = coo_matrix(
        (np.concatenate(data), (np.concatenate(rows), np.concatenate(cols))), shape=(h * w, h * w)
    ).tocsr()
    if not (free[start] and free[goal]):
        return math.inf
    return float(dijkstra(graph, indices=idx[start])[idx[goal]])


MOVE_MODELS = [
    dict(connectivity=c, diagonal=d, step_cost=sc, cut_corners=cut)
    for c in (8, 4) for d in ((1.0, SQRT2) if c == 8 else (SQRT2,)) for sc in ("mean", "enter")
    for cut in ((False, True) if c == 8 else (False,))
]


@pytest.mark.parametrize("moves", MOVE_MODELS, ids=lambda m: "-".join(str(v) for v in m.values()))
@pytest.mark.parametrize("integer", [True, False], ids=["whole-costs", "fractional-costs"])
def test_astar_move_models_match_dijkstra(moves, integer):
    rng = np.random.default_rng(77)
    for trial in range(25):
        shape = tuple(int(x) for x in rng.integers(2, 30, 2))
        cost = rng.integers(1, 6, shape).astype(float) if integer else random_cost(rng, shape, 0.0)
        cost[rng.random(shape) < rng.uniform(0.0, 0.4)] = np.inf
        grid = P.Grid(cost)
        start, goal = random_cell(rng, shape), random_cell(rng, shape)
        want = oracle_cost_moves(cost, start, goal, **moves)
        res = P.astar(grid, start, goal, **moves)
        assert same_cost(res.cost, want), (trial, res.cost, want)
        assert res.reached == math.isfinite(want)
        if res.reached:
            assert tuple(res.path[0]) == start and tuple(res.path[-1]) == goal
            assert same_cost(P.path_cost(grid, res.path, **moves), res.cost)
            assert P.is_valid_path(grid, res.path, start, goal, moves["connectivity"], moves["cut_corners"])


def test_astar_whole_cost_grids_use_the_bucket_queue_fractional_ones_the_heap():
    rng = np.random.default_rng(5)
    cost = rng.integers(1, 4, (40, 50)).astype(float)
    cost[rng.random(cost.shape) < 0.2] = np.inf
    start, goal = (39, 25), (0, 25)
    cost[start] = cost[goal] = 1.0
    whole = P.Grid(cost)
    res = P.astar(whole, start, goal, **P.PYASTAR2D_MOVES)
    assert not whole._no_buckets  # the bucket search finished
    frac = cost.copy()
    frac[frac == 3.0] = 2.5
    grid = P.Grid(frac)
    res2 = P.astar(grid, start, goal, **P.PYASTAR2D_MOVES)
    assert grid._no_buckets  # fell back to the heap
    for g, c, r in ((whole, cost, res), (grid, frac, res2)):
        assert same_cost(r.cost, oracle_cost_moves(c, start, goal, **P.PYASTAR2D_MOVES))
    # a fractional grid found out once goes straight to the heap the next time
    assert same_cost(P.astar(grid, start, goal, **P.PYASTAR2D_MOVES).cost, res2.cost)


def test_pyastar2d_is_optimal_for_its_own_move_model():
    pyastar2d = pytest.importorskip("pyastar2d")
    from visnav.benchmarks.planning import random_grid, two_walls

    for cost, start, goal in (random_grid((120, 90), seed=4), two_walls(60)):
        grid = P.Grid(cost)
        for conn in (8, 4):
            moves = dict(P.PYASTAR2D_MOVES, connectivity=conn)
            theirs = np.asarray(pyastar2d.astar_path(cost.astype(np.float32), start, goal,
                                                     allow_diagonal=conn == 8))
            want = oracle_cost_moves(cost, start, goal, **moves)
            assert same_cost(P.path_cost(grid, theirs, **moves), want)
            assert same_cost(P.astar(grid, start, goal, **moves).cost, want)


@pytest.mark.parametrize("kwargs, message", [
    (dict(connectivity=6), "connectivity must be 4 or 8"),
    (dict(diagonal=3.0), "diagonal must be a step length between 1 and 2"),
    (dict(diagonal="x"), "diagonal must be a step length"),
    (dict(step_cost="max"), "step_cost must be one of mean, enter"),
    (dict(cut_corners=1), "cut_corners must be True or False"),
])
def test_astar_error_bad_move_model(kwargs, message):
    with pytest.raises(ValueError, match=message):
        P.astar(P.grid_from_mask(np.ones((3, 3), bool)), (0, 0), (2, 2), **kwargs)


@pytest.mark.parametrize("seed", range(25))
def test_dstar_replans_equal_fresh_astar(seed):
    rng = np.random.default_rng(1000 + seed)
    shape = tuple(int(x) for x in rng.integers(4, 30, 2))
    cost = random_cost(rng, shape, blocked_fraction=rng.uniform(0.0, 0.3))
    start, goal = random_cell(rng, shape), random_cell(rng, shape)
    planner = P.DStarLite(P.Grid(cost), start, goal)
    res = planner.plan()
    for step in range(6):
        k = int(rng.integers(1, 12))
        cells = np.stack([rng.integers(0, shape[0], k), rng.integers(0, shape[1], k)], axis=1)
        # block some, make some cheaper than anything seen so far, some dearer
        new = np.where(rng.random(k) < 0.4, np.inf, rng.choice([0.3, 1.0, 6.0], k) * rng.uniform(1, 2, k))
        planner.update_cells(cells, new)
        if step % 2 and res.reached and len(res.path) > 2:
            planner.move_start(tuple(res.path[2]))  # the robot advances along its plan
        elif step == 3:
            planner.move_start(random_cell(rng, shape))  # or jumps
        res = planner.plan()
        grid = planner.grid
        fresh = P.astar(grid, planner.start, goal)
        assert same_cost(res.cost, fresh.cost)
        assert same_cost(res.cost, oracle_cost(grid.cost, planner.start, goal))
        assert res.reason == fresh.reason
        check_result(grid, res, planner.start, goal)


@pytest.mark.parametrize("seed", range(10))
def test_dstar_changes_before_the_first_plan(seed):
    rng = np.random.default_rng(2000 + seed)
    planner = P.DStarLite(P.Grid(random_cost(rng, (12, 15), 0.2)), (11, 0), (0, 14))
    cells = np.stack([rng.integers(0, 12, 6), rng.integers(0, 15, 6)], axis=1)
    planner.update_cells(cells, rng.choice([0.2, 2.0, np.inf], 6))
    planner.move_start(random_cell(rng, (12, 15)))
    res = planner.plan()
    fresh = P.astar(planner.grid, planner.start, planner.goal)
    assert same_cost(res.cost, fresh.cost) and res.reason == fresh.reason


def test_dstar_long_repair_sequences_with_float_ties():
    # Uniform costs make many keys equal in exact arithmetic but an ulp apart in floats;
    # a repair that stopped on such a "tie" once left g(start) too low.
    rng = np.random.default_rng(0)
    for _ in range(60):
        h, w = int(rng.integers(3, 9)), int(rng.integers(3, 9))
        cost = np.where(rng.random((h, w)) > rng.uniform(0, 0.3), 1.0, np.inf)
        start, goal = (h - 1, w // 2), (0, int(rng.integers(w)))
        cost[start] = cost[goal] = 1.0
        planner = P.DStarLite(P.Grid(cost), start, goal)
        res = planner.plan()
        for _ in range(10):
            if res.reached and len(res.path) > 1 and rng.random() < 0.7:
                planner.move_start(tuple(res.path[1]))
            k = int(rng.integers(1, 4))
            cells = np.stack([rng.integers(0, h, k), rng.integers(0, w, k)], axis=1)
            planner.update_cells(cells, rng.choice([1.0, np.inf, 1.5], k))
            res = planner.plan()
            fresh = P.astar(planner.grid, planner.start, goal)
            assert same_cost(res.cost, fresh.cost) and res.reason == fresh.reason
            check_result(planner.grid, res, planner.start, goal)


def test_dstar_move_start_only_equals_fresh_astar():
    rng = np.random.default_rng(7)
    cost = random_cost(rng, (30, 40), 0.2)
    cost[29, 0] = cost[0, 39] = 1.0
    grid = P.Grid(cost)
    planner = P.DStarLite(grid, (29, 0), (0, 39))
    res = planner.plan()
    assert res.reached
    while len(res.path) > 1:
        planner.move_start(tuple(res.path[1]))
        res = planner.plan()
        assert same_cost(res.cost, P.astar(grid, planner.start, (0, 39)).cost)
    assert planner.start == (0, 39) and res.cost == 0.0


def test_dstar_repair_expands_less_than_first_plan():
    rng = np.random.default_rng(3)
    grid = P.Grid(1.0 + 4.0 * rng.random((60, 80)))
    planner = P.DStarLite(grid, (59, 40), (0, 40))
    first = planner.plan()
    r, c = first.path[10]
    planner.update_cells([(r + i, c + j) for i in range(-2, 3) for j in range(-2, 3)], np.inf)
    again = planner.plan()
    assert again.reached and again.cost > first.cost
    # a block near the robot disturbs a small part of the search tree
    assert 0 < again.expanded < first.expanded / 2
    assert again.expanded < P.astar(planner.grid, (59, 40), (0, 40)).expanded / 2


def test_dstar_unblocking_restores_cost():
    mask = np.ones((9, 9), bool)
    mask[4, :] = False
    planner = P.DStarLite(P.grid_from_mask(mask), (8, 4), (0, 4))
    assert planner.plan().reason == "unreachable"
    planner.update_cells([(4, 4)], 1.0)
    res = planner.plan()
    assert res.reached and res.cost == pytest.approx(8.0)


# --------------------------------------------------------------------------- outcomes


def walled_grid() -> P.Grid:
    mask = np.ones((7, 7), bool)
    mask[3, :] = False  # a wall splits the grid in two
    mask[0, 0] = False
    return P.grid_from_mask(mask)


PLANNERS = {
    "astar": P.astar,
    "dstar-lite": P.dstar_lite,
    "field": P.potential_field,
}


@pytest.mark.parametrize("name", PLANNERS)
@pytest.mark.parametrize(
    "start, goal, reason",
    [
        ((0, 0), (6, 6), "start_blocked"),
        ((6, 6), (0, 0), "goal_blocked"),
        ((6, 3), (0, 3), "unreachable"),
        ((-1, 3), (6, 3), "out_of_bounds"),
        ((6, 3), (0, 7), "out_of_bounds"),
    ],
)
def test_no_path_reasons(name, start, goal, reason):
    grid = walled_grid()
    res = PLANNERS[name](grid, start, goal)
    assert not res.reached and res.reason == reason
    assert res.path.shape == (0, 2) and math.isinf(res.cost)
    assert res.algorithm == name


def test_field_with_fallback_reports_unreachable():
    res = P.potential_field(walled_grid(), (6, 3), (0, 3), fallback=True)
    assert res.reason == "unreachable" and not res.reached


def cup_grid() -> P.Grid:
    """A cup open away from the goal: the tilted map has a local minimum inside it."""
    mask = np.ones((30, 30), bool)
    mask[10, 8:22] = False
    mask[10:20, 8] = False
    mask[10:20, 21] = False
    return P.grid_from_mask(mask)


def test_field_reports_local_minimum_and_falls_back():
    grid = cup_grid()
    start, goal = (15, 15), (2, 15)
    res = P.potential_field(grid, start, goal)
    assert res.reason == "local_minimum" and not res.reached and res.expanded > 0
    trace, reached = P.steepest_descent(grid, P.tilted_potential(grid, goal), start, goal)
    assert not reached and tuple(trace[-1]) == (11, 15)
    fb = P.potential_field(grid, start, goal, fallback=True)
    assert fb.reached and fb.algorithm == "field+astar"
    check_result(grid, fb, start, goal)
    assert fb.cost >= P.astar(grid, start, goal).cost - 1e-9


def test_field_reaches_goal_in_open_space():
    grid = P.grid_from_mask(np.ones((40, 50), bool))
    res = P.potential_field(grid, (39, 25), (0, 10))
    assert res.reached and res.algorithm == "field"
    check_result(grid, res, (39, 25), (0, 10))
    assert res.cost == pytest.approx(P.astar(grid, (39, 25), (0, 10)).cost)


@pytest.mark.parametrize("seed", range(30))
def test_field_never_claims_an_unreached_goal(seed):
    rng = np.random.default_rng(500 + seed)
    shape = tuple(int(x) for x in rng.integers(3, 25, 2))
    grid = P.Grid(random_cost(rng, shape, rng.uniform(0.0, 0.4)))
    start, goal = random_cell(rng, shape), random_cell(rng, shape)
    slope = float(rng.choice([0.2, 1.0, 5.0]))
    res = P.potential_field(grid, start, goal, slope=slope)
    check_result(grid, res, start, goal)
    if res.reached:
        assert tuple(res.path[-1]) == goal
    trace, reached = P.steepest_descent(grid, P.tilted_potential(grid, goal, slope), start, goal)
    assert reached == (tuple(trace[-1]) == goal)
    fb = P.potential_field(grid, start, goal, slope=slope, fallback=True)
    check_result(grid, fb, start, goal)
    assert fb.reached == P.astar(grid, start, goal).reached


def test_plan_result_rejects_contradictions():
    with pytest.raises(ValueError, match="contradicts"):
        P.PlanResult(np.zeros((0, 2)), math.inf, 0, True, "unreachable", "astar")
    with pytest.raises(ValueError, match="reason must be"):
        P.PlanResult(np.zeros((0, 2)), math.inf, 0, False, "lost", "astar")


def test_is_valid_path_rejections():
    grid = walled_grid()
    assert P.is_valid_path(grid, np.array([(6, 0), (5, 1), (4, 1)]), start=(6, 0), goal=(4, 1))
    assert not P.is_valid_path(grid, np.array([(6, 0), (4, 0)]))  # jump
    assert not P.is_valid_path(grid, np.array([(4, 0), (3, 0)]))  # into the wall
    assert not P.is_valid_path(grid, np.array([(6, 0), (5, 1)]), goal=(5, 0))
    assert not P.is_valid_path(grid, np.zeros((0, 2), int))
    assert not P.is_valid_path(grid, np.array([(7, 0)]))


def test_reachable_is_4_connectivity_under_the_corner_rule():
    mask = np.ones((3, 3), bool)
    mask[0, 1] = mask[1, 0] = False  # (0, 0) touches the rest only diagonally, past blocked corners
    reach = P.reachable(P.grid_from_mask(mask), (2, 2))
    assert not reach[0, 0] and reach[1, 1] and reach.sum() == 6
    assert P.astar(P.grid_from_mask(mask), (2, 2), (0, 0)).reason == "unreachable"
    assert not P.reachable(P.grid_from_mask(mask), (0, 1)).any()  # blocked start


def test_auto_goal_topmost_reachable_row_middle():
    mask = np.zeros((10, 11), bool)
    mask[3:, 2:9] = True   # the path
    mask[0:2, 0:4] = True  # a higher blob the robot cannot reach
    grid = P.grid_from_mask(mask)
    assert P.auto_goal(grid, (9, 5)) == (3, 5)
    lone = np.zeros((4, 4), bool)
    lone[3, 1] = True
    assert P.auto_goal(P.grid_from_mask(lone), (3, 1)) is None


# --------------------------------------------------------------------------- bad input


def test_grid_error_not_2d():
    with pytest.raises(ValueError, match=r"cost must be a single-channel array"):
        P.Grid(np.ones((3, 3, 3)))


def test_grid_error_nan():
    with pytest.raises(ValueError, match="NaN"):
        P.Grid(np.array([[1.0, np.nan]]))


def test_grid_error_non_positive():
    with pytest.raises(ValueError, match="> 0"):
        P.Grid(np.array([[1.0, 0.0]]))


def test_grid_from_mask_error_not_2d():
    with pytest.raises(ValueError, match="mask must be a 2-D array"):
        P.grid_from_mask(np.ones(5, bool))


def test_grid_from_mask_error_negative_inflation():
    with pytest.raises(ValueError, match="radius must be a finite number >= 0"):
        P.grid_from_mask(np.ones((3, 3), bool), inflate_radius=-1)


def test_grid_from_cost_error_range():
    with pytest.raises(ValueError, match=r"cost must lie in \[0, 1\]"):
        P.grid_from_cost(np.full((2, 2), 1.5))


def test_grid_from_cost_error_dtype():
    with pytest.raises(ValueError, match="uint8"):
        P.grid_from_cost(np.zeros((2, 2), np.uint16))


def test_grid_from_cost_error_negative_gain():
    with pytest.raises(ValueError, match="gain"):
        P.grid_from_cost(np.zeros((2, 2)), gain=-1)


def test_grid_from_cost_error_zero_threshold():
    with pytest.raises(ValueError, match="threshold"):
        P.grid_from_cost(np.zeros((2, 2)), threshold=0)


def test_astar_error_malformed_start():
    with pytest.raises(ValueError, match=r"start must be a \(row, col\) pair"):
        P.astar(walled_grid(), (1, 2, 3), (0, 0))


def test_astar_error_fractional_goal():
    with pytest.raises(ValueError, match=r"goal must be a \(row, col\) pair"):
        P.astar(walled_grid(), (6, 0), (0.5, 1))


def test_astar_error_not_a_grid():
    with pytest.raises(ValueError, match="grid must be a visnav.planning.Grid"):
        P.astar(np.ones((3, 3)), (0, 0), (1, 1))


def test_dstar_error_move_start_outside():
    planner = P.DStarLite(walled_grid(), (6, 0), (4, 4))
    with pytest.raises(ValueError, match="cell must lie inside the 7x7 grid"):
        planner.move_start((7, 0))


def test_dstar_error_update_outside():
    planner = P.DStarLite(walled_grid(), (6, 0), (4, 4))
    with pytest.raises(ValueError, match="cells must lie inside"):
        planner.update_cells([(0, 9)], 2.0)


def test_dstar_error_update_bad_cost():
    planner = P.DStarLite(walled_grid(), (6, 0), (4, 4))
    with pytest.raises(ValueError, match="new_costs must be > 0"):
        planner.update_cells([(0, 1)], -2.0)


def test_dstar_error_update_cost_count():
    planner = P.DStarLite(walled_grid(), (6, 0), (4, 4))
    with pytest.raises(ValueError, match="one per cell"):
        planner.update_cells([(0, 1), (0, 2)], [1.0, 2.0, 3.0])


def test_path_cost_error_jump():
    with pytest.raises(ValueError, match="8-neighbour"):
        P.path_cost(walled_grid(), [(6, 0), (4, 0)])


def test_path_cost_error_outside():
    with pytest.raises(ValueError, match="inside the 7x7 grid"):
        P.path_cost(walled_grid(), [(6, 0), (7, 0)])


def test_field_error_slope():
    with pytest.raises(ValueError, match="slope must be a finite number > 0"):
        P.potential_field(walled_grid(), (6, 0), (4, 4), slope=0)


def test_tilted_potential_error_goal_outside():
    with pytest.raises(ValueError, match="goal must lie inside"):
        P.tilted_potential(walled_grid(), (9, 9))


# --------------------------------------------------------------------------- command line


def _write_map(tmp_path, array, name="map.png"):
    from visnav.image import save_png

    return str(save_png(tmp_path / name, array))


def _wall_map() -> np.ndarray:
    gray = np.full((20, 30), 255, np.uint8)
    gray[10, 5:25] = 0  # a wall with gaps at both ends
    return gray


@pytest.fixture
def map_png(tmp_path):
    return _write_map(tmp_path, _wall_map())


@pytest.mark.parametrize("algo", ["astar", "dstar-lite", "field"])
def test_cli_plan_json(map_png, capsys, algo):
    from visnav.cli import main

    argv = ["plan", map_png, "--start", "19,15", "--goal", "0,15", "--algo", algo, "--json"]
    if algo == "field":
        argv.append("--fallback")
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"cost", "path", "expanded", "goal"}
    assert out["path"][0] == [19, 15] and out["path"][-1] == [0, 15]
    grid = P.grid_from_mask(_wall_map() == 255)
    assert P.is_valid_path(grid, np.array(out["path"]))
    assert out["cost"] == pytest.approx(P.path_cost(grid, np.array(out["path"])))
    if algo != "field":
        assert out["cost"] == pytest.approx(P.astar(grid, (19, 15), (0, 15)).cost)


def test_cli_plan_cost_map_and_drawing(tmp_path, capsys):
    from visnav.cli import main
    from visnav.image import load_rgb

    cost = np.zeros((20, 30), np.uint8)
    cost[:, 10:20] = 100  # an expensive band the cheapest path goes around
    cost[5, :] = 255      # a wall ...
    cost[5, 0] = 0        # ... with one gap
    src = _write_map(tmp_path, cost)
    out_png = tmp_path / "drawn.png"
    assert main(["plan", src, "--cost", "--start", "19,15", "--goal", "0,15",
                 "--out", str(out_png)]) == 0
    text = capsys.readouterr().out
    assert text.startswith("astar: cost ") and "wrote" in text
    drawn = load_rgb(out_png)
    assert drawn.shape == (20, 30, 3)
    assert tuple(drawn[5, 0]) == (255, 0, 0)  # the path uses the only gap


def test_cli_plan_no_path_exits_2(tmp_path, capsys):
    from visnav.cli import main

    gray = np.full((10, 10), 255, np.uint8)
    gray[5, :] = 0
    src = _write_map(tmp_path, gray)
    assert main(["plan", src, "--start", "9,5", "--goal", "0,5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no path from 9,5 to 0,5" in err[0] and "cannot be reached" in err[0]
    assert main(["plan", src, "--start", "5,5", "--goal", "0,5", "--json"]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and "start cell is blocked" in captured.err


def test_cli_plan_inflation_closes_a_gap(tmp_path, capsys):
    from visnav.cli import main

    gray = np.full((15, 15), 255, np.uint8)
    gray[7, :6] = 0
    gray[7, 9:] = 0  # a 3-cell gap
    src = _write_map(tmp_path, gray)
    assert main(["plan", src, "--start", "14,7", "--goal", "0,7", "--inflate", "1"]) == 0
    assert main(["plan", src, "--start", "14,7", "--goal", "0,7", "--inflate", "2"]) == 2
    capsys.readouterr()


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--start", "19;15", "--goal", "0,15"], "--start must be ROW,COL"),
        (["--start", "19,15", "--goal", "0,a"], "--goal must be ROW,COL"),
        (["--start", "20,15", "--goal", "0,15"], "--start 20,15 lies outside the 20x30 map"),
        (["--start", "19,15", "--goal", "0,-1"], "--goal 0,-1 lies outside"),
        (["--start", "19,15", "--goal", "0,15", "--inflate", "-1"], "--inflate must be >= 0"),
        (["--start", "19,15", "--goal", "0,15", "--cost", "--gain", "x"], "--gain must be a number"),
    ],
)
def test_cli_plan_bad_input_exits_1(map_png, capsys, extra, message):
    from visnav.cli import main

    assert main(["plan", map_png, *extra]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_cli_plan_unreadable_map_exits_1(tmp_path, capsys):
    from visnav.cli import main

    assert main(["plan", str(tmp_path / "missing.png"), "--start", "0,0", "--goal", "1,1"]) == 1
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not an image")
    assert main(["plan", str(bad), "--start", "0,0", "--goal", "1,1"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "missing.png" in err[0] and "bad.png" in err[1]


def test_cli_plan_goal_auto_is_the_farthest_reachable_cell_ahead(tmp_path, capsys):
    from visnav.cli import main

    gray = np.zeros((20, 30), np.uint8)
    gray[8:, 10:20] = 255   # a corridor up from the start ...
    gray[3:8, 16:20] = 255  # ... that narrows to the right and ends at row 3 (columns 16-19)
    gray[0:2, :] = 255      # a free strip at the top that the corridor does not reach
    src = _write_map(tmp_path, gray)
    assert main(["plan", src, "--start", "19,15", "--goal", "auto", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["goal"] == [3, 17] and out["path"][-1] == [3, 17]  # top reachable row, mid-way across
    assert main(["plan", src, "--start", "5,0", "--goal", "auto"]) == 2
    assert "start cell is blocked" in capsys.readouterr().err


def test_planning_bench_quick_cases_run_and_baselines_agree():
    from visnav.benchmarks import planning as bp

    cases = bp.cases(quick=True)
    names = [c.name for c in cases]
    assert any("two walls" in n for n in names) and any("pyastar2d" in n for n in names)
    for case in cases:
        case.func()
    # MCP (corner cutting allowed) can only be cheaper than our optimum, never dearer
    cost, start, goal = bp.two_walls(60)
    ours = P.astar(P.Grid(cost), start, goal).cost
    assert bp._mcp(cost, start, goal) <= ours + 1e-9
    assert same_cost(ours, oracle_cost(cost, start, goal))


def test_planning_bench_large_plan_command(capsys):
    import subprocess
    import sys

    bad = subprocess.run([sys.executable, "-m", "visnav.benchmarks.planning", "x"], capture_output=True, text=True)
    assert bad.returncode != 0 and "integer" in bad.stderr and "Traceback" not in bad.stderr
    from visnav.benchmarks.planning import _large_plan_subprocess

    figs = _large_plan_subprocess(300)
    assert figs["reached"] == 1.0 and 0 < figs["peak_rss_mb"] < 1000 and figs["cpu_s"] > 0


# --------------------------------------------------------------------------- fresh-plan fallback, mazes


def test_dstar_change_near_the_goal_plans_afresh_and_stays_optimal():
    from visnav.benchmarks.planning import random_grid

    cost, start, goal = random_grid((80, 80), seed=3)
    grid = P.Grid(cost)
    planner = P.DStarLite(grid, start, goal)
    first = planner.plan()
    for at, fresh in ((3, True), (len(first.path) - 4, False)):  # from the goal's end, from the start's
        r, c = first.path[::-1][at] if fresh else first.path[3]
        block = np.argwhere(np.ones((3, 3), bool)) + (r - 1, c - 1)
        block = block[(block >= 0).all(axis=1) & (block < 80).all(axis=1)]
        block = block[[tuple(b) not in (start, goal) for b in block]]
        planner.update_cells(block, np.inf)
        assert planner._repair_dearer_than_fresh() == fresh
        res = planner.plan()
        changed = planner.grid
        want = oracle_cost(changed.cost, start, goal)
        assert same_cost(res.cost, want)
        check_result(changed, res, start, goal)
        assert not planner._repair_dearer_than_fresh()  # the changes are spent
        # later repairs build on the fresh search
        planner.update_cells(block, cost[block[:, 0], block[:, 1]])
        back = planner.plan()
        assert same_cost(back.cost, first.cost)


def test_small_maze_path_has_the_published_length():
    from visnav.datasets import load_maze

    maze = load_maze("small")
    assert maze.published_cells == 10032 and maze.free.shape == (1802, 1802)
    grid = P.grid_from_mask(maze.free)
    res = P.astar(grid, maze.start, maze.goal, connectivity=4, step_cost="enter")
    assert len(res.path) == maze.published_cells and res.cost == maze.published_cells - 1
    assert P.is_valid_path(grid, res.path, maze.start, maze.goal, connectivity=4)
    # the module's own convention 4-connected gives the same length (unit costs)
    assert len(P.astar(grid, maze.start, maze.goal, connectivity=4).path) == maze.published_cells


def test_load_maze_rejects_an_unknown_name():
    from visnav.datasets import load_maze

    with pytest.raises(ValueError, match="maze name must be one of small, large"):
        load_maze("medium")
