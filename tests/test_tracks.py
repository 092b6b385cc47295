"""Tests of the keypoint tracker in visnav.features against independent references:
OpenCV's brute-force matcher for the forward-backward check, scipy's connected
components for the chaining."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from visnav import features as F


def _keypoints(desc: np.ndarray) -> F.Keypoints:
    n = len(desc)
    xy = np.zeros((n, 2), np.float32)
    return F.Keypoints(xy, np.ones(n, np.float32), np.zeros(n, np.float32), np.ones(n, np.float32),
                       desc.astype(np.float32))


def _frames(rng, T=5, n=40, dim=16, noise=0.08):
    """Descriptors of a shared set of points, each frame a noisy, shuffled, partial view."""
    base = rng.normal(size=(n, dim))
    out = []
    for _ in range(T):
        keep = rng.permutation(n)[: int(0.8 * n)]
        d = base[keep] + noise * rng.normal(size=(len(keep), dim))
        out.append(_keypoints(np.vstack([d, rng.normal(size=(5, dim))])))  # plus clutter
    return out


def _opencv_forward_backward(a: F.Keypoints, b: F.Keypoints, ratio: float) -> set[tuple[int, int]]:
    bf = cv2.BFMatcher(cv2.NORM_L2)
    fwd = bf.knnMatch(a.descriptors, b.descriptors, k=2)
    back = {m[0].queryIdx: m[0].trainIdx for m in bf.knnMatch(b.descriptors, a.descriptors, k=1)}
    return {(m.queryIdx, m.trainIdx) for m, n in fwd
            if m.distance < ratio * n.distance and back[m.trainIdx] == m.queryIdx}


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_match_consecutive_equals_opencv_ratio_and_cross_check(seed):
    kps = _frames(np.random.default_rng(seed))
    got = F.match_consecutive(kps, ratio=0.8)
    assert len(got) == len(kps) - 1
    for t, m in enumerate(got):
        want = _opencv_forward_backward(kps[t], kps[t + 1], 0.8)
        assert len(want) > 10
        assert {tuple(p) for p in m.pairs.tolist()} == want


def _components(pairs, sizes):
    """Reference: tracks are the connected components of the match graph."""
    offs = np.concatenate([[0], np.cumsum(sizes)])
    rows = np.concatenate([offs[t] + np.asarray(p, int).reshape(-1, 2)[:, 0] for t, p in enumerate(pairs)] or [[]])
    cols = np.concatenate([offs[t + 1] + np.asarray(p, int).reshape(-1, 2)[:, 1] for t, p in enumerate(pairs)] or [[]])
    g = coo_matrix((np.ones(len(rows)), (rows.astype(int), cols.astype(int))), shape=(offs[-1], offs[-1]))
    _, label = connected_components(g, directed=False)
    return label, offs


@pytest.mark.parametrize("min_length", [1, 2, 3])
def test_chain_tracks_equals_connected_components(min_length):
    rng = np.random.default_rng(min_length)
    sizes = [int(s) for s in rng.integers(5, 30, 8)]
    pairs = []
    for t in range(len(sizes) - 1):
        k = int(rng.integers(0, min(sizes[t], sizes[t + 1])))
        pairs.append(np.stack([rng.permutation(sizes[t])[:k], rng.permutation(sizes[t + 1])[:k]], 1))
    ids = F.chain_tracks(pairs, sizes, min_length=min_length)
    label, offs = _components(pairs, sizes)
    flat = np.concatenate(ids)
    comp_size = np.bincount(label)
    # Same partition: keypoints share an id exactly when they share a component, and a
    # keypoint is dropped exactly when its component is shorter than min_length.
    # (a keypoint matched in no pair is in no track).
    np.testing.assert_array_equal(flat < 0, comp_size[label] < max(min_length, 2))
    kept = flat >= 0
    for a in np.unique(flat[kept]):
        assert len(np.unique(label[flat == a])) == 1
    assert len(np.unique(flat[kept])) == len(np.unique(label[kept]))
    # Ids are 0..N-1 in the order the tracks start (frame by frame).
    frame = np.searchsorted(offs, np.arange(len(flat)), side="right") - 1
    firsts = [frame[flat == a].min() for a in range(flat.max(initial=-1) + 1)]
    assert firsts == sorted(firsts)


def test_track_of_a_point_seen_in_every_frame():
    sizes = [3, 3, 3]
    ids = F.chain_tracks([np.array([[0, 2], [1, 0]]), np.array([[2, 1]])], sizes)
    assert [tr.tolist() for tr in ids] == [[0, 1, -1], [1, -1, 0], [-1, 0, -1]]
    ids = F.chain_tracks([np.array([[0, 2], [1, 0]]), np.array([[2, 1]])], sizes, min_length=3)
    assert [tr.tolist() for tr in ids] == [[0, -1, -1], [-1, -1, 0], [-1, 0, -1]]


def test_tracker_errors():
    with pytest.raises(ValueError, match="one entry per consecutive frame pair"):
        F.chain_tracks([], [3, 3])
    with pytest.raises(ValueError, match="one-to-one"):
        F.chain_tracks([np.array([[0, 1], [1, 1]])], [2, 2])
    with pytest.raises(ValueError, match="outside frames"):
        F.chain_tracks([np.array([[0, 5]])], [2, 2])
    with pytest.raises(ValueError, match="at least one frame"):
        F.match_consecutive([])
