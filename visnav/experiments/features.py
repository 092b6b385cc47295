"""Experiment 03: SIFT on grayscale vs the log-chromaticity image (thesis 4.2, 5.2; Figs 5, 9-11, Table 2).

What is measured
----------------
- Fig 9: Harris and Shi-Tomasi corners on the grayscale image and on the
  log-chromaticity projection (eq 2) of frames whose cast shadows are known, and how
  many of the corners fall on a shadow edge (within ``edge_px`` of the shadow mask's
  boundary). The thesis showed this by eye on one private photo.
- Table 2: SIFT matches between two images of the same scene under different light,
  on grayscale and on the invariant image, full frame and restricted to the detected
  path (Fig 5). The thesis counted matches only; with a true homography we also count
  the *correct* ones (image-1 point mapped by the truth within ``tol_px`` of its
  image-2 point) and the precision. Two sources:

  * Oxford leuven (img1 vs img2..img6, decreasing exposure, true homographies);
  * synthetic same-scene pairs: one world and camera pose rendered at two times of
    day (:mod:`visnav.synth`), so the true homography is the identity.

- Figs 10-11: the matches of two pairs drawn (green correct, red wrong).

Images compared: ``gray``; ``invariant``, the thesis's viewable invariant image
(:func:`visnav.color.invariant_image`); ``log_chroma``, the projection stretched between
its percentiles (see :func:`visnav.features.to_space` for why both).

Image size
----------
Leuven's images are 900x600. By default they are used at full size (``leuven_scale =
1.0``); with another scale the images are resized and the true homography is carried
to the new pixel grid, ``H_s = S H S^-1`` with ``S`` the pixel-centre-aligned scaling.
Synthetic frames are rendered at the thesis's 240x320.
"""

from __future__ import annotations

import functools
import time
import warnings
from dataclasses import dataclass, field
from typing import Any, Sequence

import cv2
import numpy as np
import pandas as pd

from visnav import color, datasets, features, thesis
from visnav._checks import check_int
from visnav.experiments._report import Table, figure, show_table
from visnav.metrics import match_score, repeatability, wilson_interval
from visnav.plots import outline, panel_grid, show_image

__all__ = [
    "THESIS_TABLE2",
    "SPACES",
    "SPACE_LABELS",
    "REGIONS",
    "Pair",
    "scale_homography",
    "detect_path_quiet",
    "leuven_pairs",
    "SYNTH_TIME_PAIRS",
    "synth_pairs",
    "WEBCAM_CONDITIONS",
    "WEBCAM_PAIRS",
    "TRAIN_SEEDS",
    "TEST_SEEDS",
    "WEBCAM_SIZE",
    "WEBCAM_JPEG_QUALITY",
    "night_lighting",
    "webcam_pairs",
    "camera_angle",
    "ef_pairs",
    "CLASSICAL_SPACES",
    "available_spaces",
    "ordered_spaces",
    "BEST_MIN_PRECISION",
    "CLASSICAL_MIN_PRECISION",
    "TIME_BUDGET",
    "time_ratios",
    "pick_within_budget",
    "choice_table",
    "ABLATION_IMAGES",
    "ablation_name",
    "ablation_spaces",
    "bootstrap_ratio",
    "ablation_table",
    "ablation_figures",
    "modern_table2_figures",
    "homography_accuracy",
    "homography_figures",
    "timing_table",
    "timing_figures",
    "modern_paragraph",
    "matcher_summary",
    "HELDOUT_METHODS",
    "heldout_summary",
    "ANGLE_SOURCE",
    "CHROMA_GRID",
    "pooled",
    "pick_method",
    "Choice",
    "choose",
    "invariant_noise",
    "winners",
    "PairResult",
    "evaluate_pairs",
    "results_table",
    "side_by_side",
    "thesis_table2",
    "table2_with_thesis",
    "summary",
    "plot_fig5",
    "shadow_edges",
    "corner_images",
    "corners_on_shadow_edges",
    "synth_shadow_frames",
    "most_shadowed",
    "photo_shadow_frames",
    "fig9_summary",
    "plot_fig9",
    "shown_image",
    "plot_matches",
    "THESIS_TOTALS",
    "THESIS_MEETS_OR_EXCEEDS",
    "source_figures",
    "fig9_figures",
    "table2",
    "titled",
    "method_figures",
    "noise_figures",
    "table2_paragraph",
    "table2_figures",
    "choice_paragraph",
]

#: Thesis Table 2: (grayscale matches, log-chromaticity matches) for its seven private pairs.
THESIS_TABLE2: tuple[tuple[int, int], ...] = thesis.value("table2_matches")

#: Every method Table 2 compares (:data:`visnav.features.METHODS`), baselines first.
SPACES = tuple(features.METHODS)
SPACE_LABELS = {"gray": "grayscale", "invariant": "invariant image (thesis: exp + equalise)",
                "log_chroma": "log-chromaticity (percentile stretch)",
                "clahe": "CLAHE gray", "rootsift": "RootSIFT on gray",
                "clahe_rootsift": "RootSIFT on CLAHE gray",
                "robust_invariant": "robust invariant image", "opponent": "OpponentSIFT",
                "csift": "C-SIFT", "clahe_invariant_concat": "CLAHE gray + invariant, concatenated",
                "clahe+invariant": "CLAHE gray + invariant, union of keypoints"}
REGIONS = ("full", "path")

#: The methods whose matcher needs no optional extra.
CLASSICAL_SPACES = tuple(m for m in SPACES if features.split_method(m)[0] not in features.LEARNED)


def available_spaces(spaces: Sequence[str] = SPACES) -> tuple[str, ...]:
    """The methods of ``spaces`` that can run on this install (learned ones need their extra,
    the binary descriptors OpenCV's contrib modules)."""
    return tuple(m for m in spaces if not features.method_unavailable(m))


def ordered_spaces(present: Any) -> list[str]:
    """The methods in ``present``, those of :data:`SPACES` first in its order, then the rest
    (``"<matcher>@<image>"`` names) in their order of appearance."""
    seen = list(dict.fromkeys(str(x) for x in present))
    return [s for s in SPACES if s in seen] + [s for s in seen if s not in SPACES]


# --------------------------------------------------------------------------- pairs


@dataclass(frozen=True, eq=False)
class Pair:
    """Two images of one scene and the true mapping between their pixels.

    Attributes
    ----------
    name : str
    rgb1, rgb2 : (H, W, 3) uint8 arrays
    homography : (3, 3) float64 array
        True map of image-1 pixels to image-2 pixels (identity for a static camera).
    mask1, mask2 : (H, W) bool arrays or None
        Ground-plane (path) masks used for the ``"path"`` region.
    source : str
        ``"leuven"`` or ``"synth"``.
    meta : dict
    """

    name: str
    rgb1: np.ndarray
    rgb2: np.ndarray
    homography: np.ndarray
    mask1: np.ndarray | None = None
    mask2: np.ndarray | None = None
    source: str = ""
    meta: dict[str, Any] = field(default_factory=dict)


def _scaling(s: float | tuple[float, float]) -> np.ndarray:
    """Pixel-centre-aligned scaling ``x' = (x + 0.5) sx - 0.5`` (and y) as a 3x3 matrix."""
    sx, sy = (s, s) if np.isscalar(s) else (float(s[0]), float(s[1]))
    return np.array([[sx, 0, 0.5 * sx - 0.5], [0, sy, 0.5 * sy - 0.5], [0, 0, 1.0]])


def scale_homography(h: np.ndarray, scale1: float | tuple[float, float],
                     scale2: float | tuple[float, float] | None = None) -> np.ndarray:
    """The homography between two images after resizing them by ``scale1`` and ``scale2``.

    ``H_s = S2 H S1^-1``, normalised so that ``H_s[2, 2] == 1``. A scale is one factor
    or ``(sx, sy)`` (new width / old width, new height / old height).
    """
    scale2 = scale1 if scale2 is None else scale2
    hs = _scaling(scale2) @ np.asarray(h, np.float64) @ np.linalg.inv(_scaling(scale1))
    return hs / hs[2, 2]


def detect_path_quiet(rgb: np.ndarray) -> tuple[np.ndarray, str]:
    """:func:`visnav.segment.detect_path`'s mask, with any warning returned as a note."""
    from visnav.segment import detect_path

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        mask = detect_path(rgb).mask
    return mask, "; ".join(str(w.message) for w in caught)


def _resize(rgb: np.ndarray, scale: float) -> np.ndarray:
    if scale == 1.0:
        return np.ascontiguousarray(rgb)
    h, w = rgb.shape[:2]
    size = (max(8, round(w * scale)), max(8, round(h * scale)))
    return cv2.resize(np.ascontiguousarray(rgb), size, interpolation=cv2.INTER_AREA)


def leuven_pairs(scale: float = 1.0, targets: Sequence[int] = (2, 3, 4, 5, 6)) -> list[Pair]:
    """Oxford leuven img1 against img2..img6, with path masks from the path detector.

    Parameters
    ----------
    scale : float
        Resize factor for the 900x600 images (1.0 = full size); the true homographies
        are carried to the new pixel grid (see :func:`scale_homography`) with the
        per-axis factors actually used (``round(900 s) / 900`` across, ``round(600 s) /
        600`` down).
    targets : sequence of int
        Which imgN to pair with img1.
    """
    ds = datasets.load("oxford_leuven")
    ref = ds["img1"]
    rgb1 = _resize(ref.rgb, scale)
    mask1, note1 = detect_path_quiet(rgb1)
    out = []
    for n in targets:
        s = ds[f"img{n}"]
        rgb2 = _resize(s.rgb, scale)
        mask2, note2 = detect_path_quiet(rgb2)
        if scale == 1.0:
            h = np.asarray(s.homography, float)
        else:
            f1 = (rgb1.shape[1] / ref.shape[1], rgb1.shape[0] / ref.shape[0])
            f2 = (rgb2.shape[1] / s.shape[1], rgb2.shape[0] / s.shape[0])
            h = scale_homography(s.homography, f1, f2)
        notes = "; ".join(x for x in (note1, note2) if x)
        out.append(Pair(f"leuven 1-{n}", rgb1, rgb2, h, mask1, mask2, "leuven",
                        {"target": n, "scale": scale, "note": notes}))
    return out


#: Times of day (hours) of the synthetic pairs, one pair of times per scene.
SYNTH_TIME_PAIRS: tuple[tuple[float, float], ...] = (
    (9.0, 15.0), (8.0, 12.0), (10.0, 16.0), (7.5, 13.0), (11.0, 14.0), (9.0, 17.0), (8.0, 16.0))


