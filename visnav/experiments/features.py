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

import warnings
from dataclasses import dataclass, field
from typing import Any, Sequence

import cv2
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from visnav import color, datasets, features
from visnav.experiments._report import figure
from visnav.metrics import match_score, repeatability

#: Thesis Table 2: (grayscale matches, log-chromaticity matches) for its seven private pairs.
THESIS_TABLE2: tuple[tuple[int, int], ...] = ((10, 25), (4, 4), (25, 22), (125, 103), (34, 18), (1, 1), (3, 4))

SPACES = ("gray", "invariant", "log_chroma")
SPACE_LABELS = {"gray": "grayscale", "invariant": "invariant image (thesis: exp + equalise)",
                "log_chroma": "log-chromaticity (percentile stretch)"}
REGIONS = ("full", "path")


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

    def row(self) -> dict:
        s = match_score(self.correct)
        return {"pair": self.pair, "space": self.space, "region": self.region,
                "keypoints1": len(self.kp1), "keypoints2": len(self.kp2),
                "repeatability": round(self.repeatability, 4),
                "matches": s.n_matches, "correct": s.n_correct, "precision": round(s.precision, 4),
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
) -> list[PairResult]:
    """Detect, describe and match every pair in every space and region.

    Keypoints of an image shared by several pairs (leuven's img1) are computed once.
    A region with no keypoints (an empty path mask, a blank frame) gives zero matches
    and a note, not an exception.

    Parameters
    ----------
    pairs : sequence of Pair
    spaces : sequence of {"gray", "invariant", "log_chroma"}
        Images SIFT runs on (see :func:`visnav.features.to_space`).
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

    Returns
    -------
    list of PairResult, ordered by pair, region, space.
    """
    sift = dict(sift or {})
    cache: dict[tuple[int, str, str], features.Keypoints] = {}

    def kps(rgb: np.ndarray, mask: np.ndarray | None, space: str, region: str) -> features.Keypoints:
        key = (id(rgb), id(mask) if region == "path" else 0, space, region)
        if key not in cache:
            img = features.to_space(rgb, space, theta_deg=theta_deg)
            m = mask if region == "path" else None
            if region == "path" and m is None:
                raise ValueError("region 'path' needs pairs with masks, got a pair without mask1/mask2")
            cache[key] = features.detect_and_describe(img, m, erode_px=erode_px,
                                                      max_hole_px=max_hole_px, **sift)
        return cache[key]

    results = []
    for p in pairs:
        for region in regions:
            for space in spaces:
                k1 = kps(p.rgb1, p.mask1, space, region)
                k2 = kps(p.rgb2, p.mask2, space, region)
                expected = p.homography if window is not None else None
                m = features.match(k1, k2, ratio=ratio, expected=expected, window=window)
                c = features.match_correctness(m, p.homography, tol_px=tol_px)
                notes = [p.meta.get("note", "")] if p.meta.get("note") else []
                if len(k1) == 0 or len(k2) == 0:
                    notes.append("no keypoints in " + " and ".join(
                        n for n, k in (("image 1", k1), ("image 2", k2)) if len(k) == 0))
                rep = repeatability(k1.xy, k2.xy, p.homography, tol_px=tol_px, shape2=p.rgb2.shape[:2])
                results.append(PairResult(p.name, space, region, k1, k2, m, c, rep, "; ".join(notes)))
    return results


def results_table(results: Sequence[PairResult]) -> pd.DataFrame:
    """One row per pair, space and region."""
    return pd.DataFrame([r.row() for r in results])


