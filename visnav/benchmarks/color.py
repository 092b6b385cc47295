"""Color stage benchmarks at 240x320, each beside the best plain version a user would write.

Per model, two same-run baselines from :mod:`visnav.baselines` (numpy + lookup tables,
and an OpenCV float32 chain), each tested to give the same output as :mod:`visnav.color`
(``tests/test_bench_baselines.py``). For the whole stage, also:

- the plain OpenCV chain a user would write on float32 (:class:`PlainOpenCVStage`:
  ``cv2.log`` of the floored channels, ``cv2.split``, ``cv2.addWeighted`` for the
  projection, ``cv2.multiply`` / ``transform`` / ``sqrt`` / ``divide`` for L2,
  ``cv2.minMaxLoc`` and a 4096-bin histogram for the equalisation), into buffers kept
  from frame to frame, beside ours with its buffers kept (``out=``);
- the allocator effect: both with fresh output arrays every call (a fresh array of more
  than the allocator's mmap threshold comes back as new pages, faulted in on first
  touch; arrays below it are reused from the heap);
- the memory floor: copying the frame into a kept buffer (target: the stage within 3x),
  and writing the stage's output bytes (1.3 MB of float32 and uint8 at 240x320) from
  kept buffers.
"""

from __future__ import annotations

import math

import cv2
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

__all__ = ["PlainOpenCVStage", "equalization_lut", "cases"]

_ONES3 = np.ones((1, 3), np.float32)


def equalization_lut(hist: np.ndarray, total: int) -> np.ndarray:
    """OpenCV's equalisation rule over ``len(hist)`` levels by ``cumsum``: the lowest
    occupied level maps to 0, level k to round(255 (cdf(k) - cdf(lowest)) / (total -
    cdf(lowest))); all zeros when one level holds every value."""
    cdf = np.cumsum(hist)
    first = cdf[np.flatnonzero(hist)[0]]
    if first == total:
        return np.zeros(len(hist), np.uint8)
    return np.clip(np.floor((cdf - first) * (255.0 / (total - first)) + 0.5), 0, 255).astype(np.uint8)