def synth_pairs(
    n_pairs: int = 7,
    *,
    time_pairs: Sequence[tuple[float, float]] = SYNTH_TIME_PAIRS,
    seed: int = 0,
    sensor: str = "broad",
    weather: str = "clear",
    mask: str = "detected",
    size_m: float = 30.0,
) -> list[Pair]:
    """Same-scene pairs at two times of day from :mod:`visnav.synth` (true homography: identity).

    Pair ``i`` is world ``make_world(seed * 1000 + i)`` (layouts in turn) seen from the
    pose 3 m along its path, rendered at ``time_pairs[i % len(time_pairs)]`` with
    independent sensor noise, at 240x320.

    Parameters
    ----------
    n_pairs : int
    time_pairs : sequence of (float, float)
        Hours, each strictly between 6 and 18.
    seed : int
    sensor : {"broad", "narrow"}
        Camera spectral sensitivities (broad-band like a webcam, or narrow-band).
    weather : {"clear", "hazy", "overcast"}
    mask : {"detected", "truth"}
        The ``"path"`` region: :func:`visnav.segment.detect_path` on each frame (as the
        robot would have it), or the rendered path truth.
    size_m : float
        World size, metres.

    Returns
    -------
    list of Pair
        ``meta`` holds ``times``, ``shadow1`` / ``shadow2`` and ``ground1`` (masks for Fig 9).
    """
    from visnav import synth

    if mask not in ("detected", "truth"):
        raise ValueError(f"mask must be 'detected' or 'truth', got {mask!r}")
    if not time_pairs:
        raise ValueError("time_pairs must hold at least one pair of times, got none")
    out = []
    for i in range(int(n_pairs)):
        t = tuple(float(x) for x in time_pairs[i % len(time_pairs)])
        layout = synth.LAYOUTS[i % len(synth.LAYOUTS)]
        world = synth.make_world(seed * 1000 + i, layout, size_m=size_m)
        f1, f2 = synth.render_times_of_day(world, None, times=t, weather=weather, sensor=sensor,
                                           seed=seed * 1000 + i)
        notes = []
        if mask == "truth":
            m1, m2 = f1.path_mask, f2.path_mask
        else:
            (m1, n1), (m2, n2) = detect_path_quiet(f1.rgb), detect_path_quiet(f2.rgb)
            notes = [n for n in (n1, n2) if n]
        name = f"synth {i + 1} ({layout}, {t[0]:g}h vs {t[1]:g}h)"
        out.append(Pair(name, f1.rgb, f2.rgb, np.eye(3), m1, m2, "synth",
                        {"times": t, "layout": layout, "shadow1": f1.shadow_mask,
                         "shadow2": f2.shadow_mask, "ground1": f1.ground_mask,
                         "note": "; ".join(notes)}))
    return out


# --------------------------------------------------------------------------- webcam-like pairs

#: Conditions a static outdoor camera sees: (label, hour or None for night, weather).
WEBCAM_CONDITIONS: dict[str, tuple[float | None, str]] = {
    "clear 9h": (9.0, "clear"), "clear 15h": (15.0, "clear"), "overcast 12h": (12.0, "overcast"),
    "hazy 10h": (10.0, "hazy"), "night": (None, "night"),
}
#: The cross-time pairs of each webcam scene and the condition each pair tests.
WEBCAM_PAIRS: tuple[tuple[str, str, str], ...] = (
    ("clear 9h", "clear 15h", "daylight"), ("clear 9h", "overcast 12h", "weather"),
    ("hazy 10h", "clear 15h", "weather"), ("clear 9h", "night", "night"))
#: The training split: the webcam-like scenes every tuned choice of this experiment
#: (``features.BEST_METHOD``, ``features.ROBUST_CHROMA``, the angle source) is made on.
TRAIN_SEEDS: tuple[int, ...] = (500, 501, 502, 503)
#: Held-out webcam-like scenes (never used for a choice).
TEST_SEEDS: tuple[int, ...] = (600, 601, 602, 603, 604, 605)
#: A pole-mounted outdoor webcam: 640x480, 3 m up, pitched 15 degrees down.
WEBCAM_SIZE = (480, 640)
WEBCAM_JPEG_QUALITY = 70


def night_lighting():
    """Street-lamp night: no sun, a dim 2700 K sodium-like sky, a noisy high-gain sensor."""
    from visnav.synth.lighting import Lighting
    from visnav.synth.render import Capture

    return (Lighting(sun_temperature_k=3000.0, sky_temperature_k=2700.0, sun_irradiance=0.0,
                     sky_irradiance=0.002, visibility_m=3000.0, weather="custom"),
            Capture(jpeg_quality=WEBCAM_JPEG_QUALITY, full_well_e=400.0, read_noise_e=8.0))


def webcam_pairs(seeds: Sequence[int] = TEST_SEEDS, *, size: tuple[int, int] = WEBCAM_SIZE,
                 jpeg_quality: int = WEBCAM_JPEG_QUALITY,
                 pairs: Sequence[tuple[str, str, str]] = WEBCAM_PAIRS, size_m: float = 40.0) -> list[Pair]:
    """Cross-time pairs of a static outdoor camera, JPEG-compressed, at full resolution.

    Scene ``k`` is ``make_world(seed)`` (layouts in turn, ``size_m`` wide) seen by a fixed
    camera 3 m above the path's start, pitched 15 degrees down, rendered under each
    condition of :data:`WEBCAM_CONDITIONS` with independent sensor noise and stored
    as JPEG at ``jpeg_quality`` (webcam streams are JPEG). The camera does not move:
    the true homography is the identity.

    Returns
    -------
    list of Pair
        ``source = "webcam"``; ``meta`` holds ``condition`` (``"daylight"``,
        ``"weather"`` or ``"night"``) and ``seed``.
    """
    from visnav import synth
    from visnav.geometry import default_camera
    from visnav.synth.lighting import Lighting
    from visnav.synth.render import Capture, render_frame

    rows, cols = (int(v) for v in size)
    cam = default_camera(cols, rows, height_m=3.0, pitch_deg=15.0)
    day_capture = Capture(jpeg_quality=int(jpeg_quality))
    night, night_capture = night_lighting()
    night_capture = Capture(jpeg_quality=int(jpeg_quality), full_well_e=night_capture.full_well_e,
                            read_noise_e=night_capture.read_noise_e)
    wanted = sorted({c for a, b, _ in pairs for c in (a, b)}, key=list(WEBCAM_CONDITIONS).index)
    out = []
    for seed in seeds:
        world = synth.make_world(int(seed), synth.LAYOUTS[int(seed) % len(synth.LAYOUTS)], size_m=size_m)
        pose = synth.trajectory(world, 1, start_m=3.0, wobble_m=0.0)[0]
        noise = np.random.default_rng(np.random.SeedSequence([int(seed), 17])).integers(0, 2 ** 63, len(wanted))
        frames = {}
        for k, name in enumerate(wanted):
            hour, weather = WEBCAM_CONDITIONS[name]
            light, cap = (night, night_capture) if hour is None else (Lighting.at(hour, weather), day_capture)
            frames[name] = render_frame(world, pose, cam, light, capture=cap, rng=int(noise[k]),
                                        keep_linear=False).rgb
        for a, b, condition in pairs:
            out.append(Pair(f"webcam {seed} ({a} vs {b})", frames[a], frames[b], np.eye(3),
                            source="webcam", meta={"condition": condition, "seed": int(seed),
                                                   "conditions": (a, b)}))
    return out


def ef_pairs(scenes: Sequence[str] | None = None, *, scale: float = 1.0, limit: int | None = None) -> list[Pair]:
    """The EF scenes' cross-time pairs: each scene's img1 against every other of its images.

    Five real places by day, night and season (``data/ef_scenes``, Zitnick & Ramnath
    2011), with true homographies img1 -> imgN; held out (nothing is chosen on them).

    ``scale`` resizes every image (the homographies carried to the new grids, see
    :func:`scale_homography`); ``limit`` keeps the first pairs of each scene.

    Returns
    -------
    list of Pair
        ``source = "ef"``; ``meta`` holds ``scene`` and ``index`` N.
    """
    ds = datasets.load("ef_scenes")
    wanted = list(scenes) if scenes is not None else list(ds.meta["scenes"])
    unknown = [s for s in wanted if s not in ds.meta["scenes"]]
    if unknown:
        raise ValueError(f"unknown EF scene(s) {unknown}; the scenes are {', '.join(ds.meta['scenes'])}")
    out = []
    for scene in wanted:
        ref = ds[f"{scene}/img1"]
        a = _resize(np.ascontiguousarray(ref.image), scale)
        others = [smp for smp in ds if smp.meta["scene"] == scene and smp.meta["index"] > 1][:limit]
        for smp in others:
            b = _resize(np.ascontiguousarray(smp.image), scale)
            h = np.asarray(smp.homography, np.float64)
            if scale != 1.0:
                h = scale_homography(h, (a.shape[1] / ref.image.shape[1], a.shape[0] / ref.image.shape[0]),
                                     (b.shape[1] / smp.image.shape[1], b.shape[0] / smp.image.shape[0]))
            out.append(Pair(f"{scene} 1-{smp.meta['index']}", a, b, h, source="ef",
                            meta={"scene": scene, "index": int(smp.meta["index"])}))
    return out


def camera_angle(pairs: Sequence[Pair], source: str = "thesis", *, rng: int = 0) -> float:
    """The invariant direction for one camera's images.

    ``"thesis"``: 43.58 degrees. ``"entropy"``: :func:`visnav.color.calibrate_angle`
    (least-entropy projection) on every image of ``pairs`` (no truth is used, so a
    held-out camera may be calibrated on its own frames).
    """
    if source == "thesis":
        return color.THESIS_THETA_DEG
    if source != "entropy":
        raise ValueError(f"angle source must be 'thesis' or 'entropy', got {source!r}")
    images = [im for p in pairs for im in (p.rgb1, p.rgb2)]
    if not images:
        raise ValueError("camera_angle needs at least one pair, got none")
    return float(color.calibrate_angle(images, n_bootstrap=0, rng=rng).theta_deg)


#: How an invariant direction is found for a camera: chosen on the training split.
ANGLE_SOURCE = "thesis"

#: The robust-invariant settings tried on the training split by :func:`choose`.
CHROMA_GRID: tuple[dict, ...] = tuple(
    {"smoothing": sm, "sigma_px": sg} for sm, sg in
    (("none", 1.0), ("gaussian", 1.0), ("gaussian", 3.0), ("bilateral", 3.0)))


def pooled(table: pd.DataFrame, by: Sequence[str] = ("space",)) -> pd.DataFrame:
    """Correct matches, matches and pooled precision per group (e.g. per space)."""
    g = table.groupby(list(by), sort=False)[["correct", "matches"]].sum().reset_index()
    g["precision"] = np.where(g["matches"] > 0, g["correct"] / g["matches"].clip(lower=1), 0.0).round(4)
    return g


