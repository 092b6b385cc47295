"""Tests of visnav.metrics.masks: SAD, confusion counts and the ratio scores."""

from __future__ import annotations

import numpy as np
import pytest

from visnav import metrics
from visnav.metrics import masks as m

A = np.array([[1, 1, 0, 0],
              [1, 0, 0, 0]], dtype=bool)
B = np.array([[1, 0, 1, 0],
              [1, 0, 0, 1]], dtype=bool)
# TP = 2 (0,0),(1,0); FP (A only) = 1 (0,1); FN (B only) = 2 (0,2),(1,3); TN = 3


def test_exported_from_metrics_package():
    assert metrics.sad is m.sad and metrics.iou is m.iou and metrics.quality is m.quality


def test_sad_counts_differing_pixels():
    assert m.sad(A, B) == 3
    assert m.sad(A, A) == 0
    assert m.sad(A, ~A) == A.size
    assert isinstance(m.sad(A, B), int)


def test_sad_accepts_0_255_masks():
    assert m.sad(A.astype(np.uint8) * 255, B) == 3


def test_confusion_known_counts():
    c = m.confusion(A, B)
    assert (c.tp, c.fp, c.fn, c.tn) == (2, 1, 2, 3)
    assert c.total == A.size


def test_confusion_valid_restricts_counts():
    valid = np.ones_like(A)
    valid[:, 3] = False
    c = m.confusion(A, B, valid)
    assert (c.tp, c.fp, c.fn, c.tn) == (2, 1, 1, 2)


def test_scores_known_values():
    assert m.iou(A, B) == pytest.approx(2 / 5)
    assert m.precision(A, B) == pytest.approx(2 / 3)
    assert m.recall(A, B) == pytest.approx(2 / 4)
    assert m.f1(A, B) == pytest.approx(4 / 7)
    assert m.quality(A, B) == pytest.approx(2 / 5)


def test_mask_scores_matches_single_functions():
    s = m.mask_scores(A, B)
    assert s["iou"] == m.iou(A, B) and s["f1"] == m.f1(A, B)
    assert s["sad"] == m.sad(A, B)


def test_empty_masks_have_defined_scores():
    z = np.zeros((3, 3), bool)
    o = np.ones((3, 3), bool)
    for fn in (m.iou, m.precision, m.recall, m.f1, m.quality):
        assert fn(z, z) == 1.0
    assert m.iou(z, o) == 0.0 and m.f1(o, z) == 0.0
    assert m.precision(z, o) == 0.0  # nothing predicted, something to find
    assert m.recall(o, z) == 0.0  # something predicted, nothing to find
    assert m.precision(o, z) == 0.0 and m.recall(z, o) == 0.0
    s = m.mask_scores(z, o)
    assert all(np.isfinite(v) for v in s.values())


def test_valid_all_false_counts_as_both_empty():
    v = np.zeros_like(A)
    assert m.iou(A, B, v) == 1.0
    assert m.confusion(A, B, v).total == 0


def test_error_shape_mismatch():
    with pytest.raises(ValueError, match="same shape"):
        m.sad(np.zeros((2, 3)), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="same shape"):
        m.iou(np.zeros((2, 3)), np.zeros((2, 4)))


def test_error_not_2d():
    with pytest.raises(ValueError, match="pred must be a 2-D array"):
        m.iou(np.zeros((2, 3, 3)), np.zeros((2, 3)))


def test_error_valid_shape():
    with pytest.raises(ValueError, match="valid must have shape"):
        m.confusion(A, B, np.ones((1, 4)))
