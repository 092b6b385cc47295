"""Tests of visnav.segment (thesis 4.1.3) and of ``visnav detect``."""

from __future__ import annotations

import warnings

import cv2
import numpy as np
import pytest

import visnav.cli
from visnav import segment as sg
from visnav.color import l2_normalize, log_chroma
from visnav.image import load_gray, resize_mask, save_png
from visnav.metrics import iou

PATH_RGB = np.array([150, 120, 90], np.float64)  # warm grey-brown path
GRASS_RGB = np.array([60, 140, 50], np.float64)  # green surround


def scene(shadow: float = 0.5, noise: float = 2.0, rng=0) -> tuple[np.ndarray, np.ndarray]:
    """A 120 x 160 frame: a trapezoid path on grass; a cast shadow (a pure intensity
    scaling by ``shadow``) across the path's middle. Returns (rgb uint8, truth mask)."""
    rng = np.random.default_rng(rng)
    h, w = 120, 160
    yy, xx = np.mgrid[0:h, 0:w]
    half = 15 + 50 * yy / h  # the path widens towards the robot
    truth = np.abs(xx - w / 2) <= half
    img = np.where(truth[..., None], PATH_RGB, GRASS_RGB)
    shade = (yy > 40) & (yy < 70)
    img = img * np.where(shade, shadow, 1.0)[..., None]
    img = img + rng.normal(0, noise, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8), truth


# ---------------------------------------------------------------------------- detect_path


def test_detect_path_result_fields():
    rgb, _ = scene()
    d = sg.detect_path(rgb)
    assert isinstance(d, sg.PathDetection) and d.method == "invariant" and d.found
    for m in (d.mask, d.combined, d.l2_mask, d.chroma_mask):
        assert m.shape == rgb.shape[:2] and m.dtype == bool
    assert np.array_equal(d.combined, d.l2_mask & d.chroma_mask)
    assert not (d.mask & ~d.combined).any()  # without hole filling the blob is a subset
    assert d.seed_box == (102, 120, 56, 104)
    assert 0.0 < d.fraction < 1.0


def test_invariant_detector_sees_through_shadow_where_color_fails():
    rgb, truth = scene()
    inv = iou(sg.detect_path(rgb).mask, truth)
    col = iou(sg.detect_path_color(rgb).mask, truth)
    assert inv > 0.9  # k = 2.5 (the training split's choice) trims a little of the noisy edge
    assert col < 0.85  # the shaded band is lost (and everything beyond it)
    assert inv - col > 0.1


def test_detect_path_without_shadow_both_work():
    rgb, truth = scene(shadow=1.0)
    assert iou(sg.detect_path(rgb).mask, truth) > 0.95
    assert iou(sg.detect_path_color(rgb).mask, truth) > 0.95


def test_detect_path_float_and_uint16_input_match_uint8():
    rgb, _ = scene()
    ref = sg.detect_path(rgb).mask
    assert np.array_equal(sg.detect_path(rgb.astype(np.float32) / 255.0).mask, ref)
    assert np.array_equal(sg.detect_path(rgb.astype(np.uint16) * 257).mask, ref)


def test_ellipse_seed_region():
    rgb, truth = scene()
    region = sg.SeedRegion(shape="ellipse", height=20, width=40)
    d = sg.detect_path(rgb, seed_region=region)
    assert d.seed_box == (100, 120, 60, 100)
    assert iou(d.mask, truth) > 0.9
    m = sg.seed_mask(rgb.shape, region)
    assert m.sum() == pytest.approx(np.pi / 4 * 20 * 40, rel=0.05)
    assert not m[100, 60] and m[110, 80]


def test_seed_region_fraction_and_pixels():
    assert sg.SeedRegion(height=0.5, width=1.0).box((100, 200)) == (50, 100, 0, 200)
    assert sg.SeedRegion(height=10, width=20, bottom=5, center_x=30).box((100, 200)) == (85, 95, 20, 40)