def pick_method(table: pd.DataFrame, min_precision: float = 0.8,
                candidates: Sequence[str] | None = None) -> str:
    """The method with the most correct matches among those at pooled precision >= ``min_precision``.

    Falls back to the most precise method when none reaches ``min_precision``.
    """
    g = pooled(table)
    if candidates is not None:
        g = g[g["space"].isin(list(candidates))]
    if g.empty:
        raise ValueError("the table holds none of the candidate methods")
    ok = g[g["precision"] >= min_precision]
    row = (ok.sort_values("correct", ascending=False, kind="stable") if len(ok)
           else g.sort_values("precision", ascending=False, kind="stable")).iloc[0]
    return str(row["space"])


#: Least pooled precision the recommended method must keep on the training split, with the
#: learned extra and without it (the classical fallback).
BEST_MIN_PRECISION = 0.85
CLASSICAL_MIN_PRECISION = 0.95
#: Most time per pair the recommended method may take, in units of OpenCV SIFT on CLAHE
#: gray timed on the same pairs in the same run.
TIME_BUDGET = 5.0


def time_ratios(table: pd.DataFrame, baseline: str = "clahe") -> pd.Series:
    """Per method: its summed time per pair over ``baseline``'s on the same pairs."""
    if not (table["space"] == baseline).any():
        raise ValueError(f"the table holds no {baseline!r} rows to time against")
    sec = table.groupby("space", sort=False)["seconds"].sum()
    return (sec / max(float(sec[baseline]), 1e-9)).round(3)


def pick_within_budget(table: pd.DataFrame, min_precision: float, time_budget: float = TIME_BUDGET,
                       candidates: Sequence[str] | None = None, baseline: str = "clahe") -> str:
    """The method with the most correct matches at pooled precision >= ``min_precision`` and
    at most ``time_budget`` times ``baseline``'s time per pair.

    Falls back to :func:`pick_method` over the methods within the time budget when none
    reaches the precision floor.
    """
    ratios = time_ratios(table, baseline)
    cand = [m for m in (candidates if candidates is not None else ratios.index) if m in ratios.index]
    fast = [m for m in cand if ratios[m] <= time_budget] or [baseline]
    return pick_method(table, min_precision, candidates=fast)


@dataclass(frozen=True)
class Choice:
    """What :func:`choose` picked on the training split, and the tables it looked at.

    ``method`` is the choice among every method that ran (learned ones included when
    their extra is installed); ``classical`` the choice among the classical ones (what
    ``best`` falls back to without the extra); ``learned`` whether learned methods ran.
    """

    method: str
    chroma: dict
    angle_source: str
    chroma_table: pd.DataFrame
    method_table: pd.DataFrame
    seeds: tuple[int, ...]
    classical: str = ""
    learned: bool = False


def choose(seeds: Sequence[int] = TRAIN_SEEDS, *, size: tuple[int, int] = WEBCAM_SIZE,
           ratio: float = 0.8, tol_px: float = 3.0, min_precision: float = BEST_MIN_PRECISION,
           classical_min_precision: float = CLASSICAL_MIN_PRECISION, time_budget: float = TIME_BUDGET,
           chroma_grid: Sequence[dict] = CHROMA_GRID, angle_sources: Sequence[str] = ("thesis", "entropy"),
           size_m: float = 40.0, spaces: Sequence[str] | None = None, workers: int = 1) -> Choice:
    """Re-derive the tuned choices of the feature stage on the training split.

    1. The robust invariant's smoothing (:data:`CHROMA_GRID`) and the angle source
       (``"thesis"`` or ``"entropy"``): the setting whose ``robust_invariant`` SIFT has
       the most correct matches over the training pairs.
    2. The method ``best`` stands for: :func:`pick_within_budget` over every method that
       can run here (``spaces``, default :func:`available_spaces`) with that setting, at
       precision >= ``min_precision`` and within ``time_budget`` x SIFT on CLAHE gray's
       time; and the classical fallback, the same over the classical methods at
       precision >= ``classical_min_precision``.

    Run as ``python -m visnav.experiments.features choose``; ``chroma_grid``,
    ``angle_sources`` and ``size_m`` exist to run a smaller version in tests.
    """
    pairs = webcam_pairs(seeds, size=size, size_m=size_m)
    rows = []
    for source in angle_sources:
        theta = camera_angle(pairs, source)
        for kw in chroma_grid:
            chroma = {**features.ROBUST_CHROMA, **kw}
            t = results_table(evaluate_pairs(pairs, spaces=("robust_invariant",), regions=("full",),
                                             ratio=ratio, tol_px=tol_px, theta_deg=theta, chroma=chroma,
                                             workers=workers))
            c, n = int(t["correct"].sum()), int(t["matches"].sum())
            rows.append({"angle source": source, "theta_deg": round(theta, 2), **kw, "correct": c,
                         "matches": n, "precision": round(c / n, 4) if n else 0.0})
    chroma_table = pd.DataFrame(rows)
    top = chroma_table.sort_values("correct", ascending=False, kind="stable").iloc[0]
    chroma = {**features.ROBUST_CHROMA, "smoothing": str(top["smoothing"]), "sigma_px": float(top["sigma_px"])}
    theta = float(top["theta_deg"])
    run = list(available_spaces(spaces if spaces is not None else SPACES))
    if "clahe" not in run:
        run.insert(0, "clahe")
    t = results_table(evaluate_pairs(pairs, spaces=run, regions=("full",), ratio=ratio, tol_px=tol_px,
                                     theta_deg=theta, chroma=chroma, workers=workers))
    t["condition"] = t["pair"].map({p.name: p.meta["condition"] for p in pairs})
    classical = [m for m in run if m in CLASSICAL_SPACES]
    method = pick_within_budget(t, min_precision, time_budget)
    fallback = pick_within_budget(t, classical_min_precision, time_budget, candidates=classical)
    learned = any(m not in CLASSICAL_SPACES for m in run)
    return Choice(method, chroma, str(top["angle source"]), chroma_table, t, tuple(int(x) for x in seeds),
                  fallback, learned)


def choice_table(choice: Choice) -> pd.DataFrame:
    """Every method of a :class:`Choice` pooled over the training pairs, with its time ratio."""
    g = pooled(choice.method_table).set_index("space")
    g["time x clahe"] = time_ratios(choice.method_table).reindex(g.index)
    return g.reindex(ordered_spaces(g.index))


def invariant_noise(pairs: Sequence[Pair], theta_deg: float = color.THESIS_THETA_DEG,
                    chroma: dict | None = None) -> dict[str, float]:
    """Mean :func:`visnav.color.noise_level` of one set's images, per image SIFT runs on.

    ``gray``: the luma; ``log_chroma``: the raw projection (eq 2); ``robust_invariant``:
    :func:`visnav.color.robust_log_chroma` over its measurable pixels.
    """
    kw = {**features.ROBUST_CHROMA, **(chroma or {})}
    out: dict[str, list[float]] = {"gray": [], "log_chroma": [], "robust_invariant": []}
    for p in pairs:
        for rgb in (p.rgb1, p.rgb2):
            out["gray"].append(color.noise_level(color.grayscale(rgb)))
            out["log_chroma"].append(color.noise_level(color.log_chroma(rgb, theta_deg)))
            proj, valid = color.robust_log_chroma(rgb, theta_deg, **kw)
            out["robust_invariant"].append(color.noise_level(proj, valid))
    return {k: float(np.mean(v)) if v else 0.0 for k, v in out.items()}


def winners(table: pd.DataFrame, by: str = "condition", min_precision: float = 0.8) -> pd.DataFrame:
    """Per group: the method with the most correct matches at precision >= ``min_precision``."""
    rows = []
    for key, g in table.groupby(by, sort=False):
        best = pick_method(g, min_precision)
        pg = pooled(g).set_index("space")
        rows.append({by: key, "winner": best, "correct": int(pg.loc[best, "correct"]),
                     "precision": float(pg.loc[best, "precision"]),
                     "clahe correct": int(pg.loc["clahe", "correct"]) if "clahe" in pg.index else None})
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------- matching


@dataclass(frozen=True, eq=False)
class PairResult:
    """Keypoints, matches and their correctness for one pair, space and region.

    ``repeatability`` is the share of image-1 keypoints (that map into image 2) with an
    image-2 keypoint within ``tol_px`` of their true position
    (:func:`visnav.metrics.repeatability`): the detector's part of the result, before
    any descriptor is compared.
    """

    pair: str
    space: str
    region: str
    kp1: features.Keypoints
    kp2: features.Keypoints
    matches: features.Matches
    correct: np.ndarray
    repeatability: float = 0.0
    note: str = ""
    seconds: float = 0.0
    corner_error_px: float = float("inf")

    def row(self) -> dict:
        s = match_score(self.correct)
        return {"pair": self.pair, "space": self.space, "region": self.region,
                "keypoints1": len(self.kp1), "keypoints2": len(self.kp2),
                "repeatability": round(self.repeatability, 4),
                "matches": s.n_matches, "correct": s.n_correct, "precision": round(s.precision, 4),
                "seconds": round(self.seconds, 4),
                "corner_error_px": round(self.corner_error_px, 3) if np.isfinite(self.corner_error_px) else None,
                "note": self.note}


def evaluate_pairs(
    pairs: Sequence[Pair],
    *,
    spaces: Sequence[str] = SPACES,
    regions: Sequence[str] = REGIONS,
    ratio: float = 0.8,
    tol_px: float = 3.0,
    window: float | None = None,
    theta_deg: float = color.THESIS_THETA_DEG,
    erode_px: int = 4,
    max_hole_px: int = 64,
    sift: dict | None = None,
    chroma: dict | None = None,
    workers: int = 1,
) -> list[PairResult]:
    """Detect, describe and match every pair in every space and region, timed.

    Each pair is matched by :func:`visnav.features.match_images` (one match per keypoint
    pair); ``seconds`` is the wall time of that call (both frames' features and the
    matching), and ``corner_error_px`` the homography accuracy of the matches. A region with no keypoints (an empty path mask, a blank frame) gives zero matches
    and a note, not an exception.

    Parameters
    ----------
    pairs : sequence of Pair
    spaces : sequence of str
        Methods (:data:`visnav.features.METHODS`; see :func:`visnav.features.extract`).
    regions : sequence of {"full", "path"}
        Whole frame, or only inside each pair's path masks.
    ratio : float
        Lowe's ratio.
    tol_px : float
        A match is correct when the true homography puts its image-1 point within this
        many pixels of its image-2 point.
    window : float, optional
        Search radius around the position the *true* homography predicts (an oracle
        for the odometry a robot would use); None = whole image.
    theta_deg : float
        Invariant direction, degrees.
    erode_px, max_hole_px : int
        Path-mask preparation (see :func:`visnav.features.detect_and_describe`).
    sift : dict, optional
        Further keyword arguments for :func:`visnav.features.detect_and_describe`.
    chroma : dict, optional
        Robust-invariant settings (default :data:`visnav.features.ROBUST_CHROMA`).
    workers : int
        Processes the pairs are spread over (1: this process).

    Returns
    -------
    list of PairResult, ordered by pair, region, space.
    """
    sift = dict(sift or {})
    kw = dict(spaces=tuple(spaces), regions=tuple(regions), ratio=ratio, tol_px=tol_px, window=window,
              theta_deg=theta_deg, erode_px=erode_px, max_hole_px=max_hole_px, sift=sift, chroma=chroma)
    for region in regions:
        if region == "path" and any(p.mask1 is None or p.mask2 is None for p in pairs):
            raise ValueError("region 'path' needs pairs with masks, got a pair without mask1/mask2")
    workers = check_int(workers, "workers", minimum=1)
    if workers == 1 or len(pairs) < 2:
        return [r for p in pairs for r in _evaluate_pair(p, **kw)]
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    # Forked workers inherit the pairs; each returns its pair's results in order. A worker
    # runs one pair at a time, so a learned matcher's torch gets one thread there (its
    # default, a thread per core in every worker, oversubscribes the cores).
    learned = any(features.split_method(sp)[0] in features.LEARNED for sp in spaces)
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork"),
                             initializer=_one_torch_thread if learned else None) as pool:
        chunks = list(pool.map(functools.partial(_evaluate_pair, **kw), pairs))
    return [r for chunk in chunks for r in chunk]


