"""Tests for the odometry's data split, the held-out KITTI drive's loader, the heading and
per-frame trajectory measures, the scale borrowing of the epipolar method and the KLT
essential-matrix baseline of ``visnav bench motion``."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from visnav import datasets, motion
from visnav.benchmarks import motion as bm
from visnav.experiments import odometry as E
from visnav.metrics import trajectory as tm


def test_split_names_bundled_drives_and_is_disjoint():
    dev, held = E.ODOMETRY_SPLIT["development"], E.ODOMETRY_SPLIT["held_out"]
    assert set(dev).isdisjoint(held)
    assert set(dev) | set(held) <= set(datasets.KITTI_DRIVES)
    assert all(name in E.DRIVE_LABELS for name in (*dev, *held))


def test_heldout_drive_loads_with_its_camera():
    ds = datasets.load_kitti_drive("kitti_odom_seq00_f100-119")
    assert len(ds) == 20 and ds.samples[0].image.shape == (376, 1241)
    assert ds.meta["sequence"] == "00"
    # The poses are re-based on the first frame (upstream they start 100 frames in).
    np.testing.assert_array_equal(ds.poses[0], np.zeros(3))
    # SOURCES.md: 7.41 m in total; fx of sequences 00-02.
    assert abs(tm.path_length(ds.poses) - 7.41) < 0.01
    assert ds.camera.fx == pytest.approx(718.856) and ds.camera.width == 1241


def test_development_drive_is_the_kitti_odometry_set():
    a = datasets.load_kitti_drive("kitti_odom_seq06_f000-050")
    b = datasets.load("kitti_odometry")
    assert len(a) == len(b) and a.meta["sequence"] == "06"
    np.testing.assert_array_equal(a.poses, b.poses)


def test_unknown_drive_is_one_line():
    with pytest.raises(ValueError, match="unknown KITTI drive 'seq99'; valid names are"):
        datasets.load_kitti_drive("seq99")
    with pytest.raises(ValueError, match="unknown drive 'x'"):
        E.kitti_drive("x")


def _arc(n: int, step: float, turn_deg: float) -> np.ndarray:
    th = np.radians(turn_deg) * np.arange(n)
    xy = np.cumsum(np.c_[np.cos(th), np.sin(th)] * step, axis=0) - np.array([step, 0.0])
    return np.c_[xy, th]


def test_final_heading_error_and_per_metre():
    truth = _arc(11, 1.0, 2.0)
    est = truth.copy()
    est[:, 2] += np.radians(np.linspace(0, 1.5, 11))  # the estimate turns 1.5 deg further
    assert tm.final_heading_error(est, truth) == pytest.approx(1.5, abs=1e-9)
    errs = tm.trajectory_errors(est, truth)
    assert errs.heading_error_deg == pytest.approx(1.5, abs=1e-9)
    assert errs.heading_deg_per_m == pytest.approx(1.5 / tm.path_length(truth), rel=1e-9)
    # Wrapped: 359 deg of difference is -1 deg.
    a = np.zeros((2, 3))
    b = np.array([[0, 0, 0], [0, 0, np.radians(359.0)]])
    assert tm.final_heading_error(a, b) == pytest.approx(1.0, abs=1e-9)


def test_relative_pose_errors_are_the_terms_of_the_rpe():
    truth = _arc(12, 0.5, 3.0)
    rng = np.random.default_rng(1)
    est = truth + rng.normal(0, 0.01, truth.shape)
    tr, rot = tm.relative_pose_errors(est, truth)
    assert tr.shape == rot.shape == (11,)
    rpe_m, rpe_deg, _ = tm.relative_pose_error(est, truth)
    # The same sums, formed in a different order (tolerance for the rounding of the two).
    assert math.sqrt(np.mean(tr**2)) == pytest.approx(rpe_m, rel=1e-12)
    assert math.sqrt(np.mean(rot**2)) == pytest.approx(rpe_deg, rel=1e-12)
    with pytest.raises(ValueError, match="delta must be an integer"):
        tm.relative_pose_errors(est, truth, delta=0)


def test_step_lengths_show_a_scale_error():
    truth = _arc(8, 1.2, 1.0)
    est = truth.copy()
    est[:, :2] *= 0.97
    e, t = tm.step_lengths(est, truth)
    np.testing.assert_allclose(t, 1.2, rtol=1e-12)
    np.testing.assert_allclose(e / t, 0.97, rtol=1e-12)


def test_speed_agreement_band():
    assert motion._speed_agrees(1.2, 1.0) and motion._speed_agrees(1.0 / 1.2, 1.0)
    assert not motion._speed_agrees(1.3, 1.0) and not motion._speed_agrees(0.7, 1.0)


def test_a_jumping_step_borrows_the_recent_speed():
    """Five trusted steps of 0.3 m per frame, then a ground fit that cannot agree with them
    (a flat grey frame pair gives no ground): the step borrows 0.3 m per frame."""
    from visnav import synth

    seq = synth.render_sequence(n_frames=8, step_m=0.1, seed=100)
    cam = seq.camera
    vo = motion.EpipolarGroundOdometry(cam)
    frames = [f.rgb for f in seq.frames]
    for f in frames[:6]:
        vo.step(f)
    assert not any(o.borrowed for o in vo.observations)
    speeds = [o.scale_m for o in vo.observations]
    # Pretend the recent speed were 3x the true one: the next fit disagrees with it.
    vo._speeds = [3 * s / cam.height_m for s in speeds]
    vo.step(frames[6])
    last = vo.observations[-1]
    assert last.borrowed and last.scale_m == pytest.approx(3 * float(np.median(speeds)), rel=1e-9)
    # After _MAX_BORROWED borrowed steps in a row the measured speed is taken again.
    for _ in range(motion._MAX_BORROWED):
        vo._speeds = [3 * s / cam.height_m for s in speeds]
        vo.step(frames[7])
    assert not vo.observations[-1].borrowed


def test_klt_baseline_is_the_direct_opencv_calls():
    frames, cam = bm.car_frames(3)
    K = cam.K
    vo = bm.KltEssentialOdometry(K)
    vo.start(frames[0])
    cv2.setRNGSeed(7)
    R, t = vo.step(frames[1])
    # The same pipeline written out: corners, LK with OpenCV's defaults, E, pose.
    p0 = cv2.goodFeaturesToTrack(frames[0], 800, 0.01, 10.0, blockSize=5)
    p1, st, _ = cv2.calcOpticalFlowPyrLK(frames[0], frames[1], p0, None)
    ok = st.ravel() == 1
    a, b = p0[ok].reshape(-1, 2), p1[ok].reshape(-1, 2)
    cv2.setRNGSeed(7)
    E_, mask = cv2.findEssentialMat(a, b, K, cv2.RANSAC, 0.999, 1.0)
    _, R2, t2, _ = cv2.recoverPose(E_, a, b, K, mask=mask)
    np.testing.assert_array_equal(R, R2)
    np.testing.assert_array_equal(t, t2.ravel())
    # It drives forward (camera z) and keeps its tracks for the next frame.
    assert t[2] < -0.9 and len(vo.pts) == int(ok.sum())


def test_klt_baseline_redetects_when_tracks_run_out():
    frames, cam = bm.car_frames(2)
    vo = bm.KltEssentialOdometry(cam.K, min_tracked=10_000)
    vo.start(frames[0])
    vo.step(frames[1])
    fresh = cv2.goodFeaturesToTrack(frames[1], 800, 0.01, 10.0, blockSize=5)
    np.testing.assert_array_equal(vo.pts, fresh)


def test_sift_contrast_record_matches_notebook_default():
    """The recorded re-derivation (docs/sift_contrast.csv) chooses notebook 05's default."""
    import json
    from pathlib import Path

    import pandas as pd

    root = Path(__file__).resolve().parents[1]
    table = pd.read_csv(root / "docs" / "sift_contrast.csv")
    assert set(table.seed) == set(E.TRAINING_SEEDS)
    assert set(table.contrast_threshold) == set(E.SIFT_CONTRAST_CANDIDATES)
    nb = json.loads((root / "notebooks" / "05_sift_odometry_map.ipynb").read_text())
    params = "".join(nb["cells"][1]["source"])
    line = next(x for x in params.splitlines() if x.startswith("contrast_threshold"))
    assert float(line.split("=")[1].split("#")[0]) == E.choose_sift_contrast(table)


