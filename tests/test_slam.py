"""Tests for visnav.slam: observation models, weights, resampling, the filter."""

from __future__ import annotations

import numpy as np
import pytest

from visnav import slam


def _fd_jacobian(f, x, eps=1e-6):
    """Central finite-difference Jacobian of f: (n,) -> (m,) at x."""
    x = np.asarray(x, dtype=np.float64)
    cols = []
    for i in range(x.size):
        d = np.zeros_like(x)
        d[i] = eps
        cols.append((np.asarray(f(x + d)) - np.asarray(f(x - d))) / (2 * eps))
    return np.stack(cols, axis=-1)


# ----------------------------------------------------------- observation models


def test_range_bearing_known_values():
    pose = [1.0, 2.0, np.pi / 2]
    z = slam.range_bearing_predict(pose, [[1.0, 4.0], [0.0, 2.0], [2.0, 2.0]])
    np.testing.assert_allclose(z, [[2.0, 0.0], [1.0, np.pi / 2], [1.0, -np.pi / 2]], atol=1e-12)


def test_range_bearing_inverse_round_trip():
    rng = np.random.default_rng(0)
    poses = np.column_stack([rng.normal(size=(20, 2)), rng.uniform(-np.pi, np.pi, 20)])
    lm = rng.normal(size=(20, 2)) * 5
    z = slam.range_bearing_predict(poses, lm)
    np.testing.assert_allclose(slam.range_bearing_inverse(poses, z), lm, atol=1e-10)


@pytest.mark.parametrize(
    "predict, jac",
    [
        (slam.range_bearing_predict, slam.range_bearing_jacobian),
        (slam.ground_plane_predict, slam.ground_plane_jacobian),
        (lambda p, m: slam.ground_plane_predict(p, m, 1.5, 0.02), lambda p, m: slam.ground_plane_jacobian(p, m, 1.5, 0.02)),
    ],
)
def test_landmark_jacobians_match_finite_differences(predict, jac):
    pose = np.array([0.3, -0.7, 0.4])
    for lm in ([3.0, 1.0], [-2.0, 0.5], [0.5, -4.0]):
        num = _fd_jacobian(lambda m: predict(pose, m), lm)
        np.testing.assert_allclose(jac(pose, np.array(lm)), num, rtol=1e-6, atol=1e-8)


def test_ground_plane_reduces_to_thesis_eq6_when_heading_is_world_y():
    # Eq 6: x_i = X_t + r^(6/5) [sin th, cos th], robot facing the world y axis.
    pose = np.array([2.0, -1.0, np.pi / 2])
    r, th = 10.0, 0.3
    expected = pose[:2] + r**1.2 * np.array([np.sin(th), np.cos(th)])
    np.testing.assert_allclose(slam.ground_plane_inverse(pose, [r, th]), expected, atol=1e-12)
    np.testing.assert_allclose(slam.ground_plane_predict(pose, expected), [r, th], atol=1e-12)


def test_ground_plane_keypoint_right_of_centreline_is_to_the_robots_right():
    pose = np.zeros(3)
    m = slam.ground_plane_inverse(pose, [20.0, 0.5], exponent=1.2, scale=0.01)
    assert m[0] > 0 and m[1] < 0  # ahead and to the right (y is left)
    np.testing.assert_allclose(np.hypot(*m), 0.01 * 20.0**1.2)


def test_image_polar_frame():
    shape = (240, 320)
    pts = [[159.5, 239.0], [159.5, 139.0], [259.5, 239.0], [59.5, 139.0]]
    rt = slam.image_polar(pts, shape)
    np.testing.assert_allclose(rt[:, 0], [0.0, 100.0, 100.0, np.hypot(100, 100)])
    np.testing.assert_allclose(rt[1:, 1], [0.0, np.pi / 2, -np.pi / 4])