def _evaluate_pair(p: Pair, *, spaces: tuple[str, ...], regions: tuple[str, ...], ratio: float, tol_px: float,
                   window: float | None, theta_deg: float, erode_px: int, max_hole_px: int, sift: dict,
                   chroma: dict | None) -> list[PairResult]:
    """:func:`evaluate_pairs` of one pair: every region and space, timed."""
    results = []
    for region in regions:
        for space in spaces:
            m1, m2 = (p.mask1, p.mask2) if region == "path" else (None, None)
            expected = p.homography if window is not None else None
            notes = [p.meta.get("note", "")] if p.meta.get("note") else []
            _warm_up(space)
            start = time.perf_counter()
            found = features.match_images(p.rgb1, p.rgb2, space, mask1=m1, mask2=m2, ratio=ratio,
                                          expected=expected, window=window, theta_deg=theta_deg,
                                          chroma=chroma, erode_px=erode_px, max_hole_px=max_hole_px, **sift)
            seconds = time.perf_counter() - start
            k1, k2, m = _without_descriptors(found.kp1), _without_descriptors(found.kp2), found.matches
            c = features.match_correctness(m, p.homography, tol_px=tol_px)
            if len(k1) == 0 or len(k2) == 0:
                notes.append("no keypoints in " + " and ".join(
                    n for n, k in (("image 1", k1), ("image 2", k2)) if len(k) == 0))
            rep = repeatability(k1.xy, k2.xy, p.homography, tol_px=tol_px, shape2=p.rgb2.shape[:2])
            results.append(PairResult(p.name, space, region, k1, k2, m, c, rep, "; ".join(notes), seconds,
                                      _corner_error(m, p)))
    return results


def _one_torch_thread() -> None:
    """A pool worker's initializer: torch on one thread (in that worker process only)."""
    import torch

    torch.set_num_threads(1)


_WARM: set[str] = set()


def _warm_up(space: str) -> None:
    """Run a learned matcher once on a small frame, so that no pair's time holds its model loading."""
    base = features.split_method(space)[0]
    if base in features.LEARNED and base not in _WARM:
        frame = np.random.default_rng(0).integers(0, 256, (96, 128, 3), dtype=np.uint8)
        features.match_images(frame, frame, base)
        _WARM.add(base)


def _without_descriptors(kp: features.Keypoints) -> features.Keypoints:
    """The keypoints without their descriptors (what a result keeps: positions, for plots)."""
    return features.Keypoints(kp.xy, kp.size, kp.angle, kp.response, kp.descriptors[:, :0], kp.channel)


#: RANSAC reprojection threshold of the estimated homography, pixels (OpenCV's default).
RANSAC_PX = 3.0


def _corner_error(m: features.Matches, p: Pair) -> float:
    """Mean distance, pixels, between image 1's corners mapped by the homography estimated
    from the matches (RANSAC) and by the truth; inf with fewer than 4 matches or no fit."""
    if len(m) < 4:
        return float("inf")
    h, _ = cv2.findHomography(m.xy1.astype(np.float64), m.xy2.astype(np.float64), cv2.RANSAC, RANSAC_PX,
                              maxIters=2000, confidence=0.999)
    if h is None or not np.all(np.isfinite(h)):
        return float("inf")
    rows, cols = p.rgb1.shape[:2]
    corners = np.array([[0, 0], [cols - 1, 0], [cols - 1, rows - 1], [0, rows - 1]], np.float64)
    gap = features.project_points(h, corners) - features.project_points(p.homography, corners)
    err = float(np.mean(np.sqrt(np.einsum("ij,ij->i", gap, gap))))
    return err if np.isfinite(err) else float("inf")


def results_table(results: Sequence[PairResult]) -> pd.DataFrame:
    """One row per pair, space and region."""
    return pd.DataFrame([r.row() for r in results])


def side_by_side(table: pd.DataFrame) -> pd.DataFrame:
    """Table 2's layout: one row per pair and region, the spaces side by side.

    Columns ``<space> matches``, ``<space> correct``, ``<space> precision`` for each
    space in the table (``gray``, ``invariant``, ``log_chroma``).
    """
    rows = []
    spaces = ordered_spaces(table["space"])
    for (pair, region), g in table.groupby(["pair", "region"], sort=False):
        row: dict[str, Any] = {"pair": pair, "region": region}
        for space in spaces:
            r = g[g["space"] == space]
            if len(r):
                r = r.iloc[0]
                row[f"{space} matches"] = int(r["matches"])
                row[f"{space} correct"] = int(r["correct"])
                row[f"{space} precision"] = float(r["precision"])
        rows.append(row)
    return pd.DataFrame(rows)


def thesis_table2() -> pd.DataFrame:
    """The thesis's Table 2 (seven private pairs, matches only)."""
    return pd.DataFrame({"thesis set": [i + 1 for i in range(len(THESIS_TABLE2))],
                         "thesis gray": [a for a, _ in THESIS_TABLE2],
                         "thesis log-chroma": [b for _, b in THESIS_TABLE2]})


def table2_with_thesis(wide: pd.DataFrame, region: str = "path") -> pd.DataFrame:
    """Our pairs' match and correct-match counts for one region beside the thesis's rows.

    ``wide`` is :func:`side_by_side`'s table. Rows are aligned by position only: the
    thesis's pairs were private, so row i of one side has nothing to do with row i of
    the other. Blank cells where one side has fewer rows.
    """
    mine = wide[wide["region"] == region].reset_index(drop=True)
    cols = ["pair"] + [c for c in mine.columns if c.endswith(" matches") or c.endswith(" correct")]
    thesis = thesis_table2()
    n = max(len(mine), len(thesis))
    out = pd.concat([thesis.reindex(range(n)), mine[cols].reindex(range(n))], axis=1)
    return out.astype(object).where(out.notna(), "")


def summary(table: pd.DataFrame) -> pd.DataFrame:
    """Totals per space and region: matches, correct, pooled precision, mean repeatability."""
    grouped = table.groupby(["space", "region"], sort=False)
    g = grouped[["matches", "correct"]].sum().reset_index()
    g["precision"] = np.where(g["matches"] > 0, g["correct"] / g["matches"].clip(lower=1), 0.0).round(4)
    if "repeatability" in table:
        g["mean repeatability"] = grouped["repeatability"].mean().round(4).to_numpy()
    return g


# --------------------------------------------------------------------------- Fig 5


def plot_fig5(rgb: np.ndarray, mask: np.ndarray, space: str = "gray", *, erode_px: int = 4,
              max_hole_px: int = 64, theta_deg: float = color.THESIS_THETA_DEG):
    """Thesis Fig 5: SIFT keypoints on the full frame (left) vs restricted to the path (right)."""
    img = features.to_space(rgb, space, theta_deg=theta_deg)
    full = features.detect_and_describe(img)
    on = features.detect_and_describe(img, mask, erode_px=erode_px, max_hole_px=max_hole_px)
    used = features.erode_mask(features.fill_small_holes(mask, max_hole_px), erode_px)
    fig, axes = panel_grid(2, 2, (5, 4))
    for ax, kp, title in ((axes[0], full, "full frame"), (axes[1], on, "ground plane (path mask)")):
        show_image(ax, rgb, f"{title}: {len(kp)} keypoints")
        if kp is on:
            outline(ax, used, "cyan")
        if len(kp):
            ax.scatter(kp.xy[:, 0], kp.xy[:, 1], s=np.clip(kp.size, 2, 40) * 2, facecolors="none",
                       edgecolors="yellow", linewidths=0.7)
    fig.suptitle(f"Fig 5: SIFT keypoints ({SPACE_LABELS.get(space, space)}) on the full frame "
                 "vs on the detected path", fontsize=10)
    fig.tight_layout()
    return fig


# --------------------------------------------------------------------------- Fig 9


def shadow_edges(shadow_mask: np.ndarray, edge_px: int = 3) -> np.ndarray:
    """Pixels within ``edge_px`` of a shadow boundary (morphological gradient, widened)."""
    m = shadow_mask.astype(np.uint8)
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * edge_px + 1, 2 * edge_px + 1))
    return (cv2.dilate(m, k) != cv2.erode(m, k))


def corner_images(rgb: np.ndarray, theta_deg: float = color.THESIS_THETA_DEG) -> dict[str, np.ndarray]:
    """The two images Fig 9 compares: grayscale and the log-chromaticity projection."""
    return {"gray": color.grayscale(rgb), "log-chroma": color.log_chroma(rgb, theta_deg)}


def corners_on_shadow_edges(
    frames: Sequence[tuple[str, np.ndarray, np.ndarray, np.ndarray | None]],
    *,
    max_corners: int = 100,
    min_distance: int = 5,
    threshold_rel: float = 0.01,
    sigma: float = 1.5,
    edge_px: int = 3,
    theta_deg: float = color.THESIS_THETA_DEG,
) -> tuple[pd.DataFrame, dict]:
    """Harris and Shi-Tomasi corners per image and how many lie on a shadow edge.

    Parameters
    ----------
    frames : sequence of (name, rgb, shadow_mask, valid)
        ``valid`` (bool mask or None) is where corners and shadow edges are counted,
        e.g. the ground well below the horizon.
    max_corners : int
        The strongest corners kept per image, so both images are compared at the same
        number of corners.
    edge_px : int
        A corner within this many pixels of the shadow boundary is "on a shadow edge".

    Returns
    -------
    table : DataFrame
        One row per frame, image and detector: ``corners``, ``on_shadow_edge``,
        ``fraction`` (on_shadow_edge / corners) and ``edge_share``, the edge band's
        share of the valid area (the fraction corners placed at random would hit).
    corners : dict
        ``corners[(name, image, detector)]`` = (N, 2) xy, for drawing.
    """
    rows, pts = [], {}
    for name, rgb, shadow, valid in frames:
        edge = shadow_edges(shadow, edge_px)
        valid = np.ones(edge.shape, bool) if valid is None else np.asarray(valid, bool)
        edge = edge & valid
        for image, img in corner_images(rgb, theta_deg).items():
            for det in ("harris", "shi_tomasi"):
                c = features.detect_corners(img, det, sigma=sigma, min_distance=min_distance,
                                            threshold_rel=threshold_rel, max_corners=max_corners,
                                            mask=valid, exclude_border=max(3, min_distance))
                xi = np.clip(np.rint(c.xy).astype(int), 0, [edge.shape[1] - 1, edge.shape[0] - 1])
                on = int(edge[xi[:, 1], xi[:, 0]].sum()) if len(c) else 0
                pts[(name, image, det)] = c.xy
                rows.append({"frame": name, "image": image, "detector": det, "corners": len(c),
                             "on_shadow_edge": on, "fraction": round(on / len(c), 4) if len(c) else 0.0,
                             "edge_share": round(float(edge[valid].mean()) if valid.any() else 0.0, 4)})
    return pd.DataFrame(rows), pts


