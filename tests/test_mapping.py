"""Tests for visnav.mapping.ViewMap and visnav.metrics.trajectory.map_iou."""

from __future__ import annotations

import numpy as np
import pytest

from visnav.geometry import default_camera, ground_to_image
from visnav.mapping import ViewMap, WorldGrid, view_extent
from visnav.metrics.trajectory import map_iou

CAM = default_camera()
FULL = np.ones(CAM.shape, bool)


def _strip_mask(half_width_m: float = 0.25) -> np.ndarray:
    """Image mask of the ground strip |y| <= half_width_m in front of the robot."""
    vv, uu = np.mgrid[0:CAM.height, 0:CAM.width]
    from visnav.geometry import image_to_ground

    below = vv > 20
    xy = np.full((CAM.height * CAM.width, 2), np.nan)
    xy[below.ravel()] = image_to_ground(CAM, np.c_[uu[below], vv[below]].astype(float))
    return (np.abs(xy[:, 1]) <= half_width_m).reshape(CAM.shape) & below


def test_view_extent_covers_the_seen_ground():
    x0, x1, y0, y1 = view_extent(CAM)
    assert 1.0 < x0 < x1 and np.isclose(y0, -y1)
    uv = ground_to_image(CAM, np.array([[x1 - 0.01, y1 * 0.99]]))
    assert 0 <= uv[0, 0] < 5 or uv[0, 0] < 0  # the far corner is at (or beyond) the image edge


def test_first_frame_lands_in_front_of_the_robot():
    vm = ViewMap(CAM, m_per_cell=0.05)
    vm.add(FULL, (0.0, 0.0, 0.0))
    rows, cols = np.nonzero(vm.grid)
    xy = vm.cell_to_world(np.c_[rows, cols])
    x0, x1, _, _ = vm.extent_m
    assert xy[:, 0].min() >= x0 - 0.05 and xy[:, 0].max() <= x1 + 0.05
    assert vm.frames == 1 and vm.observed.sum() == vm.grid.sum()


def test_strip_is_mapped_at_its_width():
    vm = ViewMap(CAM, m_per_cell=0.02)
    vm.add(_strip_mask(0.25), (0.0, 0.0, 0.0))
    rows, cols = np.nonzero(vm.grid)
    y = vm.cell_to_world(np.c_[rows, cols])[:, 1]
    assert abs(y.min() + 0.25) < 0.04 and abs(y.max() - 0.25) < 0.04


def test_rotated_pose_rotates_the_chunk():
    vm = ViewMap(CAM, m_per_cell=0.05)
    vm.add(_strip_mask(0.2), (1.0, 2.0, np.pi / 2))  # facing +y
    xy = vm.cell_to_world(np.argwhere(vm.grid))
    assert abs(np.median(xy[:, 0]) - 1.0) < 0.06 and np.median(xy[:, 1]) > 3.0


def test_map_grows_in_chunks_and_keeps_its_content():
    vm = ViewMap(CAM, m_per_cell=0.05, chunk_cells=64)
    strip = _strip_mask(0.2)
    vm.add(strip, (0.0, 0.0, 0.0))
    first = vm.world_to_cell(np.array([2.0, 0.0])).round().astype(int)
    assert vm.grid[first[0], first[1]]
    shape0 = vm.shape
    for k in range(1, 12):
        vm.add(strip, (k * 1.0, 0.0, 0.0))
        vm.add(strip, (0.0, -k * 1.0, -np.pi / 2))
    assert vm.shape[0] > shape0[0] and vm.shape[1] > shape0[1]
    assert vm.shape[0] % 64 == 0 and vm.shape[1] % 64 == 0
    again = vm.world_to_cell(np.array([2.0, 0.0])).round().astype(int)
    assert vm.grid[again[0], again[1]]
    far = vm.world_to_cell(np.array([13.0, 0.0])).round().astype(int)
    assert vm.grid[far[0], far[1]]


