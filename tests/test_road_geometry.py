"""Tests of visnav.road_geometry (vanishing point, road borders) and the ``geometric`` detector."""

from __future__ import annotations

import ast
import inspect
import warnings

import numpy as np
import pytest

from visnav import road_geometry as rg
from visnav import segment as sg
from visnav.metrics import iou

H, W = 240, 320
VP = (170.0, 90.0)
LEFT, RIGHT = -38.0, 33.0  # road borders, degrees from straight down


def _wedge(vp, lo, hi, shape=(H, W)):
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]]
    dy, dx = yy - vp[1], xx - vp[0]
    ang = np.degrees(np.arctan2(dx, np.maximum(dy, 1e-3)))
    return (dy > 0) & (ang >= lo) & (ang <= hi)


def road_scene(rng=0):
    """A road between two straight curbs converging to VP, grey sidewalks of nearly the
    same colour outside them (the classifier's confusion), a sky above the horizon, and
    two lane lines towards the same point. Returns (rgb uint8, road truth)."""
    rng = np.random.default_rng(rng)
    road = _wedge(VP, LEFT, RIGHT)
    below = np.mgrid[0:H, 0:W][0] > VP[1]
    img = np.where(below[..., None], np.array([150.0, 150, 150]), np.array([120.0, 170, 230]))
    img = np.where(road[..., None], np.array([95.0, 95, 98]), img)
    lanes = _wedge(VP, -15.0, -14.0) | _wedge(VP, 11.0, 12.0)
    img = np.where(lanes[..., None], np.array([230.0, 230, 230]), img)
    img = img + rng.normal(0, 3, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8), road


def confused_prob(truth):
    """Road probability of a classifier that cannot tell sidewalk from road: 0.9 on the
    road, 0.7 on the sidewalks, 0.05 above the horizon."""
    below = np.mgrid[0:H, 0:W][0] > VP[1]
    return np.where(truth, 0.9, np.where(below, 0.7, 0.05)).astype(np.float32)


def test_vanishing_point_of_two_converging_borders():
    rgb, _ = road_scene()
    vp = rg.vanishing_point(rgb)
    assert vp is not None
    assert abs(vp[0] - VP[0]) < 4 and abs(vp[1] - VP[1]) < 4, vp
    segs = rg.line_segments(rgb)
    assert segs.ndim == 2 and segs.shape[1] == 4 and len(segs) >= 2


def test_road_borders_and_prior_recover_the_road():
    rgb, truth = road_scene()
    prob = confused_prob(truth)
    left, right = rg.road_borders(rgb, prob, VP)
    assert abs(left - LEFT) <= 2 and abs(right - RIGHT) <= 2, (left, right)
    prior = rg.border_prior((H, W), VP, (left, right))
    assert prior.shape == (H, W) and prior.dtype == np.float32
    assert iou(prior > 0.5, truth) > 0.95
    assert prior[5, 5] == 0.0 and prior[230, 170] == 1.0 and set(np.unique(prior)) == {0.0, 1.0}
    # The weight mixes the prior in: half-way, the wedge alone decides at 0.5.
    refined, geo = rg.refine_probability(prob, rgb, weight=0.2)
    inside = rg.border_prior((H, W), geo.vp, (geo.left, geo.right)) > 0
    assert np.allclose(refined, np.where(inside, 0.8 * prob + 0.2, 0.8 * prob))


def test_refinement_cuts_the_sidewalks_the_classifier_keeps():
    rgb, truth = road_scene()
    prob = confused_prob(truth)
    plain = sg.path_from_probability(prob).mask
    assert iou(plain, truth) < 0.6  # the sidewalks are in
    det = sg.detect_path_geometric(rgb, prob=prob)
    assert det.refined is True and det.method == "geometric" and det.found
    assert iou(det.mask, truth) > 0.95
    geo = rg.find_road_geometry(prob, rgb)
    assert geo is not None and geo.support > 0.5 and geo.left < geo.right
    assert np.array_equal(rg.refine_road(prob, rgb), rg.refine_probability(prob, rgb)[0] > 0.5)
    # Any detector's map can be refined: here the thesis detector's mask as a probability.
    thesis_prob = sg.detect_path(rgb).mask.astype(np.float32)
    assert rg.refine_probability(thesis_prob, rgb)[1] is not None