def synth_shadow_frames(pairs: Sequence[Pair], horizon_margin_px: int = 10) -> list[tuple]:
    """Fig 9 inputs from synthetic pairs: both frames of each pair that have cast shadows,
    counted on the ground more than ``horizon_margin_px`` below the horizon (the far
    ground is a blur of shadows)."""
    out = []
    for p in pairs:
        if p.source != "synth":
            continue
        ground = features.erode_mask(p.meta["ground1"], horizon_margin_px)
        t1, t2 = p.meta["times"]
        for k, (rgb, shadow, t) in enumerate(((p.rgb1, p.meta["shadow1"], t1), (p.rgb2, p.meta["shadow2"], t2))):
            if (shadow & ground).any():
                out.append((f"{p.name.split(' (')[0]} at {t:g}h", rgb, shadow, ground))
    return out


def most_shadowed(frames: Sequence[tuple], edge_px: int = 3) -> tuple:
    """The frame whose shadow-edge band covers the largest share of its counted area."""
    def share(f):
        _, _, shadow, valid = f
        e = shadow_edges(shadow, edge_px)
        return float(e[valid].mean()) if valid is not None and valid.any() else float(e.mean())
    if not frames:
        raise ValueError("frames must not be empty, got no frames")
    return max(frames, key=share)


def photo_shadow_frames(max_side: int = 480) -> list[tuple]:
    """Fig 9 inputs from the bundled real ground photos with shadow masks (``shadow_ground``)."""
    out = []
    for s in datasets.load("shadow_ground").samples:
        if s.shadow_mask is None or s.image.ndim != 3:
            continue
        rgb, m = np.ascontiguousarray(s.rgb), np.asarray(s.shadow_mask, bool)
        scale = min(1.0, max_side / max(rgb.shape[:2]))
        if scale < 1.0:
            rgb = _resize(rgb, scale)
            m = cv2.resize(m.astype(np.uint8), (rgb.shape[1], rgb.shape[0]),
                           interpolation=cv2.INTER_NEAREST).astype(bool)
        out.append((s.name, rgb, m, None))
    return out


def fig9_summary(table: pd.DataFrame) -> pd.DataFrame:
    """Corners on shadow edges pooled over frames, per image and detector."""
    g = table.groupby(["image", "detector"], sort=False)[["corners", "on_shadow_edge"]].sum().reset_index()
    g["fraction"] = np.where(g["corners"] > 0, g["on_shadow_edge"] / g["corners"].clip(lower=1), 0.0).round(4)
    return g


def plot_fig9(frame: tuple, corners: dict, table: pd.DataFrame,
              theta_deg: float = color.THESIS_THETA_DEG):
    """Thesis Fig 9: Harris (red) and Shi-Tomasi (blue) on grayscale (left) vs log-chroma (right).

    ``frame`` is one ``(name, rgb, shadow_mask, valid)`` entry given to
    :func:`corners_on_shadow_edges`; ``corners`` and ``table`` are what it returned.
    """
    name, rgb, shadow, valid = frame
    imgs = corner_images(rgb, theta_deg)
    detectors = (("harris", "red", "Harris"), ("shi_tomasi", "blue", "Shi-Tomasi"))
    fig, axes = panel_grid(2, 2, (5, 4))
    for ax, (image, img) in zip(axes, imgs.items()):
        counts = []
        for det, _, label in detectors:
            r = table[(table["frame"] == name) & (table["image"] == image) & (table["detector"] == det)]
            if len(r):
                counts.append(f"{label} {int(r['on_shadow_edge'].iloc[0])}/{int(r['corners'].iloc[0])}")
        show_image(ax, img, f"{image}: on shadow edges " + ", ".join(counts))
        outline(ax, shadow, "yellow", lw=0.6)
        if valid is not None:
            outline(ax, valid, "cyan", lw=0.6, ls="dashed")
        for det, col, label in detectors:
            xy = corners[(name, image, det)]
            if len(xy):
                ax.plot(xy[:, 0], xy[:, 1], "*", color=col, ms=5, label=label)
    axes[0].legend(loc="lower right", fontsize=7)
    fig.suptitle(f"Fig 9: corners on grayscale vs log-chromaticity, {name} "
                 "(yellow: shadow boundary)", fontsize=10)
    fig.tight_layout()
    return fig


# --------------------------------------------------------------------------- Figs 10-11


#: Most lines of each kind (correct, wrong) a match drawing shows; the title gives the counts.
DRAWN_LINES = 120


def _draw_pair(ax, img1: np.ndarray, img2: np.ndarray, res: PairResult | None, title: str) -> None:
    a = img1 if img1.ndim == 3 else np.dstack([img1] * 3)
    b = img2 if img2.ndim == 3 else np.dstack([img2] * 3)
    h = max(a.shape[0], b.shape[0])
    canvas = np.zeros((h, a.shape[1] + b.shape[1], 3), np.uint8)
    canvas[:a.shape[0], :a.shape[1]] = a
    canvas[:b.shape[0], a.shape[1]:] = b
    if res is not None and len(res.matches):
        sc = match_score(res.correct)
        title += f": {sc.n_matches} matches, {sc.n_correct} correct"
    elif res is not None:
        title += ": 0 matches"
    show_image(ax, canvas, title)
    if res is not None and len(res.matches):
        m = res.matches
        from matplotlib.collections import LineCollection

        for ok, col in ((True, "lime"), (False, "red")):
            sel = np.flatnonzero(res.correct == ok)
            if sel.size:
                # At most DRAWN_LINES lines of each kind, evenly taken, so dense matches stay readable.
                sel = sel[np.unique(np.linspace(0, sel.size - 1, min(sel.size, DRAWN_LINES)).round().astype(int))]
                p2 = m.xy2[sel] + np.float32([a.shape[1], 0])
                segs = np.stack([m.xy1[sel], p2], axis=1)
                ax.add_collection(LineCollection(segs, colors=col, linewidths=0.5, alpha=0.7))


def shown_image(rgb: np.ndarray, method: str, theta_deg: float = color.THESIS_THETA_DEG) -> np.ndarray:
    """The image a method's keypoints are drawn on: the single image it detects on."""
    name = features.resolve_method(method)
    base, image = features.split_method(name)
    if image == "rgb":
        return rgb
    if image:
        name = {"invariant": "robust_invariant", "clahe+invariant": "clahe"}.get(image, image)
    space = {"rootsift": "gray", "opponent": "gray", "csift": "gray", "clahe_rootsift": "clahe",
             "clahe_invariant_concat": "clahe", "clahe+invariant": "clahe"}.get(name, name)
    return features.to_space(rgb, space, theta_deg=theta_deg)


def plot_matches(pair: Pair, results: Sequence[PairResult], region: str = "path",
                 label: str = "Fig 10", spaces: Sequence[str] = ("gray", "invariant"),
                 theta_deg: float = color.THESIS_THETA_DEG, max_hole_px: int = 64, originals: bool = True,
                 width_in: float = 5.5):
    """Thesis Figs 10-11: originals (top, unless ``originals=False``), then one row of drawn
    matches per space, ``width_in`` inches wide.

    Lines join matched keypoints: green when the true homography agrees, red when not.
    With ``region="path"`` the path masks are outlined in cyan on the originals.
    """
    by = {(r.space, r.region): r for r in results if r.pair == pair.name}
    w = pair.rgb1.shape[1] + pair.rgb2.shape[1]
    h = max(pair.rgb1.shape[0], pair.rgb2.shape[0])
    height = width_in * h / w
    fig, axes = panel_grid(int(originals) + len(spaces), 1, (width_in, height + 0.4))
    axes = list(np.atleast_1d(axes))
    if originals:
        _draw_pair(axes[0], pair.rgb1, pair.rgb2, None, f"{pair.name}: originals")
        if region == "path" and pair.mask1 is not None:
            for k, m in ((0, pair.mask1), (1, pair.mask2)):
                outline(axes[0], features.fill_small_holes(m, max_hole_px), "cyan", x_offset=k * pair.rgb1.shape[1])
    for ax, space in zip(axes[int(originals):], spaces):
        a, b = (shown_image(x, space, theta_deg) for x in (pair.rgb1, pair.rgb2))
        _draw_pair(ax, a, b, by.get((space, region)), f"{SPACE_LABELS.get(space, space)}, {region}")
    fig.suptitle(f"{label}: matches (green correct, red wrong; at most {DRAWN_LINES} lines of each drawn)",
                 fontsize=10)
    fig.tight_layout()
    return fig


# --------------------------------------------------------------------------- key figures


THESIS_TOTALS = {"gray": sum(a for a, _ in THESIS_TABLE2), "invariant": sum(b for _, b in THESIS_TABLE2)}
#: Pairs of thesis Table 2 where log-chromaticity found at least as many matches as grayscale.
THESIS_MEETS_OR_EXCEEDS = sum(b >= a for a, b in THESIS_TABLE2) / len(THESIS_TABLE2)