def test_or_keeps_what_was_seen():
    vm = ViewMap(CAM, m_per_cell=0.05)
    vm.add(FULL, (0, 0, 0))
    before = vm.grid.copy()
    vm.add(np.zeros(CAM.shape, bool), (0, 0, 0))
    np.testing.assert_array_equal(vm.grid, before)
    assert vm.count.max() == 2


def test_cost_map_is_the_mean_of_observations():
    vm = ViewMap(CAM, m_per_cell=0.05, kind="cost")
    vm.add(np.ones(CAM.shape, np.float32), (0, 0, 0))
    vm.add(np.zeros(CAM.shape, np.float32), (0, 0, 0))
    g = vm.grid
    assert g.dtype == np.float32
    inner = vm.count == 2
    np.testing.assert_allclose(g[inner], 0.5, atol=1e-6)
    assert np.all(g[~vm.observed] == 0)


def test_world_cell_round_trip():
    vm = ViewMap(CAM)
    vm.add(FULL, (0.3, -0.2, 0.4))
    xy = np.array([[1.23, -0.4], [2.0, 0.5]])
    np.testing.assert_allclose(vm.cell_to_world(vm.world_to_cell(xy)), xy, atol=1e-12)
    b = vm.bounds_m
    assert b[0] < 1.23 < b[1] and b[2] < -0.4 < b[3]


def test_to_png_writes_the_map(tmp_path):
    from visnav.image import load_mask

    vm = ViewMap(CAM)
    vm.add(_strip_mask(), (0, 0, 0))
    vm.to_png(tmp_path / "map.png")
    np.testing.assert_array_equal(load_mask(tmp_path / "map.png"), vm.grid)


def test_to_png_error_empty_map(tmp_path):
    with pytest.raises(ValueError, match="empty"):
        ViewMap(CAM).to_png(tmp_path / "map.png")


def test_add_error_wrong_shape():
    with pytest.raises(ValueError, match="observation must be"):
        ViewMap(CAM).add(np.ones((10, 10), bool), (0, 0, 0))


def test_add_error_bad_pose():
    with pytest.raises(ValueError, match="pose must be three finite numbers"):
        ViewMap(CAM).add(FULL, (0, np.nan, 0))


def test_error_kind():
    with pytest.raises(ValueError, match="kind must be"):
        ViewMap(CAM, kind="probability")


def test_error_m_per_cell():
    with pytest.raises(ValueError, match="m_per_cell"):
        ViewMap(CAM, m_per_cell=0)


def test_add_sequence_error_count():
    with pytest.raises(ValueError, match="2 observations for 3 poses"):
        ViewMap(CAM).add_sequence([FULL, FULL], np.zeros((3, 3)))


# --------------------------------------------------------------------------- map IoU


def test_map_iou_identical_and_disjoint():
    a = ViewMap(CAM).add_sequence([_strip_mask()], np.zeros((1, 3)))
    assert map_iou(a, a) == 1.0
    b = ViewMap(CAM).add_sequence([_strip_mask()], np.array([[0.0, 5.0, 0.0]]))
    assert map_iou(a, b) == 0.0


def test_map_iou_of_a_shifted_copy():
    a = ViewMap(CAM, m_per_cell=0.05).add_sequence([_strip_mask(0.25)], np.zeros((1, 3)))
    b = ViewMap(CAM, m_per_cell=0.05).add_sequence([_strip_mask(0.25)], np.array([[0.0, 0.25, 0.0]]))
    # Two 0.5 m strips overlapping by half: IoU = 0.25 / 0.75.
    assert abs(map_iou(a, b) - 1 / 3) < 0.06
    assert map_iou(a, b) == map_iou(b, a)


def test_map_iou_error_resolution():
    a = ViewMap(CAM, m_per_cell=0.05).add_sequence([FULL], np.zeros((1, 3)))
    b = ViewMap(CAM, m_per_cell=0.1).add_sequence([FULL], np.zeros((1, 3)))
    with pytest.raises(ValueError, match="share m_per_cell"):
        map_iou(a, b)


