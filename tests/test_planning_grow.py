"""A planning grid that grows without a rebuild: D* Lite keeps its search state and plans
as a planner built on the grown grid would; the closed loop's planning grid grows as
the robot nears its edge and then holds the costs a grid of the final extent would."""

from __future__ import annotations

import math

import numpy as np
import pytest

from visnav import planning as P


def _random_cost(rng, shape, blocked=0.2):
    cost = 1.0 + 4.0 * rng.random(shape)
    cost[rng.random(shape) < blocked] = np.inf
    return cost


def _same(a: float, b: float) -> bool:
    return (math.isinf(a) and math.isinf(b)) or math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9)


@pytest.mark.parametrize("seed", range(30))
def test_dstar_grow_plans_as_a_fresh_planner_on_the_grown_grid(seed):
    rng = np.random.default_rng(seed)
    h, w = (int(x) for x in rng.integers(6, 30, 2))
    cost = _random_cost(rng, (h, w))
    top, bottom, left, right = (int(x) for x in rng.integers(0, 5, 4))
    inner = cost[top : h - bottom, left : w - right]
    if min(inner.shape) < 2:
        return
    start = (int(rng.integers(inner.shape[0])), int(rng.integers(inner.shape[1])))
    goal = (int(rng.integers(inner.shape[0])), int(rng.integers(inner.shape[1])))
    planner = P.DStarLite(P.Grid(inner), start, goal)
    res = planner.plan() if seed % 5 else None  # also grow before the first plan
    if res is not None and res.reached and len(res.path) > 2:
        planner.move_start(tuple(res.path[1]))  # a move folded into km before the growth
        start = tuple(int(v) for v in res.path[1])
    planner.grow(top, bottom, left, right, cost)
    assert planner.start == (start[0] + top, start[1] + left)
    assert planner.goal == (goal[0] + top, goal[1] + left)
    got = planner.plan()
    fresh = P.DStarLite(P.Grid(cost), planner.start, planner.goal).plan()
    assert got.reason == fresh.reason
    assert _same(got.cost, P.astar(P.Grid(cost), planner.start, planner.goal).cost)
    if got.reached:  # random real costs: one cheapest path
        np.testing.assert_array_equal(got.path, fresh.path)
    np.testing.assert_array_equal(planner.grid.cost, cost)


def test_dstar_grow_then_repairs_and_moves_stay_optimal():
    rng = np.random.default_rng(5)
    cost = _random_cost(rng, (40, 50))
    planner = P.DStarLite(P.Grid(cost[10:30, 10:40]), (19, 0), (0, 29))
    res = planner.plan()
    planner.grow(10, 10, 10, 10, cost)  # to the full 40 x 50
    for step in range(8):
        cells = np.stack([rng.integers(0, 40, 4), rng.integers(0, 50, 4)], axis=1)
        planner.update_cells(cells, rng.choice([np.inf, 0.5, 3.0], 4))
        res = planner.plan()
        if res.reached and len(res.path) > 2:
            planner.move_start(tuple(res.path[2]))
            res = planner.plan()
        grid = planner.grid
        assert _same(res.cost, P.astar(grid, planner.start, planner.goal).cost)
        assert res.reason == P.astar(grid, planner.start, planner.goal).reason


def test_dstar_grow_far_from_the_path_expands_little():
    cost = np.ones((200, 200))
    planner = P.DStarLite(P.Grid(cost), (199, 100), (0, 100))
    first = planner.plan()
    planner.grow(right=200, cost=1.0)  # new ground beside, no use to the straight path
    again = planner.plan()
    assert again.cost == first.cost and again.expanded < first.expanded / 10


def test_dstar_grow_errors():
    planner = P.DStarLite(P.Grid(np.ones((5, 5))), (4, 2), (0, 2))
    with pytest.raises(ValueError, match="top"):
        planner.grow(top=-1)
    with pytest.raises(ValueError, match="grown grid's 7x5"):
        planner.grow(top=2, cost=np.ones((5, 5)))
    with pytest.raises(ValueError, match="new cells"):
        planner.grow(left=1, cost=0.0)
    with pytest.raises(ValueError, match="new cells"):
        planner.grow(left=1, cost=np.nan)
    planner.grow()  # nothing to add
    assert planner.grid.shape == (5, 5)