def test_choose_sift_contrast_lowest_mean_ate_ties_to_larger():
    import pandas as pd

    t = pd.DataFrame({"contrast_threshold": [0.01, 0.02, 0.01, 0.02], "ate_m": [0.2, 0.1, 0.2, 0.3]})
    assert E.choose_sift_contrast(t) == 0.02  # both means 0.2 (to rounding): the tie goes to the larger
    t2 = pd.DataFrame({"contrast_threshold": [0.01, 0.02], "ate_m": [0.1, 0.3]})
    assert E.choose_sift_contrast(t2) == 0.01


def test_heldout_figures_and_reading_follow_the_numbers():
    import pandas as pd

    def table(drift, heading):
        return pd.DataFrame([
            {"sequence": "KITTI 00 frames 100-119 (held-out)", "frames": 20, "method": "epipolar", "length_m": 7.4,
             "length_est_m": 7.5, "drift_pct": drift, "heading_error_deg": heading, "heading_deg_per_m": 0.1,
             "rpe_m": 0.02, "rpe_deg": 0.06, "kitti_t_pct": 2.0, "kitti_r_deg_per_m": 0.2, "pitch_deg": 1.2},
            {"sequence": "KITTI 00 frames 100-119 (held-out)", "frames": 20, "method": E.ESSENTIAL_BASELINE,
             "length_m": 7.4, "length_est_m": 7.4, "drift_pct": 3.0, "heading_error_deg": 0.5,
             "heading_deg_per_m": 0.07, "rpe_m": 0.03, "rpe_deg": 0.05, "kitti_t_pct": 3.0,
             "kitti_r_deg_per_m": 0.1, "pitch_deg": 0.0}])

    good = E.heldout_figures(table(0.9, -0.5))
    assert good["heldout_drift_pct_epipolar"]["value"] == 0.9
    text = str(E.reading_heldout(good))
    assert "0.9 %** (within the 1.5 %" in text and "(within 1" in text and "n = 1 drive" in text
    bad = str(E.reading_heldout(E.heldout_figures(table(2.0, -1.2))))
    assert "(outside the 1.5 %" in bad and "(outside 1" in bad
    assert "not run" in str(E.reading_heldout({}))


def test_step_length_summary_counts_and_spread():
    import pandas as pd

    t = pd.DataFrame({"drive": ["d"] * 4, "variant": ["speed check"] * 4, "frame": [1, 2, 3, 4],
                      "true_step_m": [1.0] * 4, "est_step_m": [1.0, 1.1, 0.9, 1.0],
                      "error_pct": [0.0, 10.0, -10.0, 0.0], "borrowed": [False, True, False, False]})
    s = E.step_length_summary(t).iloc[0]
    assert s.steps == 4 and s.borrowed_steps == 1 and s.error_mean_pct == pytest.approx(0.0, abs=1e-12)
    assert s.error_max_abs_pct == pytest.approx(10.0)
    assert s.error_sd_pct == pytest.approx(np.std([0, 10, -10, 0], ddof=1))


def test_sift_contrast_command_rejects_too_few_frames(capsys):
    assert E._main(["sift-contrast", "--frames", "1"]) == 2
    err = capsys.readouterr().err
    assert err.strip() == "--frames must be at least 3, got 1"
