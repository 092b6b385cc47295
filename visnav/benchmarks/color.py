"""Color stage benchmarks: each model at 240x320 beside plain float64 numpy formulas."""

from __future__ import annotations

import math

import numpy as np

from visnav import color
from visnav.bench import Case

THETA = color.THESIS_THETA_DEG


def _frame(quick: bool) -> np.ndarray:
    # A real-looking frame is not needed for timing: every pixel costs the same.
    rows, cols = (60, 80) if quick else (240, 320)
    return np.random.default_rng(0).integers(0, 256, (rows, cols, 3), dtype=np.uint8)


# Plain float64 numpy versions of the same formulas: the same-run baseline.
def numpy_l2(rgb: np.ndarray) -> np.ndarray:
    f = np.maximum(rgb.astype(np.float64), 0.5)
    return f / np.sqrt((f * f).sum(axis=-1, keepdims=True))


def numpy_log_chroma(rgb: np.ndarray, theta_deg: float = THETA) -> np.ndarray:
    f = np.log(np.maximum(rgb.astype(np.float64), 0.5) / 255.0)
    t = math.radians(theta_deg)
    return math.cos(t) * (f[..., 0] - f[..., 1]) + math.sin(t) * (f[..., 2] - f[..., 1])


def numpy_equalize_exp(inv: np.ndarray, levels: int = color.EQUALIZE_LEVELS) -> np.ndarray:
    e = np.exp(inv)
    # Equalisation is rank-based: bin exp's values by their logarithm, as visnav.color does.
    le = np.log(e)
    lo, hi = le.min(), le.max()
    q = np.clip(np.round((le - lo) * ((levels - 1) / (hi - lo))), 0, levels - 1).astype(np.int64)
    hist = np.bincount(q.ravel(), minlength=levels)
    cdf = np.cumsum(hist)
    first = cdf[np.nonzero(hist)[0][0]]
    lut = np.clip(np.round((cdf - first) * 255.0 / (q.size - first)), 0, 255).astype(np.uint8)
    return lut[q]


def numpy_stage(rgb: np.ndarray) -> tuple:
    inv = numpy_log_chroma(rgb)
    return numpy_l2(rgb), inv, numpy_equalize_exp(inv)


def cases(quick: bool = False) -> list[Case]:
    rgb = _frame(quick)
    buffers = color.color_stage(rgb)
    base = "float64 numpy"
    return [
        Case("color", "l2_normalize", lambda: color.l2_normalize(rgb), lambda: numpy_l2(rgb), base),
        Case("color", "log_chroma", lambda: color.log_chroma(rgb), lambda: numpy_log_chroma(rgb), base),
        Case("color", "invariant_image (exp + equalise)", lambda: color.invariant_image(rgb),
             lambda: numpy_equalize_exp(numpy_log_chroma(rgb)), base),
        Case("color", "grayscale", lambda: color.grayscale(rgb),
             lambda: rgb.astype(np.float64) @ np.array([0.299, 0.587, 0.114]) / 255.0, base),
        Case("color", "color stage (L2 + log-chroma + exp + equalise)", lambda: color.color_stage(rgb),
             lambda: numpy_stage(rgb), base),
        Case("color", "color stage, buffers reused frame to frame", lambda: color.color_stage(rgb, out=buffers),
             lambda: numpy_stage(rgb), base,
             target_ms=None if quick else 0.3, target_speedup=None if quick else 10.0),
    ]
