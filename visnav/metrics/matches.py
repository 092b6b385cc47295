"""Scores of feature matches against known motion: counts, precision, repeatability.

The inputs are plain arrays, so this module does not depend on :mod:`visnav.features`:
``correct`` is the boolean array from :func:`visnav.features.match_correctness`
(one entry per match), and keypoint positions are (N, 2) arrays of ``(x, y)`` pixels.

Zero matches
------------
No score is ever NaN. With no matches the precision is **0.0**: a matcher that returns
nothing has found nothing correct, and a table of pairs then reads "0 matches, 0
correct, precision 0" rather than carrying an undefined value. :class:`MatchScore`
keeps the counts, so a reader can always tell "0 of 0" from "0 of 40".
Repeatability with no keypoints to repeat is likewise 0.0.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from visnav._checks import check_positive

__all__ = [
    "MatchScore",
    "match_precision",
    "match_score",
    "repeatability",
]


def _check_correct(correct: Any) -> np.ndarray:
    arr = np.asarray(correct)
    if arr.ndim != 1:
        raise ValueError(f"correct must be a 1-D array of booleans, got shape {arr.shape}")
    if arr.size and arr.dtype != bool:
        if not np.issubdtype(arr.dtype, np.integer) or not np.isin(arr, (0, 1)).all():
            raise ValueError(f"correct must hold booleans (or 0/1), got dtype {arr.dtype}")
    return arr.astype(bool)


@dataclass(frozen=True)
class MatchScore:
    """How many matches there were and how many agreed with the truth.

    Attributes
    ----------
    n_matches : int
        Matches returned.
    n_correct : int
        Matches within tolerance of the true motion.
    precision : float
        ``n_correct / n_matches``; 0.0 when there are no matches.
    """

    n_matches: int
    n_correct: int
    precision: float

    @property
    def n_wrong(self) -> int:
        """Matches that disagree with the truth."""
        return self.n_matches - self.n_correct

    def as_dict(self) -> dict:
        """The score as a plain dict (for a table row)."""
        return {"matches": self.n_matches, "correct": self.n_correct, "precision": self.precision}


def match_precision(correct: Any) -> float:
    """Fraction of matches that are correct.

    Parameters
    ----------
    correct : (M,) bool array
        One entry per match.

    Returns
    -------
    float in [0, 1]
        0.0 when ``M == 0`` (see the module notes).

    Examples
    --------
    >>> match_precision([True, True, False, True])
    0.75
    >>> match_precision([])
    0.0
    """
    c = _check_correct(correct)
    return float(c.sum() / c.size) if c.size else 0.0


def match_score(correct: Any) -> MatchScore:
    """Counts and precision of a set of matches (see :func:`match_precision`)."""
    c = _check_correct(correct)
    return MatchScore(int(c.size), int(c.sum()), match_precision(c))


def repeatability(
    xy1: Any,
    xy2: Any,
    homography: Any | None = None,
    *,
    tol_px: float = 3.0,
    shape2: tuple[int, int] | None = None,
) -> float:
    """Fraction of image-1 keypoints that image 2 detects again at the true place.

    Parameters
    ----------
    xy1 : (N1, 2) array
        Keypoints ``(x, y)`` of image 1, pixels.
    xy2 : (N2, 2) array
        Keypoints of image 2.
    homography : (3, 3) array, optional
        True mapping of image-1 pixels to image-2 pixels; None = identity.
    tol_px : float
        A keypoint repeats when some image-2 keypoint lies within this distance of its
        mapped position.
    shape2 : (rows, cols), optional
        Size of image 2; image-1 keypoints that map outside it are not counted.

    Returns
    -------
    float in [0, 1]
        0.0 when no image-1 keypoint maps into image 2.
    """
    from scipy.spatial import cKDTree

    tol_px = check_positive(tol_px, "tol_px")
    p1 = np.asarray(xy1, np.float64).reshape(-1, 2) if np.size(xy1) else np.zeros((0, 2))
    p2 = np.asarray(xy2, np.float64).reshape(-1, 2) if np.size(xy2) else np.zeros((0, 2))
    h = np.eye(3) if homography is None else np.asarray(homography, np.float64)
    if h.shape != (3, 3) or not np.all(np.isfinite(h)):
        raise ValueError(f"homography must be a finite (3, 3) array, got shape {h.shape}")
    w = p1 @ h[2, :2] + h[2, 2]
    ok = w > 1e-12
    mapped = (p1[ok] @ h[:2, :2].T + h[:2, 2]) / w[ok, None]
    if shape2 is not None:
        rows, cols = int(shape2[0]), int(shape2[1])
        inside = ((mapped[:, 0] >= -0.5) & (mapped[:, 0] <= cols - 0.5)
                  & (mapped[:, 1] >= -0.5) & (mapped[:, 1] <= rows - 0.5))
        mapped = mapped[inside]
    if mapped.shape[0] == 0:
        return 0.0
    if p2.shape[0] == 0:
        return 0.0
    dist, _ = cKDTree(p2).query(mapped, k=1)
    return float(np.mean(dist <= tol_px))