def test_multilateration_exact_ranges_give_exact_position():
    anchors = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 8.0], [7.0, 9.0]])
    p = np.array([3.0, 4.0])
    ranges = slam.multilateration_predict(p, anchors)
    fix = slam.multilaterate(anchors, ranges, range_std=0.1)
    np.testing.assert_allclose(fix.position, p, atol=1e-9)
    J = slam.multilateration_jacobian(p, anchors)
    np.testing.assert_allclose(fix.covariance, 0.01 * np.linalg.inv(J.T @ J), rtol=1e-6)
    assert fix.rms_residual < 1e-9 and fix.n_anchors == 4


def test_multilateration_jacobian_matches_finite_differences():
    anchors = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 8.0]])
    p = np.array([3.0, 4.0])
    num = _fd_jacobian(lambda q: slam.multilateration_predict(q, anchors), p)
    np.testing.assert_allclose(slam.multilateration_jacobian(p, anchors), num, rtol=1e-7)


def test_multilateration_covariance_matches_scatter():
    rng = np.random.default_rng(1)
    anchors = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 8.0], [9.0, 9.0], [5.0, -3.0]])
    p = np.array([3.0, 4.0])
    model = slam.Multilateration(range_std=0.05)
    truth = model.predict(p, anchors)
    fixes = np.array([model.inverse(anchors, truth + rng.normal(0, 0.05, 5)).position for _ in range(2000)])
    emp = np.cov(fixes.T)
    pred = model.inverse(anchors, truth).covariance
    np.testing.assert_allclose(emp, pred, rtol=0.15, atol=2e-5)


def test_multilateration_error_too_few_anchors():
    with pytest.raises(ValueError, match="at least 3"):
        slam.multilaterate([[0, 0], [1, 0]], [1.0, 1.0], 0.1)


def test_multilateration_error_collinear_anchors():
    with pytest.raises(ValueError, match="one line"):
        slam.multilaterate([[0, 0], [1, 0], [2, 0]], [1.0, 1.0, 1.0], 0.1)


def test_multilateration_error_mismatched_ranges():
    with pytest.raises(ValueError, match="ranges must have shape"):
        slam.multilaterate([[0, 0], [1, 0], [0, 1]], [1.0, 1.0], 0.1)


# ---------------------------------------------------------------------- weights


def test_normalize_log_weights_survives_tiny_weights():
    lw, reset = slam.normalize_log_weights([-10000.0, -10000.0 - np.log(3.0)])
    assert not reset
    np.testing.assert_allclose(np.exp(lw), [0.75, 0.25])


def test_normalize_log_weights_all_underflow_resets_to_uniform():
    lw, reset = slam.normalize_log_weights([-np.inf, -np.inf, -np.inf, -np.inf])
    assert reset
    np.testing.assert_allclose(np.exp(lw), 0.25)


def test_effective_sample_size_known_values():
    assert slam.effective_sample_size(np.zeros(8)) == pytest.approx(8.0)
    assert slam.effective_sample_size([0.0, -np.inf, -np.inf]) == pytest.approx(1.0)
    assert slam.effective_sample_size(np.log([0.5, 0.25, 0.25])) == pytest.approx(1 / 0.375)


def test_systematic_resample_counts_are_floor_or_ceil():
    w = np.array([0.5, 0.3, 0.15, 0.05])
    for seed in range(20):
        idx = slam.systematic_resample(np.log(w), rng=seed)
        counts = np.bincount(idx, minlength=4)
        assert counts.sum() == 4
        assert np.all(np.abs(counts - 4 * w) < 1.0)


def test_systematic_resample_one_particle_takes_all():
    idx = slam.systematic_resample([-np.inf, 0.0, -np.inf], rng=0)
    np.testing.assert_array_equal(idx, [1, 1, 1])


# ----------------------------------------------------------------------- filter


def _filter_with_landmark(P=5, rng=0):
    f = slam.FastSLAM(P, 4, motion_std=(0.05, 0.05, 0.02), rng=rng)
    f.predict([1.0, 0.0, 0.0])
    f.update([[3.0, 0.2], [2.0, -0.4]], ids=[0, 2])
    return f


