"""The fair baselines of ``visnav bench`` compute what the project's own functions compute."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from visnav import color, motion, segment
from visnav import baselines as bcolor
from visnav.benchmarks import motion as bmotion
from visnav.benchmarks import segment as bsegment


@pytest.fixture(scope="module")
def frames():
    rng = np.random.default_rng(3)
    noise = rng.integers(0, 256, (60, 80, 3), dtype=np.uint8)
    road = np.full((60, 80, 3), (60, 140, 50), np.float64)
    road[:, 25:55] = (150, 120, 90)
    road[20:35] *= 0.5
    road = np.clip(road + rng.normal(0, 3, road.shape), 0, 255).astype(np.uint8)
    return [noise, road, bsegment._frame(False)]


@pytest.mark.parametrize("which", ["numpy", "opencv"])
def test_color_baselines_match_ours(frames, which):
    stage = bcolor.numpy_stage if which == "numpy" else bcolor.opencv_stage
    for rgb in frames:
        ours = color.color_stage(rgb)
        l2, inv, eq = stage(rgb)
        assert l2.dtype == inv.dtype == np.float32 and eq.dtype == np.uint8
        np.testing.assert_allclose(l2, ours.l2, atol=1e-5)
        np.testing.assert_allclose(inv, ours.chroma, atol=1e-5)
        # a value on a quantisation boundary may land one bin over: one grey level at most
        diff = np.abs(eq.astype(int) - ours.invariant)
        assert diff.max() <= 1 and (diff > 0).mean() < 1e-3
    np.testing.assert_allclose(bcolor.numpy_grayscale(frames[0]), color.grayscale(frames[0]), atol=1e-6)


def test_color_equalize_baselines_constant_frame():
    flat = np.full((10, 12), 0.25, np.float32)
    assert not bcolor.numpy_equalize(flat).any() and not bcolor.opencv_equalize(flat).any()


def test_plain_detector_matches_thesis_detector(frames):
    for rgb in frames[1:]:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", segment.PathNotFoundWarning)
            ours = segment.detect_path(rgb).mask
        plain = bsegment.plain_detect_path(rgb)
        assert ours.any()
        assert (plain != ours).mean() <= 1e-3  # a pixel on a band edge may flip by rounding
    mask = segment.detect_path(frames[2]).mask
    np.testing.assert_allclose(bsegment.opencv_cost_map(mask), segment.cost_map(mask), atol=1e-6)


@pytest.fixture(scope="module")
def pair():
    return bmotion._pair()


def test_direct_block_matcher_agrees_with_block_motion(pair):
    a, b, cam = pair
    ours = motion.block_motion(a, b, cam)
    d = bmotion.DirectBlockMatcher(cam)
    inc, inliers = d.between(d.prepare(a), d.prepare(b))
    assert ours.ok and inliers.sum() >= 4
    assert np.hypot(*(inc[:2] - ours.increment[:2])) <= 0.01
    assert abs(inc[2] - ours.dtheta) <= math.radians(0.3)


def test_direct_phase_agrees_with_phase_motion(pair):
    a, b, cam = pair
    ours = motion.phase_motion(a, b, cam)
    inc = bmotion.direct_phase(cam, a, b)
    assert ours.ok and np.hypot(*(inc[:2] - ours.increment[:2])) <= 0.01


def test_loop_baseline_replanning_from_scratch_plans_the_same_cost():
    from visnav import planning
    from visnav.benchmarks import loop as bloop

    ours = bloop.Drive(120)
    ours.run(40)
    scratch = bloop.scratch_copy(ours)
    for _ in range(30):  # across a grid growth or two
        a, b = ours.step(), scratch.step()
        assert a.reached and b.reached and b.algorithm == "astar"
        assert math.isclose(a.cost, b.cost, rel_tol=1e-9)
        assert tuple(a.path[0]) == tuple(b.path[0]) and len(b.path) <= scratch.horizon + 1
        np.testing.assert_array_equal(ours.pg.cost, scratch.pg.cost)
        assert ours.goal_cell == scratch.goal_cell
    assert planning.is_valid_path(planning.Grid(scratch.pg.cost), b.path)


@pytest.mark.parametrize("fresh", [False, True], ids=["kept-buffers", "fresh-outputs"])
def test_plain_opencv_chain_matches_our_color_stage(frames, fresh):
    from visnav.benchmarks.color import PlainOpenCVStage

    for rgb in frames:
        stage = PlainOpenCVStage(rgb.shape[:2], fresh=fresh)
        ours = color.color_stage(rgb)
        for _ in range(2):  # kept buffers: the second frame overwrites the first's
            l2, inv, eq = stage(rgb)
        assert l2.dtype == inv.dtype == np.float32 and eq.dtype == np.uint8
        np.testing.assert_allclose(l2, ours.l2, atol=1e-5)
        # cv2.log is accurate to a few float32 ulps of values up to ln 255
        np.testing.assert_allclose(inv, ours.chroma, atol=2e-5)
        # cv2.log's last bits may move a value that lies on a bin edge into the next bin;
        # in a sparse part of the histogram that moves its grey level by a few steps
        diff = np.abs(eq.astype(int) - ours.invariant)
        assert (diff > 0).mean() < 1e-3
        if not fresh:  # the chain's equalisation itself, from our log-chroma
            stage._equalize(ours.chroma)
            same = np.abs(stage.eq.astype(int) - ours.invariant)
            assert same.max() <= 1 and (same > 0).mean() < 1e-3
    flat = np.full((6, 8, 3), 90, np.uint8)
    assert not PlainOpenCVStage((6, 8), fresh=fresh)(flat)[2].any()
