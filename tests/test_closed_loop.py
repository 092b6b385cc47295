import numpy as np
import pytest

from visnav.experiments import closed_loop as cl


def test_point_along_polyline():
    line = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]])
    np.testing.assert_allclose(cl.point_along(line, 1.5), [1.5, 0.0])
    np.testing.assert_allclose(cl.point_along(line, 5.0), [3.0, 2.0])
    np.testing.assert_allclose(cl.point_along(line, 99.0), [3.0, 4.0])  # clipped to the end


def test_arc_increment():
    inc = cl._arc(1.0, 0.0)
    np.testing.assert_allclose(inc, [1.0, 0.0, 0.0])
    inc = cl._arc(1.0, 0.2)
    assert inc[2] == pytest.approx(0.2) and inc[1] > 0 and np.hypot(*inc[:2]) == pytest.approx(1.0)


@pytest.mark.parametrize("kwargs, match", [
    ({"step_m": 0.0}, "step_m"),
    ({"noise_forward": -0.1}, "noise_forward"),
    ({"off_path_limit": 0}, "off_path_limit"),
    ({"odometry_space": "hsv"}, "odometry_space"),
])
def test_config_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        cl.LoopConfig(**kwargs)


def test_pipeline_error():
    with pytest.raises(ValueError, match="pipeline must be one of"):
        cl.run_loop(0, "sonar")


@pytest.fixture(scope="module")
def short_run():
    cfg = cl.LoopConfig(goal_distance_m=3.0)
    return cfg, cl.run_loop(1, "invariant", "straight", cfg, rng=5, keep_strip=2)


def test_short_run_is_consistent(short_run):
    cfg, run = short_run
    assert run.steps == len(run.true_poses) - 1 == len(run.est_poses) - 1
    assert run.reason in ("reached", "left_path", "believed_arrived", "no_plan", "max_steps")
    assert run.success == (run.reason == "reached") == (run.cause == "none") and run.cause in cl.CAUSES
    assert run.pose_error_m == np.hypot(*(run.true_poses[-1, :2] - run.est_poses[-1, :2]))
    if run.success:
        assert run.final_error_m <= cfg.goal_tol_m
    # The shortest on-path distance is at least the straight-line distance to the goal radius.
    assert run.shortest_m >= np.hypot(*run.goal_xy) - cfg.goal_tol_m - 0.1
    assert run.driven_m > 0 and np.all(run.pipeline_ms > 0)
    assert 0.0 <= run.camera_fraction <= 1.0
    assert len(run.strip) <= 2


def test_easy_world_is_reached(short_run):
    """A straight path, 3 m, midday light: the thesis pipeline must get there."""
    cfg, run = short_run
    assert run.success and run.reason == "reached", run.reason
    assert run.final_error_m <= cfg.goal_tol_m
    assert run.distance_ratio == pytest.approx(1.0, abs=0.25)


def test_too_few_steps_must_fail():
    """With steps for half the distance the robot cannot arrive, whatever it sees."""
    cfg = cl.LoopConfig(goal_distance_m=3.0, max_steps_factor=0.5)
    run = cl.run_loop(1, "invariant", "straight", cfg, rng=5, keep_strip=0)
    assert not run.success and run.reason == "max_steps"
    assert run.steps <= 0.5 * 3.0 / cfg.step_m + 1


def test_short_run_is_deterministic(short_run):
    cfg, run = short_run
    again = cl.run_loop(1, "invariant", "straight", cfg, rng=5, keep_strip=2)
    np.testing.assert_array_equal(again.true_poses, run.true_poses)
    np.testing.assert_array_equal(again.est_poses, run.est_poses)


def test_summary_and_figures():
    import pandas as pd

    table = pd.DataFrame([
        {"world": 0, "pipeline": "invariant", "success": True, "reason": "reached", "distance_ratio": 1.1,
         "final_error_m": 0.3, "ms_per_step": 20.0, "render_ms": 10.0},
        {"world": 0, "pipeline": "color", "success": False, "reason": "left_path", "distance_ratio": 0.4,
         "final_error_m": 5.0, "ms_per_step": 22.0, "render_ms": 10.0},
    ]).assign(cause=["none", "verge taken as path"])
    s = cl.summary(table).set_index("pipeline")
    assert s.loc["invariant", "success_rate"] == 1.0 and s.loc["color", "success_rate"] == 0.0
    assert s.loc["color", "failures"] == "left_path: 1"
    figs = cl.key_figures(table)
    assert figs["success_rate_invariant"]["value"] == 1.0
    assert figs["successes_color"]["value"] == 0 and figs["success_ci95_high_color"]["value"] > 0.5
    text = str(cl.result_paragraph(figs))
    assert "1 of 1 for **invariant**" in text and "cannot be told apart" in text  # one world: undecidable
    assert "distance_ratio_color" not in figs  # no successful run to measure
    assert "training (not held out" in text  # world 0 is a training world


