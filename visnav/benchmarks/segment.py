"""Path detection benchmarks at 240x320: each detector beside a same-run baseline.

The thesis detector (target <= 2 ms per frame) is timed beside a naive float64 numpy
version of the same procedure written here (float images, numpy band tests, SciPy
labelling). The other detectors are timed beside the thesis detector, and the cost map
beside a float64 SciPy Gaussian filter.
"""

from __future__ import annotations

import math

import numpy as np

from visnav import segment
from visnav.bench import Case
from visnav.color import THESIS_THETA_DEG


def _frame(quick: bool) -> np.ndarray:
    """A real road frame (CamVid, with cast shadows) at the working size; labelling cost
    depends on content, so random pixels would not do. Quick mode: a small synthetic frame."""
    from visnav.image import resize_to_working

    if quick:
        rng = np.random.default_rng(0)
        img = np.full((60, 80, 3), (60, 140, 50), np.float64)
        img[:, 25:55] = (150, 120, 90)
        img[20:35] *= 0.5
        return np.clip(img + rng.normal(0, 2, img.shape), 0, 255).astype(np.uint8)
    from visnav import datasets

    sample = datasets.load("camvid_shadows")["0016E5_02070"]
    return resize_to_working(sample.image, (240, 320))


def naive_detect_path(rgb: np.ndarray, theta_deg: float = THESIS_THETA_DEG, k: float = 3.0,
                      std_floor: float = 0.01, chroma_std_floor: float = 0.02,
                      height: float = 0.15, width: float = 0.3) -> np.ndarray:
    """The thesis detector written plainly in float64 numpy (+ SciPy labelling): the baseline.

    Returns the (H, W) bool path mask; same seed region (bottom-centre rectangle) and
    the same rules as :func:`visnav.segment.detect_path` with its defaults.
    """
    from scipy import ndimage

    h, w = rgb.shape[:2]
    f = np.maximum(rgb.astype(np.float64), 0.5)
    l2 = f / np.sqrt((f * f).sum(axis=-1, keepdims=True))
    lf = np.log(f / 255.0)
    t = math.radians(theta_deg)
    ch = math.cos(t) * (lf[..., 0] - lf[..., 1]) + math.sin(t) * (lf[..., 2] - lf[..., 1])
    sh, sw = max(1, round(height * h)), max(1, round(width * w))
    c0 = int(round(w / 2 - sw / 2))
    r0, c1 = h - sh, c0 + sw
    lit = rgb[r0:h, c0:c1].max(axis=2) > 8
    seed_l2 = l2[r0:h, c0:c1][lit]
    seed_ch = ch[r0:h, c0:c1][lit]
    m1, s1 = seed_l2.mean(axis=0), np.maximum(seed_l2.std(axis=0), std_floor)
    m2, s2 = seed_ch.mean(), max(seed_ch.std(), chroma_std_floor)
    combined = np.all(np.abs(l2 - m1) <= k * s1, axis=-1) & (np.abs(ch - m2) <= k * s2)
    labels, n = ndimage.label(combined, structure=np.ones((3, 3)))
    if n == 0:
        return combined
    under = np.unique(labels[r0:h, c0:c1])
    under = under[under > 0]
    areas = np.bincount(labels.ravel())
    areas[0] = 0
    best = under[np.argmax(areas[under])] if under.size else int(np.argmax(areas))
    return labels == best


def naive_cost_map(mask: np.ndarray, sigma: float = 6.0) -> np.ndarray:
    from scipy import ndimage

    return 1.0 - ndimage.gaussian_filter(mask.astype(np.float64), sigma, truncate=3.0)


def cases(quick: bool = False) -> list[Case]:
    rgb = _frame(quick)
    mask = segment.detect_path(rgb).mask
    thesis = lambda: segment.detect_path(rgb)  # noqa: E731
    g = "segment"
    return [
        Case(g, "detect_path (thesis, 240x320)", thesis, lambda: naive_detect_path(rgb),
             "float64 numpy + scipy.ndimage.label", target_ms=None if quick else 2.0),
        Case(g, "detect_path_color (RGB baseline)", lambda: segment.detect_path_color(rgb), thesis,
             "thesis detector"),
        Case(g, "detect_path_likelihood (ours)", lambda: segment.detect_path_likelihood(rgb), thesis,
             "thesis detector"),
        Case(g, "detect_path_kmeans (k=4, rgb)", lambda: segment.detect_path_kmeans(rgb, k=4), thesis,
             "thesis detector"),
        Case(g, "cost_map (sigma 6)", lambda: segment.cost_map(mask), lambda: naive_cost_map(mask),
             "float64 scipy.ndimage.gaussian_filter"),
    ]