def test_resample_shares_blocks_until_a_particle_writes():
    f = _filter_with_landmark()
    f.resample(indices=np.zeros(5, dtype=int))
    before = f.means[1].copy(), f.covs[1].copy(), f.seen[1].copy()
    f.poses[0] += 1.0  # only particle 0 moves, so only its landmark updates differ
    f.update([[2.5, 0.1], [1.0, 0.3]], ids=[0, 3], reweight=False)
    f.update([[2.5, 0.1]], ids=[0], reweight=False)  # particle 0 already owns its block
    assert f.seen[0, 3] and f.seen[1, 3]
    assert not np.allclose(f.means[0, 0], f.means[1, 0])  # each particle wrote its own copy
    np.testing.assert_allclose(f.means[1, 0], f.means[2, 0])
    assert not np.allclose(f.means[1, 0], before[0][0])
    np.testing.assert_array_equal(f.means[1, 2], before[0][2])  # landmark 2 was not observed
    np.testing.assert_array_equal(f.covs[1, 2], before[1][2])


def test_resample_then_ekf_update_changes_one_particle_only():
    f = _filter_with_landmark(P=3)
    f.resample(indices=[1, 1, 1])
    mean_before = f.means[2, 0].copy()
    f.poses[0, 0] += 0.5  # only particle 0 moves, so only its landmark update differs
    f.update([[2.5, 0.1]], ids=[0], reweight=False)
    assert not np.allclose(f.means[0, 0], f.means[1, 0])
    np.testing.assert_allclose(f.means[1, 0], f.means[2, 0])
    assert not np.allclose(f.means[2, 0], mean_before)


def test_landmark_store_matches_dense_arrays_through_resampling():
    """Copy-on-write blocks against plain (P, L) arrays copied on every resample."""
    rng = np.random.default_rng(5)
    P, L = 6, 21  # blocks of 8: the last block is partial
    f = slam.FastSLAM(P, L, motion_std=(0.02, 0.02, 0.01), rng=1)
    dense = {k: getattr(f, k) for k in ("means", "covs", "seen")}
    store = f._store
    for step in range(30):
        idx = rng.integers(0, P, P)
        store.resample(idx)
        dense = {k: v[idx] for k, v in dense.items()}
        p = rng.integers(0, P, 10)
        j = rng.integers(0, L, 10)
        key = np.unique(p * L + j)
        p, j = key // L, key % L
        mu = rng.normal(size=(p.size, 2))
        store.write(p, j, est=np.concatenate([mu, np.zeros((p.size, 4))], 1), seen=True)
        dense["means"][p, j] = mu
        dense["seen"][p, j] = True
        for k in ("means", "seen"):
            np.testing.assert_array_equal(store.gather(k), dense[k])
        np.testing.assert_array_equal(store.count, dense["seen"].sum(axis=1))
        assert (store.ref >= 0).all() and store.ref.sum() == P * store.nb
    # blocks nobody points to are free and get reused
    assert len(store.ref) - len(store.free) <= P * store.nb


def test_resampling_triggers_below_ess_threshold():
    f = _filter_with_landmark(P=50)
    f.log_weights = np.log(np.r_[0.99, np.full(49, 0.01 / 49)])
    d = f.update(np.zeros((0, 2)))
    assert not d.resampled  # no observation, no reweighting, no resampling
    d = f.update_position(f.poses[0, :2], np.eye(2) * 1e-4)
    assert d.ess < 25 and d.resampled
    np.testing.assert_allclose(f.weights, 1 / 50)


def test_weight_underflow_recovers_to_uniform_and_says_so():
    f = _filter_with_landmark(P=10)
    f.log_weights = np.full(10, -np.inf)
    d = f.update([[3.0, 0.2]], ids=[0])
    assert d.weights_reset
    np.testing.assert_allclose(f.weights, 0.1)
    assert np.all(np.isfinite(f.log_weights))


