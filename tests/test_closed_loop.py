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
    assert run.success == (run.reason == "reached")
    if run.success:
        assert run.final_error_m <= cfg.goal_tol_m
    # The shortest on-path distance is at least the straight-line distance to the goal radius.
    assert run.shortest_m >= np.hypot(*run.goal_xy) - cfg.goal_tol_m - 0.1
    assert run.driven_m > 0 and np.all(run.pipeline_ms > 0)
    assert 0.0 <= run.camera_fraction <= 1.0
    assert len(run.strip) <= 2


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
    ])
    s = cl.summary(table).set_index("pipeline")
    assert s.loc["invariant", "success_rate"] == 1.0 and s.loc["color", "success_rate"] == 0.0
    assert s.loc["color", "failures"] == "left_path: 1"
    figs = cl.key_figures(table)
    assert figs["success_rate_invariant"]["value"] == 1.0
    assert "distance_ratio_color" not in figs  # no successful run to measure
