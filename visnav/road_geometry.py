"""Road geometry of a single frame: the vanishing point and the two road borders.

A per-pixel road classifier cannot tell the carriageway from a sidewalk or a tram strip of
the same grey beside it; the road's shape can. After Kong, Audibert & Ponce [1]_ (the
vanishing point of the road's dominant directions, then the two borders as the strongest
rays from it), in a simpler line-based form:

1. :func:`vanishing_point`: straight segments (Canny edges, probabilistic Hough) that are
   neither near-horizontal nor near-vertical vote for the intersections of pairs of them
   (one falling to the left, one to the right); the candidate that the most segment length
   points at wins, if enough of it does on both sides.
2. :func:`road_borders`: rays from the vanishing point down into the frame, one per
   degree. A pair of rays (left, right) is scored by the road probability inside the
   wedge between them (each pixel counts ``prob - level``: road inside adds, non-road
   subtracts) plus, for each ray, the colour contrast of its two sides (thin wedges
   either side, compared along the ray) weighted by ``edge_weight``: a curb separates
   two surfaces the probability alone does not tell apart.
3. :func:`border_prior`: 1 inside the wedge below the vanishing point, 0 elsewhere;
   :func:`refine_probability` mixes it into a road probability map with a ``weight``.

Every function works on any (H, W) road probability map (the learned model's
:func:`visnav.segment.road_probability` or another detector's); when no vanishing point
is found confidently, :func:`refine_probability` returns the map unchanged and says so.
:func:`visnav.segment.detect_path_geometric` is the detector built on it.

Angles of rays are in degrees from straight down, positive towards the right of the frame
(a ray at ``phi`` runs along ``(sin phi, cos phi)`` in (x, y) pixel coordinates, y down).

References
----------
.. [1] H. Kong, J.-Y. Audibert, J. Ponce, "General road detection from a single image",
   IEEE T-IP 19(8), 2010.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from visnav._checks import check_positive, check_unit
from visnav.image import to_uint8

__all__ = [
    "EDGE_PERCENTILE",
    "MIN_EDGE",
    "RAY_ANGLES_DEG",
    "SIDE_WEDGE_DEG",
    "RoadGeometry",
    "line_segments",
    "vanishing_point",
    "vanishing_point_support",
    "road_borders",
    "border_prior",
    "find_road_geometry",
    "apply_geometry",
    "refine_probability",
    "refine_road",
]

#: The rays :func:`road_borders` scores: one per degree from 85 deg left to 85 deg right of
#: straight down (a border closer to horizontal than 5 deg is not a road border in view).
RAY_ANGLES_DEG = np.arange(-85.0, 86.0, 1.0)

#: Canny's upper threshold is this percentile of the frame's gradient magnitude (the lower
#: is half of it): the strongest edges of the frame, whatever its exposure.
EDGE_PERCENTILE = 85.0
#: The least upper Canny threshold: the L1 Sobel response (4 x the step) of a step of 6 grey
#: levels, so that the noise of a featureless frame makes no edges.
MIN_EDGE = 24.0

# Segments steeper than this from the horizontal (poles, building edges) or flatter than
# _MIN_TILT_DEG (the horizon, crossing lines) do not vote for the vanishing point.
_MIN_TILT_DEG = 12.0
_MAX_TILT_DEG = 80.0
# A segment points at a candidate when the candidate lies within this angle of its line.
_POINT_TOL_DEG = 2.5
# The longest segments of each slope whose pairwise intersections are the candidates.
_CANDIDATE_SEGMENTS = 16
# The longest segments that vote (the rest are short and many: texture, not structure).
_VOTING_SEGMENTS = 120


@dataclass(frozen=True)
class RoadGeometry:
    """The road geometry of a frame.

    Attributes
    ----------
    vp : (x, y) tuple of float
        The vanishing point in pixels (may lie outside the frame).
    left, right : float
        The two road borders: angles of the rays from ``vp``, in degrees from straight
        down (positive to the right); ``left < right``.
    support : float
        Segment length pointing at ``vp``, on its weaker side (left- or right-falling),
        as a fraction of the frame height.
    """

    vp: tuple[float, float]
    left: float
    right: float
    support: float


def _gray(img: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(img)
    if arr.ndim == 3 and arr.shape[2] == 3:
        arr = cv2.cvtColor(np.ascontiguousarray(to_uint8(arr, name=name)), cv2.COLOR_RGB2GRAY)
    elif arr.ndim == 2:
        arr = to_uint8(arr, name=name)
    else:
        raise ValueError(f"{name} must be an (H, W) gray or (H, W, 3) RGB image, got shape {arr.shape}")
    if min(arr.shape[:2]) < 16:
        raise ValueError(f"{name} must be at least 16 x 16 pixels, got shape {arr.shape}")
    return np.ascontiguousarray(arr)


def line_segments(gray: np.ndarray) -> np.ndarray:
    """Straight segments of a frame: Canny edges of the frame smoothed by a 3 x 3 Gaussian
    (upper threshold the :data:`EDGE_PERCENTILE` percentile of the L1 Sobel gradient
    magnitude, at least :data:`MIN_EDGE`; lower threshold half of it) and the probabilistic Hough
    transform (1 pixel and 2 degree bins; at least 1/20 of the frame height long, gaps of
    up to 3 pixels bridged).

    Parameters
    ----------
    gray : (H, W) or (H, W, 3) ndarray
        uint8, uint16 or float in [0, 1]; RGB is converted to gray.

    Returns
    -------
    (N, 4) float64 ndarray
        ``x0, y0, x1, y1`` in pixels, one row per segment (N may be 0).
    """
    g = cv2.GaussianBlur(_gray(gray, "gray"), (3, 3), 0)
    gx = cv2.Sobel(g, cv2.CV_16S, 1, 0, ksize=3)
    gy = cv2.Sobel(g, cv2.CV_16S, 0, 1, ksize=3)
    mag = np.abs(gx.astype(np.int32)) + np.abs(gy.astype(np.int32))
    high = max(float(np.percentile(mag[::2, ::2], EDGE_PERCENTILE)), MIN_EDGE)  # every 4th pixel
    edges = cv2.Canny(gx, gy, 0.5 * high, high)
    min_len = max(8, g.shape[0] // 20)
    lines = cv2.HoughLinesP(edges, 1, np.pi / 90, threshold=min_len, minLineLength=min_len, maxLineGap=3)
    if lines is None:
        return np.zeros((0, 4))
    return lines.reshape(-1, 4).astype(np.float64)


def _vanishing_point(segs: np.ndarray, shape: tuple[int, int]) -> tuple[tuple[float, float] | None, float]:
    """Best candidate and its support (weaker side's pointing length / H); (None, 0) if none."""
    h, w = shape
    d = segs[:, 2:] - segs[:, :2]
    length = np.hypot(d[:, 0], d[:, 1])
    tilt = np.degrees(np.arctan2(np.abs(d[:, 1]), np.abs(d[:, 0])))
    ok = (tilt >= _MIN_TILT_DEG) & (tilt <= _MAX_TILT_DEG) & (length > 0)
    segs, d, length = segs[ok], d[ok], length[ok]
    if len(segs) > _VOTING_SEGMENTS:
        keep = np.argsort(-length, kind="stable")[:_VOTING_SEGMENTS]
        segs, d, length = segs[keep], d[keep], length[keep]
    if len(segs) < 2:
        return None, 0.0
    # Image y runs down: a segment with dx * dy < 0 rises to the right, i.e. it falls to
    # the left from the vanishing point (a left border); dx * dy > 0 is a right border.
    side = np.where(d[:, 0] * d[:, 1] < 0, -1, 1)
    left, right = np.flatnonzero(side < 0), np.flatnonzero(side > 0)
    if left.size == 0 or right.size == 0:
        return None, 0.0
    left = left[np.argsort(-length[left], kind="stable")][:_CANDIDATE_SEGMENTS]
    right = right[np.argsort(-length[right], kind="stable")][:_CANDIDATE_SEGMENTS]
    # Lines as a x + b y = c (unit normals), intersected pairwise (left x right).
    n = np.stack([-d[:, 1], d[:, 0]], axis=1) / length[:, None]
    c = (n * segs[:, :2]).sum(axis=1)
    a1, a2 = n[left][:, None, :], n[right][None, :, :]
    det = a1[..., 0] * a2[..., 1] - a1[..., 1] * a2[..., 0]
    c1, c2 = c[left][:, None], c[right][None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        x = (c1 * a2[..., 1] - a1[..., 1] * c2) / det
        y = (a1[..., 0] * c2 - c1 * a2[..., 0]) / det
    cand = np.stack([x.ravel(), y.ravel()], axis=1)
    inside = (np.abs(det.ravel()) > 1e-6) & (cand[:, 0] > -0.25 * w) & (cand[:, 0] < 1.25 * w) \
        & (cand[:, 1] > 0.05 * h) & (cand[:, 1] < 0.8 * h)
    cand = cand[inside]
    if cand.size == 0:
        return None, 0.0
    # A segment points at a candidate when the candidate lies within _POINT_TOL_DEG of its
    # line, beyond its upper end (the road's lines run down and away from the point).
    mid = 0.5 * (segs[:, :2] + segs[:, 2:])
    to = cand[:, None, :] - mid[None, :, :]
    dist = np.hypot(to[..., 0], to[..., 1])
    u = d / length[:, None]
    along = np.abs((to * u[None]).sum(axis=2))
    across = np.abs((to * n[None]).sum(axis=2))
    above = to[..., 1] < 0
    points = (across <= np.tan(np.radians(_POINT_TOL_DEG)) * dist) & (along > 0.5 * length[None]) & above
    votes = points * length[None]
    sup_l = votes[:, side < 0].sum(axis=1)
    sup_r = votes[:, side > 0].sum(axis=1)
    score = np.minimum(sup_l, sup_r)
    k = int(np.argmax(score))
    # Refined by least squares over the lines of the segments that point at it (each
    # weighted by its length): the point nearest to all of them.
    wts = votes[k]
    A = (n * wts[:, None]).T @ n
    if np.linalg.cond(A) < 1e6:
        x, y = np.linalg.solve(A, (n * (wts * c)[:, None]).sum(axis=0))
        if np.hypot(x - cand[k, 0], y - cand[k, 1]) <= 0.05 * h:
            return (float(x), float(y)), float(score[k]) / h
    return (float(cand[k, 0]), float(cand[k, 1])), float(score[k]) / h


def vanishing_point(gray: np.ndarray, *, min_support: float = 0.5) -> tuple[float, float] | None:
    """The road's vanishing point, or None when there is no confident one.

    Each intersection of a left-falling and a right-falling segment of
    :func:`line_segments` (the 16 longest of each) within the plausible region (x within
    a quarter frame width of the frame, y between 5 % and 80 % of its height) is a
    candidate; its support on each side is the total length of that side's segments (of the 120
    longest) whose
    line passes within 2.5 deg of it, beyond their upper end. The candidate with the most
    support on its weaker side wins, and is refined to the least-squares point of the
    lines of the segments that point at it (weighted by length; kept only within 5 % of the
    frame height of the candidate).

    Parameters
    ----------
    gray : (H, W) or (H, W, 3) ndarray
        uint8, uint16 or float in [0, 1].
    min_support : float
        Least support on the weaker side, as a fraction of the frame height (>= 0).

    Returns
    -------
    (x, y) tuple of float in pixels, or None
    """
    ms = check_positive(min_support, "min_support", allow_zero=True)
    vp, support = vanishing_point_support(gray)
    return vp if vp is not None and support >= ms and support > 0 else None


def vanishing_point_support(gray: np.ndarray) -> tuple[tuple[float, float] | None, float]:
    """The best vanishing-point candidate of :func:`vanishing_point` and its support, with
    no confidence test: what :func:`find_road_geometry` compares with ``min_support``
    (computed once per frame, it serves every ``min_support``).

    Parameters
    ----------
    gray : (H, W) or (H, W, 3) ndarray
        uint8, uint16 or float in [0, 1].

    Returns
    -------
    vp : (x, y) tuple of float in pixels, or None
        None when no left- and right-falling segments intersect in the plausible region.
    support : float
        Segment length pointing at ``vp`` on its weaker side, as a fraction of the frame
        height (0 without a candidate).
    """
    g = _gray(gray, "gray")
    return _vanishing_point(line_segments(g), g.shape)


def _color(img: np.ndarray, name: str) -> np.ndarray:
    """(H, W, C) float32 in [0, 1] of a gray or RGB frame."""
    arr = np.asarray(img)
    if not (arr.ndim == 2 or (arr.ndim == 3 and arr.shape[2] == 3)):
        raise ValueError(f"{name} must be an (H, W) gray or (H, W, 3) RGB image, got shape {arr.shape}")
    if min(arr.shape[:2]) < 16:
        raise ValueError(f"{name} must be at least 16 x 16 pixels, got shape {arr.shape}")
    u8 = to_uint8(arr, name=name)
    return (u8.reshape(u8.shape[0], u8.shape[1], -1).astype(np.float32) * np.float32(1.0 / 255.0))


#: Angular width, in degrees, of the wedge on each side of a ray whose mean colours
#: :func:`road_borders` compares (a lane marking, thinner than this, is not a border).
SIDE_WEDGE_DEG = 3


def _side_contrast(rgb_f: np.ndarray, vp: tuple[float, float], angles: np.ndarray) -> np.ndarray:
    """Per ray: the mean over its radius of the colour distance between the mean colours
    of the :data:`SIDE_WEDGE_DEG` one-degree rays on either side, divided by the mean over
    all rays (1 = an average ray)."""
    k = SIDE_WEDGE_DEG
    h, w = rgb_f.shape[:2]
    ext = np.concatenate([angles[0] - np.arange(k, 0, -1), angles, angles[-1] + np.arange(1, k + 1)])
    xs, ys, inside = _ray_samples(vp, (h, w), ext)
    xi = np.clip(np.rint(xs), 0, w - 1).astype(np.int64)
    yi = np.clip(np.rint(ys), 0, h - 1).astype(np.int64)
    col = rgb_f[yi, xi] * inside[..., None]
    cc = np.concatenate([np.zeros((1,) + col.shape[1:], col.dtype), np.cumsum(col, axis=0)])
    ci = np.concatenate([np.zeros((1, inside.shape[1])), np.cumsum(inside, axis=0)])
    n = angles.size
    a = np.arange(n) + k  # index of each ray in ext
    # Sides: ext rays a-k .. a-1 and a+1 .. a+k; a radius counts when all of them are in the frame.
    lo_sum, hi_sum = cc[a] - cc[a - k], cc[a + k + 1] - cc[a + 1]
    lo_n, hi_n = ci[a] - ci[a - k], ci[a + k + 1] - ci[a + 1]
    ok = (lo_n == k) & (hi_n == k)
    diff = np.linalg.norm(hi_sum - lo_sum, axis=2) / k
    cnt = ok.sum(axis=1)
    per_ray = np.where(cnt > 0, (diff * ok).sum(axis=1) / np.maximum(cnt, 1), 0.0)
    mean = float(per_ray[cnt > 0].mean()) if (cnt > 0).any() else 0.0
    return per_ray / mean if mean > 0 else per_ray


def _ray_samples(vp: tuple[float, float], shape: tuple[int, int], angles: np.ndarray,
                 step: float = 2.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample points of each ray from ``vp``: (A, S) x, y and an in-frame flag."""
    h, w = shape
    far = max(np.hypot(cx - vp[0], cy - vp[1]) for cx in (0, w) for cy in (0, h))
    r = np.arange(step, far + step, step, dtype=np.float32)
    a = np.radians(angles).astype(np.float32)
    x = np.float32(vp[0]) + np.sin(a)[:, None] * r[None, :]
    y = np.float32(vp[1]) + np.cos(a)[:, None] * r[None, :]
    inside = (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)
    return x, y, inside


def _check_vp(vp) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in vp)
    except (TypeError, ValueError):
        raise ValueError(f"vp must be an (x, y) pair of numbers, got {vp!r}") from None
    if not (np.isfinite(x) and np.isfinite(y)):
        raise ValueError(f"vp must be finite, got {vp!r}")
    return x, y


def _check_prob(prob: np.ndarray) -> np.ndarray:
    p = np.asarray(prob)
    if p.ndim != 2 or min(p.shape) < 16 or not np.issubdtype(p.dtype, np.floating):
        raise ValueError(f"prob must be an (H, W) float array of at least 16 x 16, got shape {p.shape} "
                         f"and dtype {p.dtype}")
    if not np.isfinite(p).all() or p.min() < 0 or p.max() > 1:
        raise ValueError("prob must hold finite probabilities in [0, 1]")
    return p.astype(np.float32, copy=False)


def _angle_map(vp: tuple[float, float], shape: tuple[int, int], stride: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """At every ``stride``-th pixel (pixel centres at integer coordinates): the angle from
    ``vp`` in degrees from straight down, and whether the pixel lies below ``vp``."""
    h, w = shape
    ys = np.arange(0, h, stride, dtype=np.float32)[:, None] - np.float32(vp[1])
    xs = np.arange(0, w, stride, dtype=np.float32)[None, :] - np.float32(vp[0])
    below = np.broadcast_to(ys > 0, (ys.shape[0], xs.shape[1]))
    return np.degrees(np.arctan2(xs, np.maximum(ys, np.float32(1e-3)))).astype(np.float32), below


def road_borders(rgb: np.ndarray, prob: np.ndarray, vp: tuple[float, float], *,
                 edge_weight: float = 0.02, level: float = 0.6,
                 min_width_deg: float = 10.0) -> tuple[float, float]:
    """The two road borders: the pair of rays from ``vp`` that best bounds the road.

    For each pair ``left < right`` of :data:`RAY_ANGLES_DEG` (at least ``min_width_deg``
    apart) the score is the sum over the pixels below ``vp`` between the two rays of
    ``prob - level``, as a fraction of the pixels below ``vp``, plus ``edge_weight``
    times each ray's side contrast (:func:`_side_contrast`): the colour distance between
    the mean colours of the thin wedges (:data:`SIDE_WEDGE_DEG`) either side of the ray,
    averaged along it and divided by that of the average ray. A curb or the edge of the
    asphalt separates two surfaces; a lane marking, with road on both sides, does not.

    Parameters
    ----------
    rgb : (H, W, 3) or (H, W) ndarray
        The frame (uint8, uint16 or float in [0, 1]).
    prob : (H, W) float ndarray
        Road probability per pixel, in [0, 1].
    vp : (x, y)
        The vanishing point in pixels.
    edge_weight : float
        Weight of the edge support (>= 0; 0 = the probability alone).
    level : float
        Probability at which a pixel neither adds nor subtracts, in (0, 1).
    min_width_deg : float
        Least angle between the borders, in degrees (>= 1).

    Returns
    -------
    (left, right) : tuple of float
        Ray angles in degrees from straight down.
    """
    rgb_f = _color(rgb, "rgb")
    p = _check_prob(prob)
    if p.shape != rgb_f.shape[:2]:
        raise ValueError(f"prob must have the frame's shape {rgb_f.shape[:2]}, got {p.shape}")
    x0, y0 = _check_vp(vp)
    ew = check_positive(edge_weight, "edge_weight", allow_zero=True)
    lv = check_unit(level, "level")
    mw = check_positive(min_width_deg, "min_width_deg")
    if mw < 1:
        raise ValueError(f"min_width_deg must be >= 1, got {min_width_deg!r}")
    h, w = p.shape
    angles = RAY_ANGLES_DEG
    # Wedge term: prob - level summed per 1-degree angular bin (over every other pixel of
    # every other row), then cumulated.
    ang, below = _angle_map((x0, y0), (h, w), stride=2)
    sel = below & (ang >= angles[0] - 0.5) & (ang < angles[-1] + 0.5)
    n_below = max(1, int(np.count_nonzero(below)))
    bins = np.clip(np.rint(ang[sel] - angles[0]).astype(np.int64), 0, angles.size - 1)
    mass = np.bincount(bins, weights=(p[::2, ::2][sel] - np.float32(lv)).astype(np.float64),
                       minlength=angles.size)
    cum = np.concatenate([[0.0], np.cumsum(mass)]) / n_below
    edge = _side_contrast(rgb_f, (x0, y0), angles)
    # Pairs: left ray i, right ray j > i; the wedge holds bins i .. j.
    i = np.arange(angles.size)
    wedge = cum[i[None, :] + 1] - cum[i[:, None]]
    score = wedge + ew * (edge[:, None] + edge[None, :])
    score[(angles[None, :] - angles[:, None]) < mw] = -np.inf
    li, ri = np.unravel_index(int(np.argmax(score)), score.shape)
    return float(angles[li]), float(angles[ri])


def border_prior(shape: tuple[int, int], vp: tuple[float, float], borders: tuple[float, float]) -> np.ndarray:
    """The road region of the geometry: 1 between the two borders below the vanishing
    point, 0 elsewhere.

    Parameters
    ----------
    shape : (H, W)
        Frame size in pixels.
    vp : (x, y)
        The vanishing point in pixels.
    borders : (left, right)
        Ray angles in degrees from straight down, ``left < right``.

    Returns
    -------
    (H, W) float32 ndarray of 0 and 1
    """
    try:
        h, w = (int(v) for v in shape)
    except (TypeError, ValueError):
        raise ValueError(f"shape must be an (H, W) pair of ints, got {shape!r}") from None
    if h < 1 or w < 1:
        raise ValueError(f"shape must be positive, got {shape!r}")
    x0, y0 = _check_vp(vp)
    try:
        lo, hi = (float(v) for v in borders)
    except (TypeError, ValueError):
        raise ValueError(f"borders must be a (left, right) pair of angles, got {borders!r}") from None
    if not (-90 <= lo < hi <= 90):
        raise ValueError(f"borders must satisfy -90 <= left < right <= 90 degrees, got {borders!r}")
    # Angle phi of (x, y), y > 0, is >= a exactly when x cos a - y sin a >= 0.
    ys = np.arange(h, dtype=np.float32)[:, None] - np.float32(y0)
    xs = np.arange(w, dtype=np.float32)[None, :] - np.float32(x0)
    a, b = np.radians(lo - 0.5), np.radians(hi + 0.5)
    inside = ((xs * np.float32(np.cos(a)) - ys * np.float32(np.sin(a))) >= 0) \
        & ((xs * np.float32(np.cos(b)) - ys * np.float32(np.sin(b))) <= 0) & (ys > 0)
    return inside.astype(np.float32)


def find_road_geometry(prob: np.ndarray, rgb: np.ndarray, *, min_support: float = 0.5,
                       edge_weight: float = 0.02, level: float = 0.6,
                       vanishing: tuple[tuple[float, float] | None, float] | None = None) -> RoadGeometry | None:
    """The vanishing point and road borders of a frame, or None when no confident
    vanishing point is found (:func:`vanishing_point`, then :func:`road_borders`).

    Parameters
    ----------
    prob : (H, W) float ndarray
        Road probability per pixel, in [0, 1].
    rgb : (H, W, 3) or (H, W) ndarray
        The frame (uint8, uint16 or float in [0, 1]).
    min_support, edge_weight, level
        As in :func:`vanishing_point` and :func:`road_borders`.
    vanishing : ((x, y) or None, float), optional
        :func:`vanishing_point_support` of ``rgb``, when already computed (it depends on
        the frame alone, not on ``prob`` or the other settings).

    Returns
    -------
    RoadGeometry or None
    """
    ms = check_positive(min_support, "min_support", allow_zero=True)
    g = _gray(rgb, "rgb")
    p = _check_prob(prob)
    if p.shape != g.shape:
        raise ValueError(f"prob must have the frame's shape {g.shape}, got {p.shape}")
    if vanishing is None:
        vp, support = _vanishing_point(line_segments(g), g.shape)
    else:
        try:
            vp, support = vanishing
            vp = None if vp is None else _check_vp(vp)
            support = float(support)
        except (TypeError, ValueError):
            raise ValueError(f"vanishing must be a (vp or None, support) pair, got {vanishing!r}") from None
    if vp is None or support < ms or support <= 0:
        return None
    left, right = road_borders(rgb, p, vp, edge_weight=edge_weight, level=level)
    return RoadGeometry(vp, left, right, support)


def refine_probability(prob: np.ndarray, rgb: np.ndarray, *, min_support: float = 0.5,
                       edge_weight: float = 0.02, level: float = 0.6,
                       weight: float = 0.4) -> tuple[np.ndarray, RoadGeometry | None]:
    """A road probability map refined by the frame's road geometry.

    ``(1 - weight) * prob + weight * border_prior(...)`` of :func:`find_road_geometry`'s
    borders: the geometry raises the probability inside the road wedge and lowers it
    outside (``weight`` >= 0.5 makes the wedge alone decide at a 0.5 threshold). When no
    confident vanishing point is found, ``prob`` itself (as float32) and None.

    Parameters
    ----------
    prob : (H, W) float ndarray
        Road probability per pixel, in [0, 1] (any detector's).
    rgb : (H, W, 3) or (H, W) ndarray
        The frame.
    min_support, edge_weight, level
        As in :func:`find_road_geometry`.
    weight : float
        Weight of the geometric prior, in [0, 1].

    Returns
    -------
    refined : (H, W) float32 ndarray in [0, 1]
    geometry : RoadGeometry or None
        None when the map was returned unrefined.
    """
    check_unit(weight, "weight", zero=True, one=True)
    geo = find_road_geometry(prob, rgb, min_support=min_support, edge_weight=edge_weight, level=level)
    return apply_geometry(prob, geo, weight=weight), geo


def apply_geometry(prob: np.ndarray, geometry: RoadGeometry | None, *, weight: float = 0.4) -> np.ndarray:
    """``(1 - weight) * prob + weight * border_prior(...)`` of a found geometry; ``prob``
    itself (a float32 copy) when ``geometry`` is None (the mixing step of
    :func:`refine_probability`).

    Parameters
    ----------
    prob : (H, W) float ndarray
        Road probability per pixel, in [0, 1].
    geometry : RoadGeometry or None
        Of :func:`find_road_geometry` on the same frame.
    weight : float
        Weight of the geometric prior, in [0, 1].

    Returns
    -------
    (H, W) float32 ndarray in [0, 1]
    """
    wt = check_unit(weight, "weight", zero=True, one=True)
    p = _check_prob(prob)
    if geometry is None:
        return p.copy()
    if not isinstance(geometry, RoadGeometry):
        raise ValueError(f"geometry must be a RoadGeometry or None, got {type(geometry).__name__}")
    prior = border_prior(p.shape, geometry.vp, (geometry.left, geometry.right))
    return (np.float32(1.0 - wt) * p + np.float32(wt) * prior).astype(np.float32, copy=False)


def refine_road(prob: np.ndarray, rgb: np.ndarray, *, threshold: float = 0.5, **kwargs) -> np.ndarray:
    """The road mask of a refined probability map: :func:`refine_probability` above
    ``threshold`` (the unrefined map's when no vanishing point is found).

    Parameters
    ----------
    prob : (H, W) float ndarray
        Road probability per pixel, in [0, 1].
    rgb : (H, W, 3) or (H, W) ndarray
        The frame.
    threshold : float
        In (0, 1).
    **kwargs
        Passed to :func:`refine_probability`.

    Returns
    -------
    (H, W) bool ndarray
    """
    t = check_unit(threshold, "threshold")
    refined, _ = refine_probability(prob, rgb, **kwargs)
    return refined > np.float32(t)
