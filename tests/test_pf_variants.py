"""The thesis's filter settings (every-step resampling, x / y motion noise, eq 6) beside ours."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from visnav import slam
from visnav.experiments import particle_filter as exp
from visnav.experiments import simulation as sim_

SMALL = exp.Setting(n_steps=60, n_landmarks=30)


def _sim(seed=0):
    path = sim_.make_path("curved", 60, 0.25)
    lm = sim_.scatter_landmarks(path, 30, band=3.0, rng=seed)
    return sim_.simulate(path, lm, odometry_std=(0.02, 0.01, 0.01), seed=seed)


def test_every_step_resampling_resamples_each_informative_step():
    sim = _sim()
    ess = sim_.run_simulation(sim, 50, observation="landmarks", resample_threshold=0.5, seed=1)
    every = sim_.run_simulation(sim, 50, observation="landmarks", resample_threshold=1.0, seed=1)
    informative = sum(len(i) > 0 for i in sim.ids)
    assert every.n_resampled == informative
    assert ess.n_resampled < every.n_resampled


def test_xy_motion_noise_spreads_the_cloud_in_world_xy_only():
    sim = _sim()
    sim.observations[:] = [z[:0] for z in sim.observations]  # no observation: pure prediction
    sim.ids[:] = [i[:0] for i in sim.ids]
    sim.ranges[:] = [r[:0] for r in sim.ranges]
    ms = (0.02, 0.01, 0.0)  # no heading noise: the x / y spread grows like sqrt(t)
    xy = sim_.run_simulation(sim, 400, observation="landmarks", motion_std=ms, motion_noise="xy", seed=2)
    T = sim.truth.shape[0]
    sd = np.hypot(0.02, 0.01) / np.sqrt(2.0) * np.sqrt(T - 1)
    assert xy.cloud_std[-1, :2] == pytest.approx([sd, sd], rel=0.2)
    # Every particle keeps the same heading, so the circular spread is the rounding of the
    # arctan2 mean alone (about 1e-16 rad on any BLAS kernel); before it was summed from
    # the deviations it read one ulp of R = |w @ exp(i theta)| as 2.6e-8 rad.
    assert xy.cloud_std[-1, 2] < 1e-12
    with pytest.raises(ValueError, match="motion_noise must be"):
        sim_.run_simulation(sim, 10, motion_noise="polar")


def test_eq6_model_matches_the_range_sensor_at_half_range():
    st = exp.Setting()
    m = exp.eq6_model(st)
    assert isinstance(m, slam.GroundPlane) and m.exponent == pytest.approx(1.2)
    rho = st.sensing_range / 2
    r = m.predict(np.zeros(3), [rho, 0.0])[0]
    ground = m.inverse(np.zeros(3), [r + m.r_std, 0.0])
    assert ground[0] - rho == pytest.approx(st.range_std, rel=0.05)
    assert m.predict(np.zeros(3), [st.sensing_range, 0.0])[0] == pytest.approx(exp.EQ6_RADIUS_AT_RANGE_PX)


def test_setting_rejects_unknown_choices():
    with pytest.raises(ValueError, match="resampling must be"):
        exp.Setting(resampling="sometimes")
    with pytest.raises(ValueError, match="observation must be"):
        exp.Setting(observation="gps")


def test_variant_table_is_paired_and_eq6_runs_the_filter():
    t = exp.variant_table("curved", range(3), SMALL)
    assert len(t) == 2 * len(exp.FILTER_VARIANTS) * 3
    # The same seed gives the same odometry to every variant of one observation.
    odo = t.groupby(["observation", "seed"])["pose_rmse_odometry_m"].nunique()
    assert (odo == 1).all()
    s = exp.variant_summary(t)
    assert tuple(s.iloc[0][["observation", "variant"]]) == ("multilateration", "ours")
    assert s.iloc[0]["vs_reference_m"] == 0.0
    assert (s["vs_best_m"] >= -1e-12).all()
    every = s[s["resampling"] == "every_step"]["resampled_steps"]
    assert (every >= s[s["resampling"] == "ess"]["resampled_steps"].max()).all()
    eq6 = s[s["observation"] == "eq6"]
    assert np.isfinite(eq6["pose_rmse_filter_m"]).all()
    # the thesis 5.4 row has its observation noise in x and y, the others as named
    on = t.drop_duplicates("variant").set_index("variant")["observation_noise"]
    assert on["thesis 5.4"] == on["x / y observation noise only"] == "xy" and on["ours"] == "sensor"
    figs = exp.variant_figures(s)
    assert figs["variant_eq6_thesis_54_pose_rmse_m"]["value"] == pytest.approx(
        float(eq6[eq6["variant"] == "thesis 5.4"]["pose_rmse_filter_m"].iloc[0]))


def _summary(means, halves):
    rows = []
    for (name, m), (d, h) in zip(means.items(), halves):
        rows.append({"observation": "multilateration", "variant": name, "n_seeds": 5, "pose_rmse_filter_m": m,
                     "pose_rmse_filter_ci95_m": 0.01, "pose_rmse_odometry_m": 1.0,
                     "vs_reference_m": m - list(means.values())[0], "vs_reference_ci95_m": h,
                     "vs_best_m": d, "vs_best_ci95_m": h})
    return pd.DataFrame(rows)


def test_variant_paragraph_verdict_follows_the_intervals():
    clear = _summary({"ours": 0.30, "thesis 5.4": 0.10}, [(0.2, 0.05), (0.0, 0.05)])
    text = exp.variant_paragraph(clear)
    assert "thesis 5.4: 0.100 ± 0.010 m" in text and "better than the default" in text and "it wins" in text
    tied = _summary({"ours": 0.11, "thesis 5.4": 0.10}, [(0.01, 0.05), (0.0, 0.05)])
    text = exp.variant_paragraph(tied)
    assert "not distinguishable from the default" in text and "no single setting wins" in text
    with pytest.raises(ValueError, match="empty"):
        exp.variant_paragraph(clear.iloc[:0])


def test_keypoints_on_detected_masks():
    from visnav import synth

    seq = synth.render_sequence(n_frames=6, step_m=0.1, seed=0)
    det = exp.track_keypoints(seq, masks="best")
    truth = exp.track_keypoints(seq, masks="truth")
    assert det.masks == "best" and truth.masks == "truth" and truth.mask_iou == 1.0
    assert 0.5 < det.mask_iou < 1.0
    # Different masks, different keypoints: the detector's masks are really used.
    assert det.keypoints_per_frame != truth.keypoints_per_frame
    t = exp.keypoint_table([(det, {"seed": 0, "odometry_input": "vo", **exp.keypoint_slam(det, 20)})])
    assert t["masks"].tolist() == ["best"]
    assert exp.keypoint_figures(t)["keypoints_mask_iou"]["value"] == pytest.approx(det.mask_iou)
    with pytest.raises(ValueError, match="masks must be 'truth' or one of"):
        exp.track_keypoints(seq, masks="oracle")


def test_circular_spread_is_exact_near_zero_and_matches_a_small_gaussian_spread():
    rng = np.random.default_rng(5)
    w = rng.random(4000)
    w /= w.sum()
    same = np.full(4000, 2.9)  # near +pi: the mean must not wrap
    assert slam._circular_std(same, w, 2.9, float(abs(w @ np.exp(1j * same)))) < 1e-12
    th = 2.9 + rng.normal(0.0, 0.01, 4000)
    z = w @ np.exp(1j * th)
    got = slam._circular_std(th, w, float(np.angle(z)), float(abs(z)))
    mean = np.angle(z)
    dev = np.angle(np.exp(1j * (th - mean)))
    assert got == pytest.approx(np.sqrt(w @ dev**2), rel=1e-3)  # small spreads: circular = linear


def test_eq6_observations_are_rendered_through_the_true_homography():
    from visnav import geometry

    cam = geometry.default_camera()
    model = exp.eq6_model(SMALL, cam)
    truth = sim_.make_path("straight", 5, 0.5)
    lm = np.array([[3.0, 0.5], [4.0, -1.0], [-2.0, 0.0]])  # the last one is behind the robot
    sim = sim_.simulate(truth, lm, odometry_std=(0, 0, 0), model=slam.GroundPlane(1e-9, 1e-9, 1.2, model.scale),
                        sensing_range=6.0, camera=cam, seed=0)
    assert list(sim.ids[0]) == [0, 1]
    uv = geometry.ground_to_image(cam, lm[:2] - truth[0, :2])  # first pose at the origin heading along x
    assert np.allclose(sim.observations[0], slam.image_polar(uv, (cam.height, cam.width)), atol=1e-6)
    # eq 6 read back with the fitted scale misplaces the landmarks: it only approximates perspective
    back = slam.ground_plane_inverse(truth[0], sim.observations[0], 1.2, model.scale)
    assert np.linalg.norm(back - lm[:2], axis=1).max() > 0.2
    with pytest.raises(ValueError, match="GroundPlane"):
        sim_.simulate(truth, lm, camera=cam, seed=0)


def test_xy_observation_noise_moves_the_sighted_position():
    truth = sim_.make_path("straight", 200, 0.1)
    lm = np.array([[5.0, 1.0]])
    sim = sim_.simulate(truth, lm, range_std=0.2, sensing_range=50.0, observation_noise="xy", seed=1)
    # ranges from noisy x / y positions: spread about the true range by about the x / y noise
    true_r = np.hypot(lm[0, 0] - truth[:, 0], lm[0, 1] - truth[:, 1])
    err = np.concatenate(sim.ranges) - true_r[[len(i) > 0 for i in sim.ids]]
    assert 0.1 < err.std() < 0.3
    with pytest.raises(ValueError, match="observation_noise must be"):
        sim_.simulate(truth, lm, observation_noise="polar")
