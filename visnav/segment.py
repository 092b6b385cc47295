"""Path detection (thesis 4.1.3): which pixels of a frame are traversable path.

The robot stands on the path, so a region at the bottom centre of the frame (the *seed
region*) is path by assumption. Its colour statistics decide what else is path.

Detectors
---------
:func:`detect_path`
    The thesis detector, named ``"invariant"`` (or ``"thesis"``) in :func:`detect` and
    ``visnav detect --method``; not to be confused with the invariant *image*
    (:func:`visnav.color.invariant_image`, the ``"invariant"`` space of
    :mod:`visnav.features` and :mod:`visnav.motion`). One binary image per colour model (L2-normalised RGB, eq 1, and
    the log-chromaticity projection, eq 2): a pixel passes a model when every channel
    lies within ``k`` standard deviations of the seed region's mean (the deviation
    floored at ``std_floor``). The two binary images are ANDed, the largest blob that
    touches the seed region is kept, holes are optionally filled.
:func:`detect_path_color`
    The same procedure on plain RGB (the "without colour invariance" column of Table 1).
:func:`detect_path_kmeans`
    k-means clustering (scikit-learn) of per-pixel features; the path is the cluster most
    of the seed region falls in, then the same blob step (the thesis's reference method).
:func:`detect_path_likelihood`
    Ours: a per-frame likelihood model of the seed's surface in the log-chromaticity
    plane (after Alvarez & Lopez 2011): noise-aware bands whose width follows each
    pixel's brightness, an illuminant band that lets darker pixels be bluer (shadow) and
    brighter ones warmer (sun), a brightness gate, morphological clean-up, the blob step
    and hole filling.

The blob step
-------------
The connected components (8-connectivity) of the combined mask are labelled. The largest
component that overlaps the seed region is kept. When no component overlaps the seed
region, the largest component in the frame is kept instead (the thesis's literal "largest
blob") and a :class:`PathNotFoundWarning` is emitted, because the robot-on-path
assumption failed for this frame.

Warnings
--------
:class:`PathNotFoundWarning` (a ``UserWarning``) is emitted, and the result's ``found``
is False, in exactly these cases:

* fewer than ``min_lit_fraction`` of the seed region's pixels are brighter than
  ``dark_level`` (an all-black or nearly black frame): no statistics can be trusted, and
  every returned mask is empty;
* the combined mask is empty: the returned mask is empty;
* no blob touches the seed region: the largest blob elsewhere is returned (see above).

A seed region that does not lie inside the image is a ``ValueError``.

References
----------
.. [1] West, "Enhanced Visual Navigation for Mobile Robots", 2014, sections 4.1.3, 4.6.
.. [2] Alvarez, Lopez, "Road detection based on illuminant invariance", IEEE T-ITS 12(1), 2011.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np

from visnav import _detectors, _road_net, road_geometry
from visnav._checks import check_int, check_mask, check_positive, check_rgb, check_unit
from visnav._color_kernels import FLOORED_U8, INV_SQUARED_U8, LN_U8, chroma_tables, path_bands_u8
from visnav.color import THESIS_THETA_DEG, l2_normalize, log_chroma
from visnav.image import to_uint8

__all__ = [
    "BEST_METHOD",
    "METHODS",
    "ROAD_FEATURES",
    "ROAD_MODEL_PATH",
    "ROAD_NET_PATH",
    "RoadModel",
    "RoadNet",
    "c1c2c3",
    "BALANCE_GRAY",
    "balance_image",
    "default_road_model",
    "default_road_net",
    "ROAD_NET_RUNTIMES",
    "road_net_runtime",
    "detect_path_cnn",
    "road_net_probability",
    "detect_path_geometric",
    "detect_path_learned",
    "path_from_probability",
    "road_probability",
    "detect_path_random_walker",
    "detect_path_trapezoid",
    "fit_road_model",
    "road_features",
    "trapezoid_mask",
    "PathDetection",
    "PathNotFoundWarning",
    "SeedRegion",
    "cost_map",
    "detect",
    "detect_path",
    "detect_path_color",
    "detect_path_kmeans",
    "detect_path_likelihood",
    "keep_seed_blob",
    "fill_holes",
    "seed_mask",
]

#: Names accepted by :func:`detect` (and ``visnav detect --method``), from
#: :data:`visnav._detectors.DETECTORS`, the one table of names and functions.
METHODS = _detectors.METHODS

#: The project's recommended detector: ``detect(rgb, "best")`` runs this one. It is the
#: convolutional road network (:func:`detect_path_cnn`), which beat the road MLP
#: (:func:`detect_path_learned`, the previous ``best``) on the cross-sequence check of
#: notebook 02 (:func:`visnav.experiments.path_detection.sequence_holdout`, training split only).
BEST_METHOD = _detectors.BEST_METHOD


class PathNotFoundWarning(UserWarning):
    """No trustworthy path was found in a frame (see the module notes for the cases)."""


@dataclass(frozen=True)
class SeedRegion:
    """The image region assumed to be path: the robot stands there.

    Sizes and positions are fractions of the image when given as floats in (0, 1] (or
    [0, 1] for the offsets) and pixels when given as ints.

    Attributes
    ----------
    shape : {"rect", "ellipse"}
        A rectangle, or the ellipse inscribed in that rectangle.
    height, width : float or int
        Size of the (bounding) rectangle: fraction of the image's rows / columns, or pixels.
    bottom : float or int
        Gap between the region's lower edge and the image's last row.
    center_x : float or int
        Column of the region's centre: fraction of the width (0.5 = centre) or pixel.
    """

    shape: str = "rect"
    height: float | int = 0.15
    width: float | int = 0.3
    bottom: float | int = 0.0
    center_x: float | int = 0.5

    def box(self, image_shape: Sequence[int]) -> tuple[int, int, int, int]:
        """The bounding box ``(row0, row1, col0, col1)`` (half-open) in an image of ``image_shape``.

        Raises
        ------
        ValueError
            If the shape is unknown, a size is not positive, or the box is not inside the image.
        """
        if self.shape not in ("rect", "ellipse"):
            raise ValueError(f"seed_region.shape must be 'rect' or 'ellipse', got {self.shape!r}")
        rows, cols = int(image_shape[0]), int(image_shape[1])
        h = _extent(self.height, rows, "seed_region.height")
        w = _extent(self.width, cols, "seed_region.width")
        b = _offset(self.bottom, rows, "seed_region.bottom")
        cx = _offset(self.center_x, cols, "seed_region.center_x", centre=True)
        r1 = rows - b
        r0 = r1 - h
        c0 = int(round(cx - w / 2.0))
        c1 = c0 + w
        if r0 < 0 or c0 < 0 or r1 > rows or c1 > cols or h < 1 or w < 1:
            raise ValueError(
                f"seed_region must lie inside the {rows}x{cols} image, got rows {r0}..{r1} "
                f"and columns {c0}..{c1}"
            )
        return r0, r1, c0, c1


def _extent(v: float | int, n: int, name: str) -> int:
    if isinstance(v, (bool, np.bool_)):
        raise ValueError(f"{name} must be a fraction in (0, 1] or a pixel count, got {v!r}")
    if isinstance(v, (int, np.integer)):
        if v < 1:
            raise ValueError(f"{name} must be at least 1 pixel, got {v}")
        return int(v)
    f = check_positive(v, name)
    if f > 1.0:
        raise ValueError(f"{name} as a float must be a fraction in (0, 1], got {v!r} (give pixels as an int)")
    return max(1, int(round(f * n)))


def _offset(v: float | int, n: int, name: str, centre: bool = False) -> float:
    if isinstance(v, (bool, np.bool_)):
        raise ValueError(f"{name} must be a fraction in [0, 1] or a pixel position, got {v!r}")
    if isinstance(v, (int, np.integer)):
        if v < 0:
            raise ValueError(f"{name} must be >= 0 pixels, got {v}")
        return float(v) if centre else int(v)
    f = check_positive(v, name, allow_zero=True)
    if f > 1.0:
        raise ValueError(f"{name} as a float must be a fraction in [0, 1], got {v!r} (give pixels as an int)")
    return f * n if centre else int(round(f * n))


def seed_mask(image_shape: Sequence[int], seed_region: SeedRegion = SeedRegion()) -> np.ndarray:
    """The seed region as a boolean (H, W) mask.

    Raises
    ------
    ValueError
        If the region does not lie inside the image.
    """
    r0, r1, c0, c1 = seed_region.box(image_shape)
    out = np.zeros((int(image_shape[0]), int(image_shape[1])), bool)
    out[r0:r1, c0:c1] = _roi_mask(seed_region, r1 - r0, c1 - c0)
    return out


def _roi_mask(seed_region: SeedRegion, h: int, w: int) -> np.ndarray:
    """The region's pixels inside its own bounding box, (h, w) bool."""
    if seed_region.shape == "rect":
        return np.ones((h, w), bool)
    yy = (np.arange(h, dtype=np.float32) + 0.5 - h / 2.0) / (h / 2.0)
    xx = (np.arange(w, dtype=np.float32) + 0.5 - w / 2.0) / (w / 2.0)
    inside = yy[:, None] ** 2 + xx[None, :] ** 2 <= 1.0
    if not inside.any():  # a 1-pixel ellipse still holds its centre pixel
        inside[h // 2, w // 2] = True
    return inside


@dataclass(frozen=True, eq=False)
class PathDetection:
    """The result of a path detector.

    Attributes
    ----------
    mask : (H, W) bool ndarray
        The path (the kept blob, holes filled if asked).
    combined : (H, W) bool ndarray
        The mask before the blob step (for :func:`detect_path`: ``l2_mask & chroma_mask``).
    l2_mask, chroma_mask : (H, W) bool ndarray or None
        The per-model binary images of :func:`detect_path` (and of the gates of
        :func:`detect_path_likelihood`); None for methods without them.
    seed_box : (row0, row1, col0, col1)
        The seed region's bounding box, half-open, in pixels.
    found : bool
        False when a :class:`PathNotFoundWarning` was emitted for this frame.
    method : str
        Which detector produced this (one of :data:`METHODS`).
    refined : bool or None
        For detectors with a geometric refinement (``geometric``): True when the road
        geometry was found and applied, False when the unrefined mask was returned
        instead; None for the other detectors.
    """

    mask: np.ndarray
    combined: np.ndarray
    l2_mask: np.ndarray | None
    chroma_mask: np.ndarray | None
    seed_box: tuple[int, int, int, int]
    found: bool
    method: str
    refined: bool | None = None

    @property
    def fraction(self) -> float:
        """Fraction of the frame classified as path."""
        return float(np.count_nonzero(self.mask)) / self.mask.size


# ----------------------------------------------------------------------------------------
# Shared steps


def _prepare(rgb, seed_region: SeedRegion) -> tuple[np.ndarray, tuple[int, int, int, int], np.ndarray]:
    arr = check_rgb(rgb, "rgb")
    if not isinstance(seed_region, SeedRegion):
        raise ValueError(f"seed_region must be a SeedRegion, got {type(seed_region).__name__}")
    if arr.dtype != np.uint8:
        if np.issubdtype(arr.dtype, np.integer) and arr.dtype != np.uint16:
            raise ValueError(f"rgb integer input must be uint8 or uint16, got {arr.dtype}")
        arr = to_uint8(arr, name="rgb")
    arr = np.ascontiguousarray(arr)
    box = seed_region.box(arr.shape)
    roi = _roi_mask(seed_region, box[1] - box[0], box[3] - box[2])
    return arr, box, roi


def _lit(rgb_roi: np.ndarray, roi: np.ndarray, dark_level: int) -> np.ndarray:
    """Pixels of the seed region brighter than ``dark_level`` in their largest channel."""
    return (rgb_roi.max(axis=2) > dark_level) & roi


def _empty(shape, box, method: str, with_models: bool, why: str, stacklevel: int = 3) -> PathDetection:
    warnings.warn(why, PathNotFoundWarning, stacklevel=stacklevel)
    z = np.zeros(shape[:2], bool)
    return PathDetection(z, z.copy(), z.copy() if with_models else None,
                         z.copy() if with_models else None, box, False, method)


def _seeded(rgb, seed_region: SeedRegion, dark_level: int, min_lit_fraction: float, method: str,
            with_models: bool) -> tuple[np.ndarray, tuple, np.ndarray, np.ndarray, PathDetection | None]:
    """The checked frame, seed box and region, its lit pixels, and the empty result (with
    its warning) when too few seed pixels are lit, else None."""
    arr, box, roi = _prepare(rgb, seed_region)
    r0, r1, c0, c1 = box
    sel = _lit(arr[r0:r1, c0:c1], roi, dark_level)
    if sel.sum() < max(1.0, min_lit_fraction * roi.sum()):
        return arr, box, roi, sel, _empty(arr.shape, box, method, with_models,
                                          "the seed region is too dark to detect a path (all-black frame?); "
                                          "the mask is empty", stacklevel=4)
    return arr, box, roi, sel, None


def _seed_stats(img: np.ndarray, box, sel: np.ndarray, floor: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-channel mean and std (floored) of ``img`` over ``sel`` inside ``box``."""
    r0, r1, c0, c1 = box
    roi = img[r0:r1, c0:c1]
    mean, std = cv2.meanStdDev(roi, mask=sel.view(np.uint8))
    return mean.ravel(), np.maximum(std.ravel(), floor)


def _in_band(img: np.ndarray, mean: np.ndarray, std: np.ndarray, k: float) -> np.ndarray:
    """``|img - mean| <= k * std`` for every channel, as a uint8 0/255 image (OpenCV inRange)."""
    lo = mean - k * std
    hi = mean + k * std
    if img.ndim == 2:
        return cv2.inRange(img, float(lo[0]), float(hi[0]))
    return cv2.inRange(img, tuple(float(v) for v in lo), tuple(float(v) for v in hi))


def keep_seed_blob(
    mask: np.ndarray, box: tuple[int, int, int, int], roi: np.ndarray | None = None
) -> tuple[np.ndarray, bool]:
    """Keep the largest 8-connected blob of ``mask`` that overlaps the seed region.

    Parameters
    ----------
    mask : (H, W) bool or uint8 ndarray
        Non-zero = candidate path.
    box : (row0, row1, col0, col1)
        Seed region bounding box.
    roi : (row1 - row0, col1 - col0) bool ndarray, optional
        Which pixels of the box belong to the seed region (default: all).

    Returns
    -------
    kept : (H, W) bool ndarray
        The blob; when no blob overlaps the seed region, the largest blob of the frame;
        empty when ``mask`` is empty.
    touches_seed : bool
        Whether the kept blob overlaps the seed region.
    """
    m = np.asarray(mask)
    m8 = m.view(np.uint8) if m.dtype == bool else (m != 0).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStatsWithAlgorithm(m8, 8, cv2.CV_32S, cv2.CCL_BBDT)
    if n <= 1:
        return np.zeros(m.shape, bool), False
    r0, r1, c0, c1 = box
    under = labels[r0:r1, c0:c1]
    if roi is not None:
        under = under[roi]
    present = np.unique(under)
    present = present[present > 0]
    areas = stats[:, cv2.CC_STAT_AREA]
    if present.size:
        best = int(present[np.argmax(areas[present])])
        return labels == best, True
    best = int(np.argmax(areas[1:]) + 1)
    return labels == best, False


def fill_holes(mask: np.ndarray) -> np.ndarray:
    """Fill the holes of a binary mask: background regions not connected to the border.

    Parameters
    ----------
    mask : (H, W) array_like, non-zero = foreground

    Returns
    -------
    (H, W) bool ndarray
    """
    m = check_mask(mask, name="mask")
    h, w = m.shape
    pad = np.zeros((h + 2, w + 2), np.uint8)
    pad[1:-1, 1:-1] = m
    flood = pad.copy()
    cv2.floodFill(flood, np.zeros((h + 4, w + 4), np.uint8), (0, 0), 1)
    # Pixels still 0 after flooding the outside are holes.
    return m | (flood[1:-1, 1:-1] == 0)


def _finish(combined: np.ndarray, box, roi, holes: bool, method: str,
            l2m: np.ndarray | None, chm: np.ndarray | None) -> PathDetection:
    if not combined.any():
        warnings.warn(f"{method} path detection found no pixel like the seed region; the mask is empty",
                      PathNotFoundWarning, stacklevel=3)
        return PathDetection(combined, combined, l2m, chm, box, False, method)
    kept, touches = keep_seed_blob(combined, box, roi)
    if not touches:
        warnings.warn(f"{method} path detection: no blob touches the seed region; "
                      "kept the largest blob of the frame instead", PathNotFoundWarning, stacklevel=3)
    if holes:
        kept = fill_holes(kept)
    return PathDetection(kept, combined, l2m, chm, box, touches, method)


def _check_common(k: float, std_floor: float, dark_level: int, min_lit_fraction: float):
    check_positive(k, "k")
    check_positive(std_floor, "std_floor", allow_zero=True)
    check_int(dark_level, "dark_level", minimum=0)
    f = check_positive(min_lit_fraction, "min_lit_fraction", allow_zero=True)
    if f > 1:
        raise ValueError(f"min_lit_fraction must be in [0, 1], got {min_lit_fraction!r}")


# ----------------------------------------------------------------------------------------
# The thesis detector and its colour baseline


def _thesis_bands(arr: np.ndarray, lo_l2: np.ndarray, hi_l2: np.ndarray, lo_c: float, hi_c: float,
                  theta_deg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The two band tests of :func:`detect_path` over the frame: (l2_mask, chroma_mask, AND).

    One compiled pass (:func:`visnav._color_kernels.path_bands_u8`) computes each pixel's
    L2 components and log-chromaticity from the same 256-entry tables as
    :mod:`visnav.color` and tests both bands without storing the float images.
    """
    t = math.radians(theta_deg)
    ln_r, ln_g, ln_b = chroma_tables(math.cos(t), math.sin(t))
    out = np.empty((3,) + arr.shape[:2], np.uint8)
    path_bands_u8(arr, FLOORED_U8, ln_r, ln_g, ln_b, (np.maximum(lo_l2, 0.0) ** 2).astype(np.float32),
                  (np.sign(hi_l2) * hi_l2**2).astype(np.float32),
                  np.float32(lo_c), np.float32(hi_c), out[0], out[1], out[2])
    return out[0].view(bool), out[1].view(bool), out[2].view(bool)


def detect_path(
    rgb: np.ndarray,
    *,
    seed_region: SeedRegion = SeedRegion(),
    theta_deg: float = THESIS_THETA_DEG,
    k: float = 2.5,
    k_chroma: float | None = None,
    std_floor: float = 0.01,
    chroma_std_floor: float = 0.02,
    close_holes: bool = False,
    dark_level: int = 8,
    min_lit_fraction: float = 0.25,
    bands: str = "and",
) -> PathDetection:
    """The thesis's colour-invariant path detector (4.1.3).

    Parameters
    ----------
    rgb : (H, W, 3) ndarray
        uint8 (fast path), uint16 or float in [0, 1]; the thesis works at 240 x 320.
    seed_region : SeedRegion
        Region assumed to be path (default: bottom-centre rectangle, 15% x 30% of the frame).
    theta_deg : float
        Log-chromaticity projection direction, degrees (eq 2; default 43.58).
    k : float
        Half-width of the acceptance band in seed standard deviations, for the L2 model.
    k_chroma : float, optional
        The same for the log-chromaticity model (default: ``k``).
    std_floor, chroma_std_floor : float
        Least standard deviation used for the L2 components (unitless, in [0, 1]) and for
        the log-chromaticity (natural-log units), so a uniform seed does not give a band
        of zero width.
    close_holes : bool
        Fill holes of the kept blob (the thesis does not: obstacles inside the path stay
        visible; use :func:`cost_map` instead).
    dark_level : int
        Seed pixels whose largest channel is <= this (uint8 levels) are too dark to carry
        colour and are left out of the statistics.
    min_lit_fraction : float
        Least fraction of the seed region that must be brighter than ``dark_level``.
    bands : {"and", "l2", "chroma"}
        Which binary images make ``combined``: their AND (the thesis's), the L2 band
        alone, or the log-chromaticity band alone (the ablation of notebook 02).

    Returns
    -------
    PathDetection
        With ``l2_mask``, ``chroma_mask``, ``combined`` (``l2_mask & chroma_mask`` for
        ``bands="and"``) and the kept ``mask``; see the module notes for when it warns.

    Raises
    ------
    ValueError
        For a non-RGB input, a seed region not inside the image or a bad parameter.

    Notes
    -----
    The thesis thresholds the two images but gives no threshold ("creating two binary
    images from the two models presented using thresholding", 4.1.3), so ``k`` is a project
    choice: the best mean IoU on the training split,
    ``python -m visnav.experiments.path_detection tune --only invariant`` (recorded in
    ``data/tuned_defaults.json``). ``theta_deg`` is the thesis's own value, not chosen on
    data (the same command reports the training split's best angle beside it). uint16 and float input is converted to
    uint8 first (:func:`visnav.image.to_uint8`), so every input takes the same path.
    At 240 x 320 one call takes about 1-2 ms on one core (``visnav bench segment``).

    Examples
    --------
    >>> import numpy as np
    >>> rgb = np.full((240, 320, 3), (60, 140, 50), np.uint8)  # grass
    >>> rgb[:, 100:220] = (150, 120, 90)                       # a path up the middle
    >>> rgb[100:140] //= 2                                     # a cast shadow across it
    >>> det = detect_path(rgb)
    >>> bool(det.mask[120, 160]), bool(det.mask[120, 50])
    (True, False)
    """
    _check_common(k, std_floor, dark_level, min_lit_fraction)
    if bands not in _BANDS:
        raise ValueError(f"bands must be one of {', '.join(_BANDS)}, got {bands!r}")
    kc = k if k_chroma is None else check_positive(k_chroma, "k_chroma")
    check_positive(chroma_std_floor, "chroma_std_floor", allow_zero=True)
    arr, box, roi, sel, dark = _seeded(rgb, seed_region, dark_level, min_lit_fraction, "invariant", True)
    if dark is not None:
        return dark
    r0, r1, c0, c1 = box
    # Statistics from the seed region alone; the band tests over the frame are fused.
    seed_rgb = np.ascontiguousarray(arr[r0:r1, c0:c1])
    sel8 = sel.view(np.uint8)
    m1, s1 = cv2.meanStdDev(l2_normalize(seed_rgb), mask=sel8)
    m2, s2 = cv2.meanStdDev(log_chroma(seed_rgb, theta_deg), mask=sel8)
    s1 = np.maximum(s1.ravel(), std_floor)
    s2 = np.maximum(s2.ravel(), chroma_std_floor)
    l2m, chm, combined = _thesis_bands(
        arr, m1.ravel() - k * s1, m1.ravel() + k * s1,
        float(m2[0, 0] - kc * s2[0]), float(m2[0, 0] + kc * s2[0]), theta_deg,
    )
    if bands != "and":
        combined = l2m if bands == "l2" else chm
    return _finish(combined, box, roi, close_holes, "invariant", l2m, chm)


#: Values of :func:`detect_path`'s ``bands``.
_BANDS = ("and", "l2", "chroma")


def detect_path_color(
    rgb: np.ndarray,
    *,
    seed_region: SeedRegion = SeedRegion(),
    k: float = 3.0,
    std_floor: float = 0.02,
    close_holes: bool = False,
    dark_level: int = 8,
    min_lit_fraction: float = 0.25,
) -> PathDetection:
    """The colour baseline: the thesis's procedure on plain RGB (Table 1, third column).

    Each of R, G, B (scaled to [0, 1]) must lie within ``k`` seed standard deviations
    (floored at ``std_floor``) of the seed mean; then the same blob step as
    :func:`detect_path`. Parameters and warnings as there.

    Returns
    -------
    PathDetection
        ``l2_mask`` and ``chroma_mask`` are None; ``combined`` is the RGB band mask.
    """
    _check_common(k, std_floor, dark_level, min_lit_fraction)
    arr, box, roi, sel, dark = _seeded(rgb, seed_region, dark_level, min_lit_fraction, "color", False)
    if dark is not None:
        return dark
    r0, r1, c0, c1 = box
    m, s = _seed_stats(arr, box, sel, std_floor * 255.0)
    combined = _in_band(arr, m, s, k)
    return _finish(combined > 0, box, roi, close_holes, "color", None, None)


# ----------------------------------------------------------------------------------------
# k-means reference


_KMEANS_FEATURES = ("rgb", "l2", "chroma", "xy")


def _feature_stack(arr: np.ndarray, features: Sequence[str], weights: Sequence[float],
                   theta_deg: float) -> np.ndarray:
    h, w = arr.shape[:2]
    cols = []
    for name, wt in zip(features, weights):
        if name == "rgb":
            f = arr.reshape(-1, 3).astype(np.float32) / 255.0
        elif name == "l2":
            f = l2_normalize(arr).reshape(-1, 3)
        elif name == "chroma":
            f = log_chroma(arr, theta_deg).reshape(-1, 1)
        else:  # "xy": row and column as fractions of the frame
            yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
            f = np.stack([yy.ravel() / h, xx.ravel() / w], axis=1)
        # Each group is standardised (by its overall std) so weights compare groups fairly.
        sd = float(f.std())
        cols.append(f * (float(wt) / sd if sd > 1e-12 else 0.0))
    return np.concatenate(cols, axis=1).astype(np.float32)


def detect_path_kmeans(
    rgb: np.ndarray,
    *,
    k: int = 3,
    features: Sequence[str] = ("l2", "xy"),
    weights: Sequence[float] | None = None,
    seed: int = 0,
    seed_region: SeedRegion = SeedRegion(),
    theta_deg: float = THESIS_THETA_DEG,
    n_init: int = 4,
    fit_pixels: int = 20000,
    close_holes: bool = False,
    dark_level: int = 8,
    min_lit_fraction: float = 0.25,
) -> PathDetection:
    """k-means path segmentation, the thesis's reference method (5.1).

    Pixels are clustered (scikit-learn ``KMeans``, ``n_init`` restarts, ``random_state =
    seed``) on the chosen features; the path is the cluster holding most of the seed
    region; then the blob step of :func:`detect_path`. The thesis hand-tunes k-means per
    picture; the defaults (``k = 3`` on L2 + position) are the best mean IoU on the
    training split's CamVid frames (``python -m visnav.experiments.path_detection tune
    --only kmeans``, recorded in ``data/tuned_defaults.json``).

    Parameters
    ----------
    rgb : (H, W, 3) ndarray
    k : int
        Number of clusters (>= 2).
    features : sequence of {"rgb", "l2", "chroma", "xy"}
        Per-pixel features: RGB in [0, 1], L2-normalised RGB, log-chromaticity (at
        ``theta_deg``), and (row, col) position as fractions of the frame. Each group is
        divided by its overall standard deviation before weighting.
    weights : sequence of float, optional
        One weight per feature group (default: all 1).
    seed : int
        ``random_state`` of KMeans and of the subset used for fitting.
    n_init : int
        k-means restarts.
    fit_pixels : int
        The centres are fitted on a seeded random subset of this many pixels, then every
        pixel is assigned to its nearest centre.

    Returns
    -------
    PathDetection
        ``combined`` is the path cluster before the blob step.
    """
    k = check_int(k, "k", minimum=2)
    n_init = check_int(n_init, "n_init", minimum=1)
    fit_pixels = check_int(fit_pixels, "fit_pixels", minimum=100)
    features = tuple(features)
    if not features:
        raise ValueError("features must name at least one of rgb, l2, chroma, xy, got none")
    for f in features:
        if f not in _KMEANS_FEATURES:
            raise ValueError(f"features must be among {', '.join(_KMEANS_FEATURES)}, got {f!r}")
    if weights is None:
        weights = (1.0,) * len(features)
    weights = tuple(weights)
    if len(weights) != len(features):
        raise ValueError(f"weights must have one value per feature ({len(features)}), got {len(weights)}")
    for wt in weights:
        check_positive(wt, "weights", allow_zero=True)
    _check_common(1.0, 0.0, dark_level, min_lit_fraction)
    arr, box, roi, sel, dark = _seeded(rgb, seed_region, dark_level, min_lit_fraction, "kmeans", False)
    if dark is not None:
        return dark
    r0, r1, c0, c1 = box

    from sklearn.cluster import KMeans  # imported here: scikit-learn is slow to import

    X = _feature_stack(arr, features, weights, theta_deg)
    rng = np.random.default_rng(seed)
    fit = X if X.shape[0] <= fit_pixels else X[rng.choice(X.shape[0], fit_pixels, replace=False)]
    n_clusters = min(k, len(np.unique(fit, axis=0)))
    if n_clusters < 2:
        labels = np.zeros(X.shape[0], np.int64)
    else:
        km = KMeans(n_clusters=n_clusters, n_init=n_init, random_state=seed).fit(fit)
        labels = km.predict(X)
    labels = labels.reshape(arr.shape[:2])
    counts = np.bincount(labels[r0:r1, c0:c1][sel], minlength=n_clusters)
    combined = labels == int(np.argmax(counts))
    return _finish(combined, box, roi, close_holes, "kmeans", None, None)


# ----------------------------------------------------------------------------------------
# Ours: a per-frame likelihood model of the invariant with per-pixel sensor noise


# Per-channel tables for cv2.LUT on an RGB frame, and ln(level / 255) for a gray one.
_INV_SQ_RGB = np.repeat(INV_SQUARED_U8.reshape(1, 256, 1), 3, axis=2)
_LN_U8_F32 = LN_U8.astype(np.float32)


def _noise_var(inv_sq: np.ndarray, w: tuple[float, float, float]) -> np.ndarray:
    """Per-pixel variance of a log-chromaticity combination ``w . (ln r, ln g, ln b)``
    for unit sensor noise: ``sum_i w_i^2 / v_i^2`` (first-order error propagation)."""
    out = cv2.transform(inv_sq, np.array([[w[0] ** 2, w[1] ** 2, w[2] ** 2]], np.float32))
    return out.reshape(inv_sq.shape[:2])


@dataclass(frozen=True)
class _NoiseBands:
    """The noise-aware bands of :func:`detect_path_likelihood` around one seed.

    ``inv_sq`` is the (H, W, 3) float32 ``1 / v^2`` of each channel, ``box`` the seed
    window, ``sel8`` its (uint8) seed pixels, ``sigma_n`` the sensor noise in uint8
    levels, ``floor`` the smallest surface standard deviation and ``k`` the band's
    half-width in standard deviations.
    """

    inv_sq: np.ndarray
    box: tuple[int, int, int, int]
    sel8: np.ndarray
    sigma_n: float
    floor: float
    k: float

    def band(self, values: np.ndarray, weights: tuple[float, float, float],
             allow_lo: np.ndarray | None = None, allow_hi: np.ndarray | None = None) -> np.ndarray:
        """(H, W) uint8, 255 where ``|values - seed mean| <= k sqrt(surface_var + noise_var)``.

        ``weights`` are the coordinate's coefficients on ``ln r, ln g, ln b`` (they set
        the propagated noise variance); with ``allow_lo`` / ``allow_hi`` (H, W) only the
        excess beyond the allowed shift ``[-allow_lo, allow_hi]`` counts.
        """
        r0, r1, c0, c1 = self.box
        nv = _noise_var(self.inv_sq, weights) * np.float32(self.sigma_n**2)
        mean, std = cv2.meanStdDev(values[r0:r1, c0:c1], mask=self.sel8)
        noise_seed = cv2.mean(nv[r0:r1, c0:c1], mask=self.sel8)[0]
        surf = max(float(std[0, 0]) ** 2 - noise_seed, self.floor**2)
        d = cv2.subtract(values, float(mean[0, 0]))
        if allow_lo is not None:
            d = d - np.clip(d, -allow_lo, allow_hi)
        kk = self.k
        # |d| <= kk sqrt(surf + nv)  <=>  d^2 - kk^2 nv <= kk^2 surf
        lhs = cv2.subtract(cv2.multiply(d, d), nv * np.float32(kk * kk))
        return cv2.compare(lhs, kk * kk * surf, cv2.CMP_LE)


def _illuminant_allowance(arr: np.ndarray, box: tuple[int, int, int, int], sel: np.ndarray,
                          illuminant_span: float, shadow_ratio: float) -> tuple[np.ndarray, np.ndarray]:
    """Allowed shift (H, W) float32 down and up the illuminant coordinate, per pixel.

    A darker pixel than the seed may be the path in shadow (lit by bluer skylight: the
    illuminant coordinate grows), a brighter one the path in sun (it shrinks). The shift
    grows with the brightness ratio to the seed's median gray, reaching
    ``illuminant_span`` at a factor of ``shadow_ratio``.
    """
    r0, r1, c0, c1 = box
    gray = cv2.cvtColor(arr, cv2.COLOR_RGB2GRAY)
    ref = max(float(np.median(gray[r0:r1, c0:c1][sel])), 0.5)
    ln_ratio = _LN_U8_F32[gray] - np.float32(math.log(ref / 255.0))
    allow = np.clip(np.abs(ln_ratio) * np.float32(illuminant_span / math.log(shadow_ratio)),
                    0.0, np.float32(illuminant_span))
    zero = np.zeros_like(allow)
    return np.where(ln_ratio > 0, allow, zero), np.where(ln_ratio < 0, allow, zero)


def _brightness_gate(arr: np.ndarray, box: tuple[int, int, int, int], sel: np.ndarray,
                     max_brightness: float) -> np.ndarray:
    """(H, W) uint8, 255 where the largest channel is at most ``max_brightness`` times the
    seed's 95th percentile of it."""
    r0, r1, c0, c1 = box
    rr, gg, bb = cv2.split(arr)
    bright = cv2.max(cv2.max(rr, gg), bb)
    ref = float(np.percentile(bright[r0:r1, c0:c1][sel], 95))
    return cv2.compare(bright, max_brightness * ref, cv2.CMP_LE)


def _open_close(mask_u8: np.ndarray, open_px: int, close_px: int) -> np.ndarray:
    """Morphological opening then closing with elliptical elements (a size of 0 skips it)."""
    if open_px > 0:
        mask_u8 = cv2.morphologyEx(mask_u8, cv2.MORPH_OPEN,
                                   cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (open_px, open_px)))
    if close_px > 0:
        mask_u8 = cv2.morphologyEx(mask_u8, cv2.MORPH_CLOSE,
                                   cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (close_px, close_px)))
    return mask_u8