def test_map_iou_error_not_a_map():
    with pytest.raises(ValueError, match="must be a map"):
        map_iou(np.zeros((3, 3)), np.zeros((3, 3)))


@pytest.mark.parametrize("kind", ["binary", "cost"])
def test_world_grid_resample_is_the_nearest_view_map_cell(kind):
    vm = ViewMap(CAM, m_per_cell=0.05, kind=kind)
    vm.add(_strip_mask(), (0.0, 0.0, 0.3))
    vm.add(_strip_mask().astype(np.float32) * 0.7, (0.4, 0.1, 0.5))
    # A coarser grid, offset so that no cell centre is equidistant from two map cells.
    grid = WorldGrid((-0.987, 6.013, -2.991, 3.009), 0.1)
    values, seen = grid.resample(vm)
    assert values.shape == seen.shape == grid.shape == (60, 70)
    # Reference: brute-force nearest view-map cell centre of every grid cell centre.
    rows, cols = vm.shape
    rc = np.stack(np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij"), -1).reshape(-1, 2)
    centres_vm = vm.cell_to_world(rc)
    pts = grid.xy(np.stack(np.meshgrid(np.arange(60), np.arange(70), indexing="ij"), -1).reshape(-1, 2))
    # Candidates: the map cells whose centres lie within 0.2 m of the grid's points (the
    # nearest centre is within half a 0.05 m cell), compared in blocks of points so the
    # distance table stays small.
    lo, hi = pts.min(axis=0) - 0.2, pts.max(axis=0) + 0.2
    cand = ((centres_vm >= lo) & (centres_vm <= hi)).all(axis=1)
    rc, centres_vm = rc[cand], centres_vm[cand]
    near = np.concatenate([
        rc[np.argmin(np.abs(p[:, None, 0] - centres_vm[None, :, 0]) + np.abs(p[:, None, 1] - centres_vm[None, :, 1]),
                     axis=1)] for p in np.array_split(pts, 10)])
    x0, x1, y0, y1 = vm.bounds_m
    inside = (pts[:, 0] > x0) & (pts[:, 0] < x1) & (pts[:, 1] > y0) & (pts[:, 1] < y1)
    want_seen = np.where(inside, vm.observed[near[:, 0], near[:, 1]], False)
    want = np.where(want_seen, vm.grid[near[:, 0], near[:, 1]], 0).astype(np.float32)
    assert 50 < want_seen.sum() < want_seen.size
    np.testing.assert_array_equal(seen.ravel(), want_seen)
    np.testing.assert_allclose(values.ravel(), want, atol=1e-6)
    # A block of the grid samples the same as the whole grid there.
    bv, bs = grid.resample(vm, slice(10, 20), slice(5, 9))
    np.testing.assert_array_equal(bs, seen[10:20, 5:9])


def test_world_grid_cells_and_errors():
    grid = WorldGrid((0.0, 2.0, -1.0, 1.0), 0.5)
    assert grid.shape == (4, 4)
    assert grid.cell((0.1, 0.9)) == (0, 0) and grid.cell((1.9, -0.9)) == (3, 3)
    assert grid.cell((-5.0, 5.0)) == (0, 0)  # clamped
    np.testing.assert_allclose(grid.xy([[0, 0], [3, 3]]), [[0.25, 0.75], [1.75, -0.75]])
    rows, cols = grid.cells_in((0.6, 1.1, -0.2, 0.2))
    assert rows.start <= 1 and rows.stop >= 3 and cols.start <= 1 and cols.stop >= 3
    with pytest.raises(ValueError, match="x_max > x_min"):
        WorldGrid((1.0, 0.0, 0.0, 1.0), 0.1)
    with pytest.raises(ValueError, match="m_per_cell"):
        WorldGrid((0.0, 1.0, 0.0, 1.0), 0.0)


# --------------------------------------------------------------------------- render_map


def _drive_map(m_per_cell: float = 0.05):
    from visnav.se2 import integrate

    poses = integrate(np.array([[0.1, 0.0, 0.04]] * 12))
    vm = ViewMap(CAM, m_per_cell=m_per_cell)
    for p in poses:
        vm.add(_strip_mask(), p)
    return vm, poses


def _longest_run(mask_rows: np.ndarray) -> int:
    best = 0
    for row in mask_rows:
        d = np.diff(np.r_[0, row.astype(np.int8), 0])
        starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
        if len(starts):
            best = max(best, int((ends - starts).max()))
    return best


def test_render_map_draws_the_track_along_the_poses():
    from visnav.mapping import RENDER_COLORS, render_map

    vm, poses = _drive_map()
    k = 3
    img = render_map(vm, poses, px_per_cell=k, scale_bar_m=1.0)
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    m = vm.m_per_cell
    # The end disc's centre anchors the world -> pixel mapping (x right, y up, k px per cell).
    red = np.all(img[:-44] == RENDER_COLORS["end"], axis=2)
    end_px = np.array(np.nonzero(red))[::-1].mean(axis=1)
    # Track pixels: the track colour, or within the anti-aliased blend of it.
    track = np.abs(img.astype(int) - RENDER_COLORS["track"]).sum(axis=2) < 90
    expect = end_px + (poses[:, :2] - poses[-1, :2]) * np.array([1, -1]) / m * k
    for (u, v) in expect[3:-3]:  # away from the start and end discs
        r, c = int(round(v)), int(round(u))
        assert track[r - 1:r + 2, c - 1:c + 2].any(), (u, v)
    # Cells stay readable: a path cell is white, a seen non-path cell gray, the corner dark.
    x0, x1, _, _ = view_extent(CAM)
    th = poses[-1, 2]
    for side, colour in ((0.0, "path"), (0.6, "seen")):
        ahead = poses[-1, :2] + (x0 + x1) / 2 * np.array([np.cos(th), np.sin(th)]) \
            + side * np.array([-np.sin(th), np.cos(th)])
        values, seen = vm.sample(ahead[None])
        assert seen[0] and values[0] == (colour == "path")
        u, v = np.round(end_px + (ahead - poses[-1, :2]) * np.array([1, -1]) / m * k).astype(int)
        assert tuple(img[v, u]) == RENDER_COLORS[colour]
    assert tuple(img[0, 0]) == RENDER_COLORS["unseen"]
    assert np.all(img == RENDER_COLORS["track"], axis=2).sum() > np.linalg.norm(np.diff(expect, axis=0), axis=1).sum()


@pytest.mark.parametrize("k, bar_m", [(2, 1.0), (4, 0.5), (1, 2.0)])
def test_render_map_scale_bar_matches_its_metres(k, bar_m):
    from visnav.mapping import RENDER_COLORS, render_map

    vm, poses = _drive_map()
    img = render_map(vm, poses, px_per_cell=k, scale_bar_m=bar_m)
    band = np.all(img[-44:] == RENDER_COLORS["ink"], axis=2)
    assert _longest_run(band) == round(bar_m / vm.m_per_cell * k)


def test_render_map_default_scale_bar_is_a_quarter_of_the_width_at_most():
    from visnav.mapping import RENDER_COLORS, render_map, scale_bar_length

    vm, poses = _drive_map(0.02)
    img = render_map(vm, poses, px_per_cell=1)
    bar_px = _longest_run(np.all(img[-44:] == RENDER_COLORS["ink"], axis=2))
    bar_m = bar_px * vm.m_per_cell
    assert bar_m == pytest.approx(scale_bar_length(img.shape[1] * vm.m_per_cell), abs=vm.m_per_cell)
    assert [scale_bar_length(w) for w in (10.0, 4.0, 0.3, 20.0, 3.9)] == [2.0, 1.0, 0.05, 5.0, 0.5]


@pytest.mark.parametrize("poses, match", [(np.zeros((5, 2)), r"poses must have shape \(N, 3\), got \(5, 2\)"),
                                          (np.zeros(3), r"poses must have shape \(N, 3\), got \(3,\)"),
                                          (np.zeros((0, 3)), "at least one"),
                                          (np.full((2, 3), np.nan), "finite")])
def test_render_map_refuses_bad_poses(poses, match):
    from visnav.mapping import render_map

    vm, _ = _drive_map()
    with pytest.raises(ValueError, match=match):
        render_map(vm, poses)


def test_render_map_refuses_an_empty_map_and_a_bar_too_long():
    from visnav.mapping import render_map

    with pytest.raises(ValueError, match="empty"):
        render_map(ViewMap(CAM), np.zeros((1, 3)))
    vm, poses = _drive_map()
    with pytest.raises(ValueError, match="scale_bar_m 100 m"):
        render_map(vm, poses, scale_bar_m=100.0)


def test_weighted_cost_map_is_the_weighted_mean():
    from visnav.geometry import default_camera
    from visnav.mapping import ViewMap, range_weight

    cam = default_camera()
    w = range_weight(cam, 2.0)
    assert w.dtype == np.float32 and w[: cam.height // 3].max() <= w[-1].min()  # far pixels weigh less
    assert w[0, 0] == 0.0 or w[0, 0] < w[-1, 0]
    vm = ViewMap(cam, 0.05, kind="cost")
    ones, zeros = np.ones(cam.shape, np.float32), np.zeros(cam.shape, np.float32)
    vm.add(ones, (0.0, 0.0, 0.0), weight=np.full(cam.shape, 3.0, np.float32))
    vm.add(zeros, (0.0, 0.0, 0.0), weight=np.ones(cam.shape, np.float32))
    v, n = vm.sample_counts(np.array([[2.0, 0.0]]))
    np.testing.assert_allclose(v, [0.75], atol=1e-5)  # (3 * 1 + 1 * 0) / 4 (float32 bilinear warps)
    np.testing.assert_allclose(n, [4.0], atol=1e-5)
    with pytest.raises(ValueError, match="weight is for cost maps only"):
        ViewMap(cam, 0.05).add(ones, (0.0, 0.0, 0.0), weight=ones)
    with pytest.raises(ValueError, match="weight must be finite"):
        vm.add(ones, (0.0, 0.0, 0.0), weight=-ones)


def test_disagreement_is_least_at_the_pose_a_frame_was_seen_from():
    from visnav.geometry import default_camera
    from visnav.mapping import ViewMap

    cam = default_camera()
    mask = np.zeros(cam.shape, np.float32)
    mask[:, : cam.shape[1] // 2] = 1.0
    vm = ViewMap(cam, 0.05, kind="cost")
    vm.add(mask, (0.0, 0.0, 0.0))
    poses = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.05], [0.0, 0.3, 0.0], [90.0, 0.0, 0.0]])
    err, cells = vm.disagreement(mask, poses)
    assert err[0] < 1e-6 and err[1] > err[0] and err[2] > err[0]
    assert cells[0] > 1000 and cells[3] == 0 and np.isnan(err[3])  # nothing in common far away
    assert vm.frames == 1  # nothing was added
    with pytest.raises(ValueError, match="cost map"):
        ViewMap(cam, 0.05).disagreement(mask, poses[0])


def test_render_map_draws_a_plan():
    from visnav.geometry import default_camera
    from visnav.mapping import RENDER_COLORS, ViewMap, render_map

    cam = default_camera()
    vm = ViewMap(cam, 0.05)
    vm.add(np.ones(cam.shape, bool), (0.0, 0.0, 0.0))
    poses = np.array([[0.0, 0.0, 0.0], [0.3, 0.0, 0.0]])
    plain = render_map(vm, poses)
    drawn = render_map(vm, poses, plan_xy=np.array([[0.3, 0.0], [2.0, 0.5], [6.0, 1.0]]))
    orange = np.abs(drawn.astype(int) - RENDER_COLORS["plan"]).sum(axis=2) < 60
    assert orange.sum() > 50 and not (np.abs(plain.astype(int) - RENDER_COLORS["plan"]).sum(axis=2) < 60).any()
    assert drawn.shape[1] > plain.shape[1]  # the canvas grew to hold the plan's end at 6 m
