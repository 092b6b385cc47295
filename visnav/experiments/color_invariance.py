"""Experiment 01: the color models of thesis 4.1.1-4.1.2 (Figs 1 and 2) on real shadow photos.

Measures what the thesis showed by eye: how much of a cast shadow each color model
leaves, using the shadow masks that ship with the photos; the invariant direction found
from the data next to the thesis's 43.58 deg; and the time per 240x320 frame next to the
thesis's time for its colour stage; on rendered scenes with truth, what each model and their
AND keep of the path, and how much shadow each model leaves, with paired intervals over
scenes; and the time of the whole navigation step the thesis says fits beside the colour
stage (3.2).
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
    "and_scenes",
    "and_interval_figures",
    "scene_shadow_table",
    "scene_shadow_figures",
    "theta_figures",
    "navigation_step_table",
    "navigation_step_figures",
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


def and_scenes(n_scenes: int = 12, seed: int = 3) -> list:
    """The rendered scenes with truth of the AND and shadow checks (:func:`visnav.synth.render_scenes`)."""
    from visnav import synth

    return synth.render_scenes(n_scenes, seed=seed)


def and_table(n_scenes: int = 12, seed: int = 3, theta_deg: float = color.THESIS_THETA_DEG,
              frames: list | None = None) -> pd.DataFrame:
    """What the AND of the two models (thesis 4.1.3) removes, on synthetic scenes with truth.

    For each scene of :func:`visnav.synth.render_scenes` (``seed``; no setting is chosen on
    these scenes), the thesis detector's per-model masks (L2 alone, log-chroma alone) and
    their AND are scored before the largest-blob step: ``false_path_share`` is the share of
    the true non-path pixels called path (the noise), ``path_recall`` the share of the true
    path kept, ``blobs`` the number of separate regions, ``iou`` and ``f1`` the mask against
    the true path (what the noise removed and the path lost add up to). ``frames`` (from
    :func:`and_scenes`) replaces the rendering.

    Returns
    -------
    pandas.DataFrame
        One row per (scene, model), models ``l2``, ``log_chroma`` and ``and``.
    """
    import warnings

    import cv2 as _cv2

    from visnav import synth

    rows = []
    for i, f in enumerate(frames if frames is not None else synth.render_scenes(n_scenes, seed=seed)):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", segment.PathNotFoundWarning)
            det = segment.detect_path(f.rgb, theta_deg=theta_deg)
        if det.l2_mask is None:
            continue
        truth = f.path_mask.astype(bool)
        for model, m in (("l2", det.l2_mask), ("log_chroma", det.chroma_mask), ("and", det.combined)):
            m = m.astype(bool)
            n_blobs = _cv2.connectedComponents(m.astype(np.uint8), connectivity=8)[0] - 1
            tp, fp, fn = int((m & truth).sum()), int((m & ~truth).sum()), int((~m & truth).sum())
            rows.append({"scene": i, "model": model,
                         "iou": tp / (tp + fp + fn) if tp + fp + fn else 1.0,
                         "f1": 2 * tp / (2 * tp + fp + fn) if tp + fp + fn else 1.0,
                         "false_path_share": float(m[~truth].mean()) if (~truth).any() else 0.0,
                         "path_recall": float(m[truth].mean()) if truth.any() else 0.0,
                         "blobs": int(n_blobs)})
    return pd.DataFrame(rows)


def and_summary(table: pd.DataFrame) -> pd.DataFrame:
    """Mean false-path share, recall, blob count, IoU and F1 per model (rows l2, log_chroma, and)."""
    cols = [c for c in ("false_path_share", "path_recall", "blobs", "iou", "f1") if c in table]
    return table.groupby("model")[cols].mean().reindex(["l2", "log_chroma", "and"])


def _paired(figs: dict, key: str, a, b, unit: str, what: str, n: int, seed: int) -> None:
    """``key`` (mean of a - b) with its 95 % paired bootstrap interval over the units."""
    from visnav.metrics.stats import paired_bootstrap_interval

    d, lo, hi = paired_bootstrap_interval(a, b, seed=seed)
    figs[key] = figure(d, unit, note=f"{what}, mean over {n} scenes (paired)")
    figs[key + "_lo95"] = figure(lo, unit, note=f"low end of the 95 % paired bootstrap interval over {n} scenes")
    figs[key + "_hi95"] = figure(hi, unit, note=f"high end of the 95 % paired bootstrap interval over {n} scenes")


def and_interval_figures(table: pd.DataFrame, seed: int = 0) -> dict:
    """IoU of each model's mask and of the AND with the true path, and the paired gain of
    the AND over each band alone (``and_iou_gain_vs_<band>`` with ``_lo95`` / ``_hi95``)."""
    figs: dict = {}
    if not len(table) or "iou" not in table:
        return figs
    wide = table.pivot(index="scene", columns="model", values="iou").dropna()
    n = len(wide)
    for m, label in (("l2", "L2 alone"), ("log_chroma", "log-chroma alone"), ("and", "L2 AND log-chroma")):
        figs[f"and_iou_{m}"] = figure(float(wide[m].mean()), "IoU",
                                      note=f"{label}: IoU with the true path before the blob step, mean over {n} scenes")
    for band, label in (("l2", "L2"), ("log_chroma", "log-chroma")):
        _paired(figs, f"and_iou_gain_vs_{band}", wide["and"].to_numpy(), wide[band].to_numpy(), "IoU",
                f"IoU of the AND minus IoU of {label} alone", n, seed)
    return figs


def scene_shadow_table(frames, theta_deg: float, band_px: int = 8, gap_px: int = 2) -> pd.DataFrame:
    """Shadow contrast per model on rendered scenes, and how far apart the path and its
    surround stay in log-chroma and grayscale (lit pixels only).

    The lit and shadow bands follow each scene's true shadow mask on the ground (as
    :func:`shadow_bands`, both bands kept on the ground); the surface contrast compares the
    lit path pixels with the lit non-path ground pixels. A scene with fewer than 50
    pixels in a band is left out.

    Returns
    -------
    pandas.DataFrame
        One row per scene: ``grayscale``, ``l2``, ``log_chroma`` (shadow contrast, pooled
        sd) and ``surface_gray``, ``surface_log_chroma`` (path against surround, pooled sd).
    """
    rows = []
    for i, f in enumerate(frames):
        ground = getattr(f, "ground_mask", None)
        ground = np.ones(f.path_mask.shape, bool) if ground is None else ground.astype(bool)
        h, w = f.shadow_mask.shape
        m = f.shadow_mask.astype(np.uint8)
        k = lambda r: cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))  # noqa: E731
        inner = cv2.erode(m, k(gap_px)).astype(bool) & ~cv2.erode(m, k(gap_px + band_px)).astype(bool) & ground
        outer = (cv2.dilate(m, k(gap_px + band_px)).astype(bool) & ~cv2.dilate(m, k(gap_px)).astype(bool)
                 & ground & ~f.shadow_mask)
        if inner.sum() < 50 or outer.sum() < 50:
            continue
        cols = np.broadcast_to(np.arange(w), (h, w))
        b = ShadowBands(f.rgb[outer], f.rgb[inner], cols[outer], cols[inner])
        lit = ground & ~f.shadow_mask
        path, other = lit & f.path_mask.astype(bool), lit & ~f.path_mask.astype(bool)
        row = {"scene": i, **shadow_contrast(b, theta_deg)}
        if path.sum() >= 50 and other.sum() >= 50:
            gray = color.grayscale(f.rgb)
            inv = color.log_chroma(f.rgb, theta_deg)
            row["surface_gray"] = _cohen_d(gray[path], gray[other])
            row["surface_log_chroma"] = _cohen_d(inv[path], inv[other])
        rows.append(row)
    return pd.DataFrame(rows)


def scene_shadow_figures(table: pd.DataFrame, seed: int = 0) -> dict:
    """Means over the rendered scenes with paired 95 % bootstrap intervals: each model's
    shadow contrast minus grayscale's, the log-chroma contrast itself and the log-chroma
    surface contrast."""
    from visnav.metrics.stats import bootstrap_mean_interval

    figs: dict = {}
    if not len(table):
        return figs
    n = len(table)
    figs["synth_shadow_scenes"] = figure(n, "scenes", note="rendered scenes with a shadow edge on the ground")
    for m in ("l2", "log_chroma"):
        _paired(figs, f"synth_shadow_contrast_{m}_minus_grayscale", table[m].to_numpy(), table["grayscale"].to_numpy(),
                "pooled sd", f"shadow contrast of {m} minus grayscale's", n, seed)
    for key, col, what in (("synth_shadow_contrast_log_chroma", "log_chroma", "shadow contrast of log-chroma"),
                           ("synth_surface_contrast_log_chroma", "surface_log_chroma",
                            "lit path against lit surround in log-chroma"),
                           ("synth_surface_contrast_gray", "surface_gray", "lit path against lit surround in grayscale")):
        if col not in table or table[col].isna().all():
            continue
        v = table[col].dropna().to_numpy()
        lo, hi = bootstrap_mean_interval(v, seed=seed)
        figs[key] = figure(float(v.mean()), "pooled sd", note=f"{what}, mean over {len(v)} scenes")
        figs[key + "_lo95"] = figure(lo, "pooled sd", note=f"low end of the 95 % bootstrap interval, {len(v)} scenes")
        figs[key + "_hi95"] = figure(hi, "pooled sd", note=f"high end of the 95 % bootstrap interval, {len(v)} scenes")
    return figs


#: The video frame rate the whole navigation step is held to (frames per second).
VIDEO_RATE_FPS = 30

#: Shadow contrast at the fixed angle at most this many times the calibrated angle's counts as
#: "about as much shadow" (the theta claim's tolerance).
THETA_TOLERANCE = 1.25


def theta_figures(contrast: pd.DataFrame, theta_deg: float) -> dict:
    """The angle run, the masked photos scored, and on how many of them the fixed angle
    leaves at most :data:`THETA_TOLERANCE` times the calibrated angle's shadow contrast."""
    n = len(contrast)
    within = int((contrast["log_chroma"] <= THETA_TOLERANCE * contrast["log_chroma_calibrated"]).sum()) if n else 0
    return {
        "theta_deg": figure(float(theta_deg), "deg", thesis=color.THESIS_THETA_DEG,
                            note="projection direction run (a parameter)"),
        "shadow_photos": figure(n, "photos", note="photos with a shadow mask, scored for shadow contrast"),
        "theta_photos_within_tolerance": figure(
            within, "photos", note=f"masked photos where the contrast at theta is at most {THETA_TOLERANCE} times the "
                                   f"calibrated angle's ({within} of {n})"),
    }