def detect_path_likelihood(
    rgb: np.ndarray,
    *,
    seed_region: SeedRegion = SeedRegion(),
    theta_deg: float = THESIS_THETA_DEG,
    k: float = 2.0,
    noise_sigma: float = 0.5,
    illuminant_span: float | None = 0.1,
    shadow_ratio: float = 4.0,
    max_brightness: float | None = 1.3,
    chroma_std_floor: float = 0.02,
    open_px: int = 3,
    close_px: int = 7,
    close_holes: bool = True,
    dark_level: int = 8,
    min_lit_fraction: float = 0.25,
) -> PathDetection:
    """Our path detector: a per-frame likelihood model of the seed's log-chromaticity.

    The seed region gives a per-frame model of the path's surface (after Alvarez & Lopez
    2011 [1]_) in the 2-D log-chromaticity plane, split into the invariant coordinate
    (eq 2 at ``theta_deg``) and the illuminant coordinate (``log_chroma(rgb, theta +
    90)``, along which a change of light moves a surface). Three things differ from the
    thesis detector, and all matter most in cast shadows:

    1. **Noise-aware bands.** The log-chromaticity of a dark pixel is far noisier than
       that of a lit one (``d ln v = dv / v``). Each pixel's variance is propagated from a
       sensor noise of ``noise_sigma`` uint8 levels, e.g. for the invariant
       ``sigma^2 (cos^2 / r^2 + (cos + sin)^2 / g^2 + sin^2 / b^2)``; the surface's own
       spread is the seed's variance less its mean noise variance (floored at
       ``chroma_std_floor^2``). A pixel passes a band when
       ``|x - mean| <= k sqrt(surface_var + noise_var)``: a Gaussian likelihood threshold
       whose width adapts to the pixel's brightness.
    2. **A shadow-shaped illuminant band instead of L2.** L2 normalisation removes
       intensity but not the bluer colour of skylight in a shadow, so ANDing it (as the
       thesis does) drops shadowed path. Here a pixel darker than the seed may sit up to
       ``a`` higher on the illuminant coordinate (bluer), a brighter one up to ``a`` lower
       (warmer), with ``a = illuminant_span * min(1, |ln(brightness ratio)| /
       ln(shadow_ratio))``; a pixel as bright as the seed gets no allowance. Surfaces of
       another hue that the 1-D invariant confuses with the path are still rejected.
       ``illuminant_span=None`` drops this band.
    3. Pixels brighter than ``max_brightness`` times the seed's 95th-percentile
       brightness (largest channel) are dropped: this removes sky and white walls, but
       also sunlit path when the robot itself stands in shadow (None disables it).

    Morphological opening (``open_px``) and closing (``close_px``), the seed-connected
    blob step and hole filling follow. ``k`` and ``illuminant_span`` are the best
    mean IoU on the training split (``python -m visnav.experiments.path_detection tune
    --only likelihood``, recorded in ``data/tuned_defaults.json``).

    Parameters
    ----------
    rgb : (H, W, 3) ndarray
        uint8 (fast path), uint16 or float in [0, 1].
    seed_region, theta_deg, chroma_std_floor, dark_level, min_lit_fraction
        As in :func:`detect_path`.
    k : float
        Half-width of the bands in (noise-inflated) standard deviations.
    noise_sigma : float
        Sensor noise standard deviation in uint8 levels (>= 0).
    illuminant_span : float or None
        Largest shift allowed along the illuminant coordinate, natural-log units.
    shadow_ratio : float
        Brightness ratio (> 1) at which the full ``illuminant_span`` is allowed.
    max_brightness : float or None
        Brightness gate relative to the seed.
    open_px, close_px : int
        Sizes of the elliptical structuring elements (0 skips the step).
    close_holes : bool
        Fill holes of the kept blob.

    Returns
    -------
    PathDetection
        ``chroma_mask`` is the band on the invariant, ``l2_mask`` the illuminant and
        brightness gates, ``combined`` their AND after the morphology.

    References
    ----------
    .. [1] Alvarez, Lopez, "Road detection based on illuminant invariance", IEEE T-ITS 2011.
    """
    _check_common(k, chroma_std_floor, dark_level, min_lit_fraction)
    sigma_n = check_positive(noise_sigma, "noise_sigma", allow_zero=True)
    if illuminant_span is not None:
        check_positive(illuminant_span, "illuminant_span", allow_zero=True)
    if max_brightness is not None:
        check_positive(max_brightness, "max_brightness")
    if check_positive(shadow_ratio, "shadow_ratio") <= 1.0:
        raise ValueError(f"shadow_ratio must be > 1, got {shadow_ratio!r}")
    open_px = check_int(open_px, "open_px", minimum=0)
    close_px = check_int(close_px, "close_px", minimum=0)
    arr, box, roi, sel, dark = _seeded(rgb, seed_region, dark_level, min_lit_fraction, "likelihood", True)
    if dark is not None:
        return dark
    t = math.radians(float(theta_deg))
    c, s = math.cos(t), math.sin(t)
    bands = _NoiseBands(cv2.LUT(arr, _INV_SQ_RGB), box, sel.view(np.uint8), sigma_n, chroma_std_floor, float(k))
    chm = bands.band(log_chroma(arr, theta_deg), (c, -(c + s), s))
    gate = np.full(arr.shape[:2], 255, np.uint8)
    if illuminant_span is not None:
        allow_lo, allow_hi = _illuminant_allowance(arr, box, sel, illuminant_span, shadow_ratio)
        gate = bands.band(log_chroma(arr, float(theta_deg) + 90.0), (-s, s - c, c), allow_lo, allow_hi)
    if max_brightness is not None:
        gate = cv2.bitwise_and(gate, _brightness_gate(arr, box, sel, max_brightness))
    combined = _open_close(cv2.bitwise_and(chm, gate), open_px, close_px)
    return _finish(combined > 0, box, roi, close_holes, "likelihood", gate > 0, chm > 0)