def test_ekf_update_matches_hand_kalman_step():
    model = slam.RangeBearing(0.1, 0.05)
    f = slam.FastSLAM(1, 1, motion_std=(0, 0, 0), model=model, rng=0)
    f.update([[5.0, 0.3]], ids=[0])
    mu0, sig0 = f.means[0, 0].copy(), f.covs[0, 0].copy()
    np.testing.assert_allclose(mu0, [5 * np.cos(0.3), 5 * np.sin(0.3)])
    z = np.array([5.2, 0.28])
    f.update([z], ids=[0])
    H = slam.range_bearing_jacobian(np.zeros(3), mu0)
    S = H @ sig0 @ H.T + model.noise_cov
    K = sig0 @ H.T @ np.linalg.inv(S)
    nu = z - slam.range_bearing_predict(np.zeros(3), mu0)
    np.testing.assert_allclose(f.means[0, 0], mu0 + K @ nu, rtol=1e-10)
    np.testing.assert_allclose(f.covs[0, 0], (np.eye(2) - K @ H) @ sig0, rtol=1e-8, atol=1e-14)
    assert np.trace(f.covs[0, 0]) < np.trace(sig0)


def test_prediction_only_cloud_spreads():
    f = slam.FastSLAM(500, 3, motion_std=(0.02, 0.02, 0.01), rng=3)
    stds = []
    for _ in range(60):
        f.predict([0.5, 0.0, 0.0])
        d = f.update(np.zeros((0, 2)))
        assert not d.resampled and d.n_observations == 0
        stds.append(f.estimate().std)
    stds = np.array(stds)
    assert stds[59, 1] > 2 * stds[9, 1] > 0  # lateral spread grows with heading noise
    assert stds[59, 2] > stds[9, 2]
    np.testing.assert_allclose(f.estimate().pose[0], 30.0, atol=0.3)


def test_nearest_association_reuses_landmarks():
    f = slam.FastSLAM(20, 10, motion_std=(0.01, 0.01, 0.002), association="nearest", rng=0)
    world = np.array([[4.0, 1.0], [3.0, -2.0], [8.0, 0.5]])
    rng = np.random.default_rng(0)
    for t in range(8):
        if t:
            f.predict([0.2, 0.0, 0.0])
        pose = np.array([0.2 * t, 0.0, 0.0])
        z = slam.range_bearing_predict(pose, world) + rng.normal(0, [0.05, 0.01], (3, 2))
        f.update(z)
    assert np.all(f.seen.sum(axis=1) == 3)
    e = f.estimate()
    np.testing.assert_allclose(np.sort(e.landmarks[e.seen], axis=0), np.sort(world, axis=0), atol=0.3)


def test_descriptor_gate_separates_look_alike_positions():
    f = slam.FastSLAM(4, 6, motion_std=(0, 0, 0), association="nearest", descriptor_gate=0.5, rng=0)
    z = [[4.0, 0.0]]
    f.update(z, descriptors=[[1.0, 0.0]])
    f.update(z, descriptors=[[1.0, 0.1]])  # same feature: associates
    assert np.all(f.seen.sum(axis=1) == 1)
    f.update(z, descriptors=[[0.0, 1.0]])  # same place, different feature: new landmark
    assert np.all(f.seen.sum(axis=1) == 2)


def test_ground_plane_filter_maps_landmark():
    model = slam.GroundPlane(r_std=0.5, theta_std=0.01, exponent=1.2, scale=0.05)
    f = slam.FastSLAM(30, 2, motion_std=(0.01, 0.01, 0.002), model=model, rng=0)
    lm = np.array([[5.0, 1.0]])
    for t in range(10):
        if t:
            f.predict([0.1, 0.0, 0.0])
        f.update(model.predict(np.array([0.1 * t, 0.0, 0.0]), lm), ids=[0])
    np.testing.assert_allclose(f.estimate().landmarks[0], lm[0], atol=0.1)


def test_estimate_weighted_landmarks_with_known_ids():
    f = _filter_with_landmark(P=8)
    e = f.estimate("weighted")
    np.testing.assert_array_equal(e.seen, [True, False, True, False])
    np.testing.assert_allclose(e.landmarks[0], f.weights @ f.means[:, 0], rtol=1e-12)


