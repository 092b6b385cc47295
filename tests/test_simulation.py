"""Tests for visnav.experiments.simulation: paths, landmarks, sensors and the filter on them."""

from __future__ import annotations

import numpy as np
import pytest

from visnav import slam
from visnav.experiments import simulation as sim_


def test_make_path_error_kind():
    with pytest.raises(ValueError, match="kind must be"):
        sim_.make_path("zigzag")


def test_simulate_error_fov():
    path = sim_.make_path("straight", 10)
    with pytest.raises(ValueError, match="fov_deg must be in"):
        sim_.simulate(path, [[1.0, 1.0]], fov_deg=400.0, seed=0)


def test_reference_paths_shapes_and_loop_closes():
    paths = sim_.reference_paths(n_steps=101, step_length=0.2)
    assert set(paths) == {"straight", "curved", "loop", "s_curve"}
    for p in paths.values():
        assert p.shape == (101, 3)
        np.testing.assert_allclose(np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1), 0.2, rtol=1e-3)
    np.testing.assert_allclose(paths["loop"][-1, :2], [0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(paths["curved"][-1, 2], np.pi / 2)


def test_scatter_landmarks_stay_in_band():
    path = sim_.make_path("straight", 50, 0.2)
    lm = sim_.scatter_landmarks(path, 200, band=2.0, rng=0)
    assert lm.shape == (200, 2)
    assert np.all(np.abs(lm[:, 1]) <= 2.0) and lm[:, 0].min() >= 0 and lm[:, 0].max() <= 9.8


def _seeded_run(kind, seed, observation):
    path = sim_.make_path(kind, 120, 0.25)
    lm = sim_.scatter_landmarks(path, 30, band=3.0, rng=seed)
    sim = sim_.simulate(path, lm, odometry_std=(0.02, 0.01, 0.01), seed=seed)
    return sim_.run_simulation(sim, n_particles=60, observation=observation, seed=seed)


def test_filter_beats_odometry_loop_fastslam():
    # Over 25 seeds the 5-seed mean ratio stayed below 0.32 and every filter RMSE below
    # 0.18 m; a single seed can have lucky odometry, so the ratio is asserted on the mean.
    runs = [_seeded_run("loop", seed, "landmarks") for seed in range(5)]
    filt = np.array([r.pose_rmse_filter for r in runs])
    odo = np.array([r.pose_rmse_odometry for r in runs])
    assert filt.mean() < 0.5 * odo.mean()
    assert np.all(filt < 0.3)
    assert np.mean([r.landmark_rmse for r in runs]) < 0.5 * np.mean([r.landmark_rmse_odometry for r in runs])


def test_filter_beats_odometry_multilateration():
    # Thesis 5.4 setting; over 25 seeds the 5-seed mean ratio stayed below 0.12.
    runs = [_seeded_run("curved", seed, "multilateration") for seed in range(5)]
    filt = np.array([r.pose_rmse_filter for r in runs])
    odo = np.array([r.pose_rmse_odometry for r in runs])
    assert filt.mean() < 0.25 * odo.mean()
    assert np.all(filt < 0.15)
    assert all(r.n_weight_resets == 0 for r in runs)


def test_simulation_is_deterministic():
    a = _seeded_run("s_curve", 7, "landmarks")
    b = _seeded_run("s_curve", 7, "landmarks")
    np.testing.assert_array_equal(a.filtered, b.filtered)
    np.testing.assert_array_equal(a.landmarks, b.landmarks)
    c = _seeded_run("s_curve", 8, "landmarks")
    assert not np.array_equal(a.filtered, c.filtered)


def test_simulation_observations_respect_range_and_fov():
    path = sim_.make_path("straight", 30, 0.25)
    lm = sim_.scatter_landmarks(path, 40, band=3.0, rng=0)
    sim = sim_.simulate(path, lm, sensing_range=2.0, fov_deg=90.0, seed=0)
    for t, ids in enumerate(sim.ids):
        rb = slam.range_bearing_predict(sim.truth[t], lm[ids])
        assert np.all(rb[:, 0] <= 2.0) and np.all(np.abs(rb[:, 1]) <= np.pi / 4)
        assert sim.observations[t].shape == (ids.size, 2) and sim.ranges[t].shape == (ids.size,)