def test_world_grid_grown_keeps_cell_centres():
    from visnav.mapping import WorldGrid

    g = WorldGrid((0.0, 3.0, -1.0, 1.0), 0.1)
    big = g.grown(top=5, bottom=2, left=3, right=1)
    assert big.shape == (g.shape[0] + 7, g.shape[1] + 4)
    cells = np.array([[0, 0], [7, 12], [19, 29]])
    np.testing.assert_allclose(big.xy(cells + [5, 3]), g.xy(cells), atol=1e-12)
    assert g.growth_to_hold([1.0, 0.0], 0.5) == (0, 0, 0, 0)
    top, bottom, left, right = g.growth_to_hold([[3.2, 0.95], [-0.1, 0.0]], 0.5, step_m=1.0)
    assert (top, bottom, left, right) == (10, 0, 10, 10)  # each side at least the 1 m step
    with pytest.raises(ValueError, match="margin_m"):
        g.growth_to_hold([0, 0], -1.0)


@pytest.mark.parametrize("clearance_m", [0.0, 0.3])
def test_loop_grid_grows_and_equals_a_grid_of_the_final_extent(clearance_m):
    """The benchmark drive's grid grows as the S-bend leaves it; after it, the costs equal
    a rebuild over the final extent and the plan equals a fresh planner's on them."""
    from visnav.benchmarks.loop import Drive
    from visnav.experiments.closed_loop import LoopConfig

    drive = Drive(120, cfg=LoopConfig(margin_m=5.0, clearance_m=clearance_m))
    first_shape = drive.pg.grid.shape
    for _ in range(100):
        res = drive.step()
    assert drive.grew_at and drive.pg.grid.shape[0] > first_shape[0]
    np.testing.assert_array_equal(drive.pg.base, drive.pg.costs_from(drive.vm))
    fresh = P.DStarLite(P.Grid(drive.pg.cost), drive.planner.start, drive.planner.goal).plan(
        max_cells=drive.horizon)
    assert res.cost == pytest.approx(fresh.cost, rel=1e-9)
    np.testing.assert_array_equal(res.path, fresh.path)
    assert drive.goal_cell == drive.pg.grid.cell(drive.poses[-1, :2])


@pytest.mark.parametrize("clearance_m", [0.0, 0.3])
def test_grow_recosts_old_cells_whose_clearance_reaches_past_the_old_edge(clearance_m):
    from visnav.experiments import closed_loop as cl
    from visnav.geometry import default_camera
    from visnav.mapping import ViewMap

    cam = default_camera()
    cfg = cl.LoopConfig(plan_m_per_cell=0.1, margin_m=0.5, clearance_m=clearance_m)
    pg = cl.PlanningGrid(np.zeros(2), np.array([3.0, 0.0]), cfg)  # 1 m wide: the frame sees past it
    vm = ViewMap(cam, m_per_cell=0.05, kind="cost")
    rng = np.random.default_rng(0)
    goal = pg.grid.cell(np.array([3.0, 0.0]))
    vm.add(rng.random(cam.shape).astype(np.float32), np.zeros(3))
    pg.refresh(vm, pg.grid.cell(np.zeros(2)), goal)
    top, bottom, left, right = pg.grow_to_hold(vm, np.zeros(2), margin_m=2.0)
    assert top > 0 and bottom > 0 and left > 0
    goal = (goal[0] + top, goal[1] + left)
    here = pg.grid.cell(np.zeros(2))
    vm.dirty_m = None  # no new frame: only what the growth owes is refreshed
    cells, costs = pg.refresh(vm, here, goal)
    want = pg.costs_from(vm)
    np.testing.assert_array_equal(pg.base, want)
    r0, c0 = here
    np.minimum(want[r0 - 1 : r0 + 2, c0 - 1 : c0 + 2], cfg.unknown_cost, out=want[r0 - 1 : r0 + 2, c0 - 1 : c0 + 2])
    want[goal] = min(want[goal], cfg.unknown_cost)
    np.testing.assert_array_equal(pg.cost, want)
    assert (len(cells) > 0) == (clearance_m > 0)  # old cells re-costed only under a clearance
