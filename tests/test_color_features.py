"""Colour descriptors, RootSIFT, the robust invariant image and ``--space best``."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from visnav import color
from visnav import features as F
from tests.test_features import shifted, texture


def _rgb(shape=(120, 160), seed=0) -> np.ndarray:
    return np.dstack([texture(shape, seed=seed + c) for c in range(3)])


def test_rootsift_known_values_and_unit_length():
    d = np.zeros((2, 256), np.float32)
    d[0, 0], d[0, 1] = 3.0, 1.0
    d[1, :128], d[1, 128:] = 2.0, 5.0
    r = F.rootsift(d)
    np.testing.assert_allclose(r[0, :2], [np.sqrt(0.75), 0.5], rtol=1e-6)
    # Each 128-block is normalised on its own: unit L2 length per block.
    np.testing.assert_allclose(np.linalg.norm(r.reshape(2, 2, 128), axis=2)[1], [1.0, 1.0], rtol=1e-6)
    with pytest.raises(ValueError, match=r"\(N, 128 k\)"):
        F.rootsift(np.zeros((3, 100)))


def test_color_channels_opponent_and_csift():
    grey = np.full((8, 8, 3), 90, np.uint8)
    o1, o2, o3 = F.color_channels(grey, "opponent")
    assert (o1 == 128).all() and (o2 == 128).all() and (o3 == 90).all()
    rgb = _rgb((32, 32))
    half = (rgb // 2).astype(np.uint8)
    c_full, c_half = F.color_channels(rgb, "csift"), F.color_channels(half, "csift")
    # C-SIFT's chromatic channels divide out intensity: halving the light barely moves them
    # (integer halving rounds, and the darkest pixels are floored).
    bright = rgb.sum(axis=2) > 150
    for a, b in zip(c_full[:2], c_half[:2]):
        assert np.median(np.abs(a.astype(int) - b.astype(int))[bright]) <= 2
    # Opponent's O1 is not intensity-normalised: halving the light halves its contrast.
    assert np.abs(F.color_channels(half)[0].astype(int) - 128).mean() < \
        0.6 * np.abs(F.color_channels(rgb)[0].astype(int) - 128).mean()
    with pytest.raises(ValueError, match="kind must be"):
        F.color_channels(rgb, "hsv")


def test_measurable_chroma_and_robust_invariant_ignore_dark_and_clipped_pixels():
    rng = np.random.default_rng(0)
    rgb = np.full((40, 60, 3), (150, 110, 80), np.uint8)
    rgb[:, :20] = rng.integers(0, 6, (40, 20, 3))  # dark: the chroma is noise
    rgb[:, 50:] = (255, 255, 200)  # clipped
    valid = color.measurable_chroma(rgb)
    assert not valid[:, :20].any() and not valid[:, 50:].any() and valid[:, 22:48].all()
    proj, v = color.robust_log_chroma(rgb, smoothing="gaussian", sigma_px=1.0)
    assert np.array_equal(v, valid) and np.isfinite(proj).all()
    # The dark noisy band is filled from the measurable surface, not left as noise.
    surface = color.log_chroma(rgb[:1, 30:31])[0, 0]
    assert np.abs(proj[:, :10] - surface).max() < 1e-3
    raw = color.log_chroma(rgb)
    assert raw[:, :20].std() > 0.3 and proj[:, :20].std() < 1e-3
    for smoothing in ("none", "bilateral"):
        p, _ = color.robust_log_chroma(rgb, smoothing=smoothing, sigma_px=2.0)
        assert np.isfinite(p).all() and abs(p[20, 35] - surface) < 0.02
    assert np.all(color.robust_log_chroma(np.zeros((9, 9, 3), np.uint8))[0] == 0)
    with pytest.raises(ValueError, match="smoothing must be"):
        color.robust_log_chroma(rgb, smoothing="median")
    with pytest.raises(ValueError, match="dark < saturated"):
        color.measurable_chroma(rgb, dark=0.5, saturated=0.4)


def test_noise_level_recovers_added_noise_relative_to_the_spread():
    rng = np.random.default_rng(1)
    ramp = np.tile(np.linspace(0, 200, 400, dtype=np.float32), (300, 1))
    noisy = ramp + rng.normal(0, 4.0, ramp.shape).astype(np.float32)
    spread = np.subtract(*np.percentile(noisy, [95, 5]))
    assert color.noise_level(noisy) * spread == pytest.approx(4.0, rel=0.1)
    assert color.noise_level(ramp) < 1e-4
    assert color.noise_level(np.ones((10, 10))) == 0.0
    assert color.noise_level(noisy, np.zeros(noisy.shape, bool)) == 0.0
    with pytest.raises(ValueError, match="2-D image"):
        color.noise_level(np.ones((2, 5)))


def test_to_space_new_spaces_and_the_error_names_them():
    rgb = _rgb()
    c = F.to_space(rgb, "clahe")
    assert c.dtype == np.uint8 and c.shape == rgb.shape[:2]
    np.testing.assert_array_equal(c, F.clahe(F.to_space(rgb, "gray")))
    r = F.to_space(rgb, "robust_invariant")
    assert r.dtype == np.uint8 and r.std() > 10
    with pytest.raises(ValueError, match="robust_invariant"):
        F.to_space(rgb, "hsv")


@pytest.mark.parametrize("method", [m for m in F.METHODS if F.split_method(m)[0] not in F.LEARNED] + ["best"])
def test_every_method_matches_a_shifted_frame_correctly(method):
    # The learned matchers are tested on a known homography in test_features.py.
    if F.method_unavailable(F.resolve_method(method)):
        pytest.skip(F.method_unavailable(F.resolve_method(method)))
    a = _rgb((160, 200), seed=3)
    b = np.dstack([shifted(a[..., k], 6, 3) for k in range(3)])
    if F.split_method(F.resolve_method(method))[0] in F.LEARNED:
        pytest.skip("a learned best: tested in test_features.py")
    k1, k2 = F.extract(a, method), F.extract(b, method)
    assert len(k1) > 20 and k1.descriptors.shape[1] in (32, 64, 128, 256, 384)
    m = F.match(k1, k2)
    ok = F.match_correctness(m, np.array([[1, 0, 6], [0, 1, 3], [0, 0, 1.0]]), tol_px=2.0)
    assert len(m) > 10 and ok.mean() > 0.9


def test_union_method_labels_channels_and_counts_a_correspondence_once():
    a = _rgb((160, 200), seed=5)
    k = F.extract(a, "clahe+invariant")
    assert set(np.unique(k.channel)) == {0, 1}
    m = F.match(k, k)
    # The same image: every keypoint matches itself within its own channel; a
    # channel-1 match at the place of a channel-0 match is dropped.
    assert np.allclose(m.xy1, m.xy2)
    both = F.match(k, k, duplicate_px=0.0)
    assert len(both) > len(m) >= (k.channel == 0).sum() * 0.9
    # A descriptor never matches its copy in the other channel.
    d = np.eye(4, 128, dtype=np.float32)
    z = np.zeros(4, np.float32)
    xy = np.arange(8, dtype=np.float32).reshape(4, 2) * 10
    k1 = F.Keypoints(xy, z, z, z, d, np.array([0, 0, 1, 1], np.int8))
    k2 = F.Keypoints(xy, z, z, z, d, np.array([1, 1, 0, 0], np.int8))
    assert len(F.match(k1, k2, lone="accept")) == 0


def test_extract_refuses_unknown_methods_and_method_owned_keywords():
    with pytest.raises(ValueError, match="method must be 'best' or one of"):
        F.extract(_rgb(), "hsv")
    with pytest.raises(ValueError, match="set by the method"):
        F.extract(_rgb(), "gray", descriptor="rootsift")
    assert F.resolve_method("best") == F.best_method()[0]


def test_cli_space_best_works_at_full_size_in_input_pixels(tmp_path, capsys):
    from visnav.cli import main
    from visnav.image import save_png

    a = _rgb((240, 320), seed=11)
    b = np.dstack([shifted(a[..., k], 10, 4) for k in range(3)])
    save_png(tmp_path / "a.png", a)
    save_png(tmp_path / "b.png", b)
    assert main(["match", str(tmp_path / "a.png"), str(tmp_path / "b.png"), "--space", "best", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["keypoints"][0] == len(F.match_images(a, b, "best").kp1)
    dx = np.median([m["x2"] - m["x1"] for m in out["matches"]])
    assert dx == pytest.approx(10, abs=0.5)
    assert main(["match", str(tmp_path / "a.png"), str(tmp_path / "b.png"), "--space", "best"]) == 0
    assert f"best ({F.resolve_method('best')}) at full size" in capsys.readouterr().out


def test_webcam_pairs_and_the_choice_rules():
    from visnav.experiments import features as E

    wanted = (("clear 9h", "clear 15h", "daylight"), ("clear 9h", "night", "night"))
    pairs = E.webcam_pairs((7,), size=(48, 64), pairs=wanted, size_m=20.0)
    assert [p.meta["condition"] for p in pairs] == ["daylight", "night"]
    assert pairs[0].rgb1 is pairs[1].rgb1  # one camera: the 9 h frame is shared
    assert all(p.rgb1.shape == (48, 64, 3) and np.array_equal(p.homography, np.eye(3)) for p in pairs)
    night = pairs[-1].rgb2
    assert night[..., 2].mean() < night[..., 0].mean()  # a warm street-lamp night
    assert not set(E.TRAIN_SEEDS) & set(E.TEST_SEEDS)
    t = pd.DataFrame({"space": ["a", "b", "c", "a", "b", "c"], "condition": ["x"] * 3 + ["y"] * 3,
                      "correct": [90, 120, 200, 10, 30, 50], "matches": [100, 140, 400, 10, 40, 55]})
    # c has the most correct matches but precision 0.55; b wins overall at 150 / 180.
    assert E.pick_method(t) == "b"
    w = E.winners(t).set_index("condition")
    assert w.loc["x", "winner"] == "b" and w.loc["y", "winner"] == "c"
    assert E.pick_method(t, min_precision=0.99) == "a"  # none reaches it: the most precise, 100 / 110


@pytest.mark.parametrize("method, equalise", [("gray", False), ("clahe", True)])
def test_bench_opencv_baseline_agrees_with_our_gray_and_clahe_methods(method, equalise):
    from visnav.benchmarks.features import opencv_sift_pair

    a = _rgb((200, 240), seed=21)
    b = np.dstack([shifted(a[..., k], 5, 2) for k in range(3)])
    ours = F.match(F.extract(a, method), F.extract(b, method))
    # Our luma rounds in float, OpenCV's in fixed point: a few pixels differ by one level.
    assert len(opencv_sift_pair(a, b, equalise)) == pytest.approx(len(ours), rel=0.03)


def test_table2_paragraph_numbers_and_verdict_come_from_the_figures():
    from visnav.experiments import features as E
    from visnav.experiments import figure

    best = F.resolve_method("best")

    def figs(best_correct, precision):
        f = {"webcam_correct_clahe": figure(1000, "matches"), "webcam_precision_clahe": figure(0.9, "fraction"),
             "table2_target_ratio": figure(1.1, "x"), "table2_min_precision": figure(0.8, "fraction"),
             f"webcam_correct_{best}": figure(best_correct, "matches"),
             f"webcam_precision_{best}": figure(precision, "fraction"),
             "webcam_best_over_clahe": figure(best_correct / 1000, "x")}
        for cond, r in (("daylight", 1.4), ("night", 1.02)):
            f[f"webcam_{cond}_best_over_clahe"] = figure(r, "x")
            f[f"webcam_{cond}_precision_best"] = figure(0.91, "fraction")
            f[f"webcam_{cond}_winner"] = figure(best if r > 1.1 else "clahe", "method")
        return f

    text = str(E.table2_paragraph(figs(1234, 0.88)))
    assert "1,234 correct matches at precision 0.88" in text and "1.23x the 1,000" in text
    assert "**met**" in text and "most in daylight and least in night" in text
    assert "falls short of 1.1x" in text and "`clahe` in night" in text
    assert "**not met**" in str(E.table2_paragraph(figs(1234, 0.7)))  # precision below 0.8
    assert "**not met**" in str(E.table2_paragraph(figs(1050, 0.95)))  # 1.05x


def test_headline_precisions_carry_a_wilson_interval_into_table2_and_the_prose():
    from visnav.experiments import features as E
    from visnav.metrics import wilson_interval

    best = F.resolve_method("best")
    t = pd.DataFrame({"region": "full", "pair": ["p1", "p2"] * 2, "space": [best, best, "clahe", "clahe"],
                      "correct": [60, 20, 40, 17], "matches": [70, 30, 45, 24]})
    figs = E.method_figures(t, "webcam")
    lo, hi = wilson_interval(80, 100)
    assert figs[f"webcam_wilson_lo_{best}"]["value"] == pytest.approx(lo, abs=1e-4)
    assert lo < figs[f"webcam_precision_{best}"]["value"] < figs[f"webcam_wilson_hi_{best}"]["value"]
    text = str(E.table2_paragraph(figs))
    assert f"precision 0.8 (95 % Wilson interval {lo:.3f} to {hi:.3f})" in text
    assert "95 % Wilson interval" in text.split("CLAHE gray", 1)[1]
    tab = E.table2(t)
    assert tab.loc["clahe", "precision_lo95"] == pytest.approx(wilson_interval(57, 69)[0])


def test_cli_theta_auto_calibrates_and_bad_theta_is_one_line(tmp_path, capsys):
    from visnav.cli import main
    from visnav.image import save_png

    a = _rgb((120, 160), seed=31)
    save_png(tmp_path / "a.png", a)
    assert main(["match", str(tmp_path / "a.png"), str(tmp_path / "a.png"), "--space",
                 "robust_invariant", "--theta", "auto"]) == 0
    assert "calibrated on the inputs" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["match", str(tmp_path / "a.png"), str(tmp_path / "a.png"), "--theta", "north"])
    assert exc.value.code != 0 and "degrees or 'auto'" in capsys.readouterr().err