# ----------------------------------------------------------------------------------------
# Baselines: a fixed trapezoid prior and a seeded random walker


def trapezoid_mask(
    image_shape: Sequence[int],
    *,
    top: float = 0.5,
    top_width: float = 0.2,
    bottom_width: float = 1.0,
    center_x: float = 0.5,
) -> np.ndarray:
    """A fixed trapezoid standing on the frame's bottom edge: the path as a prior shape.

    Parameters
    ----------
    image_shape : (H, W, ...) sequence of int
    top : float
        Row of the trapezoid's top edge as a fraction of the height from the top, in [0, 1).
    top_width, bottom_width : float
        Widths of the top and bottom edges as fractions of the frame's width, in (0, 2]
        (a bottom wider than the frame is cut by the frame's sides).
    center_x : float
        Column of both edges' centres as a fraction of the width.

    Returns
    -------
    (H, W) bool ndarray
    """
    rows, cols = int(image_shape[0]), int(image_shape[1])
    if rows < 1 or cols < 1:
        raise ValueError(f"image_shape must have at least one row and column, got {tuple(image_shape)!r}")
    t = check_positive(top, "top", allow_zero=True)
    if t >= 1.0:
        raise ValueError(f"top must be a fraction in [0, 1), got {top!r}")
    for v, name in ((top_width, "top_width"), (bottom_width, "bottom_width")):
        if check_positive(v, name) > 2.0:
            raise ValueError(f"{name} must be a fraction of the width in (0, 2], got {v!r}")
    cx = check_positive(center_x, "center_x", allow_zero=True) * cols
    y0, y1 = t * rows, float(rows)
    pts = np.array([[cx - top_width * cols / 2, y0], [cx + top_width * cols / 2, y0],
                    [cx + bottom_width * cols / 2, y1], [cx - bottom_width * cols / 2, y1]])
    out = np.zeros((rows, cols), np.uint8)
    # fillPoly takes fixed-point vertices: 4 fractional bits, pixel centres at integers.
    cv2.fillPoly(out, [np.round((pts - 0.5) * 16).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=4)
    return out.view(bool)


def detect_path_trapezoid(
    rgb: np.ndarray,
    *,
    top: float = 0.55,
    top_width: float = 0.2,
    bottom_width: float = 1.5,
    seed_region: SeedRegion = SeedRegion(),
) -> PathDetection:
    """The trivial prior: a fixed trapezoid (:func:`trapezoid_mask`) whatever the image shows.

    Any detector that looks at the image should beat it. The defaults are the best
    mean IoU of a grid on the training split of notebook 02
    (``python -m visnav.experiments.path_detection tune``).

    Returns
    -------
    PathDetection
        ``mask`` = ``combined`` = the trapezoid; ``found`` is always True.
    """
    arr, box, _ = _prepare(rgb, seed_region)
    m = trapezoid_mask(arr.shape, top=top, top_width=top_width, bottom_width=bottom_width)
    return PathDetection(m, m.copy(), None, None, box, True, "trapezoid")


def c1c2c3(rgb: np.ndarray) -> np.ndarray:
    """The c1c2c3 colour space (Gevers & Smeulders 1999): ``c1 = arctan(R / max(G, B))`` etc.

    Parameters
    ----------
    rgb : (H, W, 3) uint8 ndarray

    Returns
    -------
    (H, W, 3) float32 ndarray in [0, pi/2] (radians)
    """
    f = rgb.astype(np.float32) + np.float32(1.0)
    r, g, b = f[..., 0], f[..., 1], f[..., 2]
    return np.stack([np.arctan(r / np.maximum(g, b)), np.arctan(g / np.maximum(r, b)),
                     np.arctan(b / np.maximum(r, g))], axis=-1)


def detect_path_random_walker(
    rgb: np.ndarray,
    *,
    seed_region: SeedRegion = SeedRegion(),
    top_rows: float = 0.2,
    beta: float = 90.0,
    scale: float = 0.375,
    tol: float = 1e-3,
    dark_level: int = 8,
    min_lit_fraction: float = 0.25,
) -> PathDetection:
    """Random-walker road detection (scikit-image), seeded after Siogkas & Dermatas 2013 [1]_.

    Single-frame form of their method: the road seeds are the seed region at the
    bottom centre (their temporal seeds from the previous frame's road need a video),
    the non-road seeds are the top ``top_rows`` of the frame (above the horizon), and
    the walker runs on the illuminant-invariant c1c2c3 space (:func:`c1c2c3`) that they
    use, at ``scale`` times the input size. The road is the region the walker gives
    to the road seeds, upsampled, then the seed-connected blob.

    Parameters
    ----------
    top_rows : float
        Fraction of the rows, from the top, labelled non-road, in (0, 0.8].
    beta : float
        Edge penalty of :func:`skimage.segmentation.random_walker` (> 0).
    scale : float
        Resize factor before the walk, in (0, 1] (the default, 90 x 120 at the working
        size, keeps one walk near 0.15 s; the solver slows sharply on larger grids).
    tol : float
        Tolerance of the conjugate-gradient solver.

    Returns
    -------
    PathDetection

    References
    ----------
    .. [1] Siogkas, Dermatas, "Random-walker monocular road detection in adverse
       conditions using automated spatiotemporal seed selection", IEEE T-ITS 14(2), 2013.
    """
    f = check_positive(top_rows, "top_rows")
    if f > 0.8:
        raise ValueError(f"top_rows must be a fraction in (0, 0.8], got {top_rows!r}")
    check_positive(beta, "beta")
    sc = check_positive(scale, "scale")
    if sc > 1.0:
        raise ValueError(f"scale must be in (0, 1], got {scale!r}")
    check_positive(tol, "tol")
    _check_common(1.0, 0.0, dark_level, min_lit_fraction)
    arr, box, roi, sel, dark = _seeded(rgb, seed_region, dark_level, min_lit_fraction, "random_walker", False)
    if dark is not None:
        return dark
    r0, r1, c0, c1 = box
    from skimage.segmentation import random_walker  # imported here: slow to import

    h, w = arr.shape[:2]
    sh, sw = max(8, int(round(h * sc))), max(8, int(round(w * sc)))
    small = cv2.resize(arr, (sw, sh), interpolation=cv2.INTER_AREA)
    labels = np.zeros((sh, sw), np.int32)
    labels[: max(1, int(round(f * sh)))] = 2
    seed_small = cv2.resize(seed_mask(arr.shape, seed_region).view(np.uint8), (sw, sh),
                            interpolation=cv2.INTER_NEAREST) > 0
    labels[seed_small] = 1
    if not seed_small.any():
        labels[sh - 1, sw // 2] = 1
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # scipy/pyamg solver notes on tiny systems
        seg = random_walker(c1c2c3(small), labels, beta=float(beta), mode="cg_j", tol=float(tol),
                            channel_axis=-1)
    road = cv2.resize((seg == 1).view(np.uint8) if seg.dtype == bool else (seg == 1).astype(np.uint8),
                      (w, h), interpolation=cv2.INTER_NEAREST) > 0
    return _finish(road, box, roi, False, "random_walker", None, None)


# ----------------------------------------------------------------------------------------
# The recommended detector: a road classifier learned from labelled frames


#: Per-cell features of :func:`road_features`, in column order.
ROAD_FEATURES = (
    "r", "g", "b", "L", "a", "b*", "saturation", "invariant", "l2_r", "l2_g", "l2_b",
    "gradient", "local_std", "gradient_context", "L_context", "a_context", "b*_context",
    "row", "col", "abs_col", "dL_seed", "da_seed", "db_seed", "dinv_seed", "dgrad_seed",
    "row_L_mean",
)


#: Median gray level :func:`balance_image` brings every frame to (of 255).
BALANCE_GRAY = 110.0


def balance_image(rgb: np.ndarray, gray: float = BALANCE_GRAY) -> np.ndarray:
    """A frame with its camera's colour cast and exposure taken out, for :func:`road_features`.

    Per-channel gains make the three channel means equal (the gray-world assumption), then
    one gain brings the median gray level to ``gray``; values saturate at 255. Features of
    the balanced frame are relative to the frame's own statistics, so a model learned on
    one camera's white balance and exposure (CamVid day or dusk) transfers to another's.

    Parameters
    ----------
    rgb : (H, W, 3) ndarray
        uint8, uint16 or float in [0, 1] (converted to uint8 first).
    gray : float
        Target median gray level, in (0, 255].

    Returns
    -------
    (H, W, 3) uint8 ndarray
        An all-black frame is returned unchanged.
    """
    arr = to_uint8(check_rgb(rgb, "rgb"))
    g = check_positive(gray, "gray")
    if g > 255.0:
        raise ValueError(f"gray must be in (0, 255], got {gray!r}")
    sub = arr[::4, ::4].reshape(-1, 3).astype(np.float32)
    means = sub.mean(axis=0)
    if float(means.max()) <= 0.0:
        return arr.copy()
    gains = means.mean() / np.maximum(means, 1.0)
    med = float(np.median(sub @ (gains / 3.0)))
    gains = gains * (g / max(med, 1.0))
    return cv2.transform(arr, np.diag(gains.astype(np.float32)).astype(np.float32))


def _gradient_cells(gray_u8: np.ndarray, gh: int, gw: int, cell: int) -> np.ndarray:
    """Mean Sobel gradient magnitude (gray levels / 255) of each cell, the same bits in every
    process: integer Sobel, an IEEE square root and a float64 block mean (OpenCV's float
    paths round differently with the buffers' memory alignment, which made the trained
    model differ from run to run)."""
    gx = cv2.Sobel(gray_u8, cv2.CV_16S, 1, 0, ksize=3).astype(np.float32)
    gy = cv2.Sobel(gray_u8, cv2.CV_16S, 0, 1, ksize=3).astype(np.float32)
    mag = np.sqrt(gx * gx + gy * gy) * np.float32(1.0 / 255.0)
    h, w = mag.shape
    if (h, w) == (gh * cell, gw * cell):
        return mag.reshape(gh, cell, gw, cell).astype(np.float64).mean(axis=(1, 3)).astype(np.float32)
    return cv2.resize(mag, (gw, gh), interpolation=cv2.INTER_AREA)


def road_features(rgb: np.ndarray, *, cell: int = 4, seed_region: SeedRegion = SeedRegion(),
                  theta_deg: float = THESIS_THETA_DEG, balance: bool = False) -> np.ndarray:
    """Features of every ``cell`` x ``cell`` block of a frame, for :func:`detect_path_learned`.

    Colour (RGB, CIE Lab, saturation, the log-chromaticity invariant at ``theta_deg``,
    L2-normalised RGB), texture (mean Sobel gradient magnitude and the gray-level
    standard deviation inside the cell; gradient and Lab averaged over the 5 x 5 / 7 x 7
    cells around it), position (row and column as fractions, distance from the centre
    column), the difference of Lab, invariant and gradient from their medians over the
    seed region (an online appearance cue), and the mean lightness of the cell's row.
    Names and order: :data:`ROAD_FEATURES`.

    Parameters
    ----------
    rgb : (H, W, 3) ndarray
        At the working size (240 x 320); uint8, uint16 or float in [0, 1].
    cell : int
        Block size in pixels (>= 1).
    balance : bool
        Compute the features of :func:`balance_image` of the frame (colour cast and
        exposure taken out) instead of the frame itself.

    Returns
    -------
    (H // cell, W // cell, len(ROAD_FEATURES)) float32 ndarray
    """
    cell = check_int(cell, "cell", minimum=1)
    arr, box, _ = _prepare(rgb, seed_region)
    if balance:
        arr = balance_image(arr)
    h, w = arr.shape[:2]
    gh, gw = max(1, h // cell), max(1, w // cell)
    small = cv2.resize(arr, (gw, gh), interpolation=cv2.INTER_AREA)
    f = small.astype(np.float32) * np.float32(1.0 / 255.0)
    lab = cv2.cvtColor(f, cv2.COLOR_RGB2Lab) * np.float32(0.01)
    sat = cv2.cvtColor(f, cv2.COLOR_RGB2HSV)[..., 1]
    inv = log_chroma(small, theta_deg).astype(np.float32)
    l2 = l2_normalize(small).astype(np.float32)
    g8 = cv2.cvtColor(arr, cv2.COLOR_RGB2GRAY)
    gray = g8.astype(np.float32) * np.float32(1.0 / 255.0)
    grad = _gradient_cells(g8, gh, gw, cell)
    gmean = cv2.resize(gray, (gw, gh), interpolation=cv2.INTER_AREA)
    gsq = cv2.resize(gray * gray, (gw, gh), interpolation=cv2.INTER_AREA)
    lstd = np.sqrt(np.maximum(gsq - gmean * gmean, 0.0))
    grad_ctx = cv2.blur(grad, (5, 5))
    lab_ctx = cv2.blur(lab, (7, 7))
    yy = np.broadcast_to(((np.arange(gh, dtype=np.float32) + 0.5) / gh)[:, None], (gh, gw))
    xx = np.broadcast_to(((np.arange(gw, dtype=np.float32) + 0.5) / gw)[None, :], (gh, gw))
    r0, r1, c0, c1 = box
    sr0, sr1 = min(gh - 1, r0 // cell), max(r0 // cell + 1, min(gh, -(-r1 // cell)))
    sc0, sc1 = min(gw - 1, c0 // cell), max(c0 // cell + 1, min(gw, -(-c1 // cell)))
    seed_lab = np.median(lab[sr0:sr1, sc0:sc1].reshape(-1, 3), axis=0)
    seed_inv = float(np.median(inv[sr0:sr1, sc0:sc1]))
    seed_grad = float(np.median(grad[sr0:sr1, sc0:sc1]))
    row_l = np.broadcast_to(lab[..., 0].mean(axis=1, keepdims=True), (gh, gw))
    chans = [f, lab, sat[..., None], inv[..., None], l2, grad[..., None], lstd[..., None],
             grad_ctx[..., None], lab_ctx, yy[..., None], xx[..., None], np.abs(xx - 0.5)[..., None],
             (lab - seed_lab.astype(np.float32)), (inv - seed_inv)[..., None], (grad - seed_grad)[..., None],
             row_l[..., None]]
    return np.concatenate(chans, axis=-1).astype(np.float32, copy=False)


@dataclass(frozen=True, eq=False)
class RoadModel:
    """A small multilayer perceptron over :func:`road_features` (weights as plain arrays).

    Attributes
    ----------
    mean, scale : (F,) float32 ndarray
        Feature standardisation: ``(x - mean) / scale``.
    weights, biases : tuple of ndarray
        Layer ``i`` maps ``x @ weights[i] + biases[i]``; ReLU between layers, a logistic
        output (the probability that a cell is road).
    features : tuple of str
        Feature names (must equal :data:`ROAD_FEATURES`).
    cell : int
        Cell size the model was trained with.
    info : dict
        How it was built (training frames, command, scores), stored with the weights.
    balanced : bool
        Whether its features are of :func:`balance_image` of the frame
        (``road_features(..., balance=True)``).
    """

    mean: np.ndarray
    scale: np.ndarray
    weights: tuple
    biases: tuple
    features: tuple
    cell: int
    info: dict
    balanced: bool = False

    def predict(self, X: np.ndarray) -> np.ndarray:
        """Road probability of each row of ``X`` ((N, F) float) as an (N,) float32 array."""
        X = np.asarray(X, dtype=np.float32)
        if X.ndim != 2 or X.shape[1] != self.mean.shape[0]:
            raise ValueError(f"X must be (N, {self.mean.shape[0]}) features, got shape {X.shape}")
        # The standardisation is folded into the first layer, and rows go through in
        # blocks of 256: small products stay single-threaded in BLAS, which on a busy
        # machine is many times faster than one threaded product over the whole frame.
        W0 = self.weights[0] / self.scale[:, None]
        b0 = self.biases[0] - (self.mean / self.scale) @ self.weights[0]
        layers = [(W0.astype(np.float32), b0.astype(np.float32))] + list(zip(self.weights[1:], self.biases[1:]))
        out = np.empty(X.shape[0], np.float32)
        for r in range(0, X.shape[0], 256):
            a = X[r:r + 256]
            for i, (W, b) in enumerate(layers):
                a = a @ W + b
                if i < len(layers) - 1:
                    np.maximum(a, 0.0, out=a)
            out[r:r + 256] = a[:, 0]
        return (1.0 / (1.0 + np.exp(-np.clip(out, -30.0, 30.0)))).astype(np.float32)

    def save(self, path) -> None:
        """Write the model as a NumPy ``.npz`` (no pickled objects)."""
        import json as _json

        arrays = {"mean": self.mean, "scale": self.scale, "cell": np.array(self.cell),
                  "balanced": np.array(bool(self.balanced)),
                  "features": np.array(self.features), "info": np.array(_json.dumps(self.info))}
        for i, (W, b) in enumerate(zip(self.weights, self.biases)):
            arrays[f"W{i}"], arrays[f"b{i}"] = W, b
        _save_npz(path, arrays)

    @classmethod
    def load(cls, path) -> "RoadModel":
        """Read a model written by :meth:`save`.

        Raises
        ------
        FileNotFoundError
            If ``path`` does not exist.
        ValueError
            If the file is not such a model or was built for other features.
        """
        import json as _json

        def read(z):
            n = sum(1 for k in z.files if k.startswith("W"))
            return n, cls(z["mean"].astype(np.float32), z["scale"].astype(np.float32),
                          tuple(z[f"W{i}"].astype(np.float32) for i in range(n)),
                          tuple(z[f"b{i}"].astype(np.float32) for i in range(n)),
                          tuple(str(v) for v in z["features"]), int(z["cell"]), _json.loads(str(z["info"])),
                          bool(z["balanced"]) if "balanced" in z.files else False)

        p, (n, model) = _load_npz(path, "road model", read)
        if model.features != ROAD_FEATURES or n < 1:
            raise ValueError(f"road model file {p} was built for other features ({len(model.features)}); "
                             "rebuild it with python -m visnav.experiments.path_detection train")
        return model


def _save_npz(path, arrays: dict) -> None:
    """Write ``arrays`` as a compressed NumPy ``.npz`` at ``path``, atomically."""
    from visnav._io import atomic_path

    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)


def _load_npz(path, what: str, read):
    """``(path, read(z))`` for the ``.npz`` ``z`` at ``path``: a missing file is a
    FileNotFoundError, one ``read`` cannot use a ValueError, both naming ``what`` and the file."""
    from pathlib import Path

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{what} file {p} does not exist")
    try:
        with np.load(p, allow_pickle=False) as z:
            return p, read(z)
    except (KeyError, OSError, ValueError) as exc:
        raise ValueError(f"{what} file {p} is not a visnav {what}: {exc}") from None


#: The shipped model, built by ``python -m visnav.experiments.path_detection train``.
ROAD_MODEL_PATH = __import__("pathlib").Path(__file__).resolve().parent / "models" / "road_mlp.npz"
_MODEL_CACHE: dict = {}


def default_road_model() -> RoadModel:
    """The shipped :class:`RoadModel` (:data:`ROAD_MODEL_PATH`), read once per process."""
    if "default" not in _MODEL_CACHE:
        _MODEL_CACHE["default"] = RoadModel.load(ROAD_MODEL_PATH)
    return _MODEL_CACHE["default"]


def fit_road_model(features: Sequence[np.ndarray], labels: Sequence[np.ndarray],
                   *, hidden: Sequence[int] = (32, 16), max_cells: int = 120000, max_iter: int = 40,
                   alpha: float = 1e-4, seed: int = 0, cell: int = 4, info: dict | None = None,
                   balanced: bool = False) -> RoadModel:
    """Fit a :class:`RoadModel` (scikit-learn ``MLPClassifier``, Adam) on labelled cells.

    Parameters
    ----------
    features : sequence of (h, w, F) float32 ndarray
        :func:`road_features` of each training frame.
    labels : sequence of (h, w) float ndarray
        Per cell: 1 = road, 0 = not road, NaN = no truth (left out).
    hidden : sequence of int
        Hidden layer sizes.
    max_cells : int
        Cells drawn for fitting (each frame contributes equally; seeded by ``seed``).
    max_iter, alpha, seed
        Epochs, L2 penalty and ``random_state`` of the classifier.
    balanced : bool
        Whether ``features`` were computed with ``balance=True`` (stored in the model).

    Returns
    -------
    RoadModel
    """
    if len(features) != len(labels) or not features:
        raise ValueError(f"features and labels must be equal-length, non-empty lists, "
                         f"got {len(features)} and {len(labels)}")
    rng = np.random.default_rng(seed)
    per = max(1, check_int(max_cells, "max_cells", minimum=100) // len(features))
    xs, ys = [], []
    for F, y in zip(features, labels):
        F = np.asarray(F, np.float32).reshape(-1, len(ROAD_FEATURES))
        y = np.asarray(y, np.float64).ravel()
        if F.shape[0] != y.shape[0]:
            raise ValueError(f"a frame has {F.shape[0]} feature cells but {y.shape[0]} labels")
        ok = np.flatnonzero(np.isfinite(y))
        pick = ok if ok.size <= per else rng.choice(ok, per, replace=False)
        xs.append(F[pick])
        ys.append(y[pick] > 0.5)
    X, Y = np.concatenate(xs), np.concatenate(ys)
    if Y.all() or not Y.any():
        raise ValueError("the training cells must hold both road and non-road")
    from sklearn.neural_network import MLPClassifier  # imported here: slow to import

    mean = X.mean(axis=0)
    scale = np.maximum(X.std(axis=0), 1e-6)
    from threadpoolctl import threadpool_limits

    # One BLAS thread: a threaded product sums in a varying order, and Adam carries the
    # rounding differences into different weights; single-threaded, a seed gives one model.
    with warnings.catch_warnings(), threadpool_limits(1):
        warnings.simplefilter("ignore")  # ConvergenceWarning at the fixed epoch budget
        clf = MLPClassifier(hidden_layer_sizes=tuple(int(v) for v in hidden), alpha=float(alpha),
                            batch_size=256, learning_rate_init=2e-3, max_iter=int(max_iter),
                            random_state=int(seed), early_stopping=False, tol=0.0,
                            n_iter_no_change=max_iter + 1).fit((X - mean) / scale, Y)
    return RoadModel(mean.astype(np.float32), scale.astype(np.float32),
                     tuple(W.astype(np.float32) for W in clf.coefs_),
                     tuple(b.astype(np.float32) for b in clf.intercepts_),
                     ROAD_FEATURES, int(cell), dict(info or {}, cells=int(len(Y)),
                                                    road_share=float(Y.mean())), bool(balanced))


def detect_path_learned(
    rgb: np.ndarray,
    *,
    model: RoadModel | None = None,
    threshold: float = 0.5,
    smooth: float = 3.0,
    seed_region: SeedRegion = SeedRegion(),
    min_blob: float = 0.01,
    close_holes: bool = False,
    dark_level: int = 8,
    min_lit_fraction: float = 0.25,
) -> PathDetection:
    """The project's recommended detector (``visnav detect --method best``): a learned road model.

    A small neural network (:class:`RoadModel`, built by ``python -m
    visnav.experiments.path_detection train`` from the labelled frames of the training
    split only) gives each 4 x 4 cell of the frame a road probability from its colour,
    invariant, texture and position and from how it differs from the seed region
    (:func:`road_features`, of the frame balanced by :func:`balance_image` when the
    model was trained so). The cell probabilities are smoothed (a Gaussian of ``smooth``
    cells: a cell's neighbours vote; chosen by the cross-sequence check of
    :func:`visnav.experiments.path_detection.sequence_holdout`), upsampled bilinearly to
    the frame and thresholded; every blob of at least ``min_blob`` of the frame that reaches the
    lower half of the frame is kept (the road need not touch the seed region: a car may
    stand there).

    Parameters
    ----------
    rgb : (H, W, 3) ndarray
        At the working size (240 x 320); uint8 (fast path), uint16 or float in [0, 1].
    model : RoadModel, optional
        Default: :func:`default_road_model`.
    threshold : float
        Probability above which a pixel is road, in (0, 1).
    smooth : float
        Standard deviation of the Gaussian over the cell probabilities, in cells (0 = none).
    min_blob : float
        Least blob area kept, as a fraction of the frame, in [0, 1).

    Returns
    -------
    PathDetection
        ``combined`` is the thresholded probability before the blob step.
    """
    t = check_unit(threshold, "threshold")
    sm = check_positive(smooth, "smooth", allow_zero=True)
    mb = check_unit(min_blob, "min_blob", zero=True)
    _check_common(1.0, 0.0, dark_level, min_lit_fraction)
    if model is not None and not isinstance(model, RoadModel):
        raise ValueError(f"model must be a RoadModel, got {type(model).__name__}")
    arr, box, roi, sel, dark = _seeded(rgb, seed_region, dark_level, min_lit_fraction, "learned", False)
    if dark is not None:
        return dark
    full = _road_probability(arr, default_road_model() if model is None else model, sm, seed_region)
    return path_from_probability(full, threshold=t, min_blob=mb, close_holes=close_holes,
                                 seed_region=seed_region, method="learned")


def _road_probability(arr: np.ndarray, m: RoadModel, sm: float, seed_region: SeedRegion) -> np.ndarray:
    feats = road_features(arr, cell=m.cell, seed_region=seed_region, balance=m.balanced)
    gh, gw = feats.shape[:2]
    prob = m.predict(feats.reshape(gh * gw, -1)).reshape(gh, gw)
    if sm > 0:
        prob = cv2.GaussianBlur(prob, (0, 0), sm, borderType=cv2.BORDER_REPLICATE)
    h, w = arr.shape[:2]
    return cv2.resize(prob, (w, h), interpolation=cv2.INTER_LINEAR)


def road_probability(rgb: np.ndarray, *, model: RoadModel | None = None, smooth: float = 3.0,
                     seed_region: SeedRegion = SeedRegion()) -> np.ndarray:
    """The per-pixel road probability that :func:`detect_path_learned` thresholds.

    The cell probabilities of ``model`` (default :func:`default_road_model`), smoothed by a
    Gaussian of ``smooth`` cells and upsampled bilinearly to the frame: exactly the map
    :func:`detect_path_learned` compares with its ``threshold`` (the same arguments give
    the same mask through :func:`path_from_probability`).

    Parameters
    ----------
    rgb : (H, W, 3) ndarray
        At the working size (240 x 320); uint8, uint16 or float in [0, 1].
    model : RoadModel, optional
    smooth : float
        Standard deviation of the Gaussian over the cell probabilities, in cells (0 = none).

    Returns
    -------
    (H, W) float32 ndarray in [0, 1]
    """
    sm = check_positive(smooth, "smooth", allow_zero=True)
    if model is not None and not isinstance(model, RoadModel):
        raise ValueError(f"model must be a RoadModel, got {type(model).__name__}")
    arr, _, _ = _prepare(rgb, seed_region)
    return _road_probability(arr, default_road_model() if model is None else model, sm, seed_region)


def path_from_probability(prob: np.ndarray, *, threshold: float = 0.5, min_blob: float = 0.01,
                          close_holes: bool = False, seed_region: SeedRegion = SeedRegion(),
                          method: str = "learned") -> PathDetection:
    """The blob step of :func:`detect_path_learned` on any road probability map.

    Pixels above ``threshold`` are road; every 8-connected blob of at least ``min_blob``
    of the frame whose lowest row lies in the lower half of the frame is kept (when none
    does, the largest blob, with a :class:`PathNotFoundWarning` and ``found`` False).

    Parameters
    ----------
    prob : (H, W) float ndarray
        Road probability per pixel, in [0, 1].
    threshold : float
        In (0, 1).
    min_blob : float
        Least blob area kept, as a fraction of the frame, in [0, 1).
    close_holes : bool
        Fill the holes of the kept blobs.
    seed_region : SeedRegion
        Only its box is recorded in the result.
    method : str
        Recorded in the result.

    Returns
    -------
    PathDetection
        ``combined`` is the thresholded probability before the blob step.
    """
    prob = np.asarray(prob)
    if prob.ndim != 2 or prob.size == 0 or not np.issubdtype(prob.dtype, np.floating):
        raise ValueError(f"prob must be a non-empty (H, W) float array, got shape {prob.shape} "
                         f"and dtype {prob.dtype}")
    t = check_unit(threshold, "threshold")
    mb = check_unit(min_blob, "min_blob", zero=True)
    if not isinstance(seed_region, SeedRegion):
        raise ValueError(f"seed_region must be a SeedRegion, got {type(seed_region).__name__}")
    box = seed_region.box(prob.shape)
    h, w = prob.shape
    combined = np.ascontiguousarray(prob > prob.dtype.type(t))
    if not combined.any():
        warnings.warn(f"{method} path detection found no road pixel; the mask is empty",
                      PathNotFoundWarning, stacklevel=3)
        return PathDetection(combined, combined, None, None, box, False, method)
    n, labels, stats, _ = cv2.connectedComponentsWithStatsWithAlgorithm(
        combined.view(np.uint8), 8, cv2.CV_32S, cv2.CCL_BBDT)
    areas = stats[1:, cv2.CC_STAT_AREA]
    bottoms = stats[1:, cv2.CC_STAT_TOP] + stats[1:, cv2.CC_STAT_HEIGHT]
    keep = np.flatnonzero((areas >= mb * h * w) & (bottoms > h // 2)) + 1
    found = keep.size > 0
    if not found:
        warnings.warn(f"{method} path detection: no road blob reaches the lower half of the frame; "
                      "kept the largest blob instead", PathNotFoundWarning, stacklevel=3)
        keep = np.array([int(np.argmax(areas)) + 1])
    lut = np.zeros(n, np.uint8)
    lut[keep] = 1
    mask = lut[labels].view(bool)
    if close_holes:
        mask = fill_holes(mask)
    return PathDetection(mask, combined, None, None, box, found, method)


def detect_path_geometric(
    rgb: np.ndarray,
    *,
    model: RoadModel | None = None,
    prob: np.ndarray | None = None,
    min_support: float = 0.5,
    edge_weight: float = 0.02,
    level: float = 0.6,
    weight: float = 0.4,
    threshold: float = 0.5,
    smooth: float = 3.0,
    seed_region: SeedRegion = SeedRegion(),
    min_blob: float = 0.01,
    dark_level: int = 8,
    min_lit_fraction: float = 0.25,
) -> PathDetection:
    """The learned road probability refined by the frame's road geometry (``geometric``).

    :func:`road_probability` (or the given ``prob`` of any detector) is mixed with the
    wedge between the two road borders below the vanishing point, ``(1 - weight) * prob
    + weight * wedge`` (:func:`visnav.road_geometry.refine_probability`), then thresholded with the blob
    step of :func:`detect_path_learned` (:func:`path_from_probability`). Without a
    confident vanishing point the unrefined map is thresholded, so the mask is
    :func:`detect_path_learned`'s, and ``refined`` is False.

    Parameters
    ----------
    rgb : (H, W, 3) ndarray
        At the working size (240 x 320); uint8, uint16 or float in [0, 1].
    model : RoadModel, optional
        The road model of :func:`road_probability` (default :func:`default_road_model`).
    prob : (H, W) float ndarray, optional
        A road probability map in [0, 1] to refine instead of the model's.
    min_support, edge_weight, level
        Of :func:`visnav.road_geometry.find_road_geometry`.
    weight : float
        Weight of the road wedge, in [0, 1] (:func:`visnav.road_geometry.refine_probability`).
    threshold, smooth, min_blob, dark_level, min_lit_fraction
        As in :func:`detect_path_learned`.

    Returns
    -------
    PathDetection
        ``refined`` says whether the geometry was applied.
    """
    from dataclasses import replace

    t = check_unit(threshold, "threshold")
    sm = check_positive(smooth, "smooth", allow_zero=True)
    _check_common(1.0, 0.0, dark_level, min_lit_fraction)
    if model is not None and not isinstance(model, RoadModel):
        raise ValueError(f"model must be a RoadModel, got {type(model).__name__}")
    arr, box, roi, sel, dark = _seeded(rgb, seed_region, dark_level, min_lit_fraction, "geometric", False)
    if dark is not None:
        return replace(dark, refined=False)
    if prob is None:
        prob = _road_probability(arr, default_road_model() if model is None else model, sm, seed_region)
    elif np.shape(prob) != arr.shape[:2]:
        raise ValueError(f"prob must have the frame's shape {arr.shape[:2]}, got {np.shape(prob)}")
    refined, geo = road_geometry.refine_probability(prob, arr, min_support=min_support,
                                                    edge_weight=edge_weight, level=level, weight=weight)
    det = path_from_probability(refined, threshold=t, min_blob=min_blob, seed_region=seed_region,
                                method="geometric")
    return replace(det, refined=geo is not None)


# ----------------------------------------------------------------------------------------
# A convolutional road network: the road's context and shape, not one cell's appearance


@dataclass(frozen=True, eq=False)
class RoadNet:
    """The weights of the convolutional road network of :func:`detect_path_cnn`.

    Attributes
    ----------
    params : dict of str -> float32 ndarray
        ``"<layer>.weight"`` ``(out, in, k, k)`` and ``"<layer>.bias"`` ``(out,)`` for
        every layer of :data:`visnav._road_net.LAYERS`.
    widths : tuple of 4 int
        Channel widths (:func:`visnav._road_net.layer_shapes`).
    info : dict
        How it was built (command, training sets and frames, passes, seed).
    """

    params: dict
    widths: tuple
    info: dict

    def __post_init__(self):
        shapes = _road_net.layer_shapes(self.widths)
        for name, shape in shapes.items():
            for key, want in ((f"{name}.weight", shape), (f"{name}.bias", shape[:1])):
                got = None if key not in self.params else tuple(np.shape(self.params[key]))
                if got != want:
                    raise ValueError(f"road network parameter {key} must have shape {want}, got {got}")

    def logits(self, rgb_u8: np.ndarray, seed_box: tuple[int, int, int, int], runtime: str = "auto") -> np.ndarray:
        """Road logits, (30, 40) float32, of a uint8 frame (balanced by :func:`balance_image`
        here) whose seed region has the bounding box ``seed_box`` (:meth:`SeedRegion.box`),
        computed by ``runtime`` (:data:`ROAD_NET_RUNTIMES`, :func:`road_net_runtime`)."""
        return self.forward(self.input(rgb_u8, seed_box), runtime)

    def input(self, rgb_u8: np.ndarray, seed_box: tuple[int, int, int, int]) -> np.ndarray:
        """The network's (120, 160, 11) float32 input of a uint8 frame, balanced by
        :func:`balance_image` here (:func:`visnav._road_net.net_input`)."""
        return _road_net.net_input(balance_image(rgb_u8), seed_box)

    def forward(self, x: np.ndarray, runtime: str = "auto") -> np.ndarray:
        """Road logits, (30, 40) float32, of an :meth:`input`, computed by ``runtime``
        (:data:`ROAD_NET_RUNTIMES`; an onnxruntime session is opened once per network)."""
        if road_net_runtime(runtime) == "onnxruntime":
            from visnav import _road_net_onnx

            sess = _ORT_SESSIONS.get(self)
            if sess is None:
                sess = _ORT_SESSIONS[self] = _road_net_onnx.session(self.params)
            return _road_net_onnx.forward(sess, x)
        return _road_net.forward(self.params, x)

    def save(self, path) -> None:
        """Write the network as a NumPy ``.npz`` (no pickled objects)."""
        import json as _json

        arrays = {k: np.asarray(v, np.float32) for k, v in self.params.items()}
        arrays["widths"] = np.array(self.widths, np.int64)
        arrays["info"] = np.array(_json.dumps(self.info, sort_keys=True))
        _save_npz(path, arrays)

    @classmethod
    def load(cls, path) -> "RoadNet":
        """Read a network written by :meth:`save`.

        Raises
        ------
        FileNotFoundError
            If ``path`` does not exist.
        ValueError
            If the file is not such a network.
        """
        import json as _json

        def read(z):
            params = {k: z[k].astype(np.float32) for k in z.files if k not in ("widths", "info")}
            return cls(params, tuple(int(v) for v in z["widths"]), _json.loads(str(z["info"])))

        return _load_npz(path, "road network", read)[1]


#: Runtimes that compute the road network: ``numpy`` (:mod:`visnav._road_net`, always
#: there), ``onnxruntime`` (:mod:`visnav._road_net_onnx`, the optional ``onnx`` extra:
#: about twice as fast, the same masks) and ``auto`` (onnxruntime when it is installed).
ROAD_NET_RUNTIMES: tuple[str, ...] = ("auto", "numpy", "onnxruntime")
_ORT_SESSIONS: "weakref.WeakKeyDictionary" = __import__("weakref").WeakKeyDictionary()
_ORT_OK: list = []


def road_net_runtime(runtime: str = "auto") -> str:
    """The runtime a road-network call with ``runtime`` uses: ``numpy`` or ``onnxruntime``.

    Raises
    ------
    ValueError
        For a name not in :data:`ROAD_NET_RUNTIMES`, or ``onnxruntime`` when it is not
        installed (``pip install 'visnav[onnx]'``).
    """
    if runtime not in ROAD_NET_RUNTIMES:
        raise ValueError(f"runtime must be one of {', '.join(ROAD_NET_RUNTIMES)}, got {runtime!r}")
    if runtime == "numpy":
        return runtime
    if not _ORT_OK:
        from visnav import _road_net_onnx

        _ORT_OK.append(_road_net_onnx.available())
    if _ORT_OK[0]:
        return "onnxruntime"
    if runtime == "onnxruntime":
        raise ValueError("runtime 'onnxruntime' needs the packages onnx and onnxruntime "
                         "(pip install 'visnav[onnx]'); runtime 'numpy' needs nothing more")
    return "numpy"


#: The shipped network, built by ``python -m visnav.experiments.path_detection train-cnn``.
ROAD_NET_PATH = ROAD_MODEL_PATH.with_name("road_cnn.npz")


def default_road_net() -> RoadNet:
    """The shipped :class:`RoadNet` (:data:`ROAD_NET_PATH`), read once per process."""
    if "net" not in _MODEL_CACHE:
        _MODEL_CACHE["net"] = RoadNet.load(ROAD_NET_PATH)
    return _MODEL_CACHE["net"]


def road_net_probability(rgb: np.ndarray, *, model: RoadNet | None = None,
                         seed_region: SeedRegion = SeedRegion()) -> np.ndarray:
    """The per-pixel road probability that :func:`detect_path_cnn` thresholds.

    The logits of ``model`` (default :func:`default_road_net`) upsampled bilinearly to the
    frame, through the logistic function: the map to give
    :func:`path_from_probability` or :func:`detect_path_geometric` (``prob=``).

    Parameters
    ----------
    rgb : (H, W, 3) ndarray
        Any size (the working size is 240 x 320); uint8, uint16 or float in [0, 1].

    Returns
    -------
    (H, W) float32 ndarray in [0, 1]
    """
    if model is not None and not isinstance(model, RoadNet):
        raise ValueError(f"model must be a RoadNet, got {type(model).__name__}")
    arr, box, _ = _prepare(rgb, seed_region)
    return _road_net_probability(arr, default_road_net() if model is None else model, box)


def _road_net_probability(arr: np.ndarray, net: RoadNet, box, runtime: str = "auto") -> np.ndarray:
    h, w = arr.shape[:2]
    logit = cv2.resize(net.logits(arr, box, runtime), (w, h), interpolation=cv2.INTER_LINEAR)
    return (1.0 / (1.0 + np.exp(-np.clip(logit, -30.0, 30.0)))).astype(np.float32)


def detect_path_cnn(
    rgb: np.ndarray,
    *,
    model: RoadNet | None = None,
    threshold: float = 0.5,
    geometry: bool = True,
    min_support: float = 0.5,
    edge_weight: float = 0.05,
    level: float = 0.4,
    weight: float = 0.3,
    seed_region: SeedRegion = SeedRegion(),
    min_blob: float = 0.01,
    close_holes: bool = False,
    dark_level: int = 8,
    min_lit_fraction: float = 0.25,
    runtime: str = "auto",
) -> PathDetection:
    """A convolutional road network that sees the road's context (``visnav detect --method cnn``).

    The frame, balanced by :func:`balance_image`, is reduced to 120 x 160 with two
    coordinate channels; a small fully convolutional network (:class:`RoadNet`, array
    code in :mod:`visnav._road_net`, about 100 000 weights; built by ``python -m
    visnav.experiments.path_detection train-cnn`` from the training split only) whose
    dilated layers see most of the frame gives a road logit per 4 x 4 input cell; the
    logits are upsampled bilinearly to the frame (:func:`road_net_probability`),
    thresholded, and the blob step of :func:`detect_path_learned`
    (:func:`path_from_probability`) keeps every blob of at least ``min_blob`` of the
    frame that reaches its lower half. With ``geometry`` (the default) the probabilities
    are first refined by the frame's road geometry as :func:`detect_path_geometric` refines
    the road MLP's, with settings chosen for this network's probabilities: the
    ``cnn_geometric`` grid of ``python -m visnav.experiments.path_detection tune``, scored
    on the probabilities of the networks trained without each CamVid sequence, which also
    decides the default (the refinement is the default only while it scores no sequence
    or view of that cross-sequence check, nor the synthetic training scenes, below the
    plain network, and the mean of the four above it; ``tests/test_tuning.py`` holds the
    default to the record). ``geometry=False`` is
    the plain network. numpy and OpenCV only.

    Parameters
    ----------
    rgb : (H, W, 3) ndarray
        Any size (the working size is 240 x 320); uint8, uint16 or float in [0, 1].
    model : RoadNet, optional
        Default: :func:`default_road_net`.
    threshold : float
        Probability above which a pixel is road, in (0, 1).
    geometry : bool
        Refine the probabilities by the road geometry (:func:`detect_path_geometric`);
        False: the plain network.
    min_support, edge_weight, level, weight
        The road geometry's settings (:func:`detect_path_geometric`), used with
        ``geometry``; their defaults were chosen for this network's probabilities (the
        ``cnn_geometric`` grid of ``python -m visnav.experiments.path_detection tune``),
        not the road MLP's that :func:`detect_path_geometric`'s defaults were chosen on.
    min_blob : float
        Least blob area kept, as a fraction of the frame, in [0, 1).
    runtime : str
        What computes the network (:data:`ROAD_NET_RUNTIMES`): ``auto`` is onnxruntime
        when the ``onnx`` extra is installed, else numpy; both give the same masks.

    Returns
    -------
    PathDetection
        ``combined`` is the thresholded probability before the blob step; ``refined``
        says whether the geometry was applied (None without ``geometry``).
    """
    from dataclasses import replace

    t = check_positive(threshold, "threshold")
    if t >= 1.0:
        raise ValueError(f"threshold must be in (0, 1), got {threshold!r}")
    _check_common(1.0, 0.0, dark_level, min_lit_fraction)
    if model is not None and not isinstance(model, RoadNet):
        raise ValueError(f"model must be a RoadNet, got {type(model).__name__}")
    road_net_runtime(runtime)
    arr, box, roi, sel, dark = _seeded(rgb, seed_region, dark_level, min_lit_fraction, "cnn", False)
    if dark is not None:
        return dark
    prob = _road_net_probability(arr, default_road_net() if model is None else model, box, runtime)
    if not geometry:
        return path_from_probability(prob, threshold=t, min_blob=min_blob, close_holes=close_holes,
                                     seed_region=seed_region, method="cnn")
    det = detect_path_geometric(arr, prob=prob, min_support=min_support, edge_weight=edge_weight, level=level,
                                weight=weight, threshold=t, min_blob=min_blob, seed_region=seed_region,
                                dark_level=dark_level, min_lit_fraction=min_lit_fraction)
    return replace(det, mask=fill_holes(det.mask) if close_holes else det.mask, method="cnn")


# ----------------------------------------------------------------------------------------


def detect(rgb: np.ndarray, method: str = "best", **kwargs) -> PathDetection:
    """Run the detector named ``method`` (one of :data:`METHODS`) with its keyword arguments.

    ``"best"`` is an alias of :data:`BEST_METHOD` (the project's recommendation);
    ``"invariant"`` is the thesis's detector (:func:`detect_path`), also named
    ``"thesis"``. ``theta_deg`` is ignored by the detectors without a projection
    (``color``, ``trapezoid``, ``random_walker``, ``learned``).
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    name, takes_theta = _detectors.DETECTORS[_detectors.resolve(method)]
    if not takes_theta:
        kwargs.pop("theta_deg", None)
    return globals()[name](rgb, **kwargs)


def cost_map(mask: np.ndarray, sigma: float = 6.0) -> np.ndarray:
    """Pixel-density cost map of a path mask (thesis 4.1.3, Fig 4, and 4.6).

    ``cost = 1 - GaussianBlur(mask, sigma)``: a pixel deep inside the path costs 0, one
    far from any path pixel costs 1, and a path pixel near obstacles or the path's edge
    costs in between. Image borders are reflected, so the frame's edge itself adds no cost.

    Parameters
    ----------
    mask : (H, W) array_like
        Non-zero = path.
    sigma : float
        Standard deviation of the Gaussian in pixels (> 0); the kernel spans +-3 sigma.

    Returns
    -------
    cost : (H, W) float32 ndarray in [0, 1]
        0 = surely path, 1 = surely not.
    """
    m = check_mask(mask, name="mask")
    if m.size == 0:
        raise ValueError(f"mask must not be empty, got shape {m.shape}")
    sg = check_positive(sigma, "sigma")
    ksize = 2 * int(math.ceil(3.0 * sg)) + 1
    density = cv2.GaussianBlur(m.astype(np.float32), (ksize, ksize), sg)
    return np.clip(1.0 - density, 0.0, 1.0).astype(np.float32, copy=False)
