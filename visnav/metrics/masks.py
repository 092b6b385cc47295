"""Scores of a binary mask against another: SAD (thesis eq 8), confusion counts, IoU, F1, Q.

Every mask argument is a 2-D array; any non-zero value counts as "path" (so boolean masks
and 0 / 255 PNG masks both work). The two masks must have the same shape, otherwise a
``ValueError`` is raised. An optional ``valid`` mask of the same shape restricts the
counts to the pixels where it is true (e.g. to leave out a ground truth's "unlabelled"
pixels).

Empty masks
-----------
No score is ever NaN. A ratio whose denominator is zero is **1.0 when the prediction and
the truth are both empty** (they agree perfectly: nothing to find, nothing found) and
**0.0 otherwise** (e.g. precision of an empty prediction against a non-empty truth,
recall of a non-empty prediction against an empty truth). With this rule
``iou(empty, empty) == f1(empty, empty) == quality(empty, empty) == 1.0``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from visnav._checks import check_mask

__all__ = [
    "Confusion",
    "sad",
    "confusion",
    "iou",
    "precision",
    "recall",
    "f1",
    "quality",
    "mask_scores",
]


@dataclass(frozen=True)
class Confusion:
    """Pixel counts of a predicted mask against a true mask.

    Attributes
    ----------
    tp, fp, fn, tn : int
        True positives (path in both), false positives (path only in the prediction),
        false negatives (path only in the truth) and true negatives (path in neither).
    """

    tp: int
    fp: int
    fn: int
    tn: int

    @property
    def total(self) -> int:
        """Number of pixels counted."""
        return self.tp + self.fp + self.fn + self.tn

    @property
    def both_empty(self) -> bool:
        """True when neither the prediction nor the truth has a path pixel."""
        return self.tp + self.fp + self.fn == 0


def _pair(a: Any, b: Any, names: tuple[str, str]) -> tuple[np.ndarray, np.ndarray]:
    a = check_mask(a, name=names[0])
    b = check_mask(b, name=names[1])
    if a.shape != b.shape:
        raise ValueError(f"{names[0]} and {names[1]} must have the same shape, got {a.shape} and {b.shape}")
    return a, b


def _ratio(num: int, den: int, c: Confusion) -> float:
    if den == 0:
        return 1.0 if c.both_empty else 0.0
    return float(num) / float(den)


def sad(a: Any, b: Any) -> int:
    """Sum of absolute differences of two binary masks: the number of pixels that differ.

    This is the thesis's :math:`E_{SAD} = \\sum_i |X_{k\\text{-means}} - X_{compared}|`
    (eq 8) for masks holding 0 and 1.

    Parameters
    ----------
    a, b : (H, W) array_like
        Binary masks (bool, or any dtype where non-zero means path).

    Returns
    -------
    int
        Count of pixels where exactly one of the masks is path; 0 for identical masks.

    Raises
    ------
    ValueError
        If either mask is not 2-D or the shapes differ.

    Examples
    --------
    >>> sad([[1, 0], [0, 0]], [[1, 1], [0, 1]])
    2
    """
    a, b = _pair(a, b, ("a", "b"))
    return int(np.count_nonzero(a != b))


def confusion(pred: Any, truth: Any, valid: Any | None = None) -> Confusion:
    """Confusion counts of a predicted mask against a true mask.

    Parameters
    ----------
    pred, truth : (H, W) array_like
        Binary masks; non-zero means path.
    valid : (H, W) array_like, optional
        Only pixels where ``valid`` is non-zero are counted (default: all pixels).

    Returns
    -------
    Confusion
        ``tp``, ``fp``, ``fn``, ``tn`` as Python ints.

    Raises
    ------
    ValueError
        If a mask is not 2-D or the shapes differ.
    """
    pred, truth = _pair(pred, truth, ("pred", "truth"))
    if valid is not None:
        valid = check_mask(valid, shape=pred.shape, name="valid")
        pred = pred & valid
        truth = truth & valid
        n = int(np.count_nonzero(valid))
    else:
        n = pred.size
    tp = int(np.count_nonzero(pred & truth))
    p = int(np.count_nonzero(pred))
    t = int(np.count_nonzero(truth))
    fp = p - tp
    fn = t - tp
    return Confusion(tp=tp, fp=fp, fn=fn, tn=n - tp - fp - fn)


def iou(pred: Any, truth: Any, valid: Any | None = None) -> float:
    """Intersection over union, ``TP / (TP + FP + FN)``, in [0, 1]; 1.0 for two empty masks."""
    c = confusion(pred, truth, valid)
    return _ratio(c.tp, c.tp + c.fp + c.fn, c)


def precision(pred: Any, truth: Any, valid: Any | None = None) -> float:
    """Precision, ``TP / (TP + FP)``; an empty prediction scores 1.0 only if the truth is empty."""
    c = confusion(pred, truth, valid)
    return _ratio(c.tp, c.tp + c.fp, c)


def recall(pred: Any, truth: Any, valid: Any | None = None) -> float:
    """Recall, ``TP / (TP + FN)``; an empty truth scores 1.0 only if the prediction is empty."""
    c = confusion(pred, truth, valid)
    return _ratio(c.tp, c.tp + c.fn, c)


def f1(pred: Any, truth: Any, valid: Any | None = None) -> float:
    """F1 score, ``2 TP / (2 TP + FP + FN)``, in [0, 1]; 1.0 for two empty masks."""
    c = confusion(pred, truth, valid)
    return _ratio(2 * c.tp, 2 * c.tp + c.fp + c.fn, c)


def quality(pred: Any, truth: Any, valid: Any | None = None) -> float:
    """Quality ``Q = TP / (TP + FP + FN)`` of road detection (Siogkas & Dermatas).

    Numerically the same ratio as :func:`iou`; kept under its road-detection name
    because that literature reports it as Q alongside precision, recall and F1.
    """
    return iou(pred, truth, valid)


def mask_scores(pred: Any, truth: Any, valid: Any | None = None) -> dict[str, float]:
    """All scores of ``pred`` against ``truth`` at once.

    Returns
    -------
    dict
        ``{"iou", "precision", "recall", "f1", "quality"}`` as floats in [0, 1] and
        ``"sad"`` as the int number of differing (valid) pixels.
    """
    c = confusion(pred, truth, valid)
    return {
        "iou": _ratio(c.tp, c.tp + c.fp + c.fn, c),
        "precision": _ratio(c.tp, c.tp + c.fp, c),
        "recall": _ratio(c.tp, c.tp + c.fn, c),
        "f1": _ratio(2 * c.tp, 2 * c.tp + c.fp + c.fn, c),
        "quality": _ratio(c.tp, c.tp + c.fp + c.fn, c),
        "sad": c.fp + c.fn,
    }
