"""Path detection benchmarks at 240x320: each detector beside a same-run baseline.

The thesis detector (target <= 2 ms per frame) is timed beside the same procedure written
plainly with float32 numpy lookup tables and OpenCV (:func:`plain_detect_path`, tested to
give the same mask). The other detectors are timed beside the thesis detector; the road
geometry refinement (target <= 8 ms per frame added to the map it refines) beside the road
probability it refines, the road network with it (``cnn``'s default) beside the plain network,
and ``geometric`` beside ``learned``; ``detect(best)`` (target <= 15 ms) beside the trained
trapezoid, and its numpy fallback beside the same network on onnxruntime; the cost map beside a float32 ``cv2.GaussianBlur`` (the same call our cost map makes, so the
ratio shows only the wrapper's overhead).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from visnav import road_geometry, segment
from visnav.bench import Case
from visnav.baselines import numpy_l2, numpy_log_chroma
from visnav.color import THESIS_THETA_DEG

__all__ = [
    "plain_detect_path",
    "opencv_cost_map",
    "cases",
]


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


def plain_detect_path(rgb: np.ndarray, theta_deg: float = THESIS_THETA_DEG, k: float = 2.5,
                      std_floor: float = 0.01, chroma_std_floor: float = 0.02,
                      height: float = 0.15, width: float = 0.3) -> np.ndarray:
    """The thesis detector as a user would write it with numpy and OpenCV: the baseline.

    float32 L2 and log-chromaticity images from 256-entry lookup tables
    (:mod:`visnav.baselines`), seed statistics by ``cv2.meanStdDev``, the two band
    tests by ``cv2.inRange``, the blob by ``cv2.connectedComponentsWithStats``
    (8-connected). Returns the (H, W) bool path mask of a uint8 frame; same seed region
    (bottom-centre rectangle) and rules as :func:`visnav.segment.detect_path` with its
    defaults, which ``tests/test_bench_baselines.py`` checks.
    """
    h, w = rgb.shape[:2]
    l2 = numpy_l2(rgb)
    ch = numpy_log_chroma(rgb, theta_deg)
    sh, sw = max(1, round(height * h)), max(1, round(width * w))
    c0 = int(round(w / 2 - sw / 2))
    r0, c1 = h - sh, c0 + sw
    lit = (rgb[r0:h, c0:c1].max(axis=2) > 8).astype(np.uint8)
    m1, s1 = cv2.meanStdDev(np.ascontiguousarray(l2[r0:h, c0:c1]), mask=lit)
    m2, s2 = cv2.meanStdDev(np.ascontiguousarray(ch[r0:h, c0:c1]), mask=lit)
    m1, s1 = m1.ravel(), np.maximum(s1.ravel(), std_floor)
    m2, s2 = float(m2[0, 0]), max(float(s2[0, 0]), chroma_std_floor)
    band_l2 = cv2.inRange(l2, tuple(float(v) for v in m1 - k * s1), tuple(float(v) for v in m1 + k * s1))
    combined = cv2.bitwise_and(band_l2, cv2.inRange(ch, m2 - k * s2, m2 + k * s2))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(combined, connectivity=8)
    if n <= 1:
        return combined > 0
    under = np.unique(labels[r0:h, c0:c1])
    under = under[under > 0]
    areas = stats[:, cv2.CC_STAT_AREA].copy()
    areas[0] = 0
    best = under[np.argmax(areas[under])] if under.size else int(np.argmax(areas))
    return labels == best


def opencv_cost_map(mask: np.ndarray, sigma: float = 6.0) -> np.ndarray:
    """``1 - GaussianBlur(mask)`` in float32 with OpenCV (the same kernel size rule)."""
    ksize = 2 * int(math.ceil(3.0 * sigma)) + 1
    return 1.0 - cv2.GaussianBlur(mask.astype(np.float32), (ksize, ksize), sigma)


def _runtime_cases(rgb: np.ndarray, quick: bool) -> list[Case]:
    """The road network's numpy pass beside the same network on onnxruntime (when installed:
    the ``onnx`` extra), whole detector and network alone; the masks are the same
    (``tests/test_drive_labels.py``)."""
    if segment.road_net_runtime() != "onnxruntime":
        return []
    net = segment.default_road_net()
    x = net.input(rgb, segment.SeedRegion().box(rgb.shape))
    net.forward(x, "onnxruntime")  # the session is opened here, not in the timing
    return [
        Case("segment", "detect_path_cnn(runtime='numpy') (the fallback)",
             lambda: segment.detect_path_cnn(rgb, runtime="numpy"),
             lambda: segment.detect_path_cnn(rgb, runtime="onnxruntime"), "the same network on onnxruntime"),
        Case("segment", "road network forward, numpy (120x160 input)", lambda: net.forward(x, "numpy"),
             lambda: net.forward(x, "onnxruntime"), "the same network on onnxruntime, one thread"),
    ]


def cases(quick: bool = False) -> list[Case]:
    rgb = _frame(quick)
    mask = segment.detect_path(rgb).mask
    thesis = lambda: segment.detect_path(rgb)  # noqa: E731
    prob = segment.road_probability(rgb)
    g = "segment"
    return [
        Case(g, "detect_path (thesis, 240x320)", thesis, lambda: plain_detect_path(rgb),
             "float32 numpy tables + cv2.inRange + cv2.connectedComponents", target_ms=None if quick else 2.0),
        Case(g, "detect_path_color (RGB baseline)", lambda: segment.detect_path_color(rgb), thesis,
             "thesis detector"),
        Case(g, "detect_path_likelihood (ours)", lambda: segment.detect_path_likelihood(rgb), thesis,
             "thesis detector"),
        Case(g, f"detect(best) = {segment.BEST_METHOD} (recommended)",
             lambda: segment.detect(rgb, "best"), thesis, "thesis detector", target_ms=None if quick else 20.0),
        Case(g, f"detect(best) beside the trained trapezoid (runtime {segment.road_net_runtime()})",
             lambda: segment.detect(rgb, "best"), lambda: segment.detect_path_trapezoid(rgb),
             "detect_path_trapezoid (no image at all)", target_ms=None if quick else 15.0),
        *_runtime_cases(rgb, quick),
        *(Case(g, f"detect({m})", (lambda m=m: segment.detect(rgb, m)), thesis,
               "thesis detector", target_ms=None if quick else 20.0)
          for m in ("learned", "cnn") if m != segment.BEST_METHOD),
        Case(g, "detect(cnn) = the road network refined by the road geometry (its default)",
             lambda: segment.detect_path_cnn(rgb, geometry=True), lambda: segment.detect_path_cnn(rgb, geometry=False),
             "detect_path_cnn(geometry=False), the plain network"),
        Case(g, "road_geometry.refine_probability (what geometric adds to learned)",
             lambda: road_geometry.refine_probability(prob, rgb), lambda: segment.road_probability(rgb),
             "segment.road_probability (the map it refines)", target_ms=None if quick else 8.0),
        Case(g, "detect(geometric) = learned refined by the road geometry", lambda: segment.detect(rgb, "geometric"),
             lambda: segment.detect(rgb, "learned"), "detect(learned)"),
        Case(g, "detect_path_kmeans (k=3, l2+xy)", lambda: segment.detect_path_kmeans(rgb), thesis,
             "thesis detector"),
        Case(g, "cost_map (sigma 6)", lambda: segment.cost_map(mask), lambda: opencv_cost_map(mask),
             "float32 cv2.GaussianBlur"),
    ]
