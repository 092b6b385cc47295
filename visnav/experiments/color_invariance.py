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

from visnav import color, datasets, segment, thesis
from visnav.bench import time_call
from visnav.experiments._report import figure, paragraph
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
    "and_table",
    "and_summary",
    "result_paragraph",
]

THESIS_MS_PER_FRAME = thesis.value("color_stage_ms")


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


def and_table(n_scenes: int = 12, seed: int = 3, theta_deg: float = color.THESIS_THETA_DEG) -> pd.DataFrame:
    """What the AND of the two models (thesis 4.1.3) removes, on synthetic scenes with truth.

    For each scene of :func:`visnav.synth.render_scenes` (``seed``; no setting is chosen on
    these scenes), the thesis detector's per-model masks (L2 alone, log-chroma alone) and
    their AND are scored before the largest-blob step: ``false_path_share`` is the share of
    the true non-path pixels called path (the noise), ``path_recall`` the share of the true
    path kept, ``blobs`` the number of separate regions.

    Returns
    -------
    pandas.DataFrame
        One row per (scene, model), models ``l2``, ``log_chroma`` and ``and``.
    """
    import warnings

    import cv2 as _cv2

    from visnav import synth

    rows = []
    for i, f in enumerate(synth.render_scenes(n_scenes, seed=seed)):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", segment.PathNotFoundWarning)
            det = segment.detect_path(f.rgb, theta_deg=theta_deg)
        if det.l2_mask is None:
            continue
        truth = f.path_mask.astype(bool)
        for model, m in (("l2", det.l2_mask), ("log_chroma", det.chroma_mask), ("and", det.combined)):
            m = m.astype(bool)
            n_blobs = _cv2.connectedComponents(m.astype(np.uint8), connectivity=8)[0] - 1
            rows.append({"scene": i, "model": model,
                         "false_path_share": float(m[~truth].mean()) if (~truth).any() else 0.0,
                         "path_recall": float(m[truth].mean()) if truth.any() else 0.0,
                         "blobs": int(n_blobs)})
    return pd.DataFrame(rows)


def and_summary(table: pd.DataFrame) -> pd.DataFrame:
    """Mean false-path share, recall and blob count per model (rows l2, log_chroma, and)."""
    return (table.groupby("model")[["false_path_share", "path_recall", "blobs"]].mean()
            .reindex(["l2", "log_chroma", "and"]))


def result_paragraph(figs: dict) -> object:
    """The result paragraph of notebook 01, rendered from its key figures."""
    gray, lc = figs["shadow_contrast_grayscale"]["value"], figs["shadow_contrast_log_chroma"]["value"]
    cal = figs["shadow_contrast_log_chroma_calibrated"]["value"]
    left = "far less" if lc <= 0.5 * gray else ("less" if lc < gray else "no less")
    close = "about as much shadow as" if lc <= 1.25 * cal else "more shadow than"
    ms = figs["ms_per_frame_color_stage"]["value"]
    fast = "within" if ms <= 1000.0 / thesis.value("frames_per_second") else "outside"
    text = ("**Result.** The log-chroma image leaves {left} shadow than grayscale: a shadow contrast of "
            "{shadow_contrast_log_chroma} against {shadow_contrast_grayscale} pooled standard deviations "
            "(L2: {shadow_contrast_l2}). At the thesis's 43.58° it leaves {close} the angle calibrated on "
            "each photo's own shadow edge ({shadow_contrast_log_chroma_calibrated}). The colour stage takes "
            "{ms_per_frame_color_stage} ms per 240×320 frame, {fast} the thesis's 60 frames per second, "
            "{speedup_vs_numpy} times faster than the same formulas in float32 numpy with lookup tables.")
    words = dict(left=left, close=close, fast=fast)
    if "false_path_share_and" in figs:
        fa, fl, fc = (figs[f"false_path_share_{m}"]["value"] for m in ("and", "l2", "log_chroma"))
        words["and_verdict"] = ("removes most of" if fa <= 0.5 * min(fl, fc) else
                                "reduces" if fa < min(fl, fc) else "does not reduce")
        text += (" On {and_scenes} synthetic scenes the AND of the two models {and_verdict} the noise: "
                 "{false_path_share_and:pct} of the true non-path pixels are called path, against "
                 "{false_path_share_l2:pct} for L2 alone and {false_path_share_log_chroma:pct} for "
                 "log-chroma alone, while it keeps {path_recall_and:pct} of the path.")
    return paragraph(text, figs, **words)


def key_figures(contrast: pd.DataFrame, calib: pd.DataFrame, timing: pd.DataFrame,
                theta_deg: float, and_scores: pd.DataFrame | None = None) -> dict:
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
    if and_scores is not None and len(and_scores):
        summ = and_summary(and_scores)
        n = int(and_scores["scene"].nunique())
        figs["and_scenes"] = figure(n, "scenes", note="synthetic scenes with truth for the AND check")
        for m, label in (("l2", "L2 alone"), ("log_chroma", "log-chroma alone"), ("and", "L2 AND log-chroma")):
            figs[f"false_path_share_{m}"] = figure(
                float(summ.loc[m, "false_path_share"]), "fraction",
                note=f"{label}: share of true non-path pixels called path, before the blob step, mean over {n} scenes")
            figs[f"path_recall_{m}"] = figure(
                float(summ.loc[m, "path_recall"]), "fraction",
                note=f"{label}: share of the true path kept, mean over {n} scenes")
    return figs
