import math
from types import SimpleNamespace

import numpy as np
import pytest

from visnav import geometry, planning, se2
from visnav.mapping import ViewMap
from visnav.navigation import LoopConfig, Navigator, PlanningGrid, arc, gate_odometry


def _ground(cam):
    v, u = np.mgrid[0:cam.height, 0:cam.width]
    return np.asarray(geometry.image_to_ground(cam, np.c_[u.ravel(), v.ravel()].astype(float),
                                               above_horizon="nan")).reshape(cam.height, cam.width, 2)


def band_seen_from(cam, pose, half_width_m=0.8, ground=None):
    """(H, W) float32: 1 where the pixel sees the world band |y| < half_width_m, from ``pose``."""
    g = (_ground(cam) if ground is None else ground).reshape(-1, 2)
    ok = np.isfinite(g).all(axis=1)  # pixels at and above the horizon see no ground
    y = np.full(len(g), np.inf)
    y[ok] = se2.transform_points(np.asarray(pose, float), g[ok])[:, 1]
    return (np.abs(y) < half_width_m).astype(np.float32).reshape(cam.shape)


@pytest.fixture(scope="module")
def cam():
    return geometry.default_camera()


def test_a_cell_seen_once_costs_more_than_one_seen_often(cam):
    cfg = LoopConfig(prior_weight=1.0)
    ones = np.ones(cam.shape, np.float32)
    once, often = ViewMap(cam, 0.05, kind="cost"), ViewMap(cam, 0.05, kind="cost")
    once.add(ones, (0.0, 0.0, 0.0))
    for _ in range(5):
        often.add(ones, (0.0, 0.0, 0.0))
    goal = np.array([6.0, 0.0])
    a = PlanningGrid(np.zeros(2), goal, cfg).costs_from(once)
    b = PlanningGrid(np.zeros(2), goal, cfg).costs_from(often)
    seen = a < cfg.unknown_cost
    # Belief (1 + 1/2) / 2 = 0.75 once, (5 + 1/2) / 6 after five looks; cost 1 + 12 (1 - belief).
    assert np.allclose(a[seen], 1 + 12 * 0.25) and np.allclose(b[seen], 1 + 12 * (1 - 5.5 / 6))
    plain = PlanningGrid(np.zeros(2), goal, LoopConfig()).costs_from(once)
    assert np.all(plain[seen] == 1.0)  # without the prior a single look is as good as many