def test_error_seed_region_outside_image():
    rgb, _ = scene()
    with pytest.raises(ValueError, match="seed_region must lie inside"):
        sg.detect_path(rgb, seed_region=sg.SeedRegion(height=200))
    with pytest.raises(ValueError, match="seed_region must lie inside"):
        sg.detect_path(rgb, seed_region=sg.SeedRegion(center_x=0.0))
    with pytest.raises(ValueError, match="seed_region must lie inside"):
        sg.detect_path(rgb, seed_region=sg.SeedRegion(bottom=0.9))


def test_error_seed_region_bad_values():
    rgb, _ = scene()
    with pytest.raises(ValueError, match="seed_region.shape"):
        sg.detect_path(rgb, seed_region=sg.SeedRegion(shape="circle"))
    with pytest.raises(ValueError, match="seed_region.height"):
        sg.detect_path(rgb, seed_region=sg.SeedRegion(height=1.5))
    with pytest.raises(ValueError, match="seed_region.width"):
        sg.detect_path(rgb, seed_region=sg.SeedRegion(width=0))


def test_error_bad_input():
    with pytest.raises(ValueError, match="rgb must be an RGB array"):
        sg.detect_path(np.zeros((10, 10), np.uint8))
    with pytest.raises(ValueError, match="k must be a finite number"):
        sg.detect_path(scene()[0], k=0)
    with pytest.raises(ValueError, match="seed_region must be a SeedRegion"):
        sg.detect_path(scene()[0], seed_region=(0, 1, 0, 1))


@pytest.mark.parametrize("fn", [sg.detect_path, sg.detect_path_color, sg.detect_path_likelihood,
                                sg.detect_path_kmeans])
def test_all_black_frame_warns_and_returns_empty_mask(fn):
    black = np.zeros((60, 80, 3), np.uint8)
    with pytest.warns(sg.PathNotFoundWarning, match="too dark"):
        d = fn(black)
    assert not d.found and d.mask.shape == (60, 80) and not d.mask.any()


def test_empty_combined_mask_warns():
    rgb = np.random.default_rng(1).integers(30, 220, (60, 80, 3)).astype(np.uint8)
    with pytest.warns(sg.PathNotFoundWarning, match="no pixel like the seed"):
        d = sg.detect_path(rgb, k=1e-6, std_floor=0.0, chroma_std_floor=0.0)
    assert not d.found and not d.mask.any()


def test_path_found_emits_no_warning():
    rgb, _ = scene()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sg.detect_path(rgb)
        sg.detect_path_likelihood(rgb)


def test_keep_seed_blob_prefers_blob_on_seed_and_falls_back_to_largest():
    m = np.zeros((20, 20), bool)
    m[15:20, 8:12] = True  # small blob on the seed box
    m[0:8, 0:8] = True  # larger blob elsewhere
    kept, touches = sg.keep_seed_blob(m, (15, 20, 7, 13))
    assert touches and kept.sum() == 20 and kept[17, 10]
    kept, touches = sg.keep_seed_blob(m, (10, 14, 14, 20))
    assert not touches and kept.sum() == 64
    kept, touches = sg.keep_seed_blob(np.zeros((5, 5), bool), (0, 1, 0, 1))
    assert not touches and not kept.any()


def test_fill_holes():
    ring = np.zeros((9, 9), bool)
    ring[2:7, 2:7] = True
    ring[4, 4] = False
    filled = sg.fill_holes(ring)
    assert filled[4, 4] and filled.sum() == 25
    open_u = ring.copy()
    open_u[4, 2:5] = False  # a notch to the outside is not a hole
    assert not sg.fill_holes(open_u)[4, 3]


def test_detect_path_close_holes_option():
    rgb, truth = scene(shadow=1.0)
    rgb[50:56, 75:85] = (255, 0, 255)  # an obstacle inside the path
    assert not sg.detect_path(rgb).mask[52, 80]
    assert sg.detect_path(rgb, close_holes=True).mask[52, 80]