def test_a_vanishing_point_found_once_serves_every_setting():
    rgb, truth = road_scene()
    prob = confused_prob(truth)
    vp, support = rg.vanishing_point_support(rgb)
    assert vp == rg.vanishing_point(rgb) and support > 0.5
    for kw in ({}, {"edge_weight": 0.0, "level": 0.4}, {"min_support": support + 1.0}):
        assert rg.find_road_geometry(prob, rgb, vanishing=(vp, support), **kw) == rg.find_road_geometry(prob, rgb, **kw)
    assert rg.find_road_geometry(prob, rgb, vanishing=(None, 0.0)) is None
    geo = rg.find_road_geometry(prob, rgb)
    refined, geo2 = rg.refine_probability(prob, rgb, weight=0.3)
    assert geo2 == geo and np.array_equal(rg.apply_geometry(prob, geo, weight=0.3), refined)
    same = rg.apply_geometry(prob, None)
    assert np.array_equal(same, prob) and same is not prob and same.dtype == np.float32
    with pytest.raises(ValueError, match="vanishing must be a \\(vp or None, support\\) pair, got 3"):
        rg.find_road_geometry(prob, rgb, vanishing=3)
    with pytest.raises(ValueError, match="geometry must be a RoadGeometry or None, got tuple"):
        rg.apply_geometry(prob, (1, 2))
    with pytest.raises(ValueError, match="weight"):
        rg.apply_geometry(prob, geo, weight=1.5)


def test_no_structure_falls_back_to_the_unrefined_mask():
    rng = np.random.default_rng(1)
    flat = np.clip(rng.normal(128, 3, (H, W, 3)), 0, 255).astype(np.uint8)
    assert rg.vanishing_point(flat) is None
    prob = np.full((H, W), 0.8, np.float32)
    prob[:60] = 0.1
    refined, geo = rg.refine_probability(prob, flat)
    assert geo is None and np.array_equal(refined, prob)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        det = sg.detect_path_geometric(flat, prob=prob)
    assert det.refined is False and np.array_equal(det.mask, sg.path_from_probability(prob).mask)
    # Only horizontal and vertical lines (a wall of bricks): no vanishing point either.
    grid = np.full((H, W, 3), 90, np.uint8)
    grid[::20] = 200
    grid[:, ::25] = 200
    assert rg.vanishing_point(grid) is None
    # A confident point is refused when the support asked for is more than there is.
    rgb, _ = road_scene()
    assert rg.vanishing_point(rgb, min_support=50.0) is None


def test_geometric_without_a_vanishing_point_is_the_learned_detector():
    from visnav import datasets
    from visnav.image import resize_to_working

    rgb = resize_to_working(datasets.load("camvid_shadows")["0016E5_02070"].rgb)
    det = sg.detect(rgb, "geometric", min_support=1e9)
    assert det.refined is False and det.method == "geometric"
    assert np.array_equal(det.mask, sg.detect_path_learned(rgb).mask)
    assert sg.detect_path_learned(rgb).refined is None


def test_road_probability_hook_is_bit_identical_to_the_learned_detector():
    from visnav import datasets
    from visnav.image import resize_to_working

    rgb = resize_to_working(datasets.load("camvid_shadows")["0016E5_02070"].rgb)
    prob = sg.road_probability(rgb)
    assert prob.shape == (240, 320) and prob.dtype == np.float32 and 0 <= prob.min() and prob.max() <= 1
    ref = sg.detect_path_learned(rgb)
    for t in (0.5, 0.3):
        via = sg.path_from_probability(sg.road_probability(rgb, smooth=1.0), threshold=t)
        direct = sg.detect_path_learned(rgb, smooth=1.0, threshold=t)
        assert np.array_equal(via.mask, direct.mask) and np.array_equal(via.combined, direct.combined)
    assert np.array_equal(sg.path_from_probability(prob).mask, ref.mask)
    assert np.array_equal(ref.combined, prob > np.float32(0.5))