@pytest.mark.parametrize("wins, verdict", [(19, "meets the aim"), (17, "falls short of the aim")])
def test_result_paragraph_verdict_against_the_aim(wins, verdict):
    import pandas as pd

    rows = [{"world": 100 + i, "pipeline": p, "success": i < (wins if p == "best" else 5), "reason": "reached",
             "distance_ratio": 1.0, "final_error_m": 0.5, "ms_per_step": 20.0, "render_ms": 10.0,
             "cause": "none" if i < (wins if p == "best" else 5) else "obstacle taken as path"}
            for i in range(20) for p in ("best", "invariant")]
    figs = cl.key_figures(pd.DataFrame(rows))
    text = str(cl.result_paragraph(figs))
    assert f"**best** (success rate {figs['success_rate_best']['value']:.2f}) {verdict}" in text
    assert "held-out worlds 100–119" in text and "chosen on worlds 0–19" in text
    assert "best is better (the paired test rejects equal success)" in text and f"{wins} of 20 for **best**" in text
    assert figs["paired_only_best_best_vs_invariant"]["value"] == wins - 5
    assert figs["paired_p_best_vs_invariant"]["value"] < 0.05
    assert figs["failures_best"]["value"] == figs["failures_obstacle_as_path_best"]["value"] == 20 - wins
    assert f"Of its {20 - wins} failed runs most were the detector's" in text


def test_failure_causes_from_the_truth():
    """A failure is blamed on the detector only where the robot's own map called the spot path."""
    from visnav import synth

    world = synth.make_world(seed=7, layout="fork", size_m=40.0)
    rock = np.argwhere(world.obstacle)[0]
    verge = np.argwhere(~world.path & ~world.obstacle)[0]
    at = {name: world.grid.to_ground(rc.astype(float)) for name, rc in (("rock", rock), ("verge", verge))}
    assert cl.failure_cause("left_path", world, at["rock"], 1.0, True) == "obstacle taken as path"
    assert cl.failure_cause("left_path", world, at["verge"], 0.9, True) == "verge taken as path"
    assert cl.failure_cause("left_path", world, at["rock"], 0.2, True) == "drove off mapped non-path"
    assert cl.failure_cause("left_path", world, at["verge"], 1.0, False) == "drove off mapped non-path"
    assert cl.failure_cause("reached", world, at["rock"], 1.0, True) == "none"
    assert cl.failure_cause("believed_arrived", world, at["rock"], 1.0, True) == "believed arrived"
    assert cl.failure_cause("max_steps", world, at["rock"], 1.0, True) == "no plan or out of steps"
    assert set(cl.CAUSES) >= {"none", "obstacle taken as path", "verge taken as path"}
    import pandas as pd

    table = pd.DataFrame({"pipeline": ["best", "best", "invariant"], "success": [False, True, False],
                          "cause": ["obstacle taken as path", "none", "verge taken as path"]})
    counts = cl.failure_causes(table)
    assert counts.loc["best", "obstacle taken as path"] == 1 and counts.loc["best", "verge taken as path"] == 0
    assert counts.loc["invariant"].sum() == 1 and "none" not in counts.columns


@pytest.mark.parametrize("clearance_m, extra", [(0.0, {}), (0.3, {}), (0.0, {"doubt_k": 1.0, "inflation_m": 0.5}),
                                                 (0.2, {"doubt_k": 1.0, "prior_weight": 1.0, "inflation_m": 0.3})])
