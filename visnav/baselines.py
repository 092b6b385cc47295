"""Colour-stage baselines: the best plain numpy and OpenCV versions a user would write.

The colour experiment (notebook 01) and ``visnav bench color`` time :mod:`visnav.color`
against these, and ``tests/test_bench_baselines.py`` checks that they give the same
output:

- **numpy + lookup tables** (:func:`numpy_l2`, :func:`numpy_log_chroma`,
  :func:`numpy_equalize`, :func:`numpy_stage`): float32 throughout, every per-level
  function (floor, square, logarithm) taken from a 256-entry table indexed by the uint8
  frame, the equalisation by ``bincount`` + ``cumsum``;
- **OpenCV** (:func:`opencv_l2`, :func:`opencv_log_chroma`, :func:`opencv_stage`):
  ``cv2.LUT``, ``cv2.multiply`` / ``transform`` / ``sqrt`` / ``divide`` on float32,
  ``cv2.calcHist`` for the equalisation histogram.

Tolerances: L2 components and log-chromaticity agree to 1e-5 (float32 rounding); the
equalised image agrees to one grey level (a value on a quantisation boundary may fall in
the neighbouring bin).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from visnav import color

__all__ = [
    "numpy_grayscale",
    "numpy_l2",
    "numpy_log_chroma",
    "numpy_equalize",
    "numpy_stage",
    "opencv_l2",
    "opencv_log_chroma",
    "opencv_equalize",
    "opencv_stage",
]

THETA = color.THESIS_THETA_DEG

# The tables a user would build once: floored levels, their squares and logarithms.
_LEVELS = np.maximum(np.arange(256, dtype=np.float64), 0.5)
_FLOOR32 = (_LEVELS / 255.0).astype(np.float32)
_SQUARE32 = (_LEVELS / 255.0).astype(np.float32) ** 2
_LN64 = np.log(_LEVELS / 255.0)


def _chroma_tables(theta_deg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = math.radians(theta_deg)
    c, s = math.cos(t), math.sin(t)
    # inv = c ln r + s ln b - (c + s) ln g, one table per channel
    return tuple((w * _LN64).astype(np.float32) for w in (c, -(c + s), s))


# ------------------------------------------------------------------ numpy + tables


def numpy_l2(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) float32 L2-normalised uint8 frame, numpy with lookup tables."""
    sq = _SQUARE32[rgb[..., 0]] + _SQUARE32[rgb[..., 1]] + _SQUARE32[rgb[..., 2]]
    inv = 1.0 / np.sqrt(sq)
    return _FLOOR32[rgb] * inv[..., None]


def numpy_log_chroma(rgb: np.ndarray, theta_deg: float = THETA) -> np.ndarray:
    """(H, W) float32 log-chroma projection (eq 2) of a uint8 frame, one table per channel."""
    lr, lg, lb = _chroma_tables(theta_deg)
    return lr[rgb[..., 0]] + lg[rgb[..., 1]] + lb[rgb[..., 2]]


_LUMA_TABLES = tuple((w * np.arange(256) / 255.0).astype(np.float32) for w in (0.299, 0.587, 0.114))


def numpy_grayscale(rgb: np.ndarray) -> np.ndarray:
    """(H, W) float32 BT.601 luma in [0, 1] of a uint8 frame, one table per channel."""
    return _LUMA_TABLES[0][rgb[..., 0]] + _LUMA_TABLES[1][rgb[..., 1]] + _LUMA_TABLES[2][rgb[..., 2]]


def _equalization_lut(hist: np.ndarray, total: int) -> np.ndarray:
    """OpenCV's equalisation rule over ``len(hist)`` levels (see ``visnav.color.equalize``)."""
    cdf = np.cumsum(hist)
    first = cdf[np.flatnonzero(hist)[0]]
    if first == total:
        return np.zeros(len(hist), np.uint8)
    return np.clip(np.floor((cdf - first) * (255.0 / (total - first)) + 0.5), 0, 255).astype(np.uint8)


def _quantise(inv: np.ndarray, lo: float, hi: float, levels: int) -> np.ndarray:
    a = np.float32((levels - 1) / (hi - lo))
    q = (inv * a + (np.float32(0.5) - np.float32(lo) * a)).astype(np.int32)
    return np.clip(q, 0, levels - 1, out=q)


def numpy_equalize(inv: np.ndarray, levels: int = color.EQUALIZE_LEVELS) -> np.ndarray:
    """(H, W) uint8 histogram equalisation of a float32 image over ``levels`` bins of its range."""
    lo, hi = float(inv.min()), float(inv.max())
    if hi - lo <= 1e-6:
        return np.zeros(inv.shape, np.uint8)
    q = _quantise(inv, lo, hi, levels)
    return _equalization_lut(np.bincount(q.ravel(), minlength=levels), q.size)[q]


def numpy_stage(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(L2, log-chroma, invariant image) of a uint8 frame, numpy with lookup tables."""
    inv = numpy_log_chroma(rgb)
    return numpy_l2(rgb), inv, numpy_equalize(inv)


# ------------------------------------------------------------------ OpenCV

_ONES3 = np.ones((1, 3), np.float32)
_FLOOR_LUT = np.repeat(_FLOOR32.reshape(1, 256, 1), 3, axis=2)


def opencv_l2(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) float32 L2-normalised uint8 frame with OpenCV's float32 kernels."""
    f = cv2.LUT(rgb, _FLOOR_LUT)
    inv = cv2.divide(1.0, cv2.sqrt(cv2.transform(cv2.multiply(f, f), _ONES3)))
    return cv2.multiply(f, cv2.merge([inv, inv, inv]))


def opencv_log_chroma(rgb: np.ndarray, theta_deg: float = THETA) -> np.ndarray:
    """(H, W) float32 log-chroma projection with ``cv2.LUT`` + ``cv2.transform``."""
    lut = np.stack(_chroma_tables(theta_deg), axis=-1).reshape(1, 256, 3)
    return cv2.transform(cv2.LUT(rgb, lut), _ONES3).reshape(rgb.shape[:2])


def opencv_equalize(inv: np.ndarray, levels: int = color.EQUALIZE_LEVELS) -> np.ndarray:
    """(H, W) uint8 equalisation with ``cv2.minMaxLoc`` and ``cv2.calcHist``."""
    lo, hi, _, _ = cv2.minMaxLoc(inv)
    if hi - lo <= 1e-6:
        return np.zeros(inv.shape, np.uint8)
    q = _quantise(inv, lo, hi, levels)
    hist = cv2.calcHist([q.astype(np.float32)], [0], None, [levels], [0, levels]).ravel().astype(np.int64)
    return _equalization_lut(hist, q.size)[q]


def opencv_stage(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(L2, log-chroma, invariant image) of a uint8 frame with OpenCV."""
    inv = opencv_log_chroma(rgb)
    return opencv_l2(rgb), inv, opencv_equalize(inv)