def test_dark_frame_is_empty_and_unrefined():
    with pytest.warns(sg.PathNotFoundWarning, match="too dark"):
        det = sg.detect_path_geometric(np.zeros((H, W, 3), np.uint8), prob=np.zeros((H, W), np.float32))
    assert not det.mask.any() and det.refined is False


@pytest.mark.parametrize("call, match", [
    (lambda: rg.vanishing_point(np.zeros((5, 5), np.uint8)), "at least 16 x 16"),
    (lambda: rg.vanishing_point(np.zeros((40, 40, 2), np.uint8)), "gray or \\(H, W, 3\\) RGB"),
    (lambda: rg.vanishing_point(np.zeros((40, 40), np.uint8), min_support=-1), "min_support"),
    (lambda: rg.road_borders(np.zeros((40, 40), np.uint8), np.zeros((30, 40)), (20, 5)), "frame's shape"),
    (lambda: rg.road_borders(np.zeros((40, 40), np.uint8), np.full((40, 40), 2.0), (20, 5)), "in \\[0, 1\\]"),
    (lambda: rg.road_borders(np.zeros((40, 40), np.uint8), np.zeros((40, 40), int), (20, 5)), "float array"),
    (lambda: rg.road_borders(np.zeros((40, 40), np.uint8), np.zeros((40, 40)), (np.nan, 5)), "vp must be finite"),
    (lambda: rg.road_borders(np.zeros((40, 40), np.uint8), np.zeros((40, 40)), (20, 5), level=1.5), "level"),
    (lambda: rg.border_prior((40, 40), (20, 5), (30, -30)), "left < right"),
    (lambda: rg.refine_probability(np.zeros((40, 40)), np.zeros((40, 40)), weight=2), "weight must be in"),
    (lambda: rg.border_prior((40, 40), "vp", (-30, 30)), "vp must be an"),
    (lambda: sg.detect_path_geometric(np.zeros((40, 40, 3), np.uint8) + 90, prob=np.zeros((30, 40))),
     "frame's shape"),
    (lambda: sg.path_from_probability(np.zeros((4, 4, 2))), "prob must be a non-empty"),
    (lambda: sg.road_probability(np.zeros((40, 40, 3), np.uint8), smooth=-1), "smooth"),
])
def test_bad_input_is_one_clear_error(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_layering_road_geometry_imports_only_earlier_modules():
    tree = ast.parse(inspect.getsource(rg))
    mods = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    mods |= {f"visnav.{a.name}" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)
             and n.module == "visnav" for a in n.names}
    visnav_mods = {m for m in mods if m.startswith("visnav")}
    assert visnav_mods <= {"visnav", "visnav._checks", "visnav.image", "visnav.color"}, visnav_mods


def test_the_geometry_defaults_are_the_detectors_tuned_ones():
    det = inspect.signature(sg.detect_path_geometric).parameters
    for fn in (rg.find_road_geometry, rg.refine_probability, rg.road_borders, rg.vanishing_point):
        for name, par in inspect.signature(fn).parameters.items():
            if name in det and par.default is not inspect.Parameter.empty:
                assert par.default == det[name].default, (fn.__name__, name)


def test_cli_detect_method_geometric(monkeypatch, tmp_path):
    import visnav.cli
    from visnav.image import load_gray, save_png

    monkeypatch.setattr(visnav.cli, "COMMANDS", ["detect"])
    rgb, truth = road_scene()
    save_png(tmp_path / "road.png", rgb)
    assert visnav.cli.main(["detect", str(tmp_path / "road.png"), "--out", str(tmp_path / "o"),
                            "--method", "geometric"]) == 0
    mask = load_gray(tmp_path / "o" / "road_mask.png") > 0
    assert mask.shape == (H, W) and mask.any()