# ---------------------------------------------------------------------------- cost map


def test_cost_map_range_and_values():
    m = np.zeros((60, 80), bool)
    m[:, 20:60] = True
    c = sg.cost_map(m, sigma=3)
    assert c.dtype == np.float32 and c.shape == m.shape
    assert c.min() >= 0.0 and c.max() <= 1.0
    assert c[30, 40] == pytest.approx(0.0, abs=1e-5)  # deep inside the path
    assert c[30, 2] == pytest.approx(1.0, abs=1e-5)  # far from it
    assert 0.3 < c[30, 20] < 0.7  # on the edge
    assert np.all(np.diff(c[30, 40:80]) >= -1e-6)  # cost grows away from the path


def test_cost_map_empty_and_full():
    assert np.all(sg.cost_map(np.zeros((10, 10), bool)) == 1.0)
    assert np.allclose(sg.cost_map(np.ones((10, 10), bool)), 0.0, atol=1e-6)


def test_error_cost_map_sigma():
    with pytest.raises(ValueError, match="sigma must be a finite number"):
        sg.cost_map(np.zeros((5, 5), bool), sigma=0)


# ---------------------------------------------------------------------------- baselines


def test_kmeans_detector_finds_path_deterministically():
    rgb, truth = scene(shadow=1.0)
    a = sg.detect_path_kmeans(rgb, k=2, features=("rgb",), seed=3, n_init=1)
    b = sg.detect_path_kmeans(rgb, k=2, features=("rgb",), seed=3, n_init=1)
    assert np.array_equal(a.mask, b.mask)
    assert iou(a.mask, truth) > 0.95 and a.method == "kmeans"


def test_kmeans_features_and_weights():
    rgb, truth = scene()
    d = sg.detect_path_kmeans(rgb, k=2, features=("chroma", "xy"), weights=(1.0, 0.2), n_init=1)
    assert iou(d.mask, truth) > 0.9


def test_error_kmeans_arguments():
    rgb, _ = scene()
    with pytest.raises(ValueError, match="features must be among"):
        sg.detect_path_kmeans(rgb, features=("hsv",))
    with pytest.raises(ValueError, match="weights must have one value per feature"):
        sg.detect_path_kmeans(rgb, features=("rgb", "xy"), weights=(1.0,))
    with pytest.raises(ValueError, match="k must be >= 2"):
        sg.detect_path_kmeans(rgb, k=1)


def test_likelihood_detector_on_shadow_scene():
    rgb, truth = scene()
    d = sg.detect_path_likelihood(rgb)
    assert d.method == "likelihood" and iou(d.mask, truth) > 0.95


def test_likelihood_detector_keeps_dark_noisy_shadow():
    # In a deep shadow the log-chromaticity is noisy; told the sensor noise (3 levels),
    # the noise-aware band keeps the shadow.
    rgb, truth = scene(shadow=0.3, noise=3.0)
    ours = iou(sg.detect_path_likelihood(rgb, noise_sigma=3.0).mask, truth)
    thesis = iou(sg.detect_path(rgb).mask, truth)
    assert ours > 0.95 and ours > thesis + 0.05


def test_compiled_bands_match_float_images_and_opencv():
    # Reference: the float L2 and log-chroma images of visnav.color, banded by cv2.inRange.
    rgb, _ = scene()
    lo_l2, hi_l2 = np.array([0.45, 0.4, 0.3]), np.array([0.75, 0.7, 0.65])
    l2m, chm, both = sg._thesis_bands(rgb, lo_l2, hi_l2, -0.3, 0.1, 30.0)
    ref_l2 = cv2.inRange(l2_normalize(rgb), tuple(lo_l2), tuple(hi_l2)) > 0
    ref_ch = cv2.inRange(log_chroma(rgb, 30.0), -0.3, 0.1) > 0
    assert 0 < ref_l2.sum() < ref_l2.size and 0 < ref_ch.sum() < ref_ch.size
    tol = 0.001 * rgb.shape[0] * rgb.shape[1]  # pixels on a bound may round either way
    assert np.count_nonzero(l2m != ref_l2) <= tol
    assert np.count_nonzero(chm != ref_ch) <= tol
    assert np.count_nonzero(both != (ref_l2 & ref_ch)) <= tol


