"""Feature stage benchmarks: detect, describe and match one 240x320 pair.

The pair is Oxford leuven img1 / img2 (an exposure change) resized to 240x320. The
"path mask" is a fixed ground-plane trapezoid (the lower part of the frame, narrowing
towards the horizon), so the timing does not depend on the path detector.

Baselines, each timed in the same run:

- the masked pipeline against the same pipeline on the full frame (what restricting
  SIFT to the ground plane, thesis 4.2, saves);
- :func:`visnav.features.match` against OpenCV's ``BFMatcher.knnMatch(k=2)`` with the
  ratio test in Python (the library reference for brute-force matching);
- windowed matching against matching without a window (the window's cost or saving);
- ``--space best`` (:func:`visnav.features.best_method`) on a full-resolution pair
  (leuven img1 / img2, 900x600) against plain OpenCV SIFT, on gray and on CLAHE gray
  (``cvtColor``, ``createCLAHE``, ``SIFT.detectAndCompute``, ``BFMatcher`` with the ratio
  test): the time per pair the recommended method costs over the textbook pipeline;
- every installed matcher of :data:`TIMED_METHODS` (binary descriptors, and the learned
  matchers of the ``match-learned`` extra) on the same pair at full size and resized to
  640x480, against OpenCV SIFT on CLAHE gray at the same size. The learned matchers run
  in torch, which keeps its own CPU threads (the one-thread BLAS limit does not reach it).

Matching is one float32 matrix product per chunk of rows; like OpenCV (which
``visnav bench`` pins to one thread), the BLAS behind numpy is limited to one thread
while these cases are collected and timed, so the figures are per core.
"""

from __future__ import annotations

import cv2
import numpy as np

from visnav import features
from visnav.bench import Case

__all__ = [
    "trapezoid",
    "bf_ratio_match",
    "opencv_sift_pair",
    "TIMED_METHODS",
    "cases",
]


