"""Tests for visnav.motion, visnav.metrics.trajectory and ``visnav odometry``.

Frames are rendered here from a textured ground plane seen by the project's default
camera at known poses, so every increment has an exact truth.
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from visnav import geometry, motion
from visnav.cli import main
from visnav.geometry import default_camera, ground_homography, horizon_row
from visnav.se2 import integrate
from visnav.metrics import trajectory as tm

CAM = default_camera()
TEX_M = 0.01  # metres per texture pixel
TEX_ORIGIN = (-2.0, -7.0)  # world (x, y) of texture pixel (0, 0)


def _noise(size: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.zeros((size, size), np.float32)
    for s, w in ((2, 0.5), (6, 0.3), (20, 0.2)):
        t += w * cv2.GaussianBlur(rng.random((size, size)).astype(np.float32), (0, 0), s)
    return (t - t.min()) / (t.max() - t.min())


@pytest.fixture(scope="module")
def texture() -> np.ndarray:
    """(1400, 1400, 3) uint8: a gray-ish ground whose three channels differ (chroma texture)."""
    chans = [_noise(1400, s) for s in (1, 2, 3)]
    base = _noise(1400, 4)
    rgb = np.stack([0.5 * base + 0.5 * c for c in chans], axis=2)
    return (rgb * 230 + 10).astype(np.uint8)


def render(tex: np.ndarray, pose, cam=CAM) -> np.ndarray:
    """The camera image (H, W, 3) uint8 of the textured ground from a world pose."""
    x, y, th = pose
    c, s = np.cos(th), np.sin(th)
    P = np.array([[c, -s, x], [s, c, y], [0, 0, 1.0]])
    T = np.array([[1 / TEX_M, 0, -TEX_ORIGIN[0] / TEX_M], [0, 1 / TEX_M, -TEX_ORIGIN[1] / TEX_M], [0, 0, 1]])
    M = T @ P @ ground_homography(cam)
    img = cv2.warpPerspective(tex, M, (cam.width, cam.height), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
    img[: int(np.ceil(horizon_row(cam))) + 1] = 200
    return img


INCREMENTS = [(0.06, 0.0, 0.0), (0.12, 0.02, 0.03), (0.0, 0.0, -0.04)]


# --------------------------------------------------------------------------- rigid fits


def test_fit_se2_recovers_a_known_transform():
    rng = np.random.default_rng(0)
    q = rng.uniform(-2, 2, (20, 2))
    inc = np.array([0.3, -0.1, 0.2])
    c, s = np.cos(inc[2]), np.sin(inc[2])
    p = q @ np.array([[c, -s], [s, c]]).T + inc[:2]
    np.testing.assert_allclose(motion.fit_se2(p, q), inc, atol=1e-12)


def test_fit_se2_ransac_ignores_outliers():
    rng = np.random.default_rng(1)
    q = rng.uniform(0, 4, (40, 2))
    inc = np.array([0.1, 0.05, -0.03])
    c, s = np.cos(inc[2]), np.sin(inc[2])
    p = q @ np.array([[c, -s], [s, c]]).T + inc[:2]
    p[:10] += rng.uniform(0.5, 1.0, (10, 2))  # a quarter of gross outliers
    est, inl = motion.fit_se2_ransac(p, q, threshold_m=0.01)
    np.testing.assert_allclose(est, inc, atol=1e-9)
    assert not inl[:10].any() and inl[10:].all()


def test_fit_se2_error_too_few_pairs():
    with pytest.raises(ValueError, match="at least 2 point pairs"):
        motion.fit_se2(np.zeros((1, 2)), np.zeros((1, 2)))


def test_fit_se2_error_shape_mismatch():
    with pytest.raises(ValueError, match="same shape"):
        motion.fit_se2(np.zeros((3, 2)), np.zeros((4, 2)))


# --------------------------------------------------------------------------- estimators


def test_ground_grid_lies_inside_the_image():
    g = geometry.ground_grid(CAM)
    x0, x1, y0, y1 = g.extent_m
    assert 1.0 < x0 < x1 and y0 < 0 < y1
    top = motion.to_topdown(np.full(CAM.shape, 255, np.uint8), CAM, g)
    assert top.shape == g.shape and (top == 255).all()


@pytest.mark.parametrize("method", motion.METHODS)
@pytest.mark.parametrize("inc", INCREMENTS)
def test_methods_recover_known_increments(texture, method, inc):
    a = render(texture, (0.0, 0.0, 0.0))
    b = render(texture, inc)
    est = motion.estimate_motion(a, b, CAM, method)
    assert est.ok, est.reason
    # Phase correlation gets its rotation from three tiles' shifts: the least precise.
    tol_t = {"block": 0.012, "phase": 0.02}.get(method, 0.006)
    tol_r = np.radians(1.0 if method == "phase" else 0.6)
    assert abs(est.dx - inc[0]) < tol_t and abs(est.dy - inc[1]) < tol_t
    assert abs(est.dtheta - inc[2]) < tol_r


@pytest.mark.parametrize("method", motion.METHODS)
def test_methods_run_on_the_invariant_image(texture, method):
    a = render(texture, (0.0, 0.0, 0.0))
    b = render(texture, (0.08, 0.01, 0.02))
    est = motion.estimate_motion(a, b, CAM, method, space="invariant")
    assert est.ok, est.reason
    assert abs(est.dx - 0.08) < 0.02 and abs(est.dtheta - 0.02) < np.radians(1.5)


def _degenerate(kind: str, texture) -> np.ndarray:
    if kind == "blank":
        return np.zeros((*CAM.shape, 3), np.uint8)
    if kind == "saturated":
        return np.full((*CAM.shape, 3), 255, np.uint8)
    # All shadow: the textured ground at 1/200 of its light, under a grey level of 1.
    return (render(texture, (0.05, 0, 0)).astype(np.float32) / 230).astype(np.uint8)


@pytest.mark.parametrize("method", motion.METHODS)
@pytest.mark.parametrize("kind", ["blank", "saturated", "shadow"])
def test_degenerate_frames_hold_the_pose(texture, method, kind):
    a = render(texture, (0.0, 0.0, 0.0))
    bad = _degenerate(kind, texture)
    for prev, curr in ((a, bad), (bad, a), (bad, bad)):
        est = motion.estimate_motion(prev, curr, CAM, method)
        assert not est.ok and est.reason
        assert est.dx == est.dy == est.dtheta == 0.0


@pytest.mark.parametrize("method", ["block", "flow", "sift"])
def test_no_path_in_the_mask_holds_the_pose(texture, method):
    a = render(texture, (0.0, 0.0, 0.0))
    b = render(texture, (0.05, 0.0, 0.0))
    empty = np.zeros(CAM.shape, bool)
    est = motion.estimate_motion(a, b, CAM, method, mask_prev=empty, mask_curr=empty)
    assert not est.ok and est.reason and np.all(est.increment == 0)


def test_mask_restricts_sift_to_the_path(texture):
    a = render(texture, (0.0, 0.0, 0.0))
    b = render(texture, (0.05, 0.0, 0.0))
    mask = np.zeros(CAM.shape, bool)
    mask[:, 100:220] = True
    full = motion.feature_motion(a, b, CAM)
    strip = motion.feature_motion(a, b, CAM, mask_prev=mask, mask_curr=mask)
    assert strip.ok and 0 < strip.inliers < full.inliers
    assert abs(strip.dx - 0.05) < 0.006


def test_estimate_trajectory_integrates_and_survives_a_blank_frame(texture):
    truth_inc = np.array([[0.08, 0.0, 0.02]] * 6)
    truth = integrate(truth_inc)
    frames = [render(texture, p) for p in truth]
    traj = motion.estimate_trajectory(frames, CAM, "block")
    assert traj.poses.shape == (7, 3) and np.all(traj.poses[0] == 0)
    assert traj.ok_fraction == 1.0
    assert tm.absolute_trajectory_error(traj.poses, truth) < 0.02
    # A blank frame in the middle: the two steps touching it hold the pose.
    frames[3] = np.zeros_like(frames[3])
    traj = motion.estimate_trajectory(iter(frames), CAM, "block")
    oks = [e.ok for e in traj.estimates]
    assert oks == [True, True, False, False, True, True]
    np.testing.assert_array_equal(traj.poses[3], traj.poses[2])
    np.testing.assert_array_equal(traj.poses[4], traj.poses[3])


def test_estimate_trajectory_of_one_frame(texture):
    traj = motion.estimate_trajectory([render(texture, (0, 0, 0))], CAM, "phase")
    assert traj.poses.shape == (1, 3) and traj.estimates == () and traj.ok_fraction == 1.0


def test_gray_frames_are_accepted(texture):
    a = cv2.cvtColor(render(texture, (0, 0, 0)), cv2.COLOR_RGB2GRAY)
    b = cv2.cvtColor(render(texture, (0.06, 0, 0)), cv2.COLOR_RGB2GRAY)
    est = motion.block_motion(a, b, CAM)
    assert est.ok and abs(est.dx - 0.06) < 0.012


def test_error_unknown_method(texture):
    a = render(texture, (0, 0, 0))
    with pytest.raises(ValueError, match="method must be one of"):
        motion.estimate_motion(a, a, CAM, "lucas")


def test_error_unknown_space(texture):
    a = render(texture, (0, 0, 0))
    with pytest.raises(ValueError, match="space must be one of"):
        motion.estimate_motion(a, a, CAM, "block", space="hsv")


def test_error_invariant_needs_rgb():
    g = np.zeros(CAM.shape, np.uint8)
    with pytest.raises(ValueError, match="needs RGB frames"):
        motion.block_motion(g, g, CAM, space="invariant")


def test_error_frame_size_differs_from_camera():
    with pytest.raises(ValueError, match="to match the camera"):
        motion.block_motion(np.zeros((100, 100), np.uint8), np.zeros((100, 100), np.uint8), CAM)


def test_error_unknown_option(texture):
    a = render(texture, (0, 0, 0))
    with pytest.raises(ValueError, match="takes no option 'window'"):
        motion.block_motion(a, a, CAM, window=5)


def test_error_no_frames():
    with pytest.raises(ValueError, match="at least one frame"):
        motion.estimate_trajectory([], CAM)


# --------------------------------------------------------------------------- metrics


def _rigid(poses: np.ndarray, angle: float, shift) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    out = poses.copy()
    out[:, :2] = poses[:, :2] @ np.array([[c, -s], [s, c]]).T + shift
    out[:, 2] = poses[:, 2] + angle
    return out


TRUTH = integrate(np.array([[1.0, 0.0, 0.1]] * 10))


def test_ate_is_zero_after_rigid_motion():
    moved = _rigid(TRUTH, 0.7, (3.0, -2.0))
    assert tm.absolute_trajectory_error(moved, TRUTH) < 1e-9
    assert tm.absolute_trajectory_error(moved, TRUTH, align=False) < 1e-9  # start frames agree
    aligned, angle, shift = tm.align_se2(moved, TRUTH)
    np.testing.assert_allclose(aligned, TRUTH, atol=1e-9)
    assert np.isclose(angle, -0.7)


def test_ate_of_a_constant_offset_without_alignment():
    est = TRUTH.copy()
    est[1:, 1] += 0.5  # every pose but the start is 0.5 m to the left
    assert np.isclose(tm.absolute_trajectory_error(est, TRUTH, align=False), 0.5 * np.sqrt(10 / 11))


def test_rpe_and_drift_of_a_scaled_trajectory():
    inc = np.array([[1.0, 0.0, 0.0]] * 10)
    truth = integrate(inc)
    est = integrate(inc * [1.1, 1, 1])  # 10 % too long
    rpe_m, rpe_deg, per_m = tm.relative_pose_error(est, truth)
    assert np.isclose(rpe_m, 0.1) and rpe_deg == 0 and np.isclose(per_m, 0.1)
    err, pct = tm.end_point_drift(est, truth)
    assert np.isclose(err, 1.0) and np.isclose(pct, 10.0)
    e = tm.trajectory_errors(est, truth)
    assert np.isclose(e.length_m, 10.0) and np.isclose(e.drift_pct, 10.0)


def test_metrics_error_shape_mismatch():
    with pytest.raises(ValueError, match="same shape"):
        tm.absolute_trajectory_error(TRUTH[:3], TRUTH)


def test_metrics_error_not_poses():
    with pytest.raises(ValueError, match=r"\(T, 3\) array"):
        tm.path_length(np.zeros((4, 2)))


def test_metrics_error_nan():
    bad = TRUTH.copy()
    bad[2, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        tm.trajectory_errors(bad, TRUTH)


def test_rpe_error_delta():
    with pytest.raises(ValueError, match="delta must be an integer"):
        tm.relative_pose_error(TRUTH, TRUTH, delta=0)


# --------------------------------------------------------------------------- command line


@pytest.fixture(scope="module")
def sequence_dir(tmp_path_factory, texture):
    """A folder as ``visnav synth`` writes it: frames/, masks/, camera.json."""
    from visnav.image import save_png

    root = tmp_path_factory.mktemp("seq")
    truth = integrate(np.array([[0.06, 0.0, 0.01]] * 5))
    for i, p in enumerate(truth):
        save_png(root / "frames" / f"{i:04d}.png", render(texture, p))
        mask = np.zeros(CAM.shape, bool)
        mask[120:, 110:210] = True
        save_png(root / "masks" / f"{i:04d}.png", mask)
    (root / "camera.json").write_text(json.dumps(CAM.to_dict()))
    return root


def test_cli_odometry_writes_csv(sequence_dir, tmp_path, capsys):
    out = tmp_path / "poses.csv"
    assert main(["odometry", str(sequence_dir), "--method", "block", "--out", str(out)]) == 0
    lines = out.read_text().splitlines()
    assert lines[0] == "frame,x,y,theta" and len(lines) == 7
    last = np.array(lines[-1].split(","), float)
    assert last[0] == 5 and abs(last[1] - 0.3) < 0.05 and abs(last[3] - 0.05) < 0.02


def test_cli_odometry_writes_tum_and_map(sequence_dir, tmp_path):
    from visnav.image import load_mask

    out, png = tmp_path / "poses.txt", tmp_path / "map.png"
    args = ["odometry", str(sequence_dir / "frames"), "--camera", str(sequence_dir / "camera.json"),
            "--method", "phase", "--tum", "--out", str(out)]
    assert main(args) == 0
    rows = np.array([r.split() for r in out.read_text().splitlines()], float)
    assert rows.shape == (6, 8) and np.all(rows[:, 3] == 0)
    np.testing.assert_allclose(rows[:, 6] ** 2 + rows[:, 7] ** 2, 1.0, atol=1e-6)
    assert main(["odometry", str(sequence_dir), "--method", "block", "--out", str(out),
                 "--map", str(png)]) == 0
    assert load_mask(png).any()


def test_cli_odometry_to_stdout(sequence_dir, capsys):
    assert main(["odometry", str(sequence_dir), "--method", "flow", "--space", "invariant"]) == 0
    assert capsys.readouterr().out.startswith("frame,x,y,theta\n0,0.000000,0.000000,0.000000\n")


def test_cli_odometry_error_no_camera(sequence_dir, capsys):
    assert main(["odometry", str(sequence_dir / "frames"), "--method", "block"]) == 1
    err = capsys.readouterr().err
    assert "camera file not found" in err and "Traceback" not in err


def test_cli_odometry_error_missing_folder(tmp_path, capsys):
    assert main(["odometry", str(tmp_path / "nope"), "--method", "block"]) == 1
    assert "does not exist" in capsys.readouterr().err


def test_cli_odometry_error_empty_folder(tmp_path, capsys):
    assert main(["odometry", str(tmp_path), "--method", "block"]) == 1
    assert "no images" in capsys.readouterr().err


# --------------------------------------------------------------------------- benchmark


def test_naive_sad_baseline_finds_a_shift():
    from visnav.benchmarks.motion import naive_sad_blocks

    rng = np.random.default_rng(0)
    prev = cv2.GaussianBlur(rng.random((60, 60)).astype(np.float32), (0, 0), 1.5)
    cur = np.roll(prev, (3, -2), axis=(0, 1))  # content moved down 3, left 2
    d = naive_sad_blocks(prev, cur, np.array([[20, 20], [30, 24]]), 12, (5, 5, 5))
    np.testing.assert_array_equal(d, [[-3, 2], [-3, 2]])


def test_benchmark_cases_run():
    from visnav.benchmarks.motion import cases

    cs = cases(quick=True)
    assert [c.name.split()[0] for c in cs] == list(motion.TOPDOWN_METHODS) + ["block", "epipolar", "epipolar"]
    run, epi = cs[-2], cs[-1]
    from visnav.benchmarks.motion import EPIPOLAR_TARGET_MS, RUN_FRAMES

    assert "1241x376" in run.name and run.target_ms == EPIPOLAR_TARGET_MS * RUN_FRAMES
    est = run.func()
    assert est.ok and 0.9 < est.dx < 1.5, est  # KITTI 06 steps are about 1.2 m
    R, t = run.baseline()
    assert t[2] < -0.99  # the camera moved forward
    assert "1241x376" in epi.name
    est = epi.func()
    assert est.ok and 0.9 < est.dx < 1.5, est  # KITTI 06 frames 0 -> 1 moved 1.20 m
    R, t = epi.baseline()
    assert t[2] < -0.99
    block = cs[0]
    assert block.target_ms == 5.0 and block.baseline is not None
    assert block.func().ok
    inc, inl = block.baseline()
    assert abs(inc[0] - 0.1) < 0.02 and inl.sum() >= 4


def test_cli_odometry_error_invariant_on_gray_frames(tmp_path, capsys, texture):
    from visnav.image import save_png

    for i in range(2):
        save_png(tmp_path / f"{i}.png", cv2.cvtColor(render(texture, (0.05 * i, 0, 0)), cv2.COLOR_RGB2GRAY))
    (tmp_path / "camera.json").write_text(json.dumps(CAM.to_dict()))
    assert main(["odometry", str(tmp_path), "--method", "block", "--space", "invariant"]) == 1
    assert "needs RGB frames" in capsys.readouterr().err
    assert main(["odometry", str(tmp_path), "--method", "block"]) == 0  # gray space is fine


def test_to_topdown_error_image_size():
    with pytest.raises(ValueError, match="to match the camera"):
        motion.to_topdown(np.zeros((10, 10), np.uint8), CAM)


def test_error_flow_preset(texture):
    a = render(texture, (0, 0, 0))
    with pytest.raises(ValueError, match="preset must be one of"):
        motion.flow_motion(a, a, CAM, preset="slow")


@pytest.mark.parametrize("bs, reach", [(8, (7, 2, 10)), (16, (3, 3, 3))])
def test_block_search_finds_the_ssd_minimum_of_a_brute_force_search(bs, reach):
    """Both loop orders of the compiled search (wide and narrow windows) against numpy."""
    from visnav import _motion_kernels

    rng = np.random.default_rng(1)
    prev = rng.random((80, 90)).astype(np.float32)
    ahead, behind, side = reach
    blocks = np.array([[20, 20], [30, 44], [40, 30]], np.int64)
    shift = np.array([[2, -1], [-1, 3], [0, 0]])
    cur = np.zeros_like(prev)
    for (r, c), (dr, dc) in zip(blocks, shift):  # each block cut from prev at its shift
        cur[r:r + bs, c:c + bs] = prev[r + dr:r + dr + bs, c + dc:c + dc + bs]
    origins = blocks + (-ahead, -side)
    n_rows, n_cols = ahead + behind + 1, 2 * side + 1
    found, ok = _motion_kernels.block_search(prev, cur, blocks, origins, n_rows, n_cols, bs,
                                             np.zeros((3, 2)), np.zeros(3, bool))
    assert ok.all()
    np.testing.assert_array_equal(np.rint(found) + origins, blocks + shift)
    for k, ((r, c), (r0, c0)) in enumerate(zip(blocks, origins)):
        tpl = cur[r:r + bs, c:c + bs].astype(np.float64)
        ssd = np.array([[np.sum((prev[r0 + i:r0 + i + bs, c0 + j:c0 + j + bs] - tpl) ** 2) for j in range(n_cols)]
                        for i in range(n_rows)])
        mr, mc = np.unravel_index(np.argmin(ssd), ssd.shape)
        assert (mr, mc) == tuple(np.rint(found[k]).astype(int))
    # a window reaching past the searched view is skipped
    found, ok = _motion_kernels.block_search(prev, cur, blocks, origins - (30, 0), n_rows, n_cols, bs,
                                             np.zeros((3, 2)), np.zeros(3, bool))
    assert not ok[0]