# ----------------------------------------------------------------- bad settings


@pytest.mark.parametrize("n", [0, -3])
def test_fastslam_error_particles(n):
    with pytest.raises(ValueError, match="n_particles must be >= 1"):
        slam.FastSLAM(n, 5)


def test_fastslam_error_negative_noise():
    with pytest.raises(ValueError, match="motion_std must be >= 0"):
        slam.FastSLAM(10, 5, motion_std=(0.1, -0.1, 0.0))


def test_fastslam_error_noise_shape():
    with pytest.raises(ValueError, match=r"motion_std must have shape \(3\)"):
        slam.FastSLAM(10, 5, motion_std=(0.1, 0.1))


def test_fastslam_error_association():
    with pytest.raises(ValueError, match="association must be"):
        slam.FastSLAM(10, 5, association="greedy")


def test_model_error_negative_noise():
    with pytest.raises(ValueError, match="range_std must be a finite number > 0"):
        slam.RangeBearing(range_std=-1.0)


def test_update_error_observation_shape():
    f = slam.FastSLAM(10, 5, rng=0)
    with pytest.raises(ValueError, match=r"z must have shape \(N, 2\)"):
        f.update(np.zeros((3, 3)), ids=[0, 1, 2])


def test_update_error_ids_mismatch():
    f = slam.FastSLAM(10, 5, rng=0)
    with pytest.raises(ValueError, match="ids must be 2 integers"):
        f.update([[1.0, 0.0], [2.0, 0.1]], ids=[0])


def test_update_error_ids_missing():
    f = slam.FastSLAM(10, 5, rng=0)
    with pytest.raises(ValueError, match="ids must be given"):
        f.update([[1.0, 0.0]])


def test_update_error_ids_out_of_range():
    f = slam.FastSLAM(10, 5, rng=0)
    with pytest.raises(ValueError, match=r"ids must lie in \[0, 5\)"):
        f.update([[1.0, 0.0]], ids=[5])


def test_update_error_repeated_ids():
    f = slam.FastSLAM(10, 5, rng=0)
    with pytest.raises(ValueError, match="distinct"):
        f.update([[1.0, 0.0], [1.0, 0.1]], ids=[2, 2])


def test_update_error_nan_observation():
    f = slam.FastSLAM(10, 5, rng=0)
    with pytest.raises(ValueError, match="z must be finite"):
        f.update([[np.nan, 0.0]], ids=[0])


def test_update_error_negative_range():
    f = slam.FastSLAM(10, 5, rng=0)
    with pytest.raises(ValueError, match="ranges must be >= 0"):
        f.update([[-1.0, 0.0]], ids=[0])


def test_update_error_descriptor_shape():
    f = slam.FastSLAM(10, 5, association="nearest", rng=0)
    with pytest.raises(ValueError, match="descriptors must have shape"):
        f.update([[1.0, 0.0]], descriptors=np.zeros((2, 8)))


def test_predict_error_increment_shape():
    f = slam.FastSLAM(10, 5, rng=0)
    with pytest.raises(ValueError, match=r"u must have shape \(3\)"):
        f.predict([1.0, 0.0])


def test_update_position_error_covariance():
    f = slam.FastSLAM(10, 5, rng=0)
    with pytest.raises(ValueError, match="positive definite"):
        f.update_position([0.0, 0.0], [[1.0, 0.0], [0.0, -1.0]])


