"""Tests of visnav.se2 against an independent oracle: 3x3 homogeneous matrices."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from visnav import se2

POSES = np.array([[1.0, 2.0, 0.5], [-3.0, 0.5, -2.9], [0.0, 0.0, 3.1], [10.0, -4.0, 1.2]])


# The oracle: a pose is the matrix [[R, t], [0, 1]]; composition is the matrix product,
# the inverse is the matrix inverse, and the angle comes back through atan2 of R.
def _mat(p) -> np.ndarray:
    x, y, t = p
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, x], [s, c, y], [0.0, 0.0, 1.0]])


def _pose(m: np.ndarray) -> np.ndarray:
    return np.array([m[0, 2], m[1, 2], math.atan2(m[1, 0], m[0, 0])])


def _assert_same_pose(got, want) -> None:
    got, want = np.asarray(got), np.asarray(want)
    np.testing.assert_allclose(got[..., :2], want[..., :2], atol=1e-9)
    # Compare headings on the circle: atan2 returns (-pi, pi], wrap_angle [-pi, pi).
    dt = np.angle(np.exp(1j * (got[..., 2] - want[..., 2])))
    np.testing.assert_allclose(dt, 0.0, atol=1e-9)


_coord = st.floats(-50, 50, allow_nan=False)
_angle = st.floats(-10.0, 10.0, allow_nan=False)
_pose_st = st.tuples(_coord, _coord, _angle)


@settings(max_examples=80, deadline=None)
@given(_pose_st, _pose_st)
def test_compose_relative_inverse_match_homogeneous_matrices(a, b):
    A, B = _mat(a), _mat(b)
    _assert_same_pose(se2.compose(a, b), _pose(A @ B))
    _assert_same_pose(se2.inverse(a), _pose(np.linalg.inv(A)))
    _assert_same_pose(se2.relative(a, b), _pose(np.linalg.inv(A) @ B))
    xy = np.array([b[0], b[1], 1.0])
    np.testing.assert_allclose(se2.transform_points(a, b[:2]), (A @ xy)[:2], atol=1e-9)
    # Angles come out wrapped.
    for out in (se2.compose(a, b), se2.inverse(a), se2.relative(a, b)):
        assert -math.pi <= out[2] < math.pi


@settings(max_examples=40, deadline=None)
@given(st.lists(_pose_st, min_size=1, max_size=12), _pose_st)
def test_integrate_matches_chained_matrix_products(incs, start):
    traj = se2.integrate(np.array(incs), start=start)
    m = _mat(start)
    want = [_pose(m)]
    for u in incs:
        m = m @ _mat(u)
        want.append(_pose(m))
    _assert_same_pose(traj, np.array(want))


def test_unchecked_core_broadcasts_like_the_checked_functions():
    # (P, 3) particles against one increment, and (P, L, 3) against (L, 3).
    u = np.array([0.3, -0.1, 0.2])
    got = se2.compose_unchecked(POSES, u)
    for p, g in zip(POSES, got):
        _assert_same_pose(g, _pose(_mat(p) @ _mat(u)))
    stack = np.broadcast_to(POSES[:, None, :], (4, 3, 3))
    rel = se2.relative_unchecked(stack, POSES[:3])
    assert rel.shape == (4, 3, 3)
    _assert_same_pose(rel[1, 2], _pose(np.linalg.inv(_mat(POSES[1])) @ _mat(POSES[2])))
    np.testing.assert_array_equal(se2.compose(POSES, u), got)
    np.testing.assert_array_equal(se2.inverse_unchecked(POSES), se2.inverse(POSES))
    pts = np.array([[1.0, 0.5], [-2.0, 3.0], [0.0, 0.0], [4.0, 1.0]])
    np.testing.assert_array_equal(se2.transform_points_unchecked(POSES, pts), se2.transform_points(POSES, pts))


def test_known_values_and_identities():
    # Facing +y (theta = 90 deg), a point 1 m ahead lies at +y in the world.
    np.testing.assert_allclose(se2.transform_points([0, 0, math.pi / 2], [1.0, 0.0]), [0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(se2.relative([1, 1, 0], [2, 1, 0.3]), [1, 0, 0.3], atol=1e-12)
    np.testing.assert_allclose(se2.compose(POSES, se2.inverse(POSES)), 0, atol=1e-12)
    np.testing.assert_allclose(se2.integrate(np.tile([1.0, 0.0, math.pi / 2], (4, 1)))[:, :2],
                               [[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]], atol=1e-12)
    rel = se2.relative(POSES[:-1], POSES[1:])
    np.testing.assert_allclose(se2.integrate(rel, start=POSES[0]), POSES, atol=1e-9)


def test_wrap_angle_one_type_for_scalars_and_arrays():
    w = se2.wrap_angle(3 * math.pi / 2)
    assert isinstance(w, float) and w == pytest.approx(-math.pi / 2)
    assert se2.wrap_angle(math.pi) == pytest.approx(-math.pi)
    arr = se2.wrap_angle(np.array([[7.0, -7.0]]))
    assert arr.shape == (1, 2) and arr.dtype == np.float64
    np.testing.assert_allclose(arr, [[7.0 - 2 * math.pi, -7.0 + 2 * math.pi]])


def test_errors_say_what_arrived():
    with pytest.raises(ValueError, match=r"a must be a pose .* got shape \(2,\)"):
        se2.compose(np.zeros(2), np.zeros(3))
    with pytest.raises(ValueError, match="same length"):
        se2.compose(np.zeros((2, 3)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="finite"):
        se2.inverse([0, np.nan, 0])
    with pytest.raises(ValueError, match="one per point"):
        se2.transform_points(POSES, np.zeros((3, 2)))
    with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
        se2.integrate(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="single pose"):
        se2.integrate(np.zeros((2, 3)), start=np.zeros((2, 3)))