def side_by_side(table: pd.DataFrame) -> pd.DataFrame:
    """Table 2's layout: one row per pair and region, the spaces side by side.

    Columns ``<space> matches``, ``<space> correct``, ``<space> precision`` for each
    space in the table (``gray``, ``invariant``, ``log_chroma``).
    """
    rows = []
    spaces = [s for s in SPACES if (table["space"] == s).any()]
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
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, kp, title in ((axes[0], full, "full frame"), (axes[1], on, "ground plane (path mask)")):
        ax.imshow(rgb)
        if kp is on:
            ax.contour(used.astype(float), levels=[0.5], colors="cyan", linewidths=0.7)
        if len(kp):
            ax.scatter(kp.xy[:, 0], kp.xy[:, 1], s=np.clip(kp.size, 2, 40) * 2, facecolors="none",
                       edgecolors="yellow", linewidths=0.7)
        ax.set_title(f"{title}: {len(kp)} keypoints", fontsize=9)
        ax.axis("off")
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
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, (image, img) in zip(axes, imgs.items()):
        ax.imshow(img, cmap="gray")
        ax.contour(shadow.astype(float), levels=[0.5], colors="yellow", linewidths=0.6)
        if valid is not None:
            ax.contour(valid.astype(float), levels=[0.5], colors="cyan", linewidths=0.6,
                       linestyles="dashed")
        counts = []
        for det, col, label in (("harris", "red", "Harris"), ("shi_tomasi", "blue", "Shi-Tomasi")):
            xy = corners[(name, image, det)]
            if len(xy):
                ax.plot(xy[:, 0], xy[:, 1], "*", color=col, ms=5, label=label)
            r = table[(table["frame"] == name) & (table["image"] == image) & (table["detector"] == det)]
            if len(r):
                counts.append(f"{label} {int(r['on_shadow_edge'].iloc[0])}/{int(r['corners'].iloc[0])}")
        ax.set_title(f"{image}: on shadow edges " + ", ".join(counts), fontsize=9)
        ax.axis("off")
    axes[0].legend(loc="lower right", fontsize=7)
    fig.suptitle(f"Fig 9: corners on grayscale vs log-chromaticity, {name} "
                 "(yellow: shadow boundary)", fontsize=10)
    fig.tight_layout()
    return fig


# --------------------------------------------------------------------------- Figs 10-11


def _draw_pair(ax, img1: np.ndarray, img2: np.ndarray, res: PairResult | None, title: str) -> None:
    a = img1 if img1.ndim == 3 else np.dstack([img1] * 3)
    b = img2 if img2.ndim == 3 else np.dstack([img2] * 3)
    h = max(a.shape[0], b.shape[0])
    canvas = np.zeros((h, a.shape[1] + b.shape[1], 3), np.uint8)
    canvas[:a.shape[0], :a.shape[1]] = a
    canvas[:b.shape[0], a.shape[1]:] = b
    ax.imshow(canvas)
    if res is not None and len(res.matches):
        m = res.matches
        from matplotlib.collections import LineCollection

        for ok, col in ((True, "lime"), (False, "red")):
            sel = res.correct == ok
            if sel.any():
                p2 = m.xy2[sel] + np.float32([a.shape[1], 0])
                segs = np.stack([m.xy1[sel], p2], axis=1)
                ax.add_collection(LineCollection(segs, colors=col, linewidths=0.6, alpha=0.8))
        s = match_score(res.correct)
        title += f": {s.n_matches} matches, {s.n_correct} correct"
    elif res is not None:
        title += ": 0 matches"
    ax.set_title(title, fontsize=9)
    ax.axis("off")


def plot_matches(pair: Pair, results: Sequence[PairResult], region: str = "path",
                 label: str = "Fig 10", spaces: Sequence[str] = ("gray", "invariant"),
                 theta_deg: float = color.THESIS_THETA_DEG, max_hole_px: int = 64):
    """Thesis Figs 10-11: originals (top), then one row of drawn matches per space.

    Lines join matched keypoints: green when the true homography agrees, red when not.
    With ``region="path"`` the path masks are outlined in cyan on the originals.
    """
    by = {(r.space, r.region): r for r in results if r.pair == pair.name}
    w = pair.rgb1.shape[1] + pair.rgb2.shape[1]
    h = max(pair.rgb1.shape[0], pair.rgb2.shape[0])
    height = 8.0 * h / w
    fig, axes = plt.subplots(1 + len(spaces), 1, figsize=(8, (height + 0.4) * (1 + len(spaces))))
    _draw_pair(axes[0], pair.rgb1, pair.rgb2, None, f"{pair.name}: originals")
    if region == "path" and pair.mask1 is not None:
        for k, m in ((0, pair.mask1), (1, pair.mask2)):
            m = features.fill_small_holes(m, max_hole_px)
            off = k * pair.rgb1.shape[1]
            axes[0].contour(np.arange(m.shape[1]) + off, np.arange(m.shape[0]), m.astype(float),
                            levels=[0.5], colors="cyan", linewidths=0.7)
    for ax, space in zip(axes[1:], spaces):
        a, b = (features.to_space(x, space, theta_deg=theta_deg) for x in (pair.rgb1, pair.rgb2))
        _draw_pair(ax, a, b, by.get((space, region)), f"{SPACE_LABELS.get(space, space)}, {region}")
    fig.suptitle(f"{label}: SIFT matching (green correct, red wrong)", fontsize=10)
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
    spaces = list(spaces or [s for s in ("gray", "invariant", "log_chroma") if (t["space"] == s).any()])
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