def test_inflation_falls_off_with_distance_from_non_path(cam):
    mask = np.zeros(cam.shape, np.float32)
    mask[:, : cam.shape[1] // 2] = 1.0  # path on the left half only
    vm = ViewMap(cam, 0.05, kind="cost")
    vm.add(mask, (0.0, 0.0, 0.0))
    goal = np.array([6.0, 0.0])
    plain = PlanningGrid(np.zeros(2), goal, LoopConfig()).costs_from(vm)
    infl = PlanningGrid(np.zeros(2), goal, LoopConfig(inflation_m=0.5, inflation_gain=6.0)).costs_from(vm)
    assert np.all(infl >= plain) and np.all(infl[plain == 6.0] == 6.0)  # unseen cells untouched
    extra = infl - plain
    assert extra.max() <= 6.0 + 1e-9
    # Along a row of the path, moving away from the verge (toward +y, up the grid) the extra falls.
    r_mid = np.argwhere(plain == 1.0)
    row = int(np.median(r_mid[:, 1]))  # a column through the path: rows go from +y down to -y
    col = extra[:, row]
    path_rows = np.flatnonzero(plain[:, row] == 1.0)
    edge = path_rows.max()  # the path cell nearest the verge (the verge lies below, at -y)
    assert col[edge] > col[edge - 3] > col[edge - 6] >= 0.0
    assert col[edge - 6] == 0.0  # beyond 0.5 m (5 cells) nothing is added


@pytest.mark.parametrize("kw", [dict(inflation_m=0.4), dict(prior_weight=1.0, inflation_m=0.3, clearance_m=0.2)])
def test_incremental_refresh_with_inflation_equals_a_rebuild(cam, kw):
    cfg = LoopConfig(plan_m_per_cell=0.1, margin_m=2.0, **kw)
    pg = PlanningGrid(np.zeros(2), np.array([6.0, 1.0]), cfg)
    vm = ViewMap(cam, m_per_cell=0.05, kind="cost", chunk_cells=32)
    rng = np.random.default_rng(1)
    pose = np.zeros(3)
    goal = pg.grid.cell(np.array([6.0, 1.0]))
    for _ in range(8):
        vm.add(rng.random(cam.shape).astype(np.float32), pose)
        here = pg.grid.cell(pose[:2])
        pg.refresh(vm, here, goal)
        full = pg.costs_from(vm)
        r0, c0 = here
        block = full[max(r0 - 1, 0):r0 + 2, max(c0 - 1, 0):c0 + 2]
        np.minimum(block, cfg.unknown_cost, out=block)
        full[goal] = min(full[goal], cfg.unknown_cost)
        # Same float operations on the same cells in both: equal to the last bit.
        np.testing.assert_array_equal(pg.cost, full)
        pose = pose + np.array([0.45, 0.08 * rng.standard_normal(), 0.05])


def test_heading_check_catches_a_rotation_error(cam):
    """Frames of a straight band build the map; a frame placed with its heading 2 degrees
    off is turned back by the check, and a well-placed one is left alone."""
    cfg = LoopConfig(align_deg=3.0, align_step_deg=0.5)
    nav = Navigator(cam, np.array([10.0, 0.0]), cfg)
    g = _ground(cam)
    for x in (0.0, 0.2, 0.4, 0.6):
        pose = np.array([x, 0.05, 0.0])
        nav.replan(band_seen_from(cam, pose, ground=g), pose)
    true = np.array([0.8, 0.05, 0.0])
    obs = band_seen_from(cam, true, ground=g)
    wrong = true + np.array([0.0, 0.0, math.radians(2.0)])
    fixed = nav.align_heading(obs, wrong)
    assert abs(math.degrees(fixed[2] - true[2])) <= 0.5 and nav.heading_fixes == 1
    np.testing.assert_array_equal(fixed[:2], wrong[:2])
    same = nav.align_heading(obs, true)
    np.testing.assert_array_equal(same, true)
    assert nav.heading_fixes == 1
    off = Navigator(cam, np.array([10.0, 0.0]), LoopConfig())
    off.replan(obs, true)
    np.testing.assert_array_equal(off.align_heading(obs, wrong), wrong)  # check off: untouched


def test_recovery_stops_and_turns_where_the_plan_crosses_doubted_ground(cam):
    cfg = LoopConfig(recovery_below=0.3, recovery_turns=2)
    nav = Navigator(cam, np.array([6.0, 0.0]), cfg)
    mask = np.zeros(cam.shape, np.float32)  # the map calls all it sees non-path, all around
    for heading in np.radians([60, 120, 180, 240, 300]):
        nav.replan(mask, np.array([0.0, 0.0, heading]))
    plan = nav.replan(mask, np.zeros(3))  # boxed in: the plan must cross what the map calls non-path
    assert plan.reached
    first = nav.command(plan, np.zeros(3))
    second = nav.command(plan, np.zeros(3))
    third = nav.command(plan, np.zeros(3))
    assert first[0] == 0.0 and second[0] == 0.0 and abs(first[1]) == pytest.approx(math.radians(cfg.max_turn_deg))
    assert third[0] > 0.0  # after recovery_turns turns it drives on
    assert nav.recoveries == 1 and nav.recovery_steps == 2
    calm = Navigator(cam, np.array([6.0, 0.0]), cfg)
    p = calm.replan(np.ones(cam.shape, np.float32), np.zeros(3))
    assert calm.command(p, np.zeros(3))[0] > 0.0 and calm.recoveries == 0  # path ahead: no recovery


def test_odometry_gate():
    cfg = LoopConfig(gate_m=0.08, gate_deg=1.5)
    cmd = (0.2, math.radians(2.0))
    close = SimpleNamespace(ok=True, increment=arc(0.21, math.radians(2.5)), dtheta=math.radians(2.5))
    inc, used = gate_odometry(close, cmd, cfg)
    assert used and np.array_equal(inc, close.increment)
    turned = SimpleNamespace(ok=True, increment=arc(0.2, math.radians(5.0)), dtheta=math.radians(5.0))
    inc, used = gate_odometry(turned, cmd, cfg)
    assert not used and np.allclose(inc, arc(*cmd))
    failed = SimpleNamespace(ok=False, increment=arc(0.2, 0.0), dtheta=0.0)
    assert not gate_odometry(failed, cmd, cfg)[1]
    assert not gate_odometry(None, cmd, cfg)[1]


@pytest.mark.parametrize("kwargs, match", [
    ({"prior_weight": -1.0}, "prior_weight"),
    ({"align_step_deg": 0.0}, "align_step_deg"),
    ({"recovery_turns": 0}, "recovery_turns"),
    ({"inflation_m": -0.1}, "inflation_m"),
])
def test_config_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        LoopConfig(**kwargs)


def test_views_that_disagree_cost_more_than_views_that_agree(cam):
    """Two looks calling a cell path and two calling it not (mean 0.5, spread 0.5) cost
    more with doubt_k than four looks of 0.5 (same mean, no spread)."""
    ones, zeros, halves = (np.full(cam.shape, v, np.float32) for v in (1.0, 0.0, 0.5))
    split, even = ViewMap(cam, 0.05, kind="cost"), ViewMap(cam, 0.05, kind="cost")
    for obs in (ones, zeros, ones, zeros):
        split.add(obs, (0.0, 0.0, 0.0))
        even.add(halves, (0.0, 0.0, 0.0))
    goal = np.array([6.0, 0.0])
    cfg = LoopConfig(doubt_k=1.0, inflation_m=0.0)
    a = PlanningGrid(np.zeros(2), goal, cfg).costs_from(split)
    b = PlanningGrid(np.zeros(2), goal, cfg).costs_from(even)
    seen = b < cfg.unknown_cost
    # belief 0.5 - 1 * 0.5 = 0 where the views split: the full non-path cost; 0.5 where they agree.
    assert np.allclose(a[seen], 1 + 12 * 1.0) and np.allclose(b[seen], 1 + 12 * 0.5)
    np.testing.assert_allclose(split.sample_spread(np.array([[2.0, 0.0]])), [0.5], atol=1e-6)
    np.testing.assert_array_equal(even.sample_spread(np.array([[2.0, 0.0], [50.0, 0.0]])), [0.0, 0.0])