def source_figures(table: pd.DataFrame, prefix: str, region: str, *, thesis: bool = False,
                   spaces: Sequence[str] | None = None) -> dict[str, dict]:
    """Pooled precision and match / correct-match totals per space for one source and region.

    Keys: ``<prefix>_precision_<space>``, ``<prefix>_correct_<space>``,
    ``<prefix>_matches_<space>``. With ``thesis=True`` the match totals carry the sums
    of thesis Table 2 (its log-chromaticity column beside ``invariant``), and
    ``<prefix>_invariant_meets_gray`` the share of pairs where the invariant image
    found at least as many matches as grayscale (thesis: 4 of 7).
    """
    figs: dict[str, dict] = {}
    t = table[table["region"] == region]
    spaces = list(spaces or ordered_spaces(t["space"]))
    where = f"{region} region" if region == "path" else "full frame"
    for space in spaces:
        ts = t[t["space"] == space]
        n, c = int(ts["matches"].sum()), int(ts["correct"].sum())
        prec = c / n if n else 0.0
        figs[f"{prefix}_precision_{space}"] = figure(
            round(prec, 4), "fraction",
            note=f"{c} of {n} matches correct, pooled over {len(ts)} pairs, {where}"
            + ("" if n else "; no matches, precision taken as 0"))
        figs[f"{prefix}_correct_{space}"] = figure(
            c, "matches", note=f"correct matches summed over {len(ts)} pairs, {where}")
        if "repeatability" in ts and len(ts):
            figs[f"{prefix}_repeatability_{space}"] = figure(
                round(float(ts["repeatability"].mean()), 4), "fraction",
                note=f"share of image-1 keypoints detected again within tol_px in image 2, "
                     f"mean over {len(ts)} pairs, {where}")
        th = THESIS_TOTALS.get(space) if thesis else None
        figs[f"{prefix}_matches_{space}"] = figure(
            n, "matches", thesis=th,
            note=f"matches summed over {len(ts)} pairs, {where}"
            + ("; thesis: sum of its Table 2 over 7 private pairs" if th is not None else ""))
    if thesis and {"gray", "invariant"} <= set(spaces):
        g = t[t["space"] == "gray"].set_index("pair")["matches"]
        i = t[t["space"] == "invariant"].set_index("pair")["matches"]
        common = g.index.intersection(i.index)
        share = float((i[common] >= g[common]).mean()) if len(common) else 0.0
        figs[f"{prefix}_invariant_meets_gray"] = figure(
            round(share, 4), "fraction of pairs", thesis=round(THESIS_MEETS_OR_EXCEEDS, 4),
            note=f"pairs where the invariant image has at least as many matches as grayscale "
                 f"({int(round(share * len(common)))} of {len(common)}), {where}; thesis: 4 of 7")
    return figs


def fig9_figures(table: pd.DataFrame, prefix: str) -> dict[str, dict]:
    """Share of corners on shadow edges per image (both detectors pooled), and the chance level."""
    figs: dict[str, dict] = {}
    if table.empty:
        return figs
    for image, key in (("gray", "gray"), ("log-chroma", "log_chroma")):
        t = table[table["image"] == image]
        n, on = int(t["corners"].sum()), int(t["on_shadow_edge"].sum())
        figs[f"{prefix}_shadow_edge_fraction_{key}"] = figure(
            round(on / n, 4) if n else 0.0, "fraction",
            note=f"{on} of {n} Harris + Shi-Tomasi corners within the edge band of a shadow "
                 f"boundary, {t['frame'].nunique()} frames" + ("" if n else "; no corners, taken as 0"))
    chance = table.drop_duplicates("frame")["edge_share"].mean()
    figs[f"{prefix}_shadow_edge_chance"] = figure(
        round(float(chance), 4), "fraction", note="mean share of the counted area inside the edge band "
        "(what corners placed at random would score)")
    return figs



# --------------------------------------------------------------------------- Table 2, every method


def table2(table: pd.DataFrame, region: str = "full") -> pd.DataFrame:
    """Table 2 with every method: one row per method, ``correct / matches`` per pair, pooled.

    Rows follow :data:`SPACES` (baselines first); the last columns are the pooled
    ``correct``, ``matches`` and ``precision``, with its 95 % Wilson interval
    (``precision_lo95``, ``precision_hi95``; blank without matches).
    """
    t = table[table["region"] == region]
    pairs = list(dict.fromkeys(t["pair"]))
    rows = []
    for space in ordered_spaces(t["space"]):
        ts = t[t["space"] == space].set_index("pair")
        row: dict[str, Any] = {"method": space}
        for p in pairs:
            if p in ts.index:
                row[p] = f"{int(ts.loc[p, 'correct'])} / {int(ts.loc[p, 'matches'])}"
        c, n = int(ts["correct"].sum()), int(ts["matches"].sum())
        lo, hi = wilson_interval(c, n) if n else (None, None)
        row.update({"correct": c, "matches": n, "precision": round(c / n, 4) if n else 0.0,
                    "precision_lo95": lo, "precision_hi95": hi})
        rows.append(row)
    return pd.DataFrame(rows).set_index("method")


def titled(df: pd.DataFrame, title: str) -> Table:
    """A table with a caption in the shared report style (:func:`show_table`).

    Column levels are joined into one header (``correct daylight``); unnamed index levels
    get a header (``group`` for the outer level of a concatenation, whose unnamed integer
    row numbers are dropped), so no cell is headed ``level_0``.
    """
    d = df.copy()
    if isinstance(d.columns, pd.MultiIndex):
        d.columns = [" ".join(str(x) for x in col if str(x)) for col in d.columns]
    concatenated = d.index.nlevels > 1
    for i in reversed(range(1, d.index.nlevels)):  # a concatenation's row numbers
        if d.index.names[i] is None and pd.api.types.is_integer_dtype(d.index.levels[i]):
            d.index = d.index.droplevel(i)
    if not (isinstance(d.index, pd.RangeIndex) and d.index.name is None):
        d.index = d.index.set_names([name if name is not None else ("group" if concatenated and i == 0 else "item")
                                     for i, name in enumerate(d.index.names)])
    return show_table(d, title)


def method_figures(table: pd.DataFrame, prefix: str, region: str = "full", *,
                   what: str = "", by_condition: bool = False) -> dict[str, dict]:
    """Key figures of one set: correct matches and precision per method, ``best`` against CLAHE.

    Keys ``<prefix>_correct_<method>``, ``<prefix>_precision_<method>``,
    ``<prefix>_winner`` (the method with the most correct matches at precision >= 0.8,
    as a string), ``<prefix>_best_over_clahe`` (correct matches of ``best`` over those
    of OpenCV SIFT on CLAHE gray) and, with ``by_condition``, the same ratio and the
    winner per ``condition`` column value.
    """
    t = table[table["region"] == region]
    best = features.resolve_method("best")
    where = f"{t['pair'].nunique()} pairs{', ' + what if what else ''}, {'full frame' if region == 'full' else region}"
    figs: dict[str, dict] = {}
    g = pooled(t).set_index("space")
    for space in ordered_spaces(g.index):
        c, n = int(g.loc[space, "correct"]), int(g.loc[space, "matches"])
        figs[f"{prefix}_correct_{space}"] = figure(c, "matches", note=f"{c} of {n} correct, {where}")
        figs[f"{prefix}_precision_{space}"] = figure(
            float(g.loc[space, "precision"]), "fraction",
            note=f"{c} of {n} matches correct, {where}" + ("" if n else "; no matches, taken as 0"))
        if n and space in (best, "clahe"):  # the headline comparison: a 95 % Wilson interval
            for end, v in zip(("lo", "hi"), wilson_interval(c, n)):
                figs[f"{prefix}_wilson_{end}_{space}"] = figure(
                    round(v, 4), "fraction", note=f"95 % Wilson interval of the precision of {space} "
                    f"({'lower' if end == 'lo' else 'upper'} end), {c} of {n}, {where}")
    figs[f"{prefix}_winner"] = figure(pick_method(t), "method",
                                      note=f"most correct matches at pooled precision >= 0.8, {where}")

    def ratio(sub: pd.DataFrame, key: str, label: str) -> None:
        gg = pooled(sub).set_index("space")
        if best in gg.index and "clahe" in gg.index:
            base = int(gg.loc["clahe", "correct"])
            figs[key] = figure(round(float(gg.loc[best, "correct"]) / base, 4) if base else 0.0, "x",
                               note=f"correct matches of best ({best}) over OpenCV SIFT on CLAHE gray "
                                    f"({int(gg.loc[best, 'correct'])} vs {base}), {label}")
    ratio(t, f"{prefix}_best_over_clahe", where)
    if by_condition and "condition" in t:
        for cond, sub in t.groupby("condition", sort=False):
            label = f"{cond} pairs ({sub['pair'].nunique()}), {what}"
            ratio(sub, f"{prefix}_{cond}_best_over_clahe", label)
            figs[f"{prefix}_{cond}_precision_best"] = figure(
                float(pooled(sub).set_index("space").loc[best, "precision"]) if (sub["space"] == best).any()
                else 0.0, "fraction", note=f"precision of best ({best}), {label}")
            figs[f"{prefix}_{cond}_winner"] = figure(
                pick_method(sub), "method", note=f"most correct matches at precision >= 0.8, {label}")
    return figs


def noise_figures(noise: dict[str, float], prefix: str, what: str) -> dict[str, dict]:
    """:func:`invariant_noise`'s levels as key figures ``<prefix>_noise_<image>``."""
    return {f"{prefix}_noise_{k}": figure(round(v, 4), "fraction of spread",
                                          note=f"pixel noise (Immerkaer) over the 5-95 % range, mean over {what}")
            for k, v in noise.items()}


def _wilson(figs: dict, prefix: str, space: str, inside: bool = False) -> str:
    """`` (95 % Wilson interval {lo} to {hi})`` template of a precision figure (``; ...``
    when already inside parentheses), or nothing without one."""
    lo, hi = f"{prefix}_wilson_lo_{space}", f"{prefix}_wilson_hi_{space}"
    if not (figs.get(lo) and figs.get(hi)):
        return ""
    text = f"95 % Wilson interval {{{lo}}} to {{{hi}}}"
    return f"; {text}" if inside else f" ({text})"


#: What ``--space best`` is aimed at on held-out cross-time pairs: this many times the correct
#: matches of OpenCV SIFT on CLAHE gray at least at this pooled precision, with the learned
#: extra (``TARGET_RATIO``, ``MIN_PRECISION``) and without it (the classical fallback).
TARGET_RATIO = 5.0
MIN_PRECISION = 0.85
CLASSICAL_TARGET_RATIO = 1.3
CLASSICAL_MIN_PRECISION_TARGET = 0.95


def table2_figures(figs: dict[str, dict], *, webcam: str = "webcam", target: float | None = None,
                   min_precision: float | None = None) -> dict[str, dict]:
    """The figures :func:`table2_paragraph` quotes beyond the measured ones: the target and
    the precision floor it compares with (the learned or the classical one, after what
    ``best`` is on this install), and the RootSIFT share of the gain."""
    best = features.resolve_method("best")
    learned = features.split_method(best)[0] in features.LEARNED
    if target is None:
        target = TARGET_RATIO if learned else CLASSICAL_TARGET_RATIO
    if min_precision is None:
        min_precision = MIN_PRECISION if learned else CLASSICAL_MIN_PRECISION_TARGET
    out = {"table2_target_ratio": figure(float(target), "x", note="correct matches of best over CLAHE gray aimed for"),
           "table2_min_precision": figure(float(min_precision), "fraction", note="least pooled precision aimed for")}
    root, base = f"{webcam}_correct_clahe_rootsift", f"{webcam}_correct_clahe"
    if root in figs and figs[root]["value"] and base in figs:
        out[f"{webcam}_rootsift_over_clahe"] = figure(
            round(figs[root]["value"] / max(figs[base]["value"], 1), 4), "x",
            note="correct matches of RootSIFT on CLAHE gray over CLAHE gray")
        out[f"{webcam}_best_over_rootsift"] = figure(
            round(figs[f"{webcam}_correct_{best}"]["value"] / figs[root]["value"], 4), "x",
            note="correct matches of best over RootSIFT on CLAHE gray")
    return out