def test_vectorised_step_matches_per_particle_loop():
    import copy

    from visnav.benchmarks import slam as bench_slam

    model = slam.RangeBearing(0.1, 0.02)
    world = np.random.default_rng(4).uniform(-5, 5, (6, 2))
    f = slam.FastSLAM(7, 6, motion_std=(0.05, 0.05, 0.02), model=model, resample_threshold=0.9, rng=5)
    f.update(slam.range_bearing_predict(np.zeros(3), world[:4]), ids=np.arange(4))
    particles = bench_slam.particles_from(f)
    loop_rng = copy.deepcopy(f.rng)
    z = slam.range_bearing_predict([0.3, 0.0, 0.05], world[2:]) + 0.05
    ids = np.arange(2, 6)  # two landmarks in the map, two new
    u = np.array([0.3, 0.0, 0.05])
    for _ in range(3):
        f.predict(u)
        f.update(z, ids=ids)
        particles = bench_slam.loop_step(particles, u, z, ids, model, f.motion_std, loop_rng,
                                         f.new_landmark_log_likelihood, 0.9)
    np.testing.assert_allclose(f.poses, [p.pose for p in particles], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(f.means, [p.means for p in particles], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(f.covs, [p.covs for p in particles], rtol=1e-8, atol=1e-14)
    np.testing.assert_allclose(f.log_weights, [p.log_weight for p in particles], rtol=1e-9)


def test_dense_baseline_step_matches_filter():
    import copy

    from visnav.benchmarks import slam as bench_slam

    f, step, world = bench_slam.big_map(9, 40, observed=6, seed=3)
    for _ in range(2):
        step()
    state = bench_slam.dense_state(f)
    rng = copy.deepcopy(f.rng)
    for k in range(4):
        ids = np.array([1, 5, 8, 20, 33, 39]) if k % 2 else np.arange(6)
        z = slam.range_bearing_predict(np.zeros(3), world[ids]) + 0.05
        f.predict(np.zeros(3))
        f.update(z, ids=ids)
        state = bench_slam.dense_step(state, np.zeros(3), z, ids, f.model, f.motion_std, rng,
                                      f.new_landmark_log_likelihood, 1.0)
    np.testing.assert_allclose(f.poses, state["poses"], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(f.means, state["means"], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(f.covs, state["covs"], rtol=1e-8, atol=1e-14)
    np.testing.assert_array_equal(f.seen, state["seen"])


def test_experiment_mean_ci_known_value():
    from visnav.experiments import particle_filter as pf

    m, h = pf.mean_ci([1.0, 2.0, 3.0])
    assert m == pytest.approx(2.0)
    assert h == pytest.approx(4.302652729911275 * 1.0 / np.sqrt(3))  # t(0.975, 2) * sd / sqrt(n)
    assert pf.mean_ci([5.0]) == (5.0, 0.0)


def test_experiment_key_figures_carry_required_keys():
    from visnav.experiments import particle_filter as pf

    setting = pf.Setting(n_steps=30, n_landmarks=20)
    table = pf.seed_table(("straight", "loop"), range(2), setting)
    assert len(table) == 2 * 2 * 2
    figs = pf.key_figures(pf.summary_table(table, by=("observation",)), "multilateration")
    for key in ("pose_rmse_filter_m", "pose_rmse_odometry_m", "n_seeds"):
        assert key in figs
    assert figs["n_seeds"]["value"] == 2
    expected = table[table.observation == "multilateration"]["pose_rmse_filter_m"].mean()
    assert figs["pose_rmse_filter_m"]["value"] == pytest.approx(expected)


def test_benchmark_cases_run_once():
    from visnav.benchmarks import slam as bench_slam

    cases = bench_slam.cases(quick=True)
    assert [c.name.split(",")[0] for c in cases] == ["fastslam_step_100p_50lm", "fastslam_step_100p_500lm"]
    for c in cases:
        c.func()
        c.baseline()


def test_landmark_covariances_stay_symmetric_positive_definite():
    rng = np.random.default_rng(2)
    model = slam.RangeBearing(0.05, 0.01)
    f = slam.FastSLAM(20, 3, motion_std=(0.01, 0.01, 0.005), model=model, rng=2)
    world = np.array([[3.0, 1.0], [2.0, -1.5], [6.0, 0.2]])
    for t in range(300):
        f.predict([0.0, 0.0, 0.0])
        f.update(slam.range_bearing_predict(np.zeros(3), world) + rng.normal(0, [0.05, 0.01], (3, 2)), ids=[0, 1, 2])
    np.testing.assert_array_equal(f.covs, np.swapaxes(f.covs, -1, -2))
    assert np.linalg.eigvalsh(f.covs).min() > 0
    # The cloud and its maps drift together (nothing fixes the world frame), so compare
    # what does not depend on the frame: distances between the landmarks.
    est = f.estimate().landmarks
    dist = lambda m: np.linalg.norm(m[:, None] - m[None], axis=2)  # noqa: E731
    np.testing.assert_allclose(dist(est), dist(world), atol=0.05)


def test_ground_plane_ekf_update_matches_hand_kalman_step():
    model = slam.GroundPlane(r_std=1.5, theta_std=0.03, exponent=1.2, scale=0.01)
    f = slam.FastSLAM(1, 1, motion_std=(0, 0, 0), model=model, rng=0)
    f.poses[0] = [0.4, -0.2, 0.3]
    f.update([[120.0, 0.2]], ids=[0])
    mu0, sig0 = f.means[0, 0].copy(), f.covs[0, 0].copy()
    np.testing.assert_allclose(mu0, slam.ground_plane_inverse(f.poses[0], [120.0, 0.2], 1.2, 0.01))
    G = slam.ground_plane_jacobian(f.poses[0], mu0, 1.2, 0.01)
    Gi = np.linalg.inv(G)
    np.testing.assert_allclose(sig0, Gi @ model.noise_cov @ Gi.T, rtol=1e-10)
    z = np.array([123.0, 0.17])
    f.update([z], ids=[0])
    S = G @ sig0 @ G.T + model.noise_cov
    K = sig0 @ G.T @ np.linalg.inv(S)
    nu = z - slam.ground_plane_predict(f.poses[0], mu0, 1.2, 0.01)
    np.testing.assert_allclose(f.means[0, 0], mu0 + K @ nu, rtol=1e-10)
    np.testing.assert_allclose(f.covs[0, 0], (np.eye(2) - K @ G) @ sig0, rtol=1e-8, atol=1e-14)


def test_landmark_store_growth_and_compaction_leave_results_unchanged():
    """A pool that runs out of free blocks mid-update grows and resumes where it stopped;
    a pool mostly freed by resampling shrinks; neither changes a single number."""
    world = np.random.default_rng(3).uniform(-5, 5, (40, 2))
    runs = []
    for spare in (0, 5000):
        f = slam.FastSLAM(30, 40, motion_std=(0.02, 0.02, 0.01), resample_threshold=1.0, rng=7)
        if spare:
            f._store.grow(spare)
        sizes = []
        for t in range(6):
            ids = np.arange(40) if t == 0 else np.arange(t, 40, 3)
            f.predict([0.1, 0.0, 0.01])
            f.update(slam.range_bearing_predict([0.1 * t, 0.0, 0.01 * t], world[ids]) + 0.01, ids=ids)
            sizes.append(len(f._store.ref))
        runs.append((f, sizes))
    (a, grown), (b, big) = runs
    assert grown[0] > 1 and grown[0] < big[0]  # grew while writing
    assert big[-1] < big[0]  # shrank once resampling freed most of the pool
    for k in ("means", "covs", "seen"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    np.testing.assert_array_equal(a.log_weights, b.log_weights)
    st = a._store
    assert st.ref.sum() == a.n_particles * st.nb and (st.ref[st.free] == 0).all()


def test_multilaterate_nearly_collinear_anchors_is_a_clear_error():
    """Three anchors that pass the start check but leave the normal matrix singular."""
    import warnings

    anchors = np.array([[32.50217542563223, 30.757411700264278],
                        [30.68997877842467, 28.590330761820454],
                        [31.81655245713399, 29.936743230317777]])
    ranges = np.array([3.7456344169678673, 1.488090028329577, 2.6111277413316003])
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        with pytest.raises(ValueError, match="not determined"):
            slam.multilaterate(anchors, ranges, 0.1)
