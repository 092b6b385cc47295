"""Experiment 01: the color models of thesis 4.1.1-4.1.2 (Figs 1 and 2) on real shadow photos.

Measures what the thesis showed by eye: how much of a cast shadow each color model
leaves, using the shadow masks that ship with the photos; the invariant direction found
from the data next to the thesis's 43.58 deg; and the time per 240x320 frame next to the
thesis's 0.0156 s.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import pandas as pd

from visnav import color, datasets
from visnav.bench import time_call
from visnav.experiments._report import figure
from visnav.image import resize_to_working

__all__ = [
    "THESIS_MS_PER_FRAME",
    "ShadowBands",
    "shadow_bands",
    "shadow_contrast",
    "load_shadow_photos",
    "figure_models",
    "contrast_table",
    "calibration_table",
    "timing_table",
    "key_figures",
]

THESIS_MS_PER_FRAME = 15.6  # thesis 3.2: 0.0156 s per 240x320 frame for color invariance


@dataclass(frozen=True)
class ShadowBands:
    """Pixels of one surface just inside and just outside a cast shadow's edge."""

    lit: np.ndarray  # (N, 3) uint8
    shadow: np.ndarray  # (M, 3) uint8
    lit_cols: np.ndarray  # (N,) column of each lit pixel
    shadow_cols: np.ndarray  # (M,)

    def halves(self) -> tuple["ShadowBands", "ShadowBands"]:
        """Split at the median column: calibrate on one half, evaluate on the other."""
        cut = np.median(np.concatenate([self.lit_cols, self.shadow_cols]))
        a, b = self.lit_cols < cut, self.shadow_cols < cut
        return (ShadowBands(self.lit[a], self.shadow[b], self.lit_cols[a], self.shadow_cols[b]),
                ShadowBands(self.lit[~a], self.shadow[~b], self.lit_cols[~a], self.shadow_cols[~b]))


def shadow_bands(rgb: np.ndarray, shadow_mask: np.ndarray, band_px: int = 8, gap_px: int = 2) -> ShadowBands:
    """Sample the lit and shadowed sides of a shadow boundary.

    A band ``band_px`` wide on each side of the mask's edge, skipping ``gap_px`` at the
    edge itself (penumbra, mask error), holds mostly the same surface lit and in shadow.
    """
    m = shadow_mask.astype(np.uint8)
    k = lambda r: cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))  # noqa: E731
    inner = cv2.erode(m, k(gap_px)).astype(bool) & ~cv2.erode(m, k(gap_px + band_px)).astype(bool)
    outer = cv2.dilate(m, k(gap_px + band_px)).astype(bool) & ~cv2.dilate(m, k(gap_px)).astype(bool)
    cols = np.broadcast_to(np.arange(m.shape[1]), m.shape)
    return ShadowBands(rgb[outer], rgb[inner], cols[outer], cols[inner])


def _cohen_d(a: np.ndarray, b: np.ndarray) -> float:
    """Distance between two sample means in pooled standard deviations (any dimension)."""
    a = a.reshape(len(a), -1).astype(np.float64)
    b = b.reshape(len(b), -1).astype(np.float64)
    diff = np.linalg.norm(a.mean(0) - b.mean(0))
    pooled = np.sqrt(0.5 * (a.var(0).sum() + b.var(0).sum()))
    return float(diff / max(pooled, 1e-12))


def shadow_contrast(bands: ShadowBands, theta_deg: float) -> dict[str, float]:
    """Shadow contrast per model: how far apart the lit and shadow sides are, in pooled
    standard deviations (0 = shadow invisible to the model)."""
    lit, sh = bands.lit[None], bands.shadow[None]  # (1, N, 3) images for the color models
    return {
        "grayscale": _cohen_d(color.grayscale(lit)[0], color.grayscale(sh)[0]),
        "l2": _cohen_d(color.l2_normalize(lit)[0], color.l2_normalize(sh)[0]),
        "log_chroma": _cohen_d(color.log_chroma(lit, theta_deg)[0], color.log_chroma(sh, theta_deg)[0]),
    }


def load_shadow_photos(fast: bool = False) -> list[datasets.Sample]:
    """The bundled ground-shadow photos (``shadow_ground``); fast keeps a few."""
    samples = [s for s in datasets.load("shadow_ground").samples if s.image.ndim == 3]
    if fast:
        masked = [s for s in samples if s.shadow_mask is not None]
        samples = masked + [s for s in samples if s.shadow_mask is None][:2]
    return samples


def figure_models(samples, theta_deg: float, max_rows: int = 6):
    """Figs 1 and 2: original, L2-normalised and log-chroma invariant image per photo."""
    from visnav.plots import image_grid, show_l2

    rows, titles = [], []
    for s in samples[:max_rows]:
        st = color.color_stage(s.image, theta_deg)
        rows.append([s.image, show_l2(st.l2), st.invariant])
        titles.append([s.name, "L2-normalised (eq 1)", f"log-chroma, {theta_deg:.2f} deg (eq 2)"])
    return image_grid(rows, titles)