def table2_paragraph(figs: dict[str, dict], *, webcam: str = "webcam", leuven: str = "leuven",
                     synth: str = "synth_full"):
    """The result of Table 2, rendered from ``figs`` (:func:`visnav.experiments.paragraph`):
    every number is a key figure (the targets of :func:`table2_figures` included, added
    here when ``figs`` lacks them), every verdict word is chosen by a comparison."""
    from visnav.experiments._report import paragraph

    figs = {**table2_figures(figs, webcam=webcam), **figs}
    best = features.resolve_method("best")
    target, min_precision = figs["table2_target_ratio"]["value"], figs["table2_min_precision"]["value"]
    ratio = figs[f"{webcam}_best_over_clahe"]["value"]
    prec = figs[f"{webcam}_precision_{best}"]["value"]
    words = {"met": "met" if ratio >= target and prec >= min_precision else "not met"}
    parts = [
        f"On the held-out webcam-like pairs, `--space best` (`{best}`) finds "
        f"{{{webcam}_correct_{best}}} correct matches at precision {{{webcam}_precision_{best}}}"
        f"{_wilson(figs, webcam, best)}, "
        f"{{{webcam}_best_over_clahe}}x the {{{webcam}_correct_clahe}} of OpenCV SIFT on CLAHE gray "
        f"(precision {{{webcam}_precision_clahe}}{_wilson(figs, webcam, 'clahe', inside=True)}): the target of "
        "{table2_target_ratio}x at precision >= {table2_min_precision} is **{met}**."]
    conds = [k[len(webcam) + 1:-len('_best_over_clahe')] for k in figs
             if k.startswith(webcam + "_") and k.endswith("_best_over_clahe") and k != f"{webcam}_best_over_clahe"]
    if conds:
        by = {c: figs[f"{webcam}_{c}_best_over_clahe"]["value"] for c in conds}
        lo, hi = min(by, key=by.get), max(by, key=by.get)
        parts.append("By condition: " + ", ".join(
            f"{c} {{{webcam}_{c}_best_over_clahe}}x (precision {{{webcam}_{c}_precision_best}})" for c in conds)
            + f"; it gains most in {hi} and least in {lo}"
            + ("" if by[lo] >= target else ", where it falls short of {table2_target_ratio}x") + ".")
        wins = {c: figs[f"{webcam}_{c}_winner"]["value"] for c in conds}
        parts.append("The method with the most correct matches at precision >= {table2_min_precision} is "
                     + ", ".join(f"`{w}` in {c}" for c, w in wins.items()) + ".")
    for key, name in ((leuven, "Oxford leuven"), (synth, "the synthetic times-of-day pairs (full frame)")):
        if f"{key}_best_over_clahe" not in figs:
            continue
        r = figs[f"{key}_best_over_clahe"]["value"]
        parts.append(
            f"On {name}, best gives {{{key}_best_over_clahe}}x the correct matches of CLAHE gray "
            f"({'more' if r > 1 else 'fewer' if r < 1 else 'as many'}), precision "
            f"{{{key}_precision_{best}}}; the winner there is `{figs[f'{key}_winner']['value']}`; "
            f"the thesis's invariant image has precision {{{key}_precision_invariant}} "
            f"against gray's {{{key}_precision_gray}}.")
    if f"{webcam}_rootsift_over_clahe" in figs and best == "clahe+invariant":
        parts.insert(1,
            f"Of that gain, RootSIFT on CLAHE gray alone gives {{{webcam}_rootsift_over_clahe}}x "
            f"({{{webcam}_correct_clahe_rootsift}} correct); with the invariant image's own keypoints, best has "
            f"{{{webcam}_best_over_rootsift}}x its correct matches.")
    inv, gray = f"{webcam}_correct_robust_invariant", f"{webcam}_correct_clahe"
    if inv in figs:
        words["inv_verdict"] = "beats" if figs[inv]["value"] > figs[gray]["value"] else "does not replace"
        parts.append(
            f"Alone, the robust invariant image finds {{{inv}}} correct matches on the webcam pairs "
            f"(precision {{{webcam}_precision_robust_invariant}}) against CLAHE gray's {{{gray}}}: it {{inv_verdict}} "
            "gray, and its value is in the matches it adds to it.")
    return paragraph(" ".join(parts), figs, **words)


# --------------------------------------------------------------------------- every matcher


#: The images the thesis's question is asked of, for any matcher: gray, CLAHE gray, the
#: robust invariant image, and the union of CLAHE gray's and the invariant's matches.
ABLATION_IMAGES = ("gray", "clahe", "invariant", "clahe+invariant")


#: The methods of :data:`SPACES` that are a matcher on one of :data:`ABLATION_IMAGES`.
_ABLATION_ALIASES = {("sift", "gray"): "gray", ("sift", "clahe"): "clahe", ("sift", "invariant"): "robust_invariant",
                     ("rootsift", "gray"): "rootsift", ("rootsift", "clahe"): "clahe_rootsift",
                     ("rootsift", "clahe+invariant"): "clahe+invariant"}


def ablation_name(matcher: str, image: str) -> str:
    """The method that runs ``matcher`` on ``image`` (a :data:`SPACES` name where there is one)."""
    if (matcher, image) in _ABLATION_ALIASES:
        return _ABLATION_ALIASES[(matcher, image)]
    return matcher if features.split_method(matcher) == (matcher, image) else f"{matcher}@{image}"


def ablation_spaces(matchers: Sequence[str]) -> list[str]:
    """The methods of every matcher that can run here on every :data:`ABLATION_IMAGES`."""
    return [ablation_name(m, im) for m in matchers if not features.method_unavailable(m) for im in ABLATION_IMAGES]


def bootstrap_ratio(table: pd.DataFrame, num: str, den: str, *, n_boot: int = 2000, rng: int = 0,
                    level: float = 0.95) -> tuple[float, float, float, int]:
    """Ratio of summed correct matches of method ``num`` over ``den``, with a bootstrap interval.

    Pairs are resampled with replacement (``n_boot`` times, generator seeded by ``rng``);
    the interval holds the central ``level`` of the resampled ratios.

    Returns
    -------
    ratio, lo, hi : float
        0 where ``den`` has no correct match.
    n : int
        Pairs both methods ran on.
    """
    a = table[table["space"] == num].groupby("pair", sort=False)["correct"].sum()
    b = table[table["space"] == den].groupby("pair", sort=False)["correct"].sum()
    common = a.index.intersection(b.index)
    x, y = a[common].to_numpy(float), b[common].to_numpy(float)
    if not len(common) or y.sum() == 0:
        return 0.0, 0.0, 0.0, int(len(common))
    g = np.random.default_rng(rng)
    idx = g.integers(0, len(x), size=(int(n_boot), len(x)))
    sy = y[idx].sum(axis=1)
    boot = np.where(sy > 0, x[idx].sum(axis=1) / np.maximum(sy, 1e-12), 0.0)
    lo, hi = np.quantile(boot, [(1 - level) / 2, (1 + level) / 2])
    return float(x.sum() / y.sum()), float(lo), float(hi), int(len(common))


def _verdict(lo: float, hi: float) -> str:
    """``"more"`` / ``"fewer"`` when the interval excludes 1, else ``"not distinguishable"``."""
    return "more" if lo > 1 else "fewer" if hi < 1 else "not distinguishable"


def ablation_table(table: pd.DataFrame, matchers: Sequence[str], *, n_boot: int = 2000,
                   rng: int = 0) -> pd.DataFrame:
    """The thesis's question per matcher: correct matches and precision on each image, and two
    ratios with bootstrap 95 % intervals over pairs: the invariant image alone over gray,
    and the union over CLAHE gray (whether adding the invariant's matches helps).

    ``table`` holds :func:`ablation_spaces`'s methods; a matcher absent from it is skipped.
    """
    rows = []
    g = pooled(table).set_index("space")
    for m in matchers:
        names = {im: ablation_name(m, im) for im in ABLATION_IMAGES}
        if not all(n in g.index for n in names.values()):
            continue
        row: dict[str, Any] = {"matcher": m}
        for im, n in names.items():
            row[f"correct {im}"] = int(g.loc[n, "correct"])
            row[f"precision {im}"] = float(g.loc[n, "precision"])
        for key, num, den in (("invariant / gray", names["invariant"], names["gray"]),
                              ("union / clahe", names["clahe+invariant"], names["clahe"])):
            r, lo, hi, n_pairs = bootstrap_ratio(table, num, den, n_boot=n_boot, rng=rng)
            lo, hi = round(lo, 3), round(hi, 3)  # the verdict reads the interval as printed
            row.update({key: round(r, 3), f"{key} lo95": lo, f"{key} hi95": hi, f"{key} verdict": _verdict(lo, hi)})
        row["pairs"] = n_pairs
        rows.append(row)
    return pd.DataFrame(rows).set_index("matcher") if rows else pd.DataFrame()


def ablation_figures(ablation: pd.DataFrame, prefix: str, what: str) -> dict[str, dict]:
    """Key figures of :func:`ablation_table`: ``<prefix>_ablation_<matcher>_<ratio>`` (``invariant_over_gray``,
    ``union_over_clahe``) with ``_lo95`` / ``_hi95``, and ``<prefix>_ablation_<matcher>_correct_<image>``."""
    figs: dict[str, dict] = {}
    for m, row in ablation.iterrows():
        n = int(row["pairs"])
        for key, col, label in (("invariant_over_gray", "invariant / gray", "robust invariant over gray"),
                                ("union_over_clahe", "union / clahe", "CLAHE gray + invariant union over CLAHE gray")):
            base = f"{prefix}_ablation_{m}_{key}"
            figs[base] = figure(float(row[col]), "x", note=f"correct matches of {m}, {label}, {n} pairs, {what}")
            for end in ("lo95", "hi95"):
                figs[f"{base}_{end}"] = figure(float(row[f"{col} {end}"]), "x",
                                               note=f"bootstrap 95 % interval over {n} pairs "
                                                    f"({'lower' if end == 'lo95' else 'upper'} end), {what}")
        for im in ABLATION_IMAGES:
            figs[f"{prefix}_ablation_{m}_correct_{im}"] = figure(
                int(row[f"correct {im}"]), "matches", note=f"correct matches of {m} on {im}, {n} pairs, {what}")
            figs[f"{prefix}_ablation_{m}_precision_{im}"] = figure(
                float(row[f"precision {im}"]), "fraction", note=f"precision of {m} on {im}, {n} pairs, {what}")
    return figs


