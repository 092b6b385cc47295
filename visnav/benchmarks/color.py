"""Color stage benchmarks at 240x320, each beside the best plain version a user would write.

Two same-run baselines per model, from :mod:`visnav.baselines` (numpy + lookup tables,
and an OpenCV float32 chain), each tested to give the same output as :mod:`visnav.color`
(``tests/test_bench_baselines.py``).
"""

from __future__ import annotations

import numpy as np

from visnav import color
from visnav.baselines import (
    numpy_equalize,
    numpy_grayscale,
    numpy_l2,
    numpy_log_chroma,
    numpy_stage,
    opencv_equalize,
    opencv_l2,
    opencv_log_chroma,
    opencv_stage,
)
from visnav.bench import Case

__all__ = ["cases"]


def _frame(quick: bool) -> np.ndarray:
    # A real-looking frame is not needed for timing: every pixel costs the same.
    rows, cols = (60, 80) if quick else (240, 320)
    return np.random.default_rng(0).integers(0, 256, (rows, cols, 3), dtype=np.uint8)


def cases(quick: bool = False) -> list[Case]:
    rgb = _frame(quick)
    buffers = color.color_stage(rgb)
    npn, cvn = "float32 numpy + lookup tables", "OpenCV float32 chain"
    out = []
    for name, ours, base_np, base_cv in (
        ("l2_normalize", lambda: color.l2_normalize(rgb), lambda: numpy_l2(rgb), lambda: opencv_l2(rgb)),
        ("log_chroma", lambda: color.log_chroma(rgb), lambda: numpy_log_chroma(rgb),
         lambda: opencv_log_chroma(rgb)),
        ("invariant_image (exp + equalise)", lambda: color.invariant_image(rgb),
         lambda: numpy_equalize(numpy_log_chroma(rgb)), lambda: opencv_equalize(opencv_log_chroma(rgb))),
        ("color stage (L2 + log-chroma + exp + equalise)", lambda: color.color_stage(rgb),
         lambda: numpy_stage(rgb), lambda: opencv_stage(rgb)),
    ):
        out.append(Case("color", f"{name} vs numpy", ours, base_np, npn))
        out.append(Case("color", f"{name} vs OpenCV", ours, base_cv, cvn))
    out.append(Case("color", "grayscale vs numpy", lambda: color.grayscale(rgb), lambda: numpy_grayscale(rgb), npn))
    out.append(Case("color", "color stage, buffers reused frame to frame, vs OpenCV",
                    lambda: color.color_stage(rgb, out=buffers), lambda: opencv_stage(rgb), cvn,
                    target_ms=None if quick else 0.3, target_speedup=None if quick else 2.0))
    return out