def navigation_step_table(rgb: np.ndarray, theta_deg: float, repeats: int = 15, n_particles: int = 100,
                          n_landmarks: int = 30, seed: int = 0) -> pd.DataFrame:
    """Median time of each part of one navigation step on a 240x320 frame, and of the whole.

    The step is the one the thesis says fits beside its colour stage (3.2): path detection
    (the thesis detector, its colour stage included), SIFT inside the detected path (gray
    image), one particle-filter step (:class:`visnav.slam.FastSLAM`, ``n_particles``
    particles, motion prediction and ``n_landmarks`` range-bearing observations), and a
    D* Lite plan on the pixel-density cost map from the bottom centre to the goal of
    :func:`visnav.planning.auto_goal`. The colour stage alone is timed beside it.
    """
    from visnav import features, planning, slam

    frame = resize_to_working(rgb)
    rng = np.random.default_rng(seed)
    z = np.column_stack([rng.uniform(1.0, 6.0, n_landmarks), rng.uniform(-1.0, 1.0, n_landmarks)])
    ids = np.arange(n_landmarks)
    pf = slam.FastSLAM(n_particles, n_landmarks, rng=seed)
    pf.update(z, ids=ids)

    def detect():
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", segment.PathNotFoundWarning)
            return segment.detect_path(frame, theta_deg=theta_deg).mask

    mask = detect()
    gray = features.to_space(frame, "gray", theta_deg=theta_deg)

    def sift(m=mask):
        return features.detect_and_describe(gray, m)

    def pf_step():
        pf.predict((0.1, 0.0, 0.0))
        pf.update(z, ids=ids)

    def plan(m=mask):
        grid = planning.grid_from_cost(segment.cost_map(m), gain=10.0, threshold=0.5)
        h, w = m.shape
        start = (h - 1, w // 2)
        goal = planning.auto_goal(grid, start) if grid.cost[start] < np.inf else None
        return planning.dstar_lite(grid, start, goal) if goal is not None else None

    def whole():
        m = detect()
        sift(m)
        pf_step()
        plan(m)

    parts = [("colour stage alone (L2 + log-chroma + exp + equalise)", lambda: color.color_stage(frame, theta_deg)),
             ("path detection (colour stage included)", detect), ("SIFT inside the detected path", sift),
             (f"particle filter step ({n_particles} particles, {n_landmarks} observations)", pf_step),
             ("D* Lite on the pixel-density cost map", plan), ("whole step (detection + SIFT + filter + plan)", whole)]
    cv2.setNumThreads(1)
    return pd.DataFrame([{"step": name, "ms": time_call(fn, repeats=repeats)} for name, fn in parts])


def navigation_step_figures(table: pd.DataFrame, repeats: int) -> dict:
    """``ms_per_navigation_step`` (the whole step) and each part's time."""
    if not len(table):
        return {}
    keys = ("ms_step_color_stage", "ms_step_path_detection", "ms_step_sift_in_path", "ms_step_particle_filter",
            "ms_step_planning", "ms_per_navigation_step")
    figs = {k: figure(float(t), "ms", note=f"{name}, 240x320, one core, median of {repeats} runs")
            for k, (name, t) in zip(keys, zip(table["step"], table["ms"]))}
    figs["video_rate_fps"] = figure(VIDEO_RATE_FPS, "frames/s", note="the frame rate the whole step is held to")
    return figs


def _interval_word(figs: dict, key: str, below: str, above: str, neither: str) -> str:
    """``below`` / ``above`` when the 95 % interval of ``key`` lies below / above zero, else ``neither``."""
    from visnav.metrics.stats import interval_verdict

    w = interval_verdict(figs[key + "_lo95"]["value"], figs[key + "_hi95"]["value"], above=above, below=below)
    return neither if w == "not distinguishable" else w


def result_paragraph(figs: dict) -> object:
    """The result paragraph of notebook 01, rendered from its key figures: every comparison
    word comes from a paired interval (or says "not distinguishable")."""
    ms = figs["ms_per_frame_color_stage"]["value"]
    words = dict(fast="within" if ms <= 1000.0 / thesis.value("frames_per_second") else "outside")
    theta = "{theta_deg:full}°" if "theta_deg" in figs else "the angle run"
    text = ("**Result.** On the masked photos the log-chroma image has a shadow contrast of "
            "{shadow_contrast_log_chroma} against {shadow_contrast_grayscale} pooled standard deviations for "
            "grayscale (L2: {shadow_contrast_l2}); at " + theta + " the contrast is "
            "{shadow_contrast_log_chroma} against {shadow_contrast_log_chroma_calibrated} at the angle calibrated on "
            "each photo's own shadow edge")
    if "theta_photos_within_tolerance" in figs:
        text += (", within the tolerance on {theta_photos_within_tolerance} of {shadow_photos} photos (too few "
                 "photos for a verdict below three)")
    text += "."
    if "synth_shadow_contrast_log_chroma_minus_grayscale" in figs:
        shadow = ("less shadow than", "more shadow than", "an amount of shadow not distinguishable from")
        words["lc_word"] = _interval_word(figs, "synth_shadow_contrast_log_chroma_minus_grayscale", *shadow)
        words["l2_word"] = _interval_word(figs, "synth_shadow_contrast_l2_minus_grayscale", *shadow)
        text += (" On {synth_shadow_scenes} rendered scenes the log-chroma image leaves {lc_word} "
                 "grayscale (contrast {synth_shadow_contrast_log_chroma}, difference "
                 "{synth_shadow_contrast_log_chroma_minus_grayscale:sign}, 95 % paired interval "
                 "{synth_shadow_contrast_log_chroma_minus_grayscale_lo95:sign} to "
                 "{synth_shadow_contrast_log_chroma_minus_grayscale_hi95:sign}) and L2 {l2_word} grayscale "
                 "({synth_shadow_contrast_l2_minus_grayscale:sign}, "
                 "{synth_shadow_contrast_l2_minus_grayscale_lo95:sign} to "
                 "{synth_shadow_contrast_l2_minus_grayscale_hi95:sign})")
        if "synth_surface_contrast_log_chroma" in figs:
            text += ("; the lit path stays {synth_surface_contrast_log_chroma} pooled standard deviations from its "
                     "surround in log-chroma ({synth_surface_contrast_gray} in grayscale)")
        text += "."
    text += (" The colour stage takes {ms_per_frame_color_stage} ms per 240×320 frame, {fast} the thesis's "
             "60 frames per second, at {speedup_vs_numpy} times the speed of the same formulas in float32 numpy "
             "with lookup tables")
    if "ms_per_navigation_step" in figs:
        words["step_fits"] = ("within" if figs["ms_per_navigation_step"]["value"] <= 1000.0 / VIDEO_RATE_FPS
                              else "outside")
        text += ("; the whole navigation step the thesis says fits beside it (path detection, SIFT inside the "
                 "path, a particle-filter step and a D* Lite plan) takes {ms_per_navigation_step} ms, {step_fits} "
                 "a video frame at {video_rate_fps} frames per second")
    text += "."
    if "and_iou_gain_vs_l2" in figs:
        mask = ("a worse mask than", "a better mask than", "a mask not distinguishable from that of")
        words["and_l2"] = _interval_word(figs, "and_iou_gain_vs_l2", *mask)
        words["and_lc"] = _interval_word(figs, "and_iou_gain_vs_log_chroma", *mask)
        text += (" On {and_scenes} synthetic scenes the AND of the two models calls {false_path_share_and:pct} of "
                 "the true non-path pixels path (L2 alone {false_path_share_l2:pct}, log-chroma alone "
                 "{false_path_share_log_chroma:pct}) and keeps {path_recall_and:pct} of the path (L2 alone "
                 "{path_recall_l2:pct}, log-chroma alone {path_recall_log_chroma:pct}). By IoU with the true path, "
                 "which counts both, the AND gives {and_l2} L2 alone "
                 "({and_iou_gain_vs_l2:sign}, 95 % paired interval {and_iou_gain_vs_l2_lo95:sign} to "
                 "{and_iou_gain_vs_l2_hi95:sign}) and {and_lc} log-chroma alone "
                 "({and_iou_gain_vs_log_chroma:sign}, {and_iou_gain_vs_log_chroma_lo95:sign} to "
                 "{and_iou_gain_vs_log_chroma_hi95:sign}). Its noise can never exceed either band's, since the "
                 "AND keeps only pixels both call path; the comparison that can fail is the IoU.")
    return paragraph(text, figs, **words)


def key_figures(contrast: pd.DataFrame, calib: pd.DataFrame, timing: pd.DataFrame,
                theta_deg: float, and_scores: pd.DataFrame | None = None,
                scene_shadow: pd.DataFrame | None = None, step: pd.DataFrame | None = None,
                step_repeats: int = 0, seed: int = 0) -> dict:
    """The key figures of notebook 01 (``scene_shadow`` from :func:`scene_shadow_table`,
    ``step`` from :func:`navigation_step_table`, timed ``step_repeats`` times)."""
    stage = timing.iloc[-1]
    figs = {
        "shadow_contrast_grayscale": figure(float(contrast["grayscale"].mean()), "pooled sd",
                                            note="lit vs shadow side of the mask edge, mean over masked photos"),
        "shadow_contrast_l2": figure(float(contrast["l2"].mean()), "pooled sd"),
        "shadow_contrast_log_chroma": figure(float(contrast["log_chroma"].mean()), "pooled sd",
                                             note="at the angle run (figure theta_deg)"),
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
        figs.update(and_interval_figures(and_scores, seed))
    figs.update(theta_figures(contrast, theta_deg))
    if scene_shadow is not None:
        figs.update(scene_shadow_figures(scene_shadow, seed))
    if step is not None:
        figs.update(navigation_step_figures(step, step_repeats))
    return figs
