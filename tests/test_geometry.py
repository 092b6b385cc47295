"""Tests of visnav.geometry: camera model, homographies, fitting, top-down warp."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from visnav import geometry as g

CAM = g.default_camera()


# --------------------------------------------------------------------------- camera


def test_default_camera_sees_ground_about_a_metre_ahead_and_the_horizon():
    assert CAM.shape == (240, 320)
    assert CAM.fx == pytest.approx(160 / math.tan(math.radians(30)))
    near = g.image_to_ground(CAM, [CAM.cx, 239.0])
    assert 0.9 < near[0] < 1.2 and abs(near[1]) < 1e-9
    hz = g.horizon_row(CAM)
    assert 0 < hz < 40
    # Known value: cy - f tan(20 deg)
    assert hz == pytest.approx(119.5 - CAM.fy * math.tan(math.radians(20)))


def test_camera_json_round_trip(tmp_path):
    p = tmp_path / "camera.json"
    p.write_text(json.dumps(CAM.to_dict()))
    assert g.Camera.from_json(p) == CAM
    assert set(CAM.to_dict()) == {"fx", "fy", "cx", "cy", "height_m", "pitch_deg", "width", "height"}


def test_camera_from_json_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        g.Camera.from_json(tmp_path / "nope.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        g.Camera.from_json(bad)
    bad.write_text(json.dumps({"fx": 1.0}))
    with pytest.raises(ValueError, match="missing key 'fy'"):
        g.Camera.from_json(bad)


@pytest.mark.parametrize("kwargs, match", [
    ({"fx": -1.0}, "fx"),
    ({"height_m": 0.0}, "height_m"),
    ({"pitch_deg": 95.0}, "pitch_deg"),
    ({"width": 0}, "width"),
])
def test_camera_rejects_bad_values(kwargs, match):
    d = CAM.to_dict() | kwargs
    with pytest.raises(ValueError, match=match):
        g.Camera(**d)


def test_point_on_ground_projects_where_the_pinhole_model_says():
    # Ground point 3 m ahead, 0.5 m left; camera 1 m up pitched 20 deg down.
    X, Y = 3.0, 0.5
    p = math.radians(CAM.pitch_deg)
    # Camera coordinates (right, down, forward) of the point relative to the optical centre.
    dx, dz = X, -CAM.height_m
    forward = dx * math.cos(p) - dz * math.sin(p)
    down = -dx * math.sin(p) - dz * math.cos(p)
    right = -Y
    u = CAM.fx * right / forward + CAM.cx
    v = CAM.fy * down / forward + CAM.cy
    np.testing.assert_allclose(g.ground_to_image(CAM, [X, Y]), [u, v], atol=1e-9)
    assert u < CAM.cx  # left of the robot is left in the image


def test_homography_round_trips():
    rng = np.random.default_rng(0)
    uv = np.column_stack([rng.uniform(0, 319, 200), rng.uniform(30, 239, 200)])
    xy = g.image_to_ground(CAM, uv)
    np.testing.assert_allclose(g.ground_to_image(CAM, xy), uv, atol=1e-8)
    H, Hi = g.ground_homography(CAM), g.image_homography(CAM)
    M = H @ Hi
    np.testing.assert_allclose(M / M[2, 2], np.eye(3), atol=1e-12)
    assert H[2, 2] == pytest.approx(1.0)  # the thesis's form: bottom-right entry 1


def test_image_to_ground_rejects_sky_pixels_unless_asked():
    with pytest.raises(ValueError, match="above the horizon"):
        g.image_to_ground(CAM, [[100.0, 5.0]])
    out = g.image_to_ground(CAM, [[100.0, 5.0], [100.0, 200.0]], above_horizon="nan")
    assert np.isnan(out[0]).all() and np.isfinite(out[1]).all()


def test_ground_to_image_rejects_points_behind():
    with pytest.raises(ValueError, match="behind the camera"):
        g.ground_to_image(CAM, [[-5.0, 0.0]])


def test_points_shape_error():
    with pytest.raises(ValueError, match=r"shape \(N, 2\)"):
        g.image_to_ground(CAM, np.zeros((4, 3)))


# --------------------------------------------------------------------------- fitting


def _correspondences(n=120, seed=1):
    rng = np.random.default_rng(seed)
    uv = np.column_stack([rng.uniform(0, 319, n), rng.uniform(40, 239, n)])
    return uv, g.image_to_ground(CAM, uv)


def test_fit_lsq_recovers_exact_homography():
    uv, xy = _correspondences()
    fit = g.fit_homography(uv, xy, method="lsq")
    np.testing.assert_allclose(fit.H, g.ground_homography(CAM), atol=1e-9)
    assert fit.rms < 1e-9 and fit.inliers.all() and fit.iterations == 0


def test_fit_ransac_recovers_homography_with_30_percent_outliers():
    uv, xy = _correspondences(n=150, seed=2)
    rng = np.random.default_rng(3)
    bad = rng.random(len(uv)) < 0.3
    noisy = xy + rng.normal(0, 0.002, xy.shape)  # 2 mm noise on the inliers
    noisy[bad] += rng.uniform(-2, 2, (bad.sum(), 2))
    fit = g.fit_homography(uv, noisy, method="ransac", threshold=0.01, rng=0)
    assert np.array_equal(fit.inliers, ~bad)
    test_uv = np.array([[160.0, 239.0], [20.0, 120.0], [300.0, 60.0]])
    got, _ = g.apply_homography(fit.H, test_uv)
    np.testing.assert_allclose(got, g.image_to_ground(CAM, test_uv), atol=0.02)
    # LSQ on the same data is pulled away by the outliers.
    lsq, _ = g.apply_homography(g.fit_homography(uv, noisy).H, test_uv)
    assert np.abs(lsq - g.image_to_ground(CAM, test_uv)).max() > 0.05
    # OpenCV agrees on the model.
    Hcv, _ = cv2.findHomography(uv, noisy, cv2.RANSAC, 0.01)
    cv_pts, _ = g.apply_homography(Hcv, test_uv)
    np.testing.assert_allclose(got, cv_pts, atol=0.02)


def test_fit_ransac_is_deterministic_given_rng():
    uv, xy = _correspondences(n=60, seed=4)
    xy[:15] += 1.0
    a = g.fit_homography(uv, xy, method="ransac", threshold=0.01, rng=5)
    b = g.fit_homography(uv, xy, method="ransac", threshold=0.01, rng=5)
    assert np.array_equal(a.H, b.H) and np.array_equal(a.inliers, b.inliers)


def test_fit_homography_errors():
    uv, xy = _correspondences(n=10)
    with pytest.raises(ValueError, match="at least 4"):
        g.fit_homography(uv[:3], xy[:3])
    with pytest.raises(ValueError, match="same shape"):
        g.fit_homography(uv, xy[:5])
    with pytest.raises(ValueError, match="method"):
        g.fit_homography(uv, xy, method="magic")
    with pytest.raises(ValueError, match="finite"):
        g.fit_homography(np.full((5, 2), np.nan), np.zeros((5, 2)))
    with pytest.raises(ValueError, match="threshold"):
        g.fit_homography(uv, xy, method="ransac", threshold=-1)


# --------------------------------------------------------------------------- top-down


def test_ground_grid_cells_round_trip():
    grid = g.GroundGrid((0.0, 4.0, -2.0, 2.0), 0.05)
    assert grid.shape == (80, 80)
    xy = np.array([[3.975, 1.975], [0.025, -1.975]])
    np.testing.assert_allclose(grid.to_cell(xy), [[0, 0], [79, 79]], atol=1e-9)
    np.testing.assert_allclose(grid.to_ground(grid.to_cell(xy)), xy)
    with pytest.raises(ValueError, match="x_max > x_min"):
        g.GroundGrid((1.0, 0.0, 0.0, 1.0), 0.1)


def test_warp_to_ground_places_a_ground_square_where_it_is():
    # Paint the image pixels that see the ground square x in [2, 3], y in [-0.5, 0.5].
    H, W = CAM.shape
    u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    below = v > g.horizon_row(CAM) + 1
    xy = g.image_to_ground(CAM, np.column_stack([u[below], v[below]]))
    inside = (xy[:, 0] >= 2) & (xy[:, 0] <= 3) & (np.abs(xy[:, 1]) <= 0.5)
    mask = np.zeros((H, W), bool)
    mask[below] = inside
    out = g.warp_to_ground(mask, CAM, extent_m=(0.0, 6.0, -3.0, 3.0), m_per_cell=0.05)
    assert out.data.dtype == bool and out.data.shape == (120, 120)
    cx, cy = out.grid.centres()
    truth = (cx >= 2) & (cx <= 3) & (np.abs(cy) <= 0.5)
    agree = (out.data == truth)[out.valid].mean()
    assert agree > 0.99
    assert out.data.sum() == pytest.approx(truth.sum(), rel=0.1)
    # Cells behind the camera's footprint (x < 1 m) cannot be seen.
    assert not out.valid[cx < 1.0].any()


def test_warp_to_ground_linear_for_float_and_shape_check():
    cost = np.linspace(0, 1, 240 * 320, dtype=np.float32).reshape(240, 320)
    out = g.warp_to_ground(cost, CAM, m_per_cell=0.1)
    assert out.data.dtype == np.float32
    assert out.data[out.valid].min() >= 0 and out.data[out.valid].max() <= 1
    assert (out.data[~out.valid] == 0).all()
    with pytest.raises(ValueError, match="match the camera"):
        g.warp_to_ground(np.zeros((10, 10)), CAM)


def test_ground_grid_lateral_widens_the_view():
    narrow = g.ground_grid(CAM)
    wide = g.ground_grid(CAM, lateral=1.0)
    assert wide.extent_m[:2] == narrow.extent_m[:2]
    assert wide.extent_m[3] > 2 * narrow.extent_m[3]


def test_ground_grid_error_lateral():
    with pytest.raises(ValueError, match="lateral must be in"):
        g.ground_grid(CAM, lateral=1.5)


# --------------------------------------------------------------------------- properties

@settings(max_examples=60, deadline=None)
@given(st.floats(0, 319), st.floats(25, 239))
def test_pixel_ground_pixel_round_trip(u, v):
    xy = g.image_to_ground(CAM, [u, v])
    np.testing.assert_allclose(g.ground_to_image(CAM, xy), [u, v], atol=1e-7)