def test_error_likelihood_shadow_ratio():
    with pytest.raises(ValueError, match="shadow_ratio must be > 1"):
        sg.detect_path_likelihood(scene()[0], shadow_ratio=1.0)


def test_error_likelihood_noise_sigma():
    with pytest.raises(ValueError, match="noise_sigma must be a finite number"):
        sg.detect_path_likelihood(scene()[0], noise_sigma=-1.0)


def test_detect_dispatch():
    rgb, _ = scene()
    for method in sg.METHODS:
        kw = {"k": 2} if method == "kmeans" else {}
        expected = {"best": sg.BEST_METHOD, "thesis": "invariant"}.get(method, method)
        assert sg.detect(rgb, method, theta_deg=40.0, **kw).method == expected
    with pytest.raises(ValueError, match="method must be one of"):
        sg.detect(rgb, "otsu")


# ---------------------------------------------------------------------------- CLI


@pytest.fixture
def cli(monkeypatch):
    # Only this sub-command is loaded, so these tests depend on nothing else in the CLI.
    monkeypatch.setattr(visnav.cli, "COMMANDS", ["detect"])
    return visnav.cli.main


def test_detect_is_registered():
    assert "detect" in visnav.cli.COMMANDS


def test_cli_writes_mask_at_input_size(cli, tmp_path, capsys):
    rgb, truth = scene()
    save_png(tmp_path / "in" / "a.png", rgb)
    assert cli(["detect", str(tmp_path / "in" / "a.png"), "--out", str(tmp_path / "out"), "--cost",
                "--working-size", "60x80", "--method", "invariant"]) == 0
    mask = load_gray(tmp_path / "out" / "a_mask.png")
    assert mask.shape == (120, 160) and set(np.unique(mask)) <= {0, 255}
    assert iou(mask > 0, truth) > 0.9
    cost = load_gray(tmp_path / "out" / "a_cost.png")
    assert cost.shape == (120, 160) and cost[5, 2] > 200 and cost[110, 80] < 50


def test_cli_folder_bad_file_and_empty_path(cli, tmp_path, capsys):
    rgb, _ = scene()
    d = tmp_path / "in"
    save_png(d / "b.png", rgb)
    save_png(d / "c_black.png", np.zeros((40, 50, 3), np.uint8))
    (d / "a_broken.png").write_bytes(b"not a png")
    status = cli(["detect", str(d), "--out", str(tmp_path / "out"), "--method", "likelihood"])
    err = capsys.readouterr().err
    assert status == 1
    assert "a_broken.png" in err and err.count("skipped") == 1
    assert "warning" in err and "c_black.png" in err
    assert (tmp_path / "out" / "b_mask.png").exists()
    black = load_gray(tmp_path / "out" / "c_black_mask.png")
    assert black.shape == (40, 50) and not black.any()


def test_cli_empty_path_exits_zero(cli, tmp_path, capsys):
    save_png(tmp_path / "k.png", np.zeros((40, 50, 3), np.uint8))
    assert cli(["detect", str(tmp_path / "k.png"), "--out", str(tmp_path / "o")]) == 0
    assert "warning" in capsys.readouterr().err


def test_cli_bad_working_size(cli, tmp_path, capsys):
    save_png(tmp_path / "k.png", scene()[0])
    assert cli(["detect", str(tmp_path / "k.png"), "--out", str(tmp_path), "--working-size", "big"]) == 1
    assert "--working-size must look like" in capsys.readouterr().err


# ---------------------------------------------------------------------------- baselines, ablation, learned