def test_incremental_costs_equal_a_full_rebuild(clearance_m, extra):
    """The planning grid refreshed from each frame's dirty rectangle equals a rebuild."""
    from visnav.geometry import default_camera
    from visnav.mapping import ViewMap

    cam = default_camera()
    cfg = cl.LoopConfig(plan_m_per_cell=0.1, margin_m=2.0, clearance_m=clearance_m, **extra)
    pg = cl.PlanningGrid(np.zeros(2), np.array([6.0, 1.0]), cfg)
    vm = ViewMap(cam, m_per_cell=0.05, kind="cost", chunk_cells=32)  # small chunks: the map grows often
    rng = np.random.default_rng(0)
    pose = np.zeros(3)
    goal = pg.grid.cell(np.array([6.0, 1.0]))
    for step in range(12):
        vm.add(rng.random(cam.shape).astype(np.float32), pose)
        here = pg.grid.cell(pose[:2])
        cells, costs = pg.refresh(vm, here, goal)
        full = pg.costs_from(vm)
        r0, c0 = here
        block = full[max(r0 - 1, 0):r0 + 2, max(c0 - 1, 0):c0 + 2]
        np.minimum(block, cfg.unknown_cost, out=block)
        full[goal] = min(full[goal], cfg.unknown_cost)
        np.testing.assert_array_equal(pg.cost, full)
        assert len(cells) == len(costs) and (step > 0 or len(cells) > 0)
        pose = pose + np.array([0.45, 0.08 * rng.standard_normal(), 0.05])
    assert vm.frames == 12 and (pg.cost != cfg.unknown_cost).sum() > 100


def test_loop_benchmark_baseline_plans_the_same():
    from visnav.benchmarks.loop import Drive

    a, b = Drive(30), Drive(30, incremental=False)
    assert len(a.step().path) == len(b.step().path) == a.horizon + 1  # extracted only as far as needed
    for _ in range(24):
        pa, pb = a.step(), b.step()
        np.testing.assert_array_equal(pa.path, pb.path)
        assert pa.cost == pytest.approx(pb.cost, rel=1e-12)
    np.testing.assert_array_equal(a.pg.cost, b.pg.cost)


def test_wilson_interval():
    lo, hi = cl.wilson_interval(13, 20)  # 0.65
    assert abs(lo - 0.433) < 0.005 and abs(hi - 0.819) < 0.005
    assert cl.wilson_interval(20, 20)[1] == 1.0 and cl.wilson_interval(20, 20)[0] > 0.8
    assert cl.wilson_interval(0, 0) == (0.0, 1.0)


def test_best_pipeline_runs():
    assert "best" in cl.PIPELINES
    cfg = cl.LoopConfig(goal_distance_m=2.0)
    run = cl.run_loop(1, "best", "straight", cfg, rng=5)
    assert run.steps > 0 and len(run.pipeline_ms) == run.steps