def modern_table2_figures(ablation: pd.DataFrame, matcher: str, what: str) -> dict[str, dict]:
    """Table 2 asked of a modern matcher: ``table2_modern_*`` key figures (the matcher, n, and
    the two ratios of :func:`ablation_table` with their intervals). Empty when it did not run."""
    if ablation.empty or matcher not in ablation.index:
        return {}
    row = ablation.loc[matcher]
    n = int(row["pairs"])
    figs = {"table2_modern_matcher": figure(matcher, "method", note=f"the modern matcher Table 2 is asked of, {what}"),
            "table2_modern_pairs": figure(n, "pairs", note=f"held-out pairs, {what}")}
    for key, col in (("invariant_over_gray", "invariant / gray"), ("union_over_clahe", "union / clahe")):
        figs[f"table2_modern_{key}"] = figure(float(row[col]), "x", note=f"correct matches of {matcher}, {col}, "
                                                                       f"{n} pairs, {what}")
        for end in ("lo95", "hi95"):
            figs[f"table2_modern_{key}_{end}"] = figure(float(row[f"{col} {end}"]), "x",
                                                        note=f"bootstrap 95 % interval over pairs, {what}")
    for im in ABLATION_IMAGES:
        figs[f"table2_modern_precision_{im}"] = figure(float(row[f"precision {im}"]), "fraction",
                                                       note=f"precision of {matcher} on {im}, {what}")
    return figs


#: Corner-error thresholds of the homography accuracy, pixels.
HOMOGRAPHY_PX = (3.0, 5.0)


def homography_accuracy(table: pd.DataFrame, thresholds: Sequence[float] = HOMOGRAPHY_PX) -> pd.DataFrame:
    """Per method: the share of pairs whose RANSAC homography from the matches maps image 1's
    corners within each threshold of where the truth maps them (mean corner error)."""
    rows = []
    for space in ordered_spaces(table["space"]):
        t = table[table["space"] == space]
        err = t["corner_error_px"].astype(float).fillna(np.inf).to_numpy()
        row: dict[str, Any] = {"method": space, "pairs": len(t)}
        for th in thresholds:
            row[f"within {th:g} px"] = round(float(np.mean(err <= th)), 4) if len(err) else 0.0
        rows.append(row)
    return pd.DataFrame(rows).set_index("method")


def homography_figures(acc: pd.DataFrame, prefix: str, what: str) -> dict[str, dict]:
    """:func:`homography_accuracy` as ``<prefix>_homography_<px>px_<method>`` key figures."""
    figs = {}
    for m, row in acc.iterrows():
        for col in [c for c in acc.columns if c.startswith("within ")]:
            px = col.split()[1]
            figs[f"{prefix}_homography_{px}px_{m}"] = figure(
                float(row[col]), "fraction of pairs",
                note=f"pairs whose estimated homography maps the corners within {px} px (mean), "
                     f"{int(row['pairs'])} pairs, {what}")
    return figs


def timing_table(table: pd.DataFrame, baseline: str = "clahe") -> pd.DataFrame:
    """Per method: median seconds per pair and the summed time over ``baseline``'s."""
    med = table.groupby("space", sort=False)["seconds"].median()
    out = pd.DataFrame({"median s per pair": med.round(4)})
    if (table["space"] == baseline).any():
        out[f"time x {baseline}"] = time_ratios(table, baseline)
    return out.reindex(ordered_spaces(out.index))


def timing_figures(table: pd.DataFrame, prefix: str, what: str, baseline: str = "clahe") -> dict[str, dict]:
    """``<prefix>_time_over_clahe_<method>`` (summed time per pair over SIFT on CLAHE gray's, same
    run) and ``<prefix>_seconds_<method>`` (median seconds per pair)."""
    t = timing_table(table, baseline)
    figs = {}
    n = table["pair"].nunique()
    for m, row in t.iterrows():
        figs[f"{prefix}_seconds_{m}"] = figure(float(row["median s per pair"]), "s",
                                               note=f"median time per pair, {n} pairs, {what}")
        if f"time x {baseline}" in t:
            figs[f"{prefix}_time_over_clahe_{m}"] = figure(float(row[f"time x {baseline}"]), "x",
                                                           note=f"time per pair over SIFT on CLAHE gray, "
                                                                f"same run, {n} pairs, {what}")
    return figs


def modern_paragraph(figs: dict[str, dict], ablation_prefix: str = "ef"):
    """The thesis's question asked of the modern matcher, rendered from ``figs``: each verdict
    word follows its bootstrap interval ("more" / "fewer" only when the interval excludes 1)."""
    from visnav.experiments._report import paragraph

    if "table2_modern_matcher" not in figs:
        return paragraph("No modern matcher ran here, so Table 2 was not asked of one.", figs)
    words = {"matcher": str(figs["table2_modern_matcher"]["value"])}
    for key in ("invariant_over_gray", "union_over_clahe"):
        words[key] = _verdict(figs[f"table2_modern_{key}_lo95"]["value"], figs[f"table2_modern_{key}_hi95"]["value"])
    text = ("Asked of `{matcher}` on {table2_modern_pairs} held-out pairs: on the robust invariant image alone it "
            "finds {table2_modern_invariant_over_gray}x the correct matches it finds on gray (bootstrap 95 % "
            "interval {table2_modern_invariant_over_gray_lo95} to {table2_modern_invariant_over_gray_hi95}: "
            "**{invariant_over_gray}**), at precision {table2_modern_precision_invariant} against "
            "{table2_modern_precision_gray}; adding the invariant image's matches to CLAHE gray's gives "
            "{table2_modern_union_over_clahe}x CLAHE gray's correct matches (interval "
            "{table2_modern_union_over_clahe_lo95} to {table2_modern_union_over_clahe_hi95}: **{union_over_clahe}**), "
            "at precision {table2_modern_precision_clahe+invariant} against {table2_modern_precision_clahe}.")
    return paragraph(text, figs, **words)


def matcher_summary(table: pd.DataFrame, baseline: str = "clahe") -> pd.DataFrame:
    """The issue-style summary per method: correct, precision, x ``baseline`` correct, time x ``baseline``."""
    g = pooled(table).set_index("space")
    base = int(g.loc[baseline, "correct"]) if baseline in g.index else 0
    g[f"x {baseline} correct"] = (g["correct"] / base).round(3) if base else 0.0
    if (table["space"] == baseline).any():
        g[f"time x {baseline}"] = time_ratios(table, baseline)
    return g.reindex(ordered_spaces(g.index))


def choice_paragraph(choice: Choice) -> str:
    """What :func:`choose` found on the training split, against the library's settings, as Markdown."""
    g = choice_table(choice)
    agree_chroma = (choice.angle_source == ANGLE_SOURCE
                    and all(choice.chroma.get(k) == features.ROBUST_CHROMA.get(k) for k in ("smoothing", "sigma_px")))
    library = features.BEST_METHOD if choice.learned else features.BEST_CLASSICAL
    agree = agree_chroma and choice.method == library and (not choice.classical
                                                            or choice.classical == features.BEST_CLASSICAL)
    base = int(g.loc["clahe", "correct"]) if "clahe" in g.index else 0

    def said(m: str) -> str:
        return (f"`{m}` ({int(g.loc[m, 'correct'])} correct of {int(g.loc[m, 'matches'])}, precision "
                f"{g.loc[m, 'precision']:.2f}, {g.loc[m, 'time x clahe']:.2f}x the time of SIFT on CLAHE gray)")

    learned = ("" if choice.learned else " The learned matchers (extra `match-learned`) are not installed "
               "here, so only the classical methods ran.")
    text = (f"On the training scenes {list(choice.seeds)} the method with the most correct matches at pooled "
            f"precision >= {BEST_MIN_PRECISION} within {TIME_BUDGET:g}x SIFT's time is {said(choice.method)}; "
            f"among the classical methods at precision >= {CLASSICAL_MIN_PRECISION} it is "
            f"{said(choice.classical or choice.method)}; CLAHE gray finds {base}.{learned} The robust invariant "
            f"is smoothed by `{choice.chroma['smoothing']}` at {choice.chroma['sigma_px']:g} px with the "
            f"`{choice.angle_source}` angle. The library's `best` is `{features.BEST_METHOD}` with the learned "
            f"extra and `{features.BEST_CLASSICAL}` without it, with `{features.ROBUST_CHROMA['smoothing']}` at "
            f"{features.ROBUST_CHROMA['sigma_px']:g} px and the `{ANGLE_SOURCE}` angle: "
            f"**{'this run agrees' if agree else 'this run chose differently'}**.")
    return text


#: The methods ``python -m visnav.experiments.features heldout`` scores (those installed).
HELDOUT_METHODS = ("clahe", "clahe_rootsift", "clahe+invariant", "teblid", "beblid", "teblid@clahe+invariant",
                   "xfeat", "xfeat_star", "xfeat_lighterglue", "xfeat_lighterglue@clahe+invariant",
                   "aliked_lightglue", "disk_lightglue")


def heldout_summary(workers: int = 2, methods: Sequence[str] = HELDOUT_METHODS,
                    sets: Sequence[str] = ("ef", "webcam")) -> dict[str, pd.DataFrame]:
    """:func:`matcher_summary` (with the homography accuracy on the EF scenes) of every installed
    method of ``methods`` and of ``best`` on the held-out EF scenes and webcam-like scenes."""
    spaces = list(dict.fromkeys(available_spaces([*methods, features.resolve_method("best")])))
    out = {}
    loaders = {"ef": ("EF scenes", ef_pairs), "webcam": ("webcam-like", lambda: webcam_pairs(TEST_SEEDS))}
    for key in sets:
        if key not in loaders:
            raise ValueError(f"sets must be among {', '.join(loaders)}, got {key!r}")
    for name, pairs in ((loaders[k][0], loaders[k][1]()) for k in sets):
        t = results_table(evaluate_pairs(pairs, spaces=spaces, regions=("full",), workers=workers))
        summary = matcher_summary(t)
        if name == "EF scenes":
            summary = summary.join(homography_accuracy(t).drop(columns="pairs"))
        summary.insert(0, "pairs", t["pair"].nunique())
        out[name] = summary
    return out


if __name__ == "__main__":  # pragma: no cover - the re-derivation command
    import sys

    if sys.argv[1:2] == ["heldout"]:
        for name, summary in heldout_summary(sets=sys.argv[2:] or ("ef", "webcam")).items():
            print(f"{name} (best = {features.resolve_method('best')}):")
            print(summary.to_string())
        sys.exit(0)
    if sys.argv[1:] != ["choose"]:
        sys.exit("usage: python -m visnav.experiments.features choose | heldout [ef] [webcam]")
    ch = choose(workers=2)
    print(ch.chroma_table.to_string(index=False))
    print(choice_table(ch).to_string())
    print(f"training scenes {list(ch.seeds)}: best = {ch.method!r} (learned methods ran: {ch.learned}), "
          f"classical fallback = {ch.classical!r}, robust invariant {ch.chroma}, angle source {ch.angle_source!r}")