def test_bands_ablation_masks_are_the_parts_of_the_and():
    rgb, _ = scene()
    both = sg.detect_path(rgb)
    l2 = sg.detect_path(rgb, bands="l2")
    ch = sg.detect_path(rgb, bands="chroma")
    assert np.array_equal(l2.combined, both.l2_mask) and np.array_equal(ch.combined, both.chroma_mask)
    assert np.array_equal(both.combined, l2.combined & ch.combined)
    with pytest.raises(ValueError, match="bands must be one of and, l2, chroma, got 'or'"):
        sg.detect_path(rgb, bands="or")


def test_trapezoid_mask_shape_and_checks():
    m = sg.trapezoid_mask((100, 200), top=0.5, top_width=0.2, bottom_width=1.0)
    assert m.shape == (100, 200) and not m[:49].any() and m[99, 1:-1].all()
    assert 15 <= m[50].sum() <= 45 and m[50, 100]
    assert abs(m.mean() - 0.5 * (0.2 + 1.0) / 2) < 0.02
    with pytest.raises(ValueError, match="top must be a fraction in \\[0, 1\\), got 1.5"):
        sg.trapezoid_mask((10, 10), top=1.5)
    det = sg.detect_path_trapezoid(scene()[0])
    assert det.found and det.method == "trapezoid" and det.mask.shape == (120, 160)


def test_random_walker_follows_the_path():
    rgb, truth = scene()
    det = sg.detect_path_random_walker(rgb)
    # The toy path runs to the top row, where the non-road seeds are: only its lower part is found.
    assert det.method == "random_walker" and iou(det.mask, truth) > 0.5
    assert det.mask[100:, 70:90].all() and not det.mask[100:, :5].any()
    with pytest.raises(ValueError, match="top_rows must be a fraction in \\(0, 0.8\\], got 0.9"):
        sg.detect_path_random_walker(rgb, top_rows=0.9)


def test_road_features_shape_and_order():
    rgb, _ = scene()
    f = sg.road_features(rgb)
    assert f.shape == (30, 40, len(sg.ROAD_FEATURES)) and f.dtype == np.float32
    row = f[..., sg.ROAD_FEATURES.index("row")]
    assert row[0, 0] < row[-1, 0]
    # The seed-relative lightness is about zero at the seed region (bottom centre).
    assert abs(f[-1, 20, sg.ROAD_FEATURES.index("dL_seed")]) < 0.05


def test_fit_and_learned_detector_on_a_toy_scene(tmp_path):
    frames = [scene(rng=i) for i in range(3)]
    feats = [sg.road_features(rgb) for rgb, _ in frames]
    labels = [(resize_mask(t, (30, 40))).astype(float) for _, t in frames]
    model = sg.fit_road_model(feats, labels, max_iter=30, max_cells=3000, seed=1)
    rgb, truth = scene(rng=7)
    det = sg.detect_path_learned(rgb, model=model)
    assert det.method == "learned" and iou(det.mask, truth) > 0.85
    model.save(tmp_path / "m.npz")
    back = sg.RoadModel.load(tmp_path / "m.npz")
    X = feats[0].reshape(-1, len(sg.ROAD_FEATURES))
    assert np.allclose(back.predict(X), model.predict(X)) and back.balanced is False
    sg.RoadModel(**{**model.__dict__, "balanced": True}).save(tmp_path / "b.npz")
    assert sg.RoadModel.load(tmp_path / "b.npz").balanced is True
    with pytest.raises(FileNotFoundError, match="road model file .*nope.npz does not exist"):
        sg.RoadModel.load(tmp_path / "nope.npz")
    (tmp_path / "bad.npz").write_bytes(b"junk")
    with pytest.raises(ValueError, match="is not a visnav road model"):
        sg.RoadModel.load(tmp_path / "bad.npz")
    with pytest.raises(ValueError, match="threshold must be in \\(0, 1\\)"):
        sg.detect_path_learned(rgb, model=model, threshold=1.0)


