"""Tests for visnav.features, visnav.metrics.matches and ``visnav match``."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pandas as pd
import pytest

from visnav import features as F
from visnav.metrics import match_precision, match_score, repeatability


def texture(shape=(240, 320), seed=0) -> np.ndarray:
    """A deterministic blobby uint8 texture SIFT finds plenty of keypoints in."""
    rng = np.random.default_rng(seed)
    noise = rng.random((shape[0] // 4, shape[1] // 4)).astype(np.float32)
    big = cv2.resize(noise, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC)
    big = cv2.GaussianBlur(big, (0, 0), 1.5)
    big = (big - big.min()) / (big.max() - big.min())
    return np.round(big * 255).astype(np.uint8)


def shifted(img: np.ndarray, dx: int, dy: int) -> np.ndarray:
    """``img`` translated by (dx, dy) pixels (content moves right / down), edges replicated."""
    m = np.float32([[1, 0, dx], [0, 1, dy]])
    return cv2.warpAffine(img, m, (img.shape[1], img.shape[0]), borderMode=cv2.BORDER_REFLECT)


def translation(dx: float, dy: float) -> np.ndarray:
    return np.array([[1, 0, dx], [0, 1, dy], [0, 0, 1]], float)


def square(size=64, lo=40, hi=24) -> np.ndarray:
    img = np.zeros((size, size), np.uint8)
    img[hi:lo, hi:lo] = 255
    return img


# --------------------------------------------------------------------------- corners


def test_structure_tensor_of_ramp_known_values():
    # f = c * x: the 3x3 Sobel gives 8c, so A = [[64 c^2, 0], [0, 0]] everywhere inside.
    c = 0.01
    ramp = np.tile(np.arange(50, dtype=np.float32) * c, (40, 1))
    axx, axy, ayy = F.structure_tensor(ramp, sigma=1.0)
    inner = (slice(8, -8), slice(8, -8))
    np.testing.assert_allclose(axx[inner], 64 * c * c, rtol=1e-4)
    np.testing.assert_allclose(axy[inner], 0, atol=1e-9)
    np.testing.assert_allclose(ayy[inner], 0, atol=1e-9)
    np.testing.assert_allclose(F.harris(ramp, k=0.05, sigma=1.0)[inner], -0.05 * (64 * c * c) ** 2,
                               rtol=1e-3)
    assert np.abs(F.noble(ramp, sigma=1.0)[inner]).max() < 1e-9
    assert np.abs(F.shi_tomasi(ramp, sigma=1.0)[inner]).max() < 1e-6


@pytest.mark.parametrize("detector", [F.harris, F.shi_tomasi, F.noble])
def test_detectors_find_the_four_corners_of_a_square(detector):
    img = square()
    xy, resp = F.corner_peaks(detector(img), min_distance=5, threshold_rel=0.1)
    assert len(xy) == 4
    expected = np.array([[23.5, 23.5], [39.5, 23.5], [23.5, 39.5], [39.5, 39.5]])
    for e in expected:
        assert np.min(np.linalg.norm(xy - e, axis=1)) <= 2.5
    assert np.all(np.diff(resp) <= 0)  # strongest first


@pytest.mark.parametrize("dtype", [np.uint8, np.float32, np.float64])
def test_detectors_accept_uint8_and_float_and_agree(dtype):
    img = square()
    arr = img if dtype == np.uint8 else img.astype(dtype) / 255.0
    for detector in (F.harris, F.shi_tomasi, F.noble):
        r = detector(arr)
        assert r.dtype == np.float32 and r.shape == img.shape
        np.testing.assert_allclose(r, detector(img), rtol=1e-4, atol=1e-9)


def test_noble_on_flat_image_is_zero_not_nan():
    for img in (np.zeros((20, 30), np.uint8), np.full((20, 30), 0.5, np.float32)):
        r = F.noble(img)
        assert np.all(np.isfinite(r)) and np.all(r == 0)
        xy, resp = F.corner_peaks(r)
        assert xy.shape == (0, 2) and resp.shape == (0,)


def test_corner_peaks_suppression_mask_and_limit():
    r = np.zeros((50, 50), np.float32)
    r[10, 10], r[10, 13], r[40, 40] = 1.0, 0.9, 0.5
    xy, resp = F.corner_peaks(r, min_distance=5, threshold_rel=0.0)
    np.testing.assert_array_equal(xy, [[10, 10], [40, 40]])  # (x, y); 0.9 is suppressed
    xy, _ = F.corner_peaks(r, min_distance=2, threshold_rel=0.0)
    assert len(xy) == 3
    xy, _ = F.corner_peaks(r, min_distance=2, threshold_rel=0.0, max_corners=1)
    np.testing.assert_array_equal(xy, [[10, 10]])
    mask = np.zeros((50, 50), bool)
    mask[30:, 30:] = True
    xy, resp = F.corner_peaks(r, min_distance=2, threshold_rel=0.0, mask=mask)
    np.testing.assert_array_equal(xy, [[40, 40]])
    assert resp[0] == pytest.approx(0.5)
    xy, _ = F.corner_peaks(r, min_distance=2, threshold_rel=0.7)
    assert len(xy) == 2
    xy, _ = F.corner_peaks(r, min_distance=2, threshold_rel=0.0, exclude_border=10)
    np.testing.assert_array_equal(xy, [[10, 10], [13, 10]])  # row 40 is 9 px from the edge
    xy, _ = F.corner_peaks(r, min_distance=2, threshold_rel=0.0, exclude_border=11)
    assert len(xy) == 0


def test_detect_corners_table():
    c = F.detect_corners(square(), "shi_tomasi", threshold_rel=0.1)
    assert len(c) == 4
    assert list(c.to_frame().columns) == ["x", "y", "response"]


def test_corner_errors():
    with pytest.raises(ValueError, match="img must be a single-channel"):
        F.harris(np.zeros((5, 5, 3)))
    with pytest.raises(ValueError, match="k must be a finite number"):
        F.harris(square(), k=-1)
    with pytest.raises(ValueError, match="ksize must be 1, 3, 5 or 7"):
        F.noble(square(), ksize=4)
    with pytest.raises(ValueError, match="finite values"):
        F.shi_tomasi(np.full((5, 5), np.nan))
    with pytest.raises(ValueError, match="min_distance must be >= 1"):
        F.corner_peaks(np.zeros((5, 5)), min_distance=0)
    with pytest.raises(ValueError, match="threshold_rel must be in"):
        F.corner_peaks(np.zeros((5, 5)), threshold_rel=2)
    with pytest.raises(ValueError, match="mask must have shape"):
        F.corner_peaks(np.ones((5, 5)), mask=np.ones((4, 4), bool))
    with pytest.raises(ValueError, match="method must be"):
        F.detect_corners(square(), "fast")


# --------------------------------------------------------------------------- SIFT


def test_detect_and_describe_shapes_and_dtypes():
    kp = F.detect_and_describe(texture())
    assert len(kp) > 50
    assert kp.xy.shape == (len(kp), 2) and kp.xy.dtype == np.float32
    assert kp.descriptors.shape == (len(kp), 128) and kp.descriptors.dtype == np.float32
    for a in (kp.size, kp.angle, kp.response):
        assert a.shape == (len(kp),) and a.dtype == np.float32
    assert list(kp.to_frame().columns) == ["x", "y", "size", "angle", "response"]
    assert len(F.detect_and_describe(texture(), n_features=20)) <= 25  # ties may add a few


def test_detect_and_describe_blank_frame_and_empty_mask_give_no_keypoints():
    blank = F.detect_and_describe(np.full((120, 160), 128, np.uint8))
    assert len(blank) == 0 and blank.descriptors.shape == (0, 128)
    none = F.detect_and_describe(texture(), np.zeros((240, 320), bool))
    assert len(none) == 0
    # A mask that the erosion empties counts as empty too.
    thin = np.zeros((240, 320), bool)
    thin[100:103, :] = True
    assert len(F.detect_and_describe(texture(), thin, erode_px=4)) == 0


def test_detect_and_describe_mask_keeps_keypoints_inside_the_eroded_mask():
    img = texture()
    mask = np.zeros(img.shape, bool)
    mask[120:, 60:260] = True  # the bottom band, like a path ahead of the robot
    kp = F.detect_and_describe(img, mask, erode_px=6)
    assert len(kp) > 5
    x, y = kp.xy[:, 0], kp.xy[:, 1]
    assert np.all(y >= 120 + 6 - 1) and np.all(x >= 60 + 6 - 1) and np.all(x <= 260 - 6)
    assert len(kp) < len(F.detect_and_describe(img))


def test_erode_mask():
    m = np.zeros((20, 20), bool)
    m[5:15, 5:15] = True
    assert F.erode_mask(m, 2).sum() == 36
    assert F.erode_mask(m, 0).sum() == 100
    full = np.ones((10, 10), bool)
    assert F.erode_mask(full, 1).sum() == 64  # the image border erodes too


def test_fill_small_holes_keeps_large_holes_and_border_gaps():
    m = np.ones((40, 40), bool)
    m[5, 5] = False  # speckle: 1 px
    m[20:30, 20:30] = False  # an obstacle: 100 px
    m[0:3, 10:12] = False  # a notch at the border: not a hole
    out = F.fill_small_holes(m, 64)
    assert out[5, 5] and not out[25, 25] and not out[1, 10]
    assert F.fill_small_holes(m, 101)[25, 25]
    np.testing.assert_array_equal(F.fill_small_holes(m, 0), m)
    assert not F.fill_small_holes(np.zeros((5, 5), bool), 64).any()
    with pytest.raises(ValueError, match="max_hole_px must be >= 0"):
        F.fill_small_holes(m, -1)


def test_keypoints_scaled_keeps_pixel_centres_aligned():
    kp = F.detect_and_describe(texture())
    s = kp.scaled(2.0, 3.0)
    np.testing.assert_allclose(s.xy[:, 0], kp.xy[:, 0] * 2 + 0.5, rtol=1e-6)
    np.testing.assert_allclose(s.xy[:, 1], kp.xy[:, 1] * 3 + 1.0, rtol=1e-6)
    np.testing.assert_allclose(s.size, kp.size * 2.5, rtol=1e-6)


def test_detect_and_describe_errors():
    with pytest.raises(ValueError, match="image_u8 must have dtype uint8"):
        F.detect_and_describe(np.zeros((20, 20), np.float32))
    with pytest.raises(ValueError, match="image_u8 must be a single-channel"):
        F.detect_and_describe(np.zeros((20, 20, 3), np.uint8))
    with pytest.raises(ValueError, match="mask must have shape"):
        F.detect_and_describe(texture(), np.ones((10, 10), bool))
    with pytest.raises(ValueError, match="erode_px must be >= 0"):
        F.detect_and_describe(texture(), np.ones((240, 320), bool), erode_px=-1)


def test_to_space_gray_invariant_and_log_chroma():
    rgb = np.dstack([texture(seed=1), texture(seed=2), texture(seed=3)])
    for space in ("gray", "invariant", "log_chroma"):
        img = F.to_space(rgb, space)
        assert img.shape == (240, 320) and img.dtype == np.uint8
    g = F.to_space(rgb, "gray")
    np.testing.assert_array_equal(F.to_space(np.dstack([g, g, g]), "gray"), g)
    # The log-chroma stretch clips 0.5 % at each end: both ends are reached.
    lc = F.to_space(rgb, "log_chroma")
    assert lc.min() == 0 and lc.max() == 255
    assert np.mean(lc == 255) == pytest.approx(0.005, abs=0.003)
    # A gray frame has one chromaticity everywhere: a constant (zero) image, no NaN.
    assert np.all(F.to_space(np.dstack([g, g, g]), "log_chroma") == 0)
    with pytest.raises(ValueError, match="space must be 'gray', 'clahe', 'invariant', 'log_chroma' or"):
        F.to_space(rgb, "hsv")
    with pytest.raises(ValueError, match="rgb must be an RGB array"):
        F.to_space(texture(), "gray")
    with pytest.raises(ValueError, match="clip_percent must be in"):
        F.to_space(rgb, "log_chroma", clip_percent=50)


# --------------------------------------------------------------------------- matching


@pytest.fixture(scope="module")
def pair():
    img1 = texture(seed=5)
    img2 = shifted(img1, 7, -4)
    return F.detect_and_describe(img1), F.detect_and_describe(img2), translation(7, -4)


def test_match_agrees_with_bfmatcher_ratio_test(pair):
    kp1, kp2, _ = pair
    m = F.match(kp1, kp2, ratio=0.8)
    knn = cv2.BFMatcher(cv2.NORM_L2).knnMatch(kp1.descriptors, kp2.descriptors, k=2)
    ref = {(a.queryIdx, a.trainIdx) for a, b in knn if a.distance < 0.8 * b.distance}
    got = {tuple(p) for p in m.pairs.tolist()}
    assert len(ref ^ got) <= max(1, len(ref) // 100)  # float rounding at the ratio boundary
    i, j = m.pairs[:, 0], m.pairs[:, 1]
    np.testing.assert_allclose(m.distances, np.linalg.norm(kp1.descriptors[i] - kp2.descriptors[j],
                                                           axis=1), rtol=1e-5)
    np.testing.assert_array_equal(m.xy1, kp1.xy[i])
    assert m.n_keypoints == (len(kp1), len(kp2))


def test_match_on_a_translation_is_mostly_correct(pair):
    kp1, kp2, h = pair
    m = F.match(kp1, kp2)
    correct = F.match_correctness(m, h, tol_px=2.0)
    assert len(m) > 50 and match_precision(correct) > 0.95
    # The identity is the wrong motion here: almost nothing lands within 2 px.
    assert match_precision(F.match_correctness(m, None, tol_px=2.0)) < 0.05


def test_match_window_uses_the_expected_location(pair):
    kp1, kp2, h = pair
    right = F.match(kp1, kp2, expected=h, window=3.0)
    assert len(right) > 50
    assert np.all(np.linalg.norm(F.project_points(h, right.xy1) - right.xy2, axis=1) <= 3.0 + 1e-6)
    # Expecting no motion, a 3-px window around the same place holds no true partner.
    wrong = F.match(kp1, kp2, window=3.0)
    assert len(wrong) < len(right) // 5
    # A callable prediction gives the same as the homography.
    fn = F.match(kp1, kp2, expected=lambda p: p + [7.0, -4.0], window=3.0)
    np.testing.assert_array_equal(fn.pairs, right.pairs)


def test_match_mutual_is_a_subset(pair):
    kp1, kp2, _ = pair
    plain = {tuple(p) for p in F.match(kp1, kp2).pairs.tolist()}
    mutual = F.match(kp1, kp2, mutual=True)
    assert {tuple(p) for p in mutual.pairs.tolist()} <= plain
    # Each image-2 keypoint is used at most once.
    assert len(np.unique(mutual.pairs[:, 1])) == len(mutual)
    # Chunking the distance matrix changes nothing.
    small = F.match(kp1, kp2, mutual=True, chunk=97)
    np.testing.assert_array_equal(small.pairs, mutual.pairs)


def _kps(xy, desc) -> F.Keypoints:
    n = len(xy)
    ones = np.ones(n, np.float32)
    return F.Keypoints(np.float32(xy), ones, ones, ones, np.float32(desc))


def test_match_lone_candidate_policies_and_max_distance():
    d = np.eye(128, dtype=np.float32)[:3] * 100
    # Image-1 keypoint 0 (descriptor d0) at (10, 10); image 2 has a d0 twin far away
    # and a different descriptor d1 close by.
    kp1 = _kps([[10, 10]], d[:1])
    kp2 = _kps([[11, 10], [50, 50], [60, 60]], [d[1], d[0], d[2]])
    np.testing.assert_array_equal(F.match(kp1, kp2).pairs, [[0, 1]])
    # Window of 5 px around (10, 10): one candidate, j = 0, far in descriptor space.
    assert len(F.match(kp1, kp2, window=5.0)) == 0  # global: d0 twin is nearer, reject
    assert len(F.match(kp1, kp2, window=5.0, lone="reject")) == 0
    m = F.match(kp1, kp2, window=5.0, lone="accept")
    np.testing.assert_array_equal(m.pairs, [[0, 0]])
    assert m.distances[0] == pytest.approx(100 * np.sqrt(2), rel=1e-6)
    assert len(F.match(kp1, kp2, window=5.0, lone="accept", max_distance=100.0)) == 0
    # Repeated structure: two d0 twins; whole image ties, but the window keeps one.
    kp2 = _kps([[11, 10], [50, 50], [60, 60]], [d[0], d[0], d[2]])
    assert len(F.match(kp1, kp2)) == 0
    m = F.match(kp1, kp2, window=5.0, lone="accept")
    np.testing.assert_array_equal(m.pairs, [[0, 0]])
    kp2 = _kps([[11, 10], [12, 10], [60, 60]], [d[0] + 1, d[1], d[2]])  # two in the window
    np.testing.assert_array_equal(F.match(kp1, kp2, window=5.0).pairs, [[0, 0]])
    # A single keypoint in image 2: no second distance anywhere, only "accept" keeps it.
    one = _kps([[0, 0]], d[:1])
    assert len(F.match(kp1, one)) == 0 and len(F.match(kp1, one, window=50.0)) == 0
    np.testing.assert_array_equal(F.match(kp1, one, lone="accept").pairs, [[0, 0]])
    two = _kps([[10, 10], [300, 300]], d[:2])
    assert len(F.match(_kps([[10, 10], [20, 20]], d[:2]), one)) == 0
    np.testing.assert_array_equal(F.match(kp1, two).pairs, [[0, 0]])


def test_match_with_no_keypoints_gives_zero_matches(pair):
    kp1, _, _ = pair
    e = F.Keypoints.empty()
    for a, b in ((kp1, e), (e, kp1), (e, e)):
        m = F.match(a, b, mutual=True, window=5.0)
        assert len(m) == 0 and m.pairs.shape == (0, 2) and m.xy1.shape == (0, 2)
        assert m.n_keypoints == (len(a), len(b))
        c = F.match_correctness(m, np.eye(3))
        assert c.shape == (0,) and c.dtype == bool
        assert match_precision(c) == 0.0
    assert list(F.Matches.empty().to_frame().columns) == ["i", "j", "x1", "y1", "x2", "y2", "distance"]


def test_match_errors(pair):
    kp1, kp2, _ = pair
    with pytest.raises(ValueError, match="ratio must be in"):
        F.match(kp1, kp2, ratio=1.5)
    with pytest.raises(ValueError, match="window must be given when expected"):
        F.match(kp1, kp2, expected=np.eye(3))
    with pytest.raises(ValueError, match="window must be a finite number > 0"):
        F.match(kp1, kp2, window=0)
    with pytest.raises(ValueError, match="homography must be a finite"):
        F.match(kp1, kp2, expected=np.eye(2), window=5)
    with pytest.raises(ValueError, match="expected must map"):
        F.match(kp1, kp2, expected=lambda p: p[:1], window=5)
    with pytest.raises(ValueError, match="lone must be"):
        F.match(kp1, kp2, window=5, lone="maybe")
    with pytest.raises(ValueError, match="kp2 must be a Keypoints"):
        F.match(kp1, kp2.descriptors)
    with pytest.raises(ValueError, match="tol_px must be a finite number"):
        F.match_correctness(F.match(kp1, kp2), None, tol_px=0)


def test_project_points_behind_the_camera_is_never_correct():
    h = np.array([[1, 0, 0], [0, 1, 0], [-1, 0, 5]], float)  # w <= 0 for x >= 5
    p = F.project_points(h, np.array([[0.0, 0.0], [10.0, 0.0]]))
    np.testing.assert_allclose(p[0], [0, 0])
    assert np.all(np.isinf(p[1]))
    m = F.Matches(np.array([[0, 0], [1, 1]]), np.zeros(2, np.float32),
                  np.float32([[0, 0], [10, 0]]), np.float32([[0, 0], [10, 0]]), (2, 2))
    np.testing.assert_array_equal(F.match_correctness(m, h), [True, False])


# --------------------------------------------------------------------------- metrics


def test_match_metrics():
    assert match_precision([True, False, True, True]) == 0.75
    assert match_precision(np.zeros(0, bool)) == 0.0
    s = match_score([1, 0, 1])
    assert (s.n_matches, s.n_correct, s.n_wrong) == (3, 2, 1)
    assert s.precision == pytest.approx(2 / 3)
    assert s.as_dict() == {"matches": 3, "correct": 2, "precision": pytest.approx(2 / 3)}
    with pytest.raises(ValueError, match="correct must be a 1-D array"):
        match_precision([[True]])
    with pytest.raises(ValueError, match="correct must hold booleans"):
        match_precision([0.5, 1.0])


def test_repeatability():
    xy1 = np.array([[10, 10], [20, 20], [30, 30], [500, 500]], float)
    xy2 = xy1[:3] + [5, 0]
    assert repeatability(xy1, xy2, translation(5, 0)) == 0.75
    assert repeatability(xy1, xy2, translation(5, 0), shape2=(100, 100)) == 1.0
    assert repeatability(xy1, xy2, None, tol_px=1) == 0.0
    assert repeatability(np.zeros((0, 2)), xy2) == 0.0
    assert repeatability(xy1, np.zeros((0, 2))) == 0.0
    with pytest.raises(ValueError, match="homography must be a finite"):
        repeatability(xy1, xy2, np.eye(2))


# --------------------------------------------------------------------------- command line


@pytest.fixture()
def images(tmp_path):
    from visnav.image import save_png

    base = np.dstack([texture((480, 640), seed=s) for s in (7, 8, 9)])
    moved = np.dstack([shifted(base[..., c], 16, 8) for c in range(3)])
    paths = {"a": tmp_path / "a.png", "b": tmp_path / "b.png", "blank": tmp_path / "blank.png"}
    save_png(paths["a"], base)
    save_png(paths["b"], moved)
    save_png(paths["blank"], np.full((480, 640, 3), 90, np.uint8))
    bad = tmp_path / "bad.png"
    bad.write_text("not an image")
    paths["bad"] = bad
    return paths


def test_cli_json_reports_input_pixel_coordinates(images, capsys):
    from visnav.cli import main

    assert main(["match", str(images["a"]), str(images["b"]), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    n1, n2 = out["keypoints"]
    assert n1 > 20 and n2 > 20 and len(out["matches"]) > 10
    m = out["matches"][0]
    assert set(m) == {"x1", "y1", "x2", "y2", "distance"}
    dx = np.median([m["x2"] - m["x1"] for m in out["matches"]])
    dy = np.median([m["y2"] - m["y1"] for m in out["matches"]])
    # Detected at 240x320, the shift of (16, 8) input pixels comes back at input scale.
    assert dx == pytest.approx(16, abs=1.0) and dy == pytest.approx(8, abs=1.0)
    assert max(m["x1"] for m in out["matches"]) > 320  # not working-size coordinates


def test_cli_full_size_and_invariant_and_summary(images, capsys):
    from visnav.cli import main

    assert main(["match", str(images["a"]), str(images["b"]), "--full-size", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    dx = np.median([m["x2"] - m["x1"] for m in out["matches"]])
    assert dx == pytest.approx(16, abs=0.5)
    assert main(["match", str(images["a"]), str(images["b"]), "--space", "invariant"]) == 0
    text = capsys.readouterr().out
    assert text.startswith("invariant at 240x320:") and "matches" in text


def test_cli_blank_image_gives_zero_matches_and_a_note(images, capsys):
    from visnav.cli import main

    assert main(["match", str(images["a"]), str(images["blank"]), "--json"]) == 0
    cap = capsys.readouterr()
    out = json.loads(cap.out)
    assert out["keypoints"][1] == 0 and out["matches"] == []
    assert "no keypoints" in cap.err and "blank.png" in cap.err


def test_cli_unreadable_input_is_one_line_and_exit_1(images, capsys):
    from visnav.cli import main

    assert main(["match", str(images["bad"]), str(images["a"])]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("visnav match:") and "bad.png" in err and "\n" not in err
    assert main(["match", str(images["a"]), str(images["a"].with_name("missing.png"))]) == 1
    assert "missing.png" in capsys.readouterr().err
    assert main(["match", str(images["a"]), str(images["b"]), "--ratio", "2"]) == 1
    assert "--ratio" in capsys.readouterr().err


def test_cli_mask_path_restricts_keypoints(images, capsys, monkeypatch):
    segment = pytest.importorskip("visnav.segment")
    from visnav.cli import main

    class Result:
        def __init__(self, mask):
            self.mask = mask

    def bottom_half(rgb):
        m = np.zeros(rgb.shape[:2], bool)
        m[rgb.shape[0] // 2:, :] = True
        return Result(m)

    monkeypatch.setattr(segment, "detect_path", bottom_half)
    assert main(["match", str(images["a"]), str(images["b"]), "--mask-path", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["matches"]) > 0
    assert min(m["y1"] for m in out["matches"]) >= 240  # input pixels: bottom half of 480 rows


# --------------------------------------------------------------------------- experiment 03


def _textured_rgb(seed=0, shape=(120, 160)) -> np.ndarray:
    return np.dstack([texture(shape, seed=seed + c) for c in range(3)])


def test_experiment_blank_frame_and_empty_mask_give_zero_matches_and_a_note():
    from visnav.experiments import features as E

    rgb = _textured_rgb()
    blank = np.full_like(rgb, 100)
    empty = np.zeros(rgb.shape[:2], bool)
    full = np.ones(rgb.shape[:2], bool)
    pairs = [E.Pair("blank", rgb, blank, np.eye(3), full, full),
             E.Pair("empty mask", rgb, rgb, np.eye(3), empty, full),
             E.Pair("same", rgb, rgb, np.eye(3), full, full)]
    res = E.evaluate_pairs(pairs, spaces=("gray", "log_chroma"))
    t = E.results_table(res)
    assert len(t) == 3 * 2 * 2
    blank_rows = t[t["pair"] == "blank"]
    assert (blank_rows["matches"] == 0).all() and (blank_rows["precision"] == 0).all()
    assert blank_rows["note"].str.contains("no keypoints in image 2").all()
    em = t[(t["pair"] == "empty mask") & (t["region"] == "path")]
    assert (em["matches"] == 0).all() and em["note"].str.contains("no keypoints in image 1").all()
    same = t[(t["pair"] == "same") & (t["space"] == "gray")]
    assert (same["matches"] > 10).all() and (same["precision"] == 1.0).all()
    wide = E.side_by_side(t)
    assert {"gray matches", "gray correct", "log_chroma matches"} <= set(wide.columns)
    both = E.table2_with_thesis(wide, "path")
    assert len(both) == 7 and list(both["thesis gray"]) == [10, 4, 25, 125, 34, 1, 3]
    assert list(both["pair"][:3]) == ["blank", "empty mask", "same"] and both["pair"][3] == ""
    s = E.summary(t)
    assert np.isfinite(s["precision"]).all()
    figs = E.source_figures(t, "x", "path", thesis=True, spaces=("gray", "invariant"))
    assert figs["x_matches_gray"]["thesis"] == 202 and figs["x_precision_invariant"]["value"] == 0.0
    assert "no matches" in figs["x_precision_invariant"]["note"]


def test_experiment_scale_homography_carries_the_truth_to_the_new_grid():
    from visnav.experiments import features as E

    h = np.array([[1.1, 0.02, 5.0], [-0.01, 0.95, -3.0], [1e-5, 2e-5, 1.0]])
    pts = np.array([[10.0, 20.0], [400.0, 300.0], [850.0, 590.0]])
    s = 0.35
    hs = E.scale_homography(h, s)
    to_small = lambda p: (p + 0.5) * s - 0.5  # noqa: E731
    np.testing.assert_allclose(F.project_points(hs, to_small(pts)), to_small(F.project_points(h, pts)),
                               atol=1e-9)
    assert hs[2, 2] == pytest.approx(1.0)
    ha = E.scale_homography(h, (0.5, 0.25), (0.5, 0.25))
    to_a = lambda p: (p + 0.5) * [0.5, 0.25] - 0.5  # noqa: E731
    np.testing.assert_allclose(F.project_points(ha, to_a(pts)), to_a(F.project_points(h, pts)), atol=1e-9)


def test_experiment_fig9_counts_corners_on_a_pure_shadow_edge():
    from visnav.experiments import features as E

    # A uniform coloured surface with a rectangular cast shadow that only darkens it:
    # the shadow's corners are corners in grayscale, and invisible to log-chromaticity.
    rgb = np.zeros((120, 160, 3), np.uint8)
    rgb[...] = (180, 120, 60)
    shadow = np.zeros((120, 160), bool)
    shadow[40:80, 50:110] = True
    rgb[shadow] = (90, 60, 30)
    table, pts = E.corners_on_shadow_edges([("box", rgb, shadow, None)], max_corners=10, edge_px=3)
    gray = table[table["image"] == "gray"]
    assert (gray["corners"] == 4).all() and (gray["on_shadow_edge"] == 4).all()
    chroma = table[table["image"] == "log-chroma"]
    assert (chroma["on_shadow_edge"] == 0).all()
    assert 0 < table["edge_share"].iloc[0] < 0.2
    figs = E.fig9_figures(table, "f")
    assert figs["f_shadow_edge_fraction_gray"]["value"] == 1.0
    assert figs["f_shadow_edge_fraction_log_chroma"]["value"] == 0.0


def test_cli_mask_path_with_the_real_detector_never_fails(images, capsys):
    pytest.importorskip("visnav.segment")
    from visnav.cli import main

    for other in ("b", "blank"):
        assert main(["match", str(images["a"]), str(images[other]), "--mask-path", "--json"]) == 0
        cap = capsys.readouterr()
        out = json.loads(cap.out)
        assert len(out["keypoints"]) == 2
        assert all(line.startswith("visnav match: note:") for line in cap.err.splitlines())


def test_cli_gray_input_works_for_gray_sift_only(tmp_path, capsys):
    from visnav.cli import main
    from visnav.image import save_png

    path = tmp_path / "gray.png"
    save_png(path, texture((240, 320), seed=4))
    assert main(["match", str(path), str(path), "--json", "--space", "gray"]) == 0
    out = json.loads(capsys.readouterr().out)
    # Every keypoint matches itself; SIFT's keypoints with two orientations at one place count once.
    places = len({(m["x1"], m["y1"]) for m in out["matches"]})
    assert out["keypoints"][0] > 20 and len(out["matches"]) == places >= 0.7 * out["keypoints"][0]
    assert all(m["distance"] == 0 and m["x1"] == m["x2"] for m in out["matches"])
    assert main(["match", str(path), str(path), "--space", "invariant"]) == 1
    assert "RGB" in capsys.readouterr().err


# --------------------------------------------------------------------------- every matcher on known geometry


def _rgb_texture(shape=(240, 320), seed=3) -> np.ndarray:
    return np.dstack([texture(shape, seed=seed + k) for k in range(3)])


#: A perspective warp: rotation, scale, shear and a little keystone.
WARP = np.array([[0.96, 0.06, 9.0], [-0.05, 1.01, -6.0], [3e-5, 2e-5, 1.0]])


@pytest.fixture(scope="module")
def warped():
    a = _rgb_texture()
    b = cv2.warpPerspective(a, WARP, (a.shape[1], a.shape[0]), flags=cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_REFLECT)
    return a, b


ALL_MATCHERS = ["gray", "clahe+invariant", "sift@clahe+invariant", "teblid", "beblid", "sift_teblid",
                "teblid@clahe", "teblid@clahe+invariant", "xfeat", "xfeat_star", "xfeat_lighterglue",
                "xfeat_lighterglue@clahe+invariant", "aliked_lightglue", "disk_lightglue"]


@pytest.mark.parametrize("method", ALL_MATCHERS)
def test_every_matcher_recovers_a_known_homography_in_input_pixels(warped, method):
    why = F.method_unavailable(method)
    if why:
        pytest.skip(why)
    a, b = warped
    found = F.match_images(a, b, method)
    m = found.matches
    assert found.method == method and len(m) >= 40
    ok = F.match_correctness(m, WARP, tol_px=3.0)
    # The learned detectors place keypoints on a coarser grid than SIFT's sub-pixel extrema.
    assert ok.mean() >= (0.8 if F.split_method(method)[0] in F.LEARNED else 0.9)
    for kp, shape in ((found.kp1, a.shape), (found.kp2, b.shape)):  # in the frames' own pixels
        assert kp.xy.min() >= -1 and (kp.xy[:, 0] < shape[1] + 1).all() and (kp.xy[:, 1] < shape[0] + 1).all()
    assert m.n_keypoints == (len(found.kp1), len(found.kp2))
    np.testing.assert_array_equal(m.xy2, found.kp2.xy[m.pairs[:, 1]])
    if method != "xfeat_star":  # XFeat* refines the image-1 end of each match
        np.testing.assert_array_equal(m.xy1, found.kp1.xy[m.pairs[:, 0]])
    ends = np.round(np.hstack([m.xy1, m.xy2]).astype(np.float64), 3)
    assert len(np.unique(ends, axis=0)) == len(m)  # one match per keypoint pair
    assert len(np.unique(m.pairs, axis=0)) == len(m)


def test_binary_descriptors_are_packed_bits_matched_by_hamming_distance(warped):
    if F.method_unavailable("teblid"):
        pytest.skip(F.method_unavailable("teblid"))
    a, b = warped
    k1 = F.binary_describe(F.to_space(a, "gray"), descriptor="teblid")
    k2 = F.binary_describe(F.to_space(b, "gray"), descriptor="teblid")
    assert k1.descriptors.dtype == np.uint8 and k1.descriptors.shape[1] == 32
    assert F.binary_describe(F.to_space(a, "gray"), descriptor="beblid").descriptors.shape[1] == 64
    m = F.match(k1, k2, ratio=0.8)
    knn = cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(k1.descriptors, k2.descriptors, k=2)
    ref = {(p[0].queryIdx, p[0].trainIdx) for p in knn if p[0].distance < 0.8 * p[1].distance}
    assert {tuple(r) for r in m.pairs.tolist()} == ref
    i, j = m.pairs[0]
    assert m.distances[0] == np.unpackbits(k1.descriptors[i] ^ k2.descriptors[j]).sum()
    # With a window the bit vectors go through the matrix product: the same Hamming ratio test.
    w = F.match(k1, k2, ratio=0.8, expected=WARP, window=4000.0)
    assert len(w) == pytest.approx(len(m), rel=0.02)  # ties of equal Hamming distances break either way
    with pytest.raises(ValueError, match="both be binary"):
        F.match(k1, F.extract(a, "gray"))
    blank = F.binary_describe(np.zeros((64, 64), np.uint8))
    assert len(blank) == 0 and blank.descriptors.dtype == np.uint8


def test_unique_matches_keeps_the_closest_of_matches_joining_the_same_points():
    xy1 = np.array([[1, 1], [1, 1], [5, 5], [1, 1]], np.float32)
    xy2 = np.array([[2, 2], [2, 2], [6, 6], [3, 3]], np.float32)
    m = F.Matches(np.array([[0, 0], [1, 1], [2, 2], [3, 3]]), np.array([5.0, 2.0, 1.0, 4.0], np.float32),
                  xy1, xy2, (4, 4))
    u = F.unique_matches(m)
    assert u.pairs.tolist() == [[1, 1], [2, 2], [3, 3]]  # order kept, the closer duplicate kept
    assert len(F.unique_matches(F.Matches.empty())) == 0


def test_best_falls_back_to_the_classical_choice_and_says_so(monkeypatch, warped):
    monkeypatch.setattr(F, "BEST_METHOD", "xfeat_lighterglue@clahe+invariant")
    monkeypatch.setattr(F, "learned_unavailable", lambda method="xfeat": "not installed here")
    name, note = F.best_method()
    assert name == F.BEST_CLASSICAL and "not installed here" in note and F.BEST_CLASSICAL in note
    assert F.resolve_method("best") == F.BEST_CLASSICAL
    found = F.match_images(*warped, "best")
    assert found.method == F.BEST_CLASSICAL and "classical" in found.note
    with pytest.raises(RuntimeError, match="not installed here"):
        F.match_images(*warped, "xfeat")


def test_method_names_of_matcher_and_image():
    assert F.split_method("teblid") == ("teblid", "gray")
    assert F.split_method("xfeat") == ("xfeat", "rgb")
    assert F.split_method("clahe+invariant") == ("rootsift", "clahe+invariant")
    assert F.split_method("opponent") == ("opponent", "")
    assert F.resolve_method("teblid@invariant") == "teblid@invariant"
    with pytest.raises(ValueError, match="image after '@' must be one of"):
        F.resolve_method("teblid@hsv")
    with pytest.raises(ValueError, match="method must be 'best' or one of"):
        F.resolve_method("surf@gray")


def test_cli_draw_writes_a_png_and_the_json_holds_each_pair_once(images, tmp_path, capsys):
    from visnav.cli import main

    out_png = tmp_path / "drawn" / "m.png"
    assert main(["match", str(images["a"]), str(images["b"]), "--space", "gray", "--json",
                 "--draw", str(out_png)]) == 0
    out = json.loads(capsys.readouterr().out)
    ends = {(m["x1"], m["y1"], m["x2"], m["y2"]) for m in out["matches"]}
    assert len(ends) == len(out["matches"]) > 10
    drawn = cv2.imread(str(out_png))
    assert drawn.shape == (480, 1280, 3)
    assert not list(out_png.parent.glob(".m.png.*"))  # no temporary file left


def test_cli_default_is_best_and_an_uninstalled_method_is_one_line(images, capsys, monkeypatch):
    from visnav.cli import main

    assert main(["match", str(images["a"]), str(images["b"])]) == 0
    assert capsys.readouterr().out.startswith(f"best ({F.resolve_method('best')}) at full size:")
    monkeypatch.setattr(F, "method_unavailable", lambda m: "needs the match-learned extra")
    assert main(["match", str(images["a"]), str(images["b"]), "--space", "xfeat"]) == 1
    err = capsys.readouterr().err.strip()
    assert err == "visnav match: --space xfeat: needs the match-learned extra"


def test_ef_scenes_pairs_and_homography_accuracy_of_a_perfect_matcher():
    from visnav.experiments import features as E

    pairs = E.ef_pairs(["notredame"])
    assert [p.name for p in pairs] == [f"notredame 1-{n}" for n in range(2, 7)]
    p = pairs[0]
    rows, cols = p.rgb1.shape[:2]
    grid = np.stack(np.meshgrid(np.linspace(20, cols - 20, 12), np.linspace(20, rows - 20, 9)), -1).reshape(-1, 2)
    m = F.Matches(np.tile(np.arange(len(grid))[:, None], 2), np.zeros(len(grid), np.float32),
                  grid.astype(np.float32), F.project_points(p.homography, grid).astype(np.float32))
    assert E._corner_error(m, p) < 0.05  # float32 ends: a small rounding error only
    shifted_m = F.Matches(m.pairs, m.distances, m.xy1, m.xy2 + np.float32(4.0))
    assert E._corner_error(shifted_m, p) == pytest.approx(4 * np.sqrt(2), abs=0.1)
    t = pd.DataFrame({"space": ["a", "a", "b", "b"], "corner_error_px": [1.0, 4.0, None, 6.0]})
    acc = E.homography_accuracy(t)
    assert acc.loc["a", "within 3 px"] == 0.5 and acc.loc["a", "within 5 px"] == 1.0
    assert acc.loc["b", "within 5 px"] == 0.0
    with pytest.raises(ValueError, match="unknown EF scene"):
        E.ef_pairs(["louvre"])


def test_bootstrap_ratio_and_the_time_budget_rule():
    from visnav.experiments import features as E

    t = pd.DataFrame({"pair": ["p1", "p2", "p3"] * 3, "space": ["clahe"] * 3 + ["x"] * 3 + ["y"] * 3,
                      "correct": [100, 100, 100, 300, 200, 250, 900, 800, 1000],
                      "matches": [110, 110, 110, 310, 210, 260, 950, 850, 1050],
                      "seconds": [1.0] * 3 + [2.0] * 3 + [20.0] * 3})
    r, lo, hi, n = E.bootstrap_ratio(t, "x", "clahe", n_boot=500, rng=1)
    assert r == pytest.approx(2.5) and lo <= r <= hi and n == 3 and lo >= 2.0 and hi <= 3.0
    assert E.bootstrap_ratio(t, "x", "clahe", n_boot=500, rng=1) == (r, lo, hi, n)  # seeded
    assert E.time_ratios(t)["y"] == 20.0
    assert E.pick_within_budget(t, 0.85, time_budget=5.0) == "x"  # y finds more but takes 20x
    assert E.pick_within_budget(t, 0.85, time_budget=50.0) == "y"
    assert E._verdict(1.2, 1.5) == "more" and E._verdict(0.9, 1.1) == "not distinguishable"
    assert E._verdict(0.5, 0.9) == "fewer"