class PlainOpenCVStage:
    """The whole colour stage as a plain OpenCV float32 chain, into buffers it keeps.

    ``stage(rgb)`` returns ``(l2, chroma, invariant)`` of a uint8 (H, W, 3) frame, the
    same arrays every call (overwritten). ``fresh=True`` allocates new outputs every
    call instead (OpenCV's functions without ``dst``).
    """

    def __init__(self, shape: tuple[int, int], theta_deg: float = color.THESIS_THETA_DEG,
                 fresh: bool = False) -> None:
        h, w = shape
        t = math.radians(theta_deg)
        self.c, self.s = math.cos(t), math.sin(t)
        self.fresh = fresh
        self.f = np.empty((h, w, 3), np.float32)
        self.logf = np.empty((h, w, 3), np.float32)
        self.chans = [np.empty((h, w), np.float32) for _ in range(3)]
        self.norm = np.empty((h, w), np.float32)
        self.norm3 = np.empty((h, w, 3), np.float32)
        self.l2 = np.empty((h, w, 3), np.float32)
        self.inv = np.empty((h, w), np.float32)
        self.tmp = np.empty((h, w), np.float32)
        self.q = np.empty((h, w), np.int32)
        self.eq = np.empty((h, w), np.uint8)

    def __call__(self, rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self.fresh:
            return self._fresh(rgb)
        f = self.f
        np.copyto(f, rgb, casting="unsafe")
        np.maximum(f, 0.5, out=f)  # a zero channel floored at half a level
        # log-chroma: c ln r + s ln b - (c + s) ln g (the levels' 1/255 cancels)
        cv2.log(f, dst=self.logf)
        r, g, b = cv2.split(self.logf, self.chans)
        cv2.addWeighted(r, self.c, b, self.s, 0.0, dst=self.tmp)
        cv2.addWeighted(self.tmp, 1.0, g, -(self.c + self.s), 0.0, dst=self.inv)
        # L2: each channel over the pixel's norm
        cv2.multiply(f, f, dst=self.norm3)
        cv2.transform(self.norm3, _ONES3, dst=self.norm)
        cv2.sqrt(self.norm, dst=self.norm)
        cv2.divide(1.0, self.norm, dst=self.norm)
        cv2.merge([self.norm, self.norm, self.norm], dst=self.norm3)
        cv2.multiply(f, self.norm3, dst=self.l2)
        self._equalize(self.inv)
        return self.l2, self.inv, self.eq

    def _equalize(self, inv: np.ndarray) -> None:
        lo, hi, _, _ = cv2.minMaxLoc(inv)
        if hi - lo <= 1e-6:
            self.eq[:] = 0
            return
        levels = color.EQUALIZE_LEVELS
        a = np.float32((levels - 1) / (hi - lo))
        np.multiply(inv, a, out=self.tmp)
        np.add(self.tmp, np.float32(0.5) - np.float32(lo) * a, out=self.tmp)
        np.copyto(self.q, self.tmp, casting="unsafe")
        np.clip(self.q, 0, levels - 1, out=self.q)
        lut = equalization_lut(np.bincount(self.q.ravel(), minlength=levels), self.q.size)
        np.take(lut, self.q, out=self.eq)

    def _fresh(self, rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        f = np.maximum(rgb.astype(np.float32), 0.5)
        r, g, b = cv2.split(cv2.log(f))
        inv = cv2.addWeighted(cv2.addWeighted(r, self.c, b, self.s, 0.0), 1.0, g, -(self.c + self.s), 0.0)
        norm = cv2.divide(1.0, cv2.sqrt(cv2.transform(cv2.multiply(f, f), _ONES3)))
        l2 = cv2.multiply(f, cv2.merge([norm, norm, norm]))
        return l2, inv, opencv_equalize(inv)


def _frame(quick: bool) -> np.ndarray:
    # A real-looking frame is not needed for timing: every pixel costs the same.
    rows, cols = (60, 80) if quick else (240, 320)
    return np.random.default_rng(0).integers(0, 256, (rows, cols, 3), dtype=np.uint8)


def cases(quick: bool = False) -> list[Case]:
    rgb = _frame(quick)
    buffers = color.color_stage(rgb)
    color.color_stage(rgb, out=buffers)  # the equalisation's scratch joins the kept buffers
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
    warm = PlainOpenCVStage(rgb.shape[:2])
    fresh = PlainOpenCVStage(rgb.shape[:2], fresh=True)
    stage_warm = lambda: color.color_stage(rgb, out=buffers)  # noqa: E731
    out.append(Case("color", "color stage, buffers kept frame to frame, vs the plain OpenCV chain into kept buffers",
                    stage_warm, lambda: warm(rgb), "cv2.log / split / addWeighted / multiply chain, kept buffers",
                    target_ms=None if quick else 0.3, target_speedup=None if quick else 2.0))
    out.append(Case("color", "color stage, fresh outputs every call, vs the plain OpenCV chain with fresh outputs "
                    "(allocator effect: compare with the row above)", lambda: color.color_stage(rgb),
                    lambda: fresh(rgb), "cv2.log / split / addWeighted / multiply chain, fresh outputs"))
    frame_copy = np.empty_like(rgb)
    out.append(Case("color", f"color stage, buffers kept, vs copying the frame ({rgb.nbytes / 1e3:.0f} kB) into a "
                    "kept buffer (target within 3x)", stage_warm, lambda: np.copyto(frame_copy, rgb),
                    "np.copyto of the frame", target_speedup=None if quick else 1 / 3))
    sources = [np.ones_like(buffers.l2), np.ones_like(buffers.chroma), np.ones_like(buffers.invariant)]
    dests = [buffers.l2.copy(), buffers.chroma.copy(), buffers.invariant.copy()]
    nbytes = sum(a.nbytes for a in dests)

    def write_outputs() -> None:
        for d, s in zip(dests, sources):
            np.copyto(d, s)

    out.append(Case("color", f"color stage, buffers kept, vs writing its outputs' {nbytes / 1e6:.2f} MB from kept "
                    "buffers (the memory floor)", stage_warm, write_outputs, "np.copyto of the output bytes"))
    return out