def test_balance_image_takes_out_colour_cast_and_exposure():
    rgb, _ = scene()
    cast = np.clip(rgb * np.array([0.5, 0.8, 1.2]), 0, 255).astype(np.uint8)
    a, b = sg.balance_image(rgb), sg.balance_image(cast)
    assert a.dtype == np.uint8 and a.shape == rgb.shape
    means = b.reshape(-1, 3).mean(axis=0)
    assert np.ptp(means) < 0.05 * means.mean()  # gray world: equal channel means
    assert abs(np.median(b.mean(axis=-1)) - sg.BALANCE_GRAY) < 8
    # The same scene under another white balance and exposure balances to nearly the same frame.
    assert np.abs(a.astype(int) - b.astype(int)).mean() < 6
    assert not sg.balance_image(np.zeros((8, 8, 3), np.uint8)).any()
    with pytest.raises(ValueError, match="gray must be in \\(0, 255\\], got 300"):
        sg.balance_image(rgb, gray=300)
    # A model's features remember whether they were balanced.
    f = sg.road_features(cast, balance=True)
    assert np.allclose(f, sg.road_features(b)) and not np.allclose(f, sg.road_features(cast))


def test_best_is_the_shipped_road_network_on_a_real_frame():
    from visnav import datasets
    from visnav.image import resize_to_working

    s = datasets.load("camvid_shadows")["0016E5_02070"]  # a training frame
    rgb = resize_to_working(s.rgb)
    best = sg.detect(rgb)  # the default method
    assert best.method == sg.BEST_METHOD == "cnn"
    assert iou(best.mask, resize_mask(s.truth_mask, (240, 320))) > 0.8
    assert sg.default_road_net().info["command"] == "python -m visnav.experiments.path_detection train-cnn"
    learned = sg.detect(rgb, "learned")  # the previous best stays selectable
    assert learned.method == "learned" and iou(learned.mask, resize_mask(s.truth_mask, (240, 320))) > 0.8


def test_cli_default_is_best(cli, tmp_path, capsys):
    rgb, _ = scene()
    save_png(tmp_path / "a.png", rgb)
    assert cli(["detect", str(tmp_path / "a.png"), "--out", str(tmp_path / "o")]) == 0
    assert load_gray(tmp_path / "o" / "a_mask.png").shape == (120, 160)
    assert cli(["detect", str(tmp_path / "a.png"), "--out", str(tmp_path / "o"), "--theta", "40"]) == 1
    assert "--theta applies to --method invariant" in capsys.readouterr().err


def test_cli_thesis_is_the_invariant_detector(cli, tmp_path):
    rgb, _ = scene()
    save_png(tmp_path / "a.png", rgb)
    for method in ("invariant", "thesis"):
        assert cli(["detect", str(tmp_path / "a.png"), "--out", str(tmp_path / method),
                    "--method", method, "--theta", "40", "--cost"]) == 0
    for name in ("a_mask.png", "a_cost.png"):
        assert (tmp_path / "thesis" / name).read_bytes() == (tmp_path / "invariant" / name).read_bytes()


def test_cli_method_names_match_the_library():
    from visnav.cli import detect as cli_detect

    assert cli_detect.METHODS == sg.METHODS and cli_detect.BEST_METHOD == sg.BEST_METHOD


def test_detector_table_names_functions_and_their_theta():
    """Each name of the one detector table runs its segment function, which takes
    ``theta_deg`` exactly when the table says so."""
    import inspect

    from visnav import _detectors

    assert sg.METHODS == ("best",) + tuple(_detectors.DETECTORS) + ("thesis",)
    assert {_detectors.resolve(m) for m in sg.METHODS} == set(_detectors.DETECTORS)
    assert _detectors.BEST_METHOD in _detectors.DETECTORS
    for name, (fn_name, takes_theta) in _detectors.DETECTORS.items():
        fn = getattr(sg, fn_name)
        assert fn_name in sg.__all__
        assert ("theta_deg" in inspect.signature(fn).parameters) == takes_theta, name
    assert _detectors.THETA_METHODS == ("invariant", "kmeans", "likelihood")