def test_clearance_keeps_the_plan_off_the_verge():
    """With a clearance, seen path cells within it of a non-path cell cost more, the rest the same."""
    from visnav.geometry import default_camera
    from visnav.mapping import ViewMap

    cam = default_camera()
    mask = np.zeros(cam.shape, np.float32)
    mask[:, : cam.shape[1] // 2] = 1.0  # path on the left half of the view only
    vm = ViewMap(cam, m_per_cell=0.05, kind="cost")
    vm.add(mask, (0.0, 0.0, 0.0))
    costs = {c: cl.PlanningGrid(np.zeros(2), np.array([6.0, 0.0]),
                                cl.LoopConfig(clearance_m=c, doubt_k=0.0, inflation_m=0.0)).costs_from(vm)
             for c in (0.0, 0.3)}
    plain, clear = costs[0.0], costs[0.3]
    assert (plain == 1.0).sum() > 200
    assert (clear == 1.0).sum() < (plain == 1.0).sum()  # the verge of the path is dearer
    assert np.all(clear >= plain) and np.all(clear[plain == 6.0] == 6.0)  # unseen cells untouched
    # A cheap cell with clearance has no non-path cell within 0.3 m (3 cells) in the plain costs.
    r, c = np.argwhere(clear == 1.0).T
    for i in range(0, len(r), 25):
        block = plain[max(r[i] - 3, 0):r[i] + 4, max(c[i] - 3, 0):c[i] + 4]
        assert not np.any((block > 1.0) & (block != 6.0))


def test_tuned_defaults_are_in_the_grid_and_are_the_recorded_choice():
    import ast
    from pathlib import Path

    defaults = cl.tuned_defaults()
    assert set(defaults) == set(cl.TUNE_GRID)
    assert all(defaults[k] in cl.TUNE_GRID[k] for k in defaults)
    record = Path(__file__).resolve().parents[1] / "docs" / "closed_loop_tune.txt"
    lines = record.read_text().splitlines()
    choice = ast.literal_eval(next(ln for ln in lines if ln.startswith("choice: "))[len("choice: "):])
    assert choice == defaults
    lo, n = cl.TRAIN_WORLDS
    assert any(ln.startswith(f"training worlds {lo}-{lo + n - 1}, pipeline {cl.TUNE_PIPELINE}") for ln in lines)
    assert not set(range(lo, lo + n)) & set(range(cl.HELD_OUT_WORLDS[0], sum(cl.HELD_OUT_WORLDS)))


def test_tiny_tune_runs_and_refuses_held_out_worlds():
    table, choice = cl.tune({"clearance_m": (0.0, 0.3)}, seed=0, n_worlds=1,
                            config=cl.LoopConfig(goal_distance_m=2.0))
    assert list(table["clearance_m"]) == [0.0, 0.3] and table["runs"].tolist() == [1, 1]
    assert choice["clearance_m"] in (0.0, 0.3)
    best = table.sort_values(["successes"], ascending=False, kind="stable").iloc[0]
    assert table.loc[table["clearance_m"] == choice["clearance_m"], "successes"].iloc[0] == best["successes"]
    with pytest.raises(ValueError, match="held-out worlds 100-199"):
        cl.tune({"clearance_m": (0.0,)}, seed=110, n_worlds=2)
    with pytest.raises(ValueError, match="LoopConfig fields"):
        cl.tune({"no_such": (1,)}, seed=0, n_worlds=1)


def test_fused_pipeline_maps_the_mean_of_its_detectors():
    """The fused map observation is the mean of the best and thesis masks; odometry gets best's."""
    from visnav import geometry, segment, synth

    world = synth.make_world(seed=7, layout="fork", size_m=40.0)
    pose = np.array([*cl.point_along(world.centreline, 2.5), 0.0])
    ahead = cl.point_along(world.centreline, 2.6)
    pose[2] = np.arctan2(ahead[1] - pose[1], ahead[0] - pose[0])
    rgb = synth.render_frame(world, pose, geometry.default_camera(), synth.Lighting.at(10.0, "clear"),
                             synth.Sensor.broadband(), rng=0, keep_linear=False).rgb
    mask, obs = cl._perceive("fused", rgb)
    best, thesis = segment.detect(rgb, "best").mask, segment.detect_path(rgb).mask
    np.testing.assert_array_equal(mask, best)
    np.testing.assert_array_equal(obs, (best.astype(np.float32) + thesis) / 2)
    assert obs.dtype == np.float32 and (obs == 0.5).any()  # they disagree somewhere in this frame
    only, plain = cl._perceive("best", rgb)
    np.testing.assert_array_equal(plain, best.astype(np.float32))
    np.testing.assert_array_equal(only, best)


def test_failures_command_refuses_held_out_worlds_and_reports_causes(capsys):
    assert cl._main(["failures", "105", "3"]) == 1
    assert "must not see the held-out worlds 100-199" in capsys.readouterr().err
    assert cl._main(["failures", "0", "1", "sonar"]) == 1
    assert "PIPELINE is one of" in capsys.readouterr().err
    stats, causes = cl.failures(1, 1, ("invariant",), cl.LoopConfig(goal_distance_m=2.0))
    assert stats["runs"].tolist() == [1] and list(causes.index) == ["invariant"]
    assert list(causes.columns) == [c for c in cl.CAUSES if c != "none"]


def test_report_pipelines_are_pipelines_with_best():
    assert set(cl.REPORT_PIPELINES) <= set(cl.PIPELINES) and cl.TUNE_PIPELINE in cl.REPORT_PIPELINES


def test_obstacle_check_scores_views_along_the_route_and_refuses_held_out_worlds(capsys):
    cfg = cl.LoopConfig(goal_distance_m=3.0)
    t = cl.obstacle_check(0, 1, ("invariant",), cfg).set_index("pipeline")
    assert t.loc["invariant", "views"] == int(3.0 / cl.OBSTACLE_VIEW_STEP_M) + 1
    assert 0.0 <= t.loc["invariant", "obstacle_as_road"] <= 1.0 and 0.0 < t.loc["invariant", "path_iou"] <= 1.0
    with pytest.raises(ValueError, match="held-out worlds"):
        cl.obstacle_check(110, 2)
    assert cl._main(["obstacles", "99", "3"]) == 1
    assert "must not see the held-out worlds 100-199" in capsys.readouterr().err


def test_runs_spread_over_workers_give_the_same_table():
    cfg = cl.LoopConfig(goal_distance_m=2.0)
    one, runs = cl.run_many(2, 0, cfg, pipelines=("invariant",), jobs=1)
    two, none = cl.run_many(2, 0, cfg, pipelines=("invariant",), jobs=2)
    cols = ["world", "pipeline", "success", "reason", "steps", "driven_m", "pose_error_m", "recoveries"]
    pd_equal = one[cols].equals(two[cols])
    assert pd_equal, (one[cols], two[cols])
    assert len(runs) == 2 and none == []  # with workers, runs are kept only when asked for


def test_odometry_jitter_moves_the_estimate_only():
    cfg = cl.LoopConfig(goal_distance_m=2.0)
    a = cl.run_loop(1, "invariant", "straight", cfg, rng=5, keep_strip=0)
    b = cl.run_loop(1, "invariant", "straight", cfg, rng=5, keep_strip=0, odometry_jitter=1e-9, jitter_seed=3)
    n = min(len(a.est_poses), len(b.est_poses))
    d = np.abs(a.est_poses[:n] - b.est_poses[:n])
    assert d[1:].max() > 0  # perturbed ...
    np.testing.assert_array_equal(a.true_poses[:2], b.true_poses[:2])  # ... the motion noise is the same draw
    assert d[2].max() < 1e-6  # and by a tiny amount at first


def test_sensitivity_table_and_paragraph():
    cfg = cl.LoopConfig(goal_distance_m=2.0)
    sens = cl.sensitivity(1, 0, cfg, "invariant", jitter=1e-9, jitter_seeds=(1,))
    assert list(sens["jitter"]) == ["none", "seed 1"] and sens["runs"].tolist() == [1, 1]
    assert sens.loc[0, "flipped"] == 0 and sens.loc[1, "flipped"] in (0, 1)
    figs = cl.sensitivity_figures(sens, 1e-9, "invariant")
    text = str(cl.sensitivity_paragraph(figs, "invariant"))
    assert "Sensitivity" in text and "interval" in text
    with pytest.raises(ValueError, match="pipeline must be one of"):
        cl.sensitivity(1, 0, cfg, "sonar")


def test_paired_table_names_the_better_pipeline():
    import pandas as pd

    rows = [{"world": w, "pipeline": p, "success": (p == "best") or w < 2} for w in range(12)
            for p in ("best", "invariant", "color")]
    t = cl.paired_table(pd.DataFrame(rows)).set_index("a")
    assert t.loc["best", "verdict"] == "best better" and t.loc["best", "only a"] == 10
    assert t.loc["invariant", "verdict"] == "undecidable" and t.loc["invariant", "p_value"] == 1.0


def test_before_settings_turn_the_new_behaviour_off_and_pair_with_after(tmp_path):
    import pandas as pd

    from dataclasses import replace

    off = replace(cl.LoopConfig(), **cl.BEFORE_SETTINGS)
    assert off.doubt_k == 0.0 and off.inflation_m == 0.0 and off.recovery_below == 0.0
    before = pd.DataFrame({"world": [1, 2, 3, 4, 5, 6, 7], "pipeline": "best", "success": [0, 0, 0, 0, 0, 0, 1],
                           "reason": "left_path", "cause": "verge taken as path"})
    after = before.assign(success=[1, 1, 1, 1, 1, 1, 1], reason="reached", cause="none")
    t = cl.before_after_table(before, after).set_index("pipeline")
    assert t.loc["best", "only_after"] == 6 and t.loc["best", "only_before"] == 0
    assert t.loc["best", "verdict"] == "after better" and t.loc["best", "successes_before"] == 1
    path = tmp_path / "b.csv"
    before.to_csv(path, index=False)
    assert cl.load_before(path).equals(before) and cl.load_before(tmp_path / "none.csv") is None
    before.drop(columns="cause").to_csv(path, index=False)
    with pytest.raises(ValueError, match="lacks the columns"):
        cl.load_before(path)


@pytest.mark.parametrize("argv", [["before", "100"], ["before", "100", "5", "sonar"], ["tune", "--jobs", "0"]])
def test_command_line_usage_errors(argv, capsys):
    assert cl._main(argv) == 1
    assert "usage:" in capsys.readouterr().err


def test_the_recorded_before_runs_are_readable_and_on_held_out_worlds():
    t = cl.load_before()
    assert t is not None and len(t) > 0
    lo, n = cl.HELD_OUT_WORLDS
    assert t["world"].between(lo, lo + n - 1).all() and set(t["pipeline"]) <= set(cl.PIPELINES)
    assert set(t["cause"]) <= set(cl.CAUSES) and (t["success"] == (t["cause"] == "none")).all()