def contrast_table(samples, theta_deg: float, band_px: int = 8, gap_px: int = 2,
                   n_bootstrap: int = 20, seed: int = 0) -> pd.DataFrame:
    """Shadow contrast per masked photo and model.

    The log-chroma model is scored at the thesis angle and at an angle calibrated from the
    photo's own lit/shadow bands; to keep that honest the angle is calibrated on the left
    half of the shadow edge and the contrast measured on the right half (all models are
    scored on that right half).
    """
    rows = []
    for i, s in enumerate(samples):
        if s.shadow_mask is None:
            continue
        train, test = shadow_bands(s.image, s.shadow_mask, band_px, gap_px).halves()
        est = color.calibrate_angle(train.lit, method="shadow", shadow_pixels=train.shadow,
                                    n_bootstrap=n_bootstrap, rng=seed + i)
        c = shadow_contrast(test, theta_deg)
        rows.append({"image": s.name, "lit_px": len(test.lit), "shadow_px": len(test.shadow), **c,
                     "log_chroma_calibrated": shadow_contrast(test, est.theta_deg)["log_chroma"],
                     "calibrated_theta_deg": est.theta_deg, "calibrated_std_deg": est.std_deg})
    return pd.DataFrame(rows)


def calibration_table(samples, band_px: int = 8, gap_px: int = 2, n_bootstrap: int = 20,
                      seed: int = 0) -> pd.DataFrame:
    """The invariant direction estimated per photo: entropy minimisation on every photo,
    and from lit/shadow bands where a mask exists."""
    rows = []
    for i, s in enumerate(samples):
        img = resize_to_working(s.image) if s.image.shape[0] * s.image.shape[1] > 240 * 320 else s.image
        e = color.calibrate_angle(img, method="entropy", n_bootstrap=n_bootstrap, rng=seed + i)
        row = {"image": s.name, "entropy_theta_deg": e.theta_deg, "entropy_std_deg": e.std_deg,
               "entropy_confidence": e.confidence}
        if s.shadow_mask is not None:
            b = shadow_bands(s.image, s.shadow_mask, band_px, gap_px)
            sh = color.calibrate_angle(b.lit, method="shadow", shadow_pixels=b.shadow,
                                       n_bootstrap=n_bootstrap, rng=seed + i)
            row.update(shadow_theta_deg=sh.theta_deg, shadow_std_deg=sh.std_deg,
                       shadow_confidence=sh.confidence)
        rows.append(row)
    return pd.DataFrame(rows)


def timing_table(samples, theta_deg: float, repeats: int = 15) -> pd.DataFrame:
    """Median time per 240x320 frame of each model and of the whole stage, beside the
    same formulas in float32 numpy with lookup tables, timed in the same run."""
    from visnav.baselines import numpy_l2, numpy_log_chroma, numpy_stage

    frame = resize_to_working(samples[0].image)
    cv2.setNumThreads(1)
    rows = [
        ("L2 normalisation", lambda: color.l2_normalize(frame), lambda: numpy_l2(frame)),
        ("log-chroma projection", lambda: color.log_chroma(frame, theta_deg),
         lambda: numpy_log_chroma(frame, theta_deg)),
        ("color stage (L2 + log-chroma + exp + equalise)", lambda: color.color_stage(frame, theta_deg),
         lambda: numpy_stage(frame)),
    ]
    out = []
    for name, fast_fn, base_fn in rows:
        ms = time_call(fast_fn, repeats=repeats)
        base = time_call(base_fn, repeats=repeats)
        out.append({"step": name, "ms_per_frame": ms, "numpy_lut_ms": base, "speedup": base / ms})
    return pd.DataFrame(out)


def key_figures(contrast: pd.DataFrame, calib: pd.DataFrame, timing: pd.DataFrame,
                theta_deg: float) -> dict:
    stage = timing.iloc[-1]
    figs = {
        "shadow_contrast_grayscale": figure(float(contrast["grayscale"].mean()), "pooled sd",
                                            note="lit vs shadow side of the mask edge, mean over masked photos"),
        "shadow_contrast_l2": figure(float(contrast["l2"].mean()), "pooled sd"),
        "shadow_contrast_log_chroma": figure(float(contrast["log_chroma"].mean()), "pooled sd",
                                             note=f"at theta = {theta_deg:.2f} deg"),
        "shadow_contrast_log_chroma_calibrated": figure(
            float(contrast["log_chroma_calibrated"].mean()), "pooled sd",
            note="angle calibrated on the other half of each shadow edge"),
        "theta_entropy_median_deg": figure(float(calib["entropy_theta_deg"].median()), "deg",
                                           thesis=color.THESIS_THETA_DEG,
                                           note="entropy minimisation, median over photos"),
        "ms_per_frame_color_stage": figure(float(stage["ms_per_frame"]), "ms",
                                           thesis=THESIS_MS_PER_FRAME,
                                           note="240x320, one core, median of repeats"),
        "speedup_vs_numpy": figure(float(stage["speedup"]), "x",
                                   note="same formulas in float32 numpy with lookup tables, same run"),
    }
    if "shadow_theta_deg" in calib:
        figs["theta_shadow_median_deg"] = figure(float(calib["shadow_theta_deg"].dropna().median()), "deg",
                                                 thesis=color.THESIS_THETA_DEG,
                                                 note="from lit/shadow bands of masked photos")
    return figs