def _pair(quick: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from visnav import datasets
    from visnav.image import resize_to_working

    size = (120, 160) if quick else (240, 320)
    ds = datasets.load("oxford_leuven")
    a = resize_to_working(np.ascontiguousarray(ds["img1"].rgb), size)
    b = resize_to_working(np.ascontiguousarray(ds["img2"].rgb), size)
    return a, b, trapezoid(size)


def trapezoid(size: tuple[int, int]) -> np.ndarray:
    """A ground-plane mask: the lower 55 % of the frame, full width at the bottom."""
    rows, cols = size
    top = int(rows * 0.45)
    pts = np.array([[0, rows - 1], [cols - 1, rows - 1], [int(cols * 0.7), top],
                    [int(cols * 0.3), top]], np.int32)
    m = np.zeros(size, np.uint8)
    cv2.fillPoly(m, [pts], 1)
    return m.astype(bool)


def bf_ratio_match(kp1: features.Keypoints, kp2: features.Keypoints, ratio: float = 0.8) -> list:
    """OpenCV brute-force k=2 matching with Lowe's ratio test (the library baseline)."""
    if len(kp1) == 0 or len(kp2) < 2:
        return []
    knn = cv2.BFMatcher(cv2.NORM_L2).knnMatch(kp1.descriptors, kp2.descriptors, k=2)
    return [m for m, n in knn if m.distance < ratio * n.distance]


def opencv_sift_pair(a: np.ndarray, b: np.ndarray, equalise: bool = False, ratio: float = 0.8) -> list:
    """Plain OpenCV: gray (optionally CLAHE), SIFT, brute-force k=2 with the ratio test."""
    sift = cv2.SIFT_create()
    clahe = cv2.createCLAHE(clipLimit=2.0, tileGridSize=(8, 8))
    desc = []
    for rgb in (a, b):
        g = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        _, d = sift.detectAndCompute(clahe.apply(g) if equalise else g, None)
        desc.append(d)
    if desc[0] is None or desc[1] is None or len(desc[1]) < 2:
        return []
    knn = cv2.BFMatcher(cv2.NORM_L2).knnMatch(desc[0], desc[1], k=2)
    return [m for m, n in knn if m.distance < ratio * n.distance]


def _best_pair(a, b):
    return features.match_images(a, b, "best").matches


#: The matchers timed per pair against OpenCV SIFT on CLAHE gray (those installed).
TIMED_METHODS = ("teblid", "beblid", "teblid@clahe+invariant", "xfeat", "xfeat_star", "xfeat_lighterglue",
                 "xfeat_lighterglue@clahe+invariant", "aliked_lightglue", "disk_lightglue")


def _method_pair(a, b, method):
    return features.match_images(a, b, method).matches


def _pipeline(a, b, space, mask, matcher):
    ia, ib = features.to_space(a, space), features.to_space(b, space)
    k1 = features.detect_and_describe(ia, mask)
    k2 = features.detect_and_describe(ib, mask)
    return matcher(k1, k2)


_BLAS_LIMIT = None


def _one_blas_thread() -> None:
    # Kept for the life of the process: timing runs after cases() returns.
    global _BLAS_LIMIT
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - a dependency of scikit-learn
        return
    if _BLAS_LIMIT is None:
        _BLAS_LIMIT = threadpool_limits(limits=1, user_api="blas")


def cases(quick: bool = False) -> list[Case]:
    _one_blas_thread()
    a, b, mask = _pair(quick)
    ours = features.match
    out: list[Case] = []
    spaces = ("gray",) if quick else ("gray", "invariant")
    for space in spaces:
        out.append(Case(
            "features", f"{space}: detect+describe+match, path mask",
            lambda s=space: _pipeline(a, b, s, mask, ours),
            lambda s=space: _pipeline(a, b, s, None, ours),
            "same on the full frame",
        ))
        out.append(Case(
            "features", f"{space}: detect+describe+match, full frame",
            lambda s=space: _pipeline(a, b, s, None, ours),
            lambda s=space: _pipeline(a, b, s, None, bf_ratio_match),
            "cv2.BFMatcher knnMatch + ratio test",
        ))
    g1 = features.detect_and_describe(features.to_space(a, "gray"))
    g2 = features.detect_and_describe(features.to_space(b, "gray"))
    out.append(Case(
        "features", f"match only ({len(g1)} x {len(g2)} keypoints)",
        lambda: ours(g1, g2), lambda: bf_ratio_match(g1, g2),
        "cv2.BFMatcher knnMatch + ratio test",
    ))
    out.append(Case(
        "features", "match only, 20 px expected-location window",
        lambda: ours(g1, g2, window=20.0), lambda: ours(g1, g2),
        "match without a window",
    ))
    if quick:
        fa, fb = a, b
    else:
        from visnav import datasets

        ds = datasets.load("oxford_leuven")
        fa, fb = (np.ascontiguousarray(ds[n].rgb) for n in ("img1", "img2"))
    size = f"{fa.shape[1]}x{fa.shape[0]}"
    best = features.resolve_method("best")
    for equalise, what in ((False, "gray"), (True, "CLAHE gray")):
        out.append(Case(
            "features", f"best ({best}): one {size} pair vs OpenCV SIFT on {what}",
            lambda: _best_pair(fa, fb), lambda e=equalise: opencv_sift_pair(fa, fb, e),
            f"cv2 SIFT on {what} + BFMatcher ratio test", repeats=None if quick else 5,
        ))
    # Every installed matcher per pair, at full size and at 640x480, against the same baseline.
    sizes = [(fa, fb)]
    if not quick:
        sizes.append(tuple(cv2.resize(x, (640, 480), interpolation=cv2.INTER_AREA) for x in (fa, fb)))
    methods = [m for m in (TIMED_METHODS[:1] if quick else TIMED_METHODS) if not features.method_unavailable(m)]
    for pa, pb in sizes:
        sz = f"{pa.shape[1]}x{pa.shape[0]}"
        for method in methods:
            out.append(Case(
                "features", f"{method}: one {sz} pair vs OpenCV SIFT on CLAHE gray",
                lambda m=method, pa=pa, pb=pb: _method_pair(pa, pb, m),
                lambda pa=pa, pb=pb: opencv_sift_pair(pa, pb, True),
                "cv2 SIFT on CLAHE gray + BFMatcher ratio test", repeats=None if quick else 3,
            ))
    return out
