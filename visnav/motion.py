"""Frame-to-frame global motion of a ground camera, and trajectories from it (thesis 4.3).

Every estimator looks only at the ground in front of the robot: a
:class:`visnav.geometry.GroundGrid` rectangle of the ground plane in the robot frame of
one pose (x forward, y left, metres), chosen by :func:`visnav.geometry.ground_grid` from the camera, onto
which :func:`to_topdown` resamples an image with the camera's ground homography
(:func:`visnav.geometry.ground_homography`). Four estimators turn two frames into one
SE(2) increment ``(dx, dy, dtheta)``, the motion from the previous pose to the current
one in the robot frame of the previous pose:

``block``
    Sum of squared differences of up to 14 blocks of the current top-down view searched
    in the previous one (``cv2.matchTemplate``): a coarse pass at half resolution over the
    whole motion range, a robust rigid fit (RANSAC), then a fine pass a few cells around
    the predicted place with parabola sub-cell refinement and a least-squares refit. This
    is our own top-down SE(2) block matcher, written after the thesis's description of the
    global-motion module it ran in RoboRealm (4.3); it is not RoboRealm's code.
``phase``
    Phase correlation (``cv2.phaseCorrelate``, Hanning window) of the two top-down views:
    tiles along the view's depth give shifts whose rigid fit is the rotation (a turn moves
    far ground sideways more than near ground); the current view, resampled rotated by
    it, correlated with the previous one gives the translation.
``flow``
    Dense optical flow (OpenCV DIS) on the image, sampled on a lattice of textured ground
    pixels, both ends back-projected to the ground, reduced to one motion by RANSAC and a
    least-squares rigid fit.
``sift``
    SIFT keypoints inside the ground region and the path mask (:mod:`visnav.features`),
    ratio-test matched, mapped to the ground, rigid fit with RANSAC (thesis 4.2 and 5.4).

``epipolar`` (:class:`EpipolarGroundOdometry`, at the end of this module)
    The odometry of a real car camera, which needs no given pitch: rotation and direction
    of travel from the essential matrix of corners tracked over the whole frame, the step
    length and the camera's pitch and roll from a direct fit of the ground's homography
    on a lane-wide corridor ahead, the mounting height the only metric input; it keeps a
    keyframe, so a standing car or a bad frame holds the pose with its reason.

Each runs on ``space="gray"`` (:func:`visnav.color.grayscale`) or ``space="invariant"``
(the invariant image, :func:`visnav.color.invariant_image`; path masks come from a
detector of :mod:`visnav.segment`, whatever the space). A frame pair that gives no
usable evidence (blank, saturated, all shadow, no path, too few matches) yields a zero
increment with ``ok=False`` and a ``reason``; the estimators never raise on image
content (they do raise ``ValueError`` on a wrong argument: a frame of the wrong size, an
unknown option).

Geometry of the fit: a ground point seen at ``q`` in the current robot frame lies at
``p = R(dtheta) q + (dx, dy)`` in the previous one, so the rigid transform that carries
current-frame points onto previous-frame points *is* the increment.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable

import cv2
import numpy as np

from visnav._checks import check_int, check_mask, check_positive
from visnav.geometry import GroundGrid, ground_grid, ground_homography, horizon_row
from visnav.se2 import integrate, transform_points

__all__ = [
    "METHODS",
    "TOPDOWN_METHODS",
    "SPACES",
    "MotionEstimate",
    "Trajectory",
    "to_topdown",
    "prepare_image",
    "fit_se2",
    "fit_se2_ransac",
    "block_motion",
    "phase_motion",
    "flow_motion",
    "feature_motion",
    "Estimator",
    "estimator",
    "estimate_motion",
    "estimate_trajectory",
    "integrate_increments",
    "EPIPOLAR_DEFAULTS",
    "GroundObservation",
    "EpipolarGroundOdometry",
    "refine_relative_pose",
]

#: Motion estimators by name (``epipolar`` is the ground-camera odometry at the end of
#: this module; the other four are the thesis's top-down family).
METHODS = ("block", "phase", "flow", "sift", "epipolar")
#: The top-down estimators (frame pairs on the ground view, with a given pitch).
TOPDOWN_METHODS = METHODS[:4]
#: Image spaces the estimators can run on.
SPACES = ("gray", "invariant")

# Least standard deviation (image in [0, 1]) of a region for it to count as textured:
# about two grey levels of an 8-bit image.
_MIN_STD = 2.0 / 255.0


# --------------------------------------------------------------------------- results


@dataclass(frozen=True)
class MotionEstimate:
    """One frame-to-frame motion.

    Attributes
    ----------
    dx, dy : float
        Translation from the previous pose to the current one, metres, in the robot
        frame of the previous pose (x forward, y left).
    dtheta : float
        Rotation, radians, counter-clockwise positive (towards +y).
    ok : bool
        Whether the estimate rests on enough evidence; when False the increment is zero.
    confidence : float
        Quality in [0, 1] (inlier fraction, or phase-correlation peak response).
    inliers : int
        Number of blocks, flow samples or matches that agree with the motion.
    reason : str
        Why the estimate is not ok ("" when it is).
    """

    dx: float
    dy: float
    dtheta: float
    ok: bool = True
    confidence: float = 1.0
    inliers: int = 0
    reason: str = ""

    @property
    def increment(self) -> np.ndarray:
        """The increment ``(dx, dy, dtheta)`` as a (3,) float array."""
        return np.array([self.dx, self.dy, self.dtheta], dtype=float)

    @staticmethod
    def failed(reason: str) -> "MotionEstimate":
        """A zero increment marked not ok, with its ``reason``."""
        return MotionEstimate(0.0, 0.0, 0.0, ok=False, confidence=0.0, inliers=0, reason=reason)


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Poses integrated from frame-to-frame estimates.

    Attributes
    ----------
    poses : (T, 3) float ndarray
        ``(x, y, theta)`` of every frame in the frame of the first one (metres, radians);
        ``poses[0]`` is ``(0, 0, 0)``.
    estimates : tuple of MotionEstimate
        The T - 1 increments, ``estimates[i]`` from frame i to frame i + 1.
    method, space : str
        How the estimates were made.
    pitch_deg, roll_deg : float
        The camera's pitch and roll the ``epipolar`` method ended with (estimated, or the
        camera's pitch when it was held); NaN for the top-down methods, and for an
        estimate that no frame pair could make.
    observations : tuple of GroundObservation
        Per-step ground fits of the ``epipolar`` method (empty for the others).
    """

    poses: np.ndarray
    estimates: tuple[MotionEstimate, ...]
    method: str
    space: str
    pitch_deg: float = float("nan")
    roll_deg: float = float("nan")
    observations: tuple = ()

    @property
    def ok_fraction(self) -> float:
        """Share of steps whose estimate is ok (1.0 for a single frame)."""
        if not self.estimates:
            return 1.0
        return float(np.mean([e.ok for e in self.estimates]))


# --------------------------------------------------------------------------- ground grid


def _cell_to_ground(grid: GroundGrid) -> np.ndarray:
    """3x3 matrix mapping homogeneous ``(col, row, 1)`` of ``grid`` to ``(x, y, 1)`` metres."""
    m = grid.m_per_cell
    _, x_max, _, y_max = grid.extent_m
    return np.array([[0.0, -m, x_max - 0.5 * m], [-m, 0.0, y_max - 0.5 * m], [0.0, 0.0, 1.0]])


def _homography(camera: Any) -> np.ndarray:
    """Pixel -> ground homography of ``camera`` (3x3 float, column-vector convention)."""
    return np.asarray(ground_homography(camera), dtype=float)


def _pixels_to_ground(H: np.ndarray, uv: np.ndarray) -> np.ndarray:
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    h = np.c_[uv, np.ones(len(uv))] @ H.T
    with np.errstate(divide="ignore", invalid="ignore"):
        return h[:, :2] / h[:, 2:3]


def _topdown_map(H: np.ndarray, grid: GroundGrid, angle: float = 0.0) -> np.ndarray:
    """3x3 matrix taking top-down cells to image pixels (view rotated by ``angle``)."""
    c, s = math.cos(angle), math.sin(angle)
    # Sample the current image at R(angle)^T g: see phase_motion for why.
    rot_t = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    return np.linalg.inv(H) @ rot_t @ _cell_to_ground(grid)


def to_topdown(
    image: np.ndarray,
    camera: Any,
    grid: GroundGrid | None = None,
    *,
    interpolation: int = cv2.INTER_LINEAR,
    angle: float = 0.0,
) -> np.ndarray:
    """Resample ``image`` onto the ground ``grid`` (bird's-eye view).

    Parameters
    ----------
    image : (H, W) or (H, W, C) ndarray
        Camera image (any dtype OpenCV warps: uint8, float32, bool via uint8).
    camera : visnav.geometry.Camera
    grid : GroundGrid, optional
        Default :func:`visnav.geometry.ground_grid` of the camera.
    interpolation : int
        OpenCV flag (``cv2.INTER_NEAREST`` for masks).
    angle : float
        Sample the ground at ``R(angle)^T g`` (the view turned by ``angle`` radians about
        the robot), as phase correlation does to undo a turn.

    Returns
    -------
    (rows, cols) or (rows, cols, C) ndarray, same dtype
        Cells outside the image are 0.
    """
    grid = grid or ground_grid(camera)
    arr = np.asarray(image)
    want = (int(camera.height), int(camera.width))
    if arr.ndim not in (2, 3) or arr.shape[:2] != want:
        raise ValueError(f"image must be {want[0]}x{want[1]} to match the camera, got shape {arr.shape}")
    src = arr.astype(np.uint8) if arr.dtype == bool else arr
    M = _topdown_map(_homography(camera), grid, angle)
    rows, cols = grid.shape
    out = cv2.warpPerspective(src, M, (cols, rows), flags=interpolation | cv2.WARP_INVERSE_MAP,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return out.astype(bool) if arr.dtype == bool else out


# --------------------------------------------------------------------------- image space


def prepare_image(frame: np.ndarray, space: str = "gray") -> np.ndarray:
    """One frame as a float32 (H, W) image in [0, 1] in the chosen space.

    Parameters
    ----------
    frame : (H, W, 3) uint8 RGB, or (H, W) gray (uint8, uint16, or float in [0, 1])
    space : {"gray", "invariant"}
        ``"invariant"`` needs an RGB frame.
    """
    if space not in SPACES:
        raise ValueError(f"space must be one of {', '.join(SPACES)}, got {space!r}")
    arr = np.asarray(frame)
    if arr.ndim == 3 and arr.shape[2] == 4:
        arr = arr[..., :3]
    if arr.ndim == 2:
        if space == "invariant":
            raise ValueError("space 'invariant' needs RGB frames, got a single-channel frame")
        if arr.size == 0:
            raise ValueError(f"frame must not be empty, got shape {arr.shape}")
        return _to_unit(arr)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ValueError(f"frame must be (H, W, 3) RGB or (H, W) gray, got shape {arr.shape}")
    from visnav import color

    if space == "gray":
        return np.asarray(color.grayscale(arr), dtype=np.float32)
    return np.asarray(color.invariant_image(arr), dtype=np.float32) / np.float32(255.0)


def _to_unit(arr: np.ndarray) -> np.ndarray:
    if arr.dtype == np.uint8:
        return arr.astype(np.float32) / np.float32(255.0)
    if arr.dtype == np.uint16:
        return arr.astype(np.float32) / np.float32(65535.0)
    if arr.dtype == bool:
        return arr.astype(np.float32)
    if np.issubdtype(arr.dtype, np.floating):
        out = np.nan_to_num(arr.astype(np.float32), nan=0.0, posinf=1.0, neginf=0.0)
        return np.clip(out, 0.0, 1.0)
    if np.issubdtype(arr.dtype, np.integer):
        return np.clip(arr.astype(np.float32) / np.float32(255.0), 0.0, 1.0)
    raise ValueError(f"frame must hold integer or float values, got dtype {arr.dtype}")


# --------------------------------------------------------------------------- rigid fits


def fit_se2(p_prev: np.ndarray, q_curr: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Least-squares rigid 2-D transform with ``p_prev ~ R(theta) q_curr + t``.

    Parameters
    ----------
    p_prev, q_curr : (N, 2) float arrays, N >= 2
        The same ground points in the previous and the current robot frame, metres.
    weights : (N,) array, optional
        Non-negative weights.

    Returns
    -------
    (3,) float ndarray
        ``(tx, ty, theta)``: the increment from the previous pose to the current one.
    """
    p = np.asarray(p_prev, dtype=float).reshape(-1, 2)
    q = np.asarray(q_curr, dtype=float).reshape(-1, 2)
    if p.shape != q.shape:
        raise ValueError(f"p_prev and q_curr must have the same shape, got {p.shape} and {q.shape}")
    if len(p) < 2:
        raise ValueError(f"fit_se2 needs at least 2 point pairs, got {len(p)}")
    w = np.ones(len(p)) if weights is None else np.asarray(weights, dtype=float).reshape(-1)
    if w.shape != (len(p),) or np.any(w < 0) or w.sum() <= 0:
        raise ValueError(f"weights must be {len(p)} non-negative numbers with a positive sum")
    return _fit_se2(p, q, w / w.sum())


def _fit_se2(p: np.ndarray, q: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
    """:func:`fit_se2` on checked (N, 2) float arrays; ``w`` sums to one (default equal)."""
    if w is None:
        w = np.ones(len(p)) / len(p)
    mp, mq = w @ p, w @ q
    a, b = q - mq, p - mp
    cross = float(np.sum(w * (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])))
    dot = float(np.sum(w * (a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1])))
    theta = math.atan2(cross, dot) if (cross or dot) else 0.0
    c, s = math.cos(theta), math.sin(theta)
    t = mp - np.array([c * mq[0] - s * mq[1], s * mq[0] + c * mq[1]])
    return np.array([t[0], t[1], theta])


def _residuals(inc: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    c, s = math.cos(inc[2]), math.sin(inc[2])
    px = c * q[:, 0] - s * q[:, 1] + inc[0]
    py = s * q[:, 0] + c * q[:, 1] + inc[1]
    return np.hypot(px - p[:, 0], py - p[:, 1])


def _draw_pairs(rng: np.random.Generator, n: int, iterations: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(i, j)``, ``j != i``, of the two pairs behind each RANSAC hypothesis."""
    i = rng.integers(0, n, iterations)
    return i, (i + rng.integers(1, n, iterations)) % n


@functools.lru_cache(maxsize=256)
def _ransac_pairs(seed: int, n: int, iterations: int) -> tuple[np.ndarray, np.ndarray]:
    # The draws of a fixed seed depend only on (n, iterations): a sequence matching a
    # similar number of blocks every frame draws them once.
    i, j = _draw_pairs(np.random.default_rng(seed), n, iterations)
    i.setflags(write=False)
    j.setflags(write=False)
    return i, j


def fit_se2_ransac(
    p_prev: np.ndarray,
    q_curr: np.ndarray,
    threshold_m: float,
    *,
    iterations: int = 200,
    rng: np.random.Generator | int | None = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Rigid fit robust to outliers: RANSAC over pairs of matches, then least squares.

    Parameters
    ----------
    p_prev, q_curr : (N, 2) float arrays
        Matched ground points (previous, current robot frame), metres.
    threshold_m : float
        Largest residual of an inlier, metres.
    iterations : int
        Hypotheses drawn (each from 2 pairs); all are scored at once.
    rng : Generator or int, optional
        Source of the samples (default seed 0, so results repeat).

    Returns
    -------
    increment : (3,) float ndarray
        ``(tx, ty, theta)`` refitted on the inliers.
    inliers : (N,) bool ndarray
    """
    thr = check_positive(threshold_m, "threshold_m")
    iterations = check_int(iterations, "iterations", minimum=1)
    p = np.asarray(p_prev, dtype=float).reshape(-1, 2)
    q = np.asarray(q_curr, dtype=float).reshape(-1, 2)
    n = len(p)
    if p.shape != q.shape:
        raise ValueError(f"p_prev and q_curr must have the same shape, got {p.shape} and {q.shape}")
    if n < 2:
        raise ValueError(f"fit_se2_ransac needs at least 2 point pairs, got {n}")
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
        i, j = _ransac_pairs(int(rng), n, iterations)
    else:
        i, j = _draw_pairs(np.random.default_rng(rng), n, iterations)
    dp, dq = p[j] - p[i], q[j] - q[i]
    theta = np.arctan2(dp[:, 1], dp[:, 0]) - np.arctan2(dq[:, 1], dq[:, 0])
    c, s = np.cos(theta), np.sin(theta)
    tx = p[i, 0] - (c * q[i, 0] - s * q[i, 1])
    ty = p[i, 1] - (s * q[i, 0] + c * q[i, 1])
    # (iterations, n) residuals of every hypothesis on every pair.
    rx = c[:, None] * q[None, :, 0] - s[:, None] * q[None, :, 1] + tx[:, None] - p[None, :, 0]
    ry = s[:, None] * q[None, :, 0] + c[:, None] * q[None, :, 1] + ty[:, None] - p[None, :, 1]
    inl = (rx * rx + ry * ry) <= thr * thr
    counts = inl.sum(axis=1)
    # Ties go to the hypothesis with the smaller summed inlier residual.
    best = int(np.lexsort((np.where(inl, rx * rx + ry * ry, 0).sum(axis=1), -counts))[0])
    mask = inl[best]
    if mask.sum() < 2:
        mask = np.ones(n, bool) if n == 2 else mask
        if mask.sum() < 2:
            return _fit_se2(p, q), np.ones(n, bool)
    inc = _fit_se2(p[mask], q[mask])
    for _ in range(2):  # refit on the refined inlier set
        new = _residuals(inc, p, q) <= thr
        if new.sum() < 2 or np.array_equal(new, mask):
            break
        mask = new
        inc = _fit_se2(p[mask], q[mask])
    return inc, mask


# --------------------------------------------------------------------------- estimators


@dataclass(frozen=True)
class _Context:
    """What every estimator needs about the camera, computed once per sequence."""

    camera: Any
    grid: GroundGrid
    H: np.ndarray
    cell_to_pixel: np.ndarray
    valid: np.ndarray  # (rows, cols) bool: top-down cells inside the image
    pixel_roi: np.ndarray  # (H, W) bool: image pixels whose ground point is in the grid


# Default lateral extent of the ground view per method: the block matcher, the flow and
# the features gain from seeing the path's edges; phase correlation wants a view with no
# image border inside it (a fixed edge pulls the peak to zero shift).
_LATERAL = {"block": 0.4, "phase": 0.0, "flow": 0.4, "sift": 0.4}


def _context(camera: Any, grid: GroundGrid | None, lateral: float = 0.0) -> _Context:
    for attr in ("fx", "fy", "cx", "cy", "width", "height", "pitch_deg"):
        if not hasattr(camera, attr):
            raise ValueError(f"camera must be a visnav.geometry.Camera, got {type(camera).__name__} "
                             f"without {attr!r}")
    if grid is not None and not isinstance(grid, GroundGrid):
        raise ValueError(f"grid must be a visnav.geometry.GroundGrid, got {type(grid).__name__}")
    try:
        return _cached_context(camera, grid, float(lateral))
    except TypeError:  # an unhashable camera-like object: build it afresh
        return _build_context(camera, grid, float(lateral))


@functools.lru_cache(maxsize=16)
def _cached_context(camera: Any, grid: GroundGrid | None, lateral: float) -> _Context:
    # Pair-by-pair callers (estimate_motion in a loop) would otherwise rebuild the
    # per-pixel ground lookup of the camera for every pair.
    return _build_context(camera, grid, lateral)


def _build_context(camera: Any, grid: GroundGrid | None, lateral: float) -> _Context:
    grid = grid or ground_grid(camera, lateral=lateral)
    H = _homography(camera)
    M = _topdown_map(H, grid)
    rows, cols = grid.shape
    w, h = int(camera.width), int(camera.height)
    valid = cv2.warpPerspective(np.ones((h, w), np.uint8), M, (cols, rows),
                                flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=0).astype(bool)
    uu, vv = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    g = _pixels_to_ground(H, np.c_[uu.ravel(), vv.ravel()])
    x0, x1, y0, y1 = grid.extent_m
    with np.errstate(invalid="ignore"):
        roi = (g[:, 0] >= x0) & (g[:, 0] <= x1) & (g[:, 1] >= y0) & (g[:, 1] <= y1)
    # A pixel above the horizon maps to a point behind the camera: not ground.
    roi &= vv.ravel() > horizon_row(camera)
    roi = roi.reshape(h, w)
    for arr in (H, M, valid, roi):
        arr.setflags(write=False)  # shared between calls through the cache
    return _Context(camera, grid, H, M, valid, roi)


def _check_frame_shape(img: np.ndarray, ctx: _Context, name: str) -> None:
    want = (int(ctx.camera.height), int(ctx.camera.width))
    if img.shape[:2] != want:
        raise ValueError(f"{name} must be {want[0]}x{want[1]} to match the camera, got {img.shape[:2]}")


def _warp(img: np.ndarray, ctx: _Context, angle: float = 0.0, nearest: bool = False) -> np.ndarray:
    M = ctx.cell_to_pixel if angle == 0.0 else _topdown_map(ctx.H, ctx.grid, angle)
    rows, cols = ctx.grid.shape
    flags = (cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR) | cv2.WARP_INVERSE_MAP
    return cv2.warpPerspective(img, M, (cols, rows), flags=flags,
                               borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def _parabola(fm: float, f0: float, fp: float) -> float:
    """Offset in [-0.5, 0.5] of the extremum of the parabola through three samples."""
    fm, f0, fp = float(fm), float(f0), float(fp)
    den = fm - 2.0 * f0 + fp
    if not den > 0:  # not a minimum (or not finite): no refinement
        return 0.0
    return min(0.5, max(-0.5, 0.5 * (fm - fp) / den))


@dataclass(frozen=True)
class _BlockState:
    top: np.ndarray  # float32 top-down view
    textured: bool
    mask_top: np.ndarray | None


def _block_prepare(img: np.ndarray, ctx: _Context, mask: np.ndarray | None) -> _BlockState:
    top = _warp(img, ctx)
    # Spread of the view's cells inside the image (cv2.meanStdDev under the valid mask:
    # no gathered copy of the cells).
    std = float(cv2.meanStdDev(top, mask=ctx.valid.view(np.uint8))[1][0, 0]) if ctx.valid.any() else 0.0
    mtop = None if mask is None else _warp(mask.astype(np.uint8), ctx, nearest=True).astype(bool)
    return _BlockState(top, std >= _MIN_STD, mtop)


# Least number of blocks that must agree on one motion.
_MIN_BLOCKS = 4

# Value given to cells outside the image in the searched view: far from any image value
# in [0, 1], so a block never matches there.
_OUTSIDE = -1.0


def _block_search(prev_pad: np.ndarray, pad: int, cur_top: np.ndarray, blocks: np.ndarray,
                  expected: np.ndarray, reach: tuple[int, int, int], bs: int
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Find each block of ``cur_top`` in the padded previous view.

    Parameters
    ----------
    prev_pad : 2-D float32
        The previous view with ``pad`` cells of :data:`_OUTSIDE` on every side.
    blocks : (N, 2) int
        Top-left cells ``(row, col)`` of the blocks in ``cur_top``.
    expected : (N, 2) float
        Where each block's top-left is expected in the previous view (unpadded cells).
    reach : (ahead, behind, side)
        Search range in cells: rows above and below the expected place, columns each side.

    Returns
    -------
    found : (K, 2) float
        Sub-cell top-left of each found block in the previous view.
    index : (K,) int
        Which blocks were found (distinct minimum of the SSD surface).
    """
    from visnav import _motion_kernels

    ahead, behind, side = reach
    # Window origins for every block at once (np.rint rounds half to even, as round does).
    origins = np.rint(np.asarray(expected, float)).astype(np.int64) + (pad - ahead, pad - side)
    n = len(origins)
    found, ok = _motion_kernels.block_search(prev_pad, cur_top, np.asarray(blocks, np.int64).reshape(n, 2),
                                             origins, ahead + behind + 1, 2 * side + 1, int(bs),
                                             np.zeros((n, 2)), np.zeros(n, bool))
    index = np.flatnonzero(ok)
    return found[index] + (origins[index] - pad), index


def _block_between(a: _BlockState, b: _BlockState, ctx: _Context, *, block_cells: int,
                   max_step_m: float, max_turn_deg: float, max_blocks: int) -> MotionEstimate:
    if not (a.textured and b.textured):
        return MotionEstimate.failed("no texture in the ground view")
    g = ctx.grid
    m = g.m_per_cell
    rows, cols = g.shape
    bs = block_cells - block_cells % 2  # even, so it halves exactly for the coarse pass
    if rows < bs or cols < bs:
        return MotionEstimate.failed("ground view smaller than one block")
    # Candidate blocks tile the view; those wholly inside the image, textured and (with a
    # mask) on the path are kept, thinned evenly to at most max_blocks.
    c_start = ((cols % bs) // 2) & ~1
    nr, nc = rows // bs, (cols - c_start) // bs
    region = np.s_[:nr * bs, c_start:c_start + nc * bs]

    def tiles(arr: np.ndarray) -> np.ndarray:
        return arr[region].reshape(nr, bs, nc, bs)

    # Each tile's cells made contiguous first: a std over the last axis is twice as fast.
    tile_std = np.ascontiguousarray(tiles(b.top).transpose(0, 2, 1, 3)).reshape(nr, nc, bs * bs).std(axis=2)
    keep = tiles(ctx.valid).all(axis=(1, 3)) & (tile_std >= _MIN_STD)
    if b.mask_top is not None:
        keep &= tiles(b.mask_top).mean(axis=(1, 3)) >= 0.5
    blocks = np.argwhere(keep) * bs + (0, c_start)
    if len(blocks) < 3:
        return MotionEstimate.failed(f"only {len(blocks)} textured ground blocks")
    if len(blocks) > max_blocks:
        blocks = blocks[np.linspace(0, len(blocks) - 1, max_blocks).round().astype(int)]
    half = (bs - 1) / 2.0
    q = g.to_ground(blocks + half)  # block centres, current robot frame

    # Coarse pass at half resolution over the whole motion range. Forward motion moves
    # the current view's content to smaller rows (farther ahead) in the previous view;
    # turning moves it sideways by about x * dtheta.
    ahead = int(math.ceil(max_step_m / m / 2)) + 1
    behind = max(2, ahead // 4)
    side = int(math.ceil((0.5 * max_step_m + g.extent_m[1] * math.radians(max_turn_deg)) / m / 2)) + 1
    prev = np.where(ctx.valid, a.top, _OUTSIDE).astype(np.float32)
    pad = max(ahead, behind, side) + 2
    small = cv2.copyMakeBorder(cv2.pyrDown(prev), pad, pad, pad, pad, cv2.BORDER_CONSTANT,
                               value=_OUTSIDE)
    cur_small = cv2.pyrDown(b.top)
    found, idx = _block_search(small, pad, cur_small, blocks // 2, (blocks // 2).astype(float),
                               (ahead, behind, side), bs // 2)
    if len(idx) < 3:
        return MotionEstimate.failed(f"only {len(idx)} blocks found a distinct match")
    # A coarse cell i covers full cells 2i and 2i + 1.
    p = g.to_ground(2.0 * found + half)
    inc, inl = fit_se2_ransac(p, q[idx], threshold_m=3.0 * m, iterations=64)
    if inl.sum() < _MIN_BLOCKS:
        return MotionEstimate.failed(f"only {int(inl.sum())} blocks agree on one motion")

    # Fine pass at full resolution, a few cells around where the coarse motion puts each
    # block; this also recovers blocks whose coarse match was ambiguous.
    pad_f = 2 * pad + 4
    full = cv2.copyMakeBorder(prev, pad_f, pad_f, pad_f, pad_f, cv2.BORDER_CONSTANT, value=_OUTSIDE)
    expected = g.to_cell(transform_points(inc, q)) - half
    found, idx = _block_search(full, pad_f, b.top, blocks, expected, (3, 3, 3), bs)
    if len(idx) >= _MIN_BLOCKS:
        # Within the few cells searched, a least-squares fit with one round of outlier
        # rejection is as robust as RANSAC and cheaper.
        pf, qf = g.to_ground(found + half), q[idx]
        inc2 = _fit_se2(pf, qf)
        keep = _residuals(inc2, pf, qf) <= 1.0 * m
        if keep.sum() >= _MIN_BLOCKS:
            inc, inl = _fit_se2(pf[keep], qf[keep]), keep
    return MotionEstimate(float(inc[0]), float(inc[1]), float(inc[2]), ok=True,
                          confidence=float(inl.sum() / len(blocks)), inliers=int(inl.sum()))


@dataclass(frozen=True)
class _ImageState:
    img: np.ndarray  # float32 in [0, 1]
    mask: np.ndarray | None


def _phase_between(a: _ImageState, b: _ImageState, ctx: _Context, *, max_turn_deg: float,
                   tiles: int, min_response: float) -> MotionEstimate:
    rows, cols = ctx.grid.shape
    m = ctx.grid.m_per_cell
    pa = _warp(a.img, ctx)
    va = pa[ctx.valid]
    if va.size == 0 or float(va.std()) < _MIN_STD:
        return MotionEstimate.failed("no texture in the previous ground view")
    cb = _warp(b.img, ctx)
    vb = cb[ctx.valid]
    if vb.size == 0 or float(vb.std()) < _MIN_STD:
        return MotionEstimate.failed("no texture in the current ground view")
    # Zero-mean views so the constant outside the image does not dominate the spectrum.
    pa = np.where(ctx.valid, pa - va.mean(), 0).astype(np.float32)
    mean_b = float(vb.mean())

    def shift_of(p: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, float]:
        win = cv2.createHanningWindow((p.shape[1], p.shape[0]), cv2.CV_32F)
        (dcol, drow), resp = cv2.phaseCorrelate(p, c, win)
        # c(cell) ~ p(cell - shift): a point at cell q of the current view sits at q + shift
        # ... of the previous one (row, col).
        return np.array([drow, dcol]), float(resp)

    both = np.dstack([b.img, np.ones_like(b.img)])

    def view(angle: float) -> np.ndarray:
        # The current view resampled at R(angle)^T g, zero-mean, 0 outside the image.
        w = _warp(both, ctx, angle)
        return np.where(w[..., 1] > 0.999, w[..., 0] - mean_b, 0).astype(np.float32)

    def tile_angle(cv: np.ndarray) -> float:
        # Phase-correlate tiles along the view's depth; a turn shifts far tiles sideways
        # more than near ones, and the rigid fit through the tile shifts gives it.
        edges = np.linspace(0, rows, tiles + 1).round().astype(int)
        ps, qs, ws = [], [], []
        for r0, r1 in zip(edges[:-1], edges[1:]):
            if r1 - r0 < 8:
                continue
            sh, resp = shift_of(pa[r0:r1], cv[r0:r1])
            if resp < min_response:
                continue
            centre = np.array([(r0 + r1 - 1) / 2.0, (cols - 1) / 2.0])
            qs.append(centre)
            ps.append(centre - sh)
            ws.append(resp)
        if len(ps) < 2:
            return 0.0
        return float(fit_se2(ctx.grid.to_ground(np.array(ps)), ctx.grid.to_ground(np.array(qs)),
                             np.array(ws))[2])

    angle = 0.0
    limit = math.radians(max_turn_deg)
    if tiles >= 2 and max_turn_deg > 0:
        angle = float(np.clip(tile_angle(view(0.0)), -limit, limit))
    # Translation: the current view resampled at R(angle)^T g is the previous view moved
    # by -t (see the module notes), so one correlation finds t.
    sh, resp = shift_of(pa, view(angle))
    if resp < min_response:
        return MotionEstimate.failed(f"phase correlation peak {resp:.3f} below {min_response}")
    # One cell down (+row) is -m in x, one cell right (+col) is -m in y; the previous view's
    # content at cell c appears at c + shift in the current one, so t = +shift * m.
    tx, ty = float(sh[0] * m), float(sh[1] * m)
    return MotionEstimate(tx, ty, angle, ok=True, confidence=float(np.clip(resp, 0, 1)), inliers=0)


def _to_u8(img: np.ndarray) -> np.ndarray:
    return np.clip(img * 255.0 + 0.5, 0, 255).astype(np.uint8)


_DIS: dict[int, Any] = {}


def _dis(preset: int) -> Any:
    if preset not in _DIS:
        _DIS[preset] = cv2.DISOpticalFlow_create(preset)
    return _DIS[preset]


_DIS_PRESETS = {"ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
                "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
                "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM}


def _flow_between(a: _ImageState, b: _ImageState, ctx: _Context, *, step_px: int,
                  min_samples: int, threshold_m: float | None, rng: Any,
                  preset: str) -> MotionEstimate:
    roi = ctx.pixel_roi
    for st, which in ((a, "previous"), (b, "current")):
        if float(st.img[roi].std()) < _MIN_STD:
            return MotionEstimate.failed(f"no texture on the ground in the {which} frame")
    ua, ub = _to_u8(a.img), _to_u8(b.img)
    flow = _dis(_DIS_PRESETS[preset]).calc(ua, ub, None)
    # Flow is only trustworthy where the previous image has gradient.
    gx = cv2.Sobel(a.img, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(a.img, cv2.CV_32F, 0, 1, ksize=3)
    grad = np.hypot(gx, gy)
    sel = np.zeros(ua.shape, bool)
    sel[step_px // 2::step_px, step_px // 2::step_px] = True
    sel &= ctx.pixel_roi & (grad > 8 * _MIN_STD)
    if a.mask is not None:
        sel &= a.mask
    vv, uu = np.nonzero(sel)
    if len(uu) < min_samples:
        return MotionEstimate.failed(f"only {len(uu)} textured ground samples for the flow")
    f = flow[vv, uu]
    ok = np.all(np.isfinite(f), axis=1)
    uv0 = np.c_[uu, vv].astype(float)[ok]
    return _rigid_from_pixel_pairs(uv0, uv0 + f[ok], ctx, min_samples, threshold_m, 200, rng,
                                   "flow samples")


@dataclass(frozen=True, eq=False)
class _FeatureState:
    kp: Any
    n: int


def _feature_prepare(img: np.ndarray, ctx: _Context, mask: np.ndarray | None,
                     contrast_threshold: float) -> _FeatureState:
    from visnav import features

    roi = ctx.pixel_roi if mask is None else (ctx.pixel_roi & mask)
    if not roi.any() or float(img[roi].std()) < _MIN_STD:
        return _FeatureState(None, 0)
    kp = features.detect_and_describe(_to_u8(img), roi, contrast_threshold=contrast_threshold)
    return _FeatureState(kp, len(np.asarray(kp.xy)))


def _feature_between(a: _FeatureState, b: _FeatureState, ctx: _Context, *, ratio: float,
                     min_matches: int, threshold_m: float | None, rng: Any) -> MotionEstimate:
    from visnav import features

    if a.n < 2 or b.n < 2:
        return MotionEstimate.failed(f"too few keypoints on the ground ({a.n} and {b.n})")
    mt = features.match(a.kp, b.kp, ratio=ratio)
    xy1, xy2 = np.asarray(mt.xy1, dtype=float), np.asarray(mt.xy2, dtype=float)
    if len(xy1) < min_matches:
        return MotionEstimate.failed(f"only {len(xy1)} feature matches")
    return _rigid_from_pixel_pairs(xy1, xy2, ctx, min_matches, threshold_m, 300, rng, "feature matches")


def _rigid_from_pixel_pairs(uv0: np.ndarray, uv1: np.ndarray, ctx: _Context, min_pairs: int,
                            threshold_m: float | None, iterations: int, rng: Any,
                            what: str) -> MotionEstimate:
    """Map pixel correspondences to the ground and fit one SE(2) motion by RANSAC.

    Pairs whose points do not land on the ground are dropped; too few pairs, before or
    after RANSAC, give a failed estimate naming ``what`` was counted.
    """
    p = _pixels_to_ground(ctx.H, uv0)
    q = _pixels_to_ground(ctx.H, uv1)
    fin = np.all(np.isfinite(p), axis=1) & np.all(np.isfinite(q), axis=1)
    p, q = p[fin], q[fin]
    if len(p) < min_pairs:
        return MotionEstimate.failed(f"only {len(p)} {what} map to the ground")
    thr = threshold_m if threshold_m is not None else 2.0 * ctx.grid.m_per_cell
    inc, inl = fit_se2_ransac(p, q, threshold_m=thr, iterations=iterations, rng=rng)
    if inl.sum() < min_pairs:
        return MotionEstimate.failed(f"only {int(inl.sum())} {what} agree on one motion")
    return MotionEstimate(float(inc[0]), float(inc[1]), float(inc[2]), ok=True,
                          confidence=float(inl.mean()), inliers=int(inl.sum()))


# --------------------------------------------------------------------------- public API

_DEFAULTS: dict[str, dict[str, Any]] = {
    "block": dict(block_cells=16, max_step_m=None, max_turn_deg=5.0, max_blocks=14),
    "phase": dict(max_turn_deg=6.0, tiles=3, min_response=0.03),
    "flow": dict(step_px=8, min_samples=12, threshold_m=None, rng=0, preset="medium"),
    "sift": dict(ratio=0.8, min_matches=6, threshold_m=None, rng=0, contrast_threshold=0.04),
}


@dataclass
class Estimator:
    """One motion estimator on one camera, from :func:`estimator`.

    Each frame is prepared once (:meth:`prepare`: the image in the chosen space, its
    top-down view or keypoints) and two prepared frames are compared (:meth:`between`),
    so a sequence pays each frame's preparation once.
    """

    method: str
    space: str
    ctx: _Context
    options: dict[str, Any] = field(default_factory=dict)

    def prepare(self, frame: np.ndarray, mask: np.ndarray | None, name: str) -> Any:
        img = prepare_image(frame, self.space)
        _check_frame_shape(img, self.ctx, name)
        if mask is not None:
            mask = check_mask(mask, img.shape, name=f"{name} mask")
        if self.method == "block":
            return _block_prepare(img, self.ctx, mask)
        if self.method == "sift":
            return _feature_prepare(img, self.ctx, mask, self.options["contrast_threshold"])
        return _ImageState(img, mask)

    def between(self, a: Any, b: Any) -> MotionEstimate:
        o = self.options
        if self.method == "block":
            return _block_between(a, b, self.ctx, **o)
        if self.method == "phase":
            return _phase_between(a, b, self.ctx, **o)
        if self.method == "flow":
            return _flow_between(a, b, self.ctx, **o)
        return _feature_between(a, b, self.ctx, **{k: v for k, v in o.items() if k != "contrast_threshold"})


def estimator(method: str, space: str, camera: Any, grid: GroundGrid | None,
               options: dict[str, Any]) -> Estimator:
    """The estimator :func:`estimate_motion` and :func:`estimate_trajectory` use.

    Parameters
    ----------
    method : str
        One of :data:`METHODS`.
    space : str
        Image space the frames are compared in (see :func:`prepare_image`).
    camera : visnav.geometry.Camera
    grid : GroundGrid, optional
        Ground region (default :func:`visnav.geometry.ground_grid`).
    options : dict
        The method's keyword options.

    Returns
    -------
    Estimator
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    if space not in SPACES:
        raise ValueError(f"space must be one of {', '.join(SPACES)}, got {space!r}")
    unknown = set(options) - set(_DEFAULTS[method])
    if unknown:
        raise ValueError(f"method {method!r} takes no option {sorted(unknown)[0]!r}; "
                         f"it takes {', '.join(_DEFAULTS[method])}")
    ctx = _context(camera, grid, _LATERAL[method])
    opts = {**_DEFAULTS[method], **options}
    if method == "block":
        if opts["max_step_m"] is None:
            # An eighth of the ground view's depth per frame.
            opts["max_step_m"] = 0.125 * (ctx.grid.extent_m[1] - ctx.grid.extent_m[0])
        check_positive(opts["max_step_m"], "max_step_m")
        opts["block_cells"] = check_int(opts["block_cells"], "block_cells", minimum=4)
        opts["max_blocks"] = check_int(opts["max_blocks"], "max_blocks", minimum=3)
    if method in ("block", "phase"):
        check_positive(opts["max_turn_deg"], "max_turn_deg", allow_zero=True)
    if method == "phase":
        opts["tiles"] = check_int(opts["tiles"], "tiles", minimum=1)
    if method == "flow":
        if opts["preset"] not in _DIS_PRESETS:
            raise ValueError(f"preset must be one of {', '.join(_DIS_PRESETS)}, got {opts['preset']!r}")
        opts["step_px"] = check_int(opts["step_px"], "step_px", minimum=1)
    return Estimator(method, space, ctx, opts)


def _pair(method: str, prev: np.ndarray, curr: np.ndarray, camera: Any, space: str,
          grid: GroundGrid | None, mask_prev: np.ndarray | None, mask_curr: np.ndarray | None,
          options: dict[str, Any]) -> MotionEstimate:
    if method == "epipolar":
        traj = estimate_trajectory([prev, curr], camera, "epipolar", space, **options)
        return traj.estimates[0]
    est = estimator(method, space, camera, grid, options)
    a = est.prepare(prev, mask_prev, "prev")
    b = est.prepare(curr, mask_curr, "curr")
    return est.between(a, b)


def block_motion(prev: np.ndarray, curr: np.ndarray, camera: Any, *, space: str = "gray",
                 grid: GroundGrid | None = None, mask_prev: np.ndarray | None = None,
                 mask_curr: np.ndarray | None = None, **options: Any) -> MotionEstimate:
    """Global motion by block matching on the top-down views.

    Parameters
    ----------
    prev, curr : (H, W, 3) uint8 RGB or (H, W) gray
        Consecutive frames of the camera's size.
    camera : visnav.geometry.Camera
    space : {"gray", "invariant"}
    grid : GroundGrid, optional
        Ground region (default :func:`visnav.geometry.ground_grid`).
    mask_prev, mask_curr : (H, W) bool, optional
        Path masks; blocks are taken where the current mask covers half the block.
    **options
        ``block_cells`` (16), ``max_step_m`` (an eighth of the view depth),
        ``max_turn_deg`` (5), ``max_blocks`` (14).

    Returns
    -------
    MotionEstimate
        ``inliers`` counts the blocks that agree; ``confidence`` is their share.
    """
    return _pair("block", prev, curr, camera, space, grid, mask_prev, mask_curr, options)


def phase_motion(prev: np.ndarray, curr: np.ndarray, camera: Any, *, space: str = "gray",
                 grid: GroundGrid | None = None, **options: Any) -> MotionEstimate:
    """Global motion by phase correlation of the top-down views.

    The rotation comes from the shifts of ``tiles`` bands along the view's depth; the
    current view resampled at ``R(dtheta)^T g`` is then the previous view moved by
    ``-t``, which ``cv2.phaseCorrelate`` finds. ``options``: ``max_turn_deg`` (6, the
    rotation is clipped to it), ``tiles`` (3), ``min_response`` (0.03, least peak).
    ``confidence`` is the final peak response.
    """
    return _pair("phase", prev, curr, camera, space, grid, None, None, options)


def flow_motion(prev: np.ndarray, curr: np.ndarray, camera: Any, *, space: str = "gray",
                grid: GroundGrid | None = None, mask_prev: np.ndarray | None = None,
                **options: Any) -> MotionEstimate:
    """Global motion from dense DIS optical flow back-projected to the ground.

    ``options``: ``step_px`` (8, lattice of samples), ``min_samples`` (12),
    ``threshold_m`` (RANSAC inlier distance, default two cells), ``rng`` (0), ``preset``
    ("medium"; "fast" and "ultrafast" trade accuracy for speed, DIS's presets).
    """
    return _pair("flow", prev, curr, camera, space, grid, mask_prev, None, options)


def feature_motion(prev: np.ndarray, curr: np.ndarray, camera: Any, *, space: str = "gray",
                   grid: GroundGrid | None = None, mask_prev: np.ndarray | None = None,
                   mask_curr: np.ndarray | None = None, **options: Any) -> MotionEstimate:
    """Global motion from SIFT matches on the ground (inside the path masks if given).

    ``options``: ``ratio`` (0.8, Lowe's test), ``min_matches`` (6), ``threshold_m``
    (RANSAC inlier distance, default two cells), ``rng`` (0), ``contrast_threshold``
    (0.04, Lowe's; lower finds keypoints on weak texture).
    """
    return _pair("sift", prev, curr, camera, space, grid, mask_prev, mask_curr, options)


def estimate_motion(prev: np.ndarray, curr: np.ndarray, camera: Any, method: str = "block", *,
                    space: str = "gray", grid: GroundGrid | None = None,
                    mask_prev: np.ndarray | None = None, mask_curr: np.ndarray | None = None,
                    **options: Any) -> MotionEstimate:
    """Frame-to-frame motion by the named ``method`` (one of :data:`METHODS`)."""
    return _pair(method, prev, curr, camera, space, grid, mask_prev, mask_curr, options)


def integrate_increments(increments: np.ndarray) -> np.ndarray:
    """Compose (N, 3) increments from the start pose (0, 0, 0) into (N + 1, 3) poses."""
    return integrate(np.asarray(increments, dtype=float).reshape(-1, 3))


def estimate_trajectory(
    frames: Iterable[np.ndarray],
    camera: Any,
    method: str = "block",
    space: str = "gray",
    *,
    masks: Iterable[np.ndarray | None] | None = None,
    grid: GroundGrid | None = None,
    progress: Callable[[int], None] | None = None,
    **options: Any,
) -> Trajectory:
    """Integrate frame-to-frame motion over a sequence.

    Parameters
    ----------
    frames : iterable of (H, W, 3) uint8 RGB or (H, W) gray
        The sequence, read once in order (a generator is fine).
    camera : visnav.geometry.Camera
    method : {"block", "phase", "flow", "sift"}
    space : {"gray", "invariant"}
    masks : iterable of (H, W) bool or None, optional
        Path mask of each frame (used by block, flow and sift).
    grid : GroundGrid, optional
    progress : callable, optional
        Called with the index of each frame after it is processed.
    **options
        Passed to the estimator (see :func:`block_motion` and the others).

    Returns
    -------
    Trajectory
        Poses (T, 3) from ``(0, 0, 0)``; a step that is not ok holds the pose.
    """
    if method == "epipolar":
        return _epipolar_trajectory(frames, camera, space, progress, options)
    est = estimator(method, space, camera, grid, options)
    mask_iter = iter(masks) if masks is not None else None
    prev_state = None

    def pair_step(i: int, frame: np.ndarray) -> MotionEstimate | None:
        nonlocal prev_state
        mask = next(mask_iter, None) if mask_iter is not None else None
        state = est.prepare(frame, mask, f"frame {i}")
        e = est.between(prev_state, state) if prev_state is not None else None
        prev_state = state
        return e

    estimates = _run_frames(frames, pair_step, progress)
    return Trajectory(poses=_poses(estimates), estimates=tuple(estimates), method=method, space=space)


def _run_frames(frames: Iterable[np.ndarray], step: Callable[[int, np.ndarray], MotionEstimate | None],
                progress: Callable[[int], None] | None) -> list[MotionEstimate]:
    """Feed the frames in order to ``step(i, frame)``; the estimates it returns (None skipped)."""
    estimates: list[MotionEstimate] = []
    n = 0
    for i, frame in enumerate(frames):
        e = step(i, frame)
        if e is not None:
            estimates.append(e)
        n += 1
        if progress is not None:
            progress(i)
    if n == 0:
        raise ValueError("frames must hold at least one frame, got none")
    return estimates


def _poses(estimates: list[MotionEstimate]) -> np.ndarray:
    """(T, 3) poses from ``(0, 0, 0)`` integrating the estimates' increments."""
    return integrate_increments(np.array([e.increment for e in estimates]).reshape(-1, 3))


# --------------------------------------------------------------------------- epipolar-ground odometry
#
# ``epipolar``: the odometry of a car camera (thesis 4.3 and 5.4 ask the camera alone to
# keep track of the robot; the top-down estimators above assume a known pitch, which a
# real mounting does not give to a tenth of a degree, and a tenth of a degree is a
# percent of scale on a level car camera).
#
# * Rotation and direction of travel come from the epipolar geometry of corners over the
#   whole frame: distant points fix the rotation, which ground points alone do not.
#   Shi-Tomasi corners are tracked by pyramidal Lucas-Kanade (forward and backward), the
#   essential matrix is fitted by RANSAC (cv2.findEssentialMat, five-point) and the
#   pose (cv2.recoverPose) refined by Gauss-Newton on the Sampson error of the inliers
#   with Huber weights.
# * Metric scale comes from the ground: with R and the unit translation t fixed, the
#   ground's homography between the frames is H = R + t m^T with m = (s / h) n (s the
#   length of the step, h the camera height, n the ground normal in the camera frame).
#   m is linear in H, so a direct (photometric) Gauss-Newton fit of m, with an affine
#   brightness change, on the textured pixels of a lane-wide corridor ahead of the car
#   gives the step length s = h |m| and the ground normal n = m / |m| -- the camera's
#   pitch and roll -- in one fit. Dense alignment, not tracked ground corners: a ground
#   patch near the bottom of a car's image grows by a quarter between frames, which
#   biases translation-only corner tracking (on KITTI 06 a sparse ground fit read the
#   step 7 % short and the pitch 0.7 deg high).
# * The pitch and roll are refined as the sequence goes: the running median of the
#   per-frame normals levels the robot frame, places the corridor and seeds the next fit;
#   a frame whose own normal strays from it by more than ``max_tilt_deg`` is refitted with
#   the normal held (scale only). A given pitch (``estimate_pitch=False``) holds the
#   normal at the camera's pitch and zero roll from the start.
# * Frames are compared with the last keyframe, so a car that stands still (rotation-
#   compensated parallax below ``min_parallax_px``), a blank frame or a frame the fits
#   reject holds the pose with the reason and the next frame is compared with the same
#   keyframe.
#
# Tracker, chosen by measurement: ``visnav.experiments.odometry.compare_trackers`` feeds
# the same pose solver with KLT tracks, ORB matches and SIFT matches on the synthetic
# training drives (``TRAINING_SEEDS``, 30 frames each). KLT gave every pair a pose with a
# mean rotation error of 0.01-0.02 deg and direction-of-travel error of 0.1-0.3 deg;
# ORB and SIFT found too few repeatable keypoints on the smooth synthetic ground to give
# most pairs a pose at all (ORB 11 and 0 of 29, SIFT 0 and 8 of 29), and SIFT costs
# several times KLT's time per pair. Notebook 04 shows the table (and KITTI 06's,
# where KLT also has the lowest errors; KITTI 06 is the development drive). Re-derive with
#   python -c "from visnav.experiments import odometry as e; print(e.compare_trackers(
#       [e.synthetic_sequence(30, s) for s in e.TRAINING_SEEDS]))"

#: Options of the epipolar-ground method and their defaults.
EPIPOLAR_DEFAULTS: dict[str, Any] = dict(
    estimate_pitch=True, max_corners=800, corner_quality=0.01, min_parallax_px=0.5,
    min_inliers=30, corridor_half_width_m=1.75, corridor_range_heights=12.0,
    max_tilt_deg=3.0, ransac_threshold_px=1.0, max_pixels=3000, speed_check=True, rng=0,
)

# Resolutions of the ground fit, coarse to fine (the frame is halved between them).
_LEVEL_SCALES = (0.25, 0.5, 1.0)
#: Largest number of Gauss-Newton steps of the ground fit at each level.
_LEVEL_ITERATIONS = (8, 5, 3)


@dataclass(frozen=True, eq=False)
class _Level:
    """One level of a frame's pyramid: the blurred image, its derivatives, textured pixels."""

    img: np.ndarray
    gx: np.ndarray  # (H, W) float32 d/du
    gy: np.ndarray  # (H, W) float32 d/dv
    textured: np.ndarray

    @staticmethod
    def of(img: np.ndarray) -> "_Level":
        gx = cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=3, scale=0.125)
        gy = cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=3, scale=0.125)
        return _Level(img, gx, gy, (gx * gx + gy * gy) > np.float32((1.0 / 255.0) ** 2))


class _GroundWarp:
    """Textured corridor pixels of one pyramid level and the warp of the next frame onto them."""

    def __init__(self, A: "_Level", B: "_Level", K: np.ndarray, roi: np.ndarray,
                 R: np.ndarray, t: np.ndarray, max_pixels: int) -> None:
        # One grey level per pixel.
        sel = roi & A.textured
        vv, uu = np.nonzero(sel)
        if len(uu) > max_pixels:
            keep = np.linspace(0, len(uu) - 1, max_pixels).astype(int)
            vv, uu = vv[keep], uu[keep]
        self.size = len(uu)
        self.B, self.Bx, self.By = B.img, B.gx, B.gy
        self.ia = A.img[vv, uu].astype(float)
        self.K = K
        self.y = np.column_stack([(uu - K[0, 2]) / K[0, 0], (vv - K[1, 2]) / K[1, 1], np.ones(len(uu))])
        self.Ry = self.y @ np.asarray(R, float).T
        self.t = np.asarray(t, float)
        self._res = np.empty(len(uu))
        self._J = np.empty((len(uu), 5))
        self._zero3 = np.zeros(3)

    def evaluate(self, m: np.ndarray, gain_bias: np.ndarray, n_fixed: np.ndarray | None,
                 huber: float | None = None):
        """(robust cost, residuals, Jacobian, Huber weights, Huber threshold) at ``m``;
        residuals None when fewer than 50 pixels land inside the next frame. The Huber
        threshold is 1.345 robust sigmas of these residuals unless ``huber`` is given."""
        from visnav import _motion_kernels

        fx, fy, cx, cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        hold = n_fixed is not None
        n = _motion_kernels.ground_residuals(
            self.B, self.Bx, self.By, self.y, self.Ry, self.ia, self.t, np.asarray(m, float), float(gain_bias[0]),
            float(gain_bias[1]), fx, fy, cx, cy, n_fixed if hold else self._zero3, hold, self._res, self._J)
        if n < 50:
            return math.inf, None, None, None, huber
        res = self._res[:n].copy()
        J = self._J[:n, :3 if hold else 5].copy()
        a = np.abs(res)
        c = huber if huber is not None else 1.345 * (1.4826 * float(np.median(a)) + 1e-6)
        w = np.where(a <= c, 1.0, c / np.maximum(a, 1e-12))
        # Mean over the pixels inside the next frame (a step ahead takes the nearest
        # ground out of the bottom of the image; counting those would favour standing).
        cost = float(np.mean(np.where(a <= c, 0.5 * a * a, c * a - 0.5 * c * c)))
        return cost, res, J, w, c

    def misfit(self, m: np.ndarray) -> float:
        """Mean absolute photometric difference at ``m`` after removing the median
        difference (a brightness offset), over the pixels that stay in the frame."""
        fx, fy, cx, cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        q = self.Ry + np.outer(self.y @ m, self.t)
        with np.errstate(divide="ignore", invalid="ignore"):
            u = (fx * q[:, 0] / q[:, 2] + cx).astype(np.float32).reshape(-1, 1)
            v = (fy * q[:, 1] / q[:, 2] + cy).astype(np.float32).reshape(-1, 1)
        ib = cv2.remap(self.B, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                       borderValue=float("nan")).ravel()
        ok = np.isfinite(ib) & (q[:, 2] > 0)
        if ok.sum() < 50:
            return math.inf
        d = ib[ok] - self.ia[ok]
        return float(np.mean(np.abs(d - np.median(d))))



@dataclass(frozen=True)
class GroundObservation:
    """What the epipolar-ground method saw of the ground in one frame pair.

    Attributes
    ----------
    pitch_deg, roll_deg : float
        The ground normal of this pair as the camera's downward pitch and its roll
        (degrees; roll positive when the ground normal leans to the image's right).
        NaN when the pair held the pose.
    scale_m : float
        Length of the step, metres (NaN when held).
    pixels : int
        Ground pixels the fit used.
    held_normal : bool
        Whether the normal was held at the running estimate (scale-only fit).
    borrowed : bool
        Whether the step's own scale was not trusted (its speed jumped from that of the
        recent steps, and a fit seeded there did not agree either), so that ``scale_m``
        is the recent steps' speed times the frames of the step.
    """

    pitch_deg: float
    roll_deg: float
    scale_m: float
    pixels: int = 0
    held_normal: bool = False
    borrowed: bool = False


_LK = dict(winSize=(15, 15), maxLevel=3,
           criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03))
_LK_BACK = dict(winSize=(15, 15), maxLevel=1,
                criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 10, 0.03))
#: A keyframe keeps the corners tracked into it while at least this share of
#: ``max_corners`` is left; below it, its corners are found afresh.
_KEEP_SHARE = 0.6
#: Largest number of correspondences the homography test and the pose refinement use
#: (an even subsample; chosen on the synthetic test drives, where 300 let one step in seven read 6 % long).
_MAX_FIT_POINTS = 450
#: RANSAC draws of the homography test: the test asks whether nine in ten tracks fit one
#: plane, and at that share 50 draws of four miss an all-inlier sample with probability
#: (1 - 0.9^4)^50, below 1e-20.
_H_ITERATIONS = 50


def _normal_from_angles(pitch: float, roll: float) -> np.ndarray:
    """Unit ground normal (pointing down, camera frame) of a pitch and roll in radians."""
    return np.array([math.sin(roll) * math.cos(pitch), math.cos(roll) * math.cos(pitch), math.sin(pitch)])


def _angles_from_normal(n: np.ndarray) -> tuple[float, float]:
    """(pitch, roll) in radians of a unit downward ground normal in the camera frame."""
    return math.asin(float(np.clip(n[2], -1.0, 1.0))), math.atan2(float(n[0]), float(n[1]))


def _skew(t: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])


def _sampson(E: np.ndarray, x0: np.ndarray, x1: np.ndarray) -> np.ndarray:
    """Sampson distances (normalised image units) of correspondences x0 -> x1 under E."""
    return _sampson_h(E, np.c_[x0, np.ones(len(x0))], np.c_[x1, np.ones(len(x1))])


def _sampson_h(E: np.ndarray, X0: np.ndarray, X1: np.ndarray) -> np.ndarray:
    """:func:`_sampson` of homogeneous points (N, 3) with last coordinate 1."""
    Ex0 = X0 @ E.T
    Etx1 = X1 @ E
    num = np.einsum("ij,ij->i", X1, Ex0)
    den = Ex0[:, 0] ** 2 + Ex0[:, 1] ** 2 + Etx1[:, 0] ** 2 + Etx1[:, 1] ** 2
    return num / np.sqrt(den + 1e-300)


def _unit_from_angles(a: float, b: float) -> np.ndarray:
    return np.array([math.sin(a) * math.cos(b), math.sin(a) * math.sin(b), math.cos(a)])


def refine_relative_pose(R: np.ndarray, t: np.ndarray, x0: np.ndarray, x1: np.ndarray,
                         focal_px: float, iterations: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Newton refinement of a relative pose on the Sampson error, Huber-weighted.

    Parameters
    ----------
    R : (3, 3) float
        Rotation with ``X1 = R X0 + s t`` (camera frames of the two views).
    t : (3,) float
        Unit direction of the translation.
    x0, x1 : (N, 2) float
        Corresponding points in normalised image coordinates (N >= 5).
    focal_px : float
        Focal length, so that the Huber threshold is one pixel.
    iterations : int

    Returns
    -------
    R, t : refined rotation (3, 3) and unit translation (3,)
    """
    t = np.asarray(t, float).ravel() / np.linalg.norm(t)
    w0 = cv2.Rodrigues(np.asarray(R, float))[0].ravel()
    p = np.r_[w0, math.acos(float(np.clip(t[2], -1, 1))), math.atan2(t[1], t[0])]

    X0 = np.ones((len(x0), 3))
    X0[:, :2] = x0
    X1 = np.ones((len(x1), 3))
    X1[:, :2] = x1

    def res(q: np.ndarray) -> np.ndarray:
        Rq = cv2.Rodrigues(q[:3].reshape(3, 1))[0]
        return focal_px * _sampson_h(_skew(_unit_from_angles(q[3], q[4])) @ Rq, X0, X1)

    eps = 1e-6
    for _ in range(iterations):
        r = res(p)
        J = np.empty((len(r), 5))
        for k in range(5):
            dq = p.copy()
            dq[k] += eps
            J[:, k] = (res(dq) - r) / eps
        a = np.abs(r)
        w = np.where(a <= 1.0, 1.0, 1.0 / np.maximum(a, 1e-12))
        A = J.T @ (J * w[:, None])
        step = -np.linalg.solve(A + 1e-9 * np.trace(A) * np.eye(5), J.T @ (w * r))
        p = p + step
        if np.abs(step).max() < 1e-9:
            break
    return cv2.Rodrigues(p[:3].reshape(3, 1))[0], _unit_from_angles(p[3], p[4])


@dataclass(frozen=True, eq=False)
class _Keyframe:
    img: np.ndarray  # uint8 gray
    pts: np.ndarray  # (N, 2) float32 corners
    pyr: tuple  # blurred float32 images per level for the ground fit
    index: int


def _even(n: int, k: int) -> np.ndarray:
    """Indices of at most ``k`` of ``n`` items, evenly spread (all of them when n <= k)."""
    return np.arange(n) if n <= k else np.linspace(0, n - 1, k).round().astype(int)


#: Sine of the largest angle between the direction of travel and the running ground
#: plane (30 deg: a car drives along the ground; the wide margin covers a start from a
#: pitch guess far from the camera's).
_MAX_CLIMB_SIN = 0.5
#: Trusted steps whose median speed (ground vector length per frame) predicts the next.
_SPEED_WINDOW = 5
#: Largest relative change of speed from one step to the next that is taken as measured
#: (0.25: a quarter in a frame, far beyond a car's acceleration at 10 Hz).
_MAX_SPEED_CHANGE = 0.25
#: Steps in a row that may borrow the recent speed; the next is taken as measured.
_MAX_BORROWED = 2


def _speed_agrees(length: float, predicted: float) -> bool:
    """Whether a step's ground vector length is within :data:`_MAX_SPEED_CHANGE` of the prediction."""
    return abs(math.log(max(length, 1e-12) / predicted)) <= math.log1p(_MAX_SPEED_CHANGE)


def _blank(img: np.ndarray) -> bool:
    # Every fourth pixel of every fourth row: a frame with texture shows it there too.
    return float(img[::4, ::4].std()) < 255.0 * _MIN_STD


class EpipolarGroundOdometry:
    """Frame-by-frame epipolar-ground odometry (the ``epipolar`` method of this module).

    Parameters
    ----------
    camera : visnav.geometry.Camera
        Intrinsics, image size and mounting height; its ``pitch_deg`` is the starting
        guess (``estimate_pitch=True``) or the pitch held throughout (False).
    space : {"gray", "invariant"}
        Image the corners and the ground are measured on.
    **options
        See :data:`EPIPOLAR_DEFAULTS`: ``estimate_pitch`` (True), ``max_corners``
        (800), ``corner_quality`` (0.01, Shi-Tomasi), ``min_parallax_px`` (0.5,
        rotation-compensated median parallax below which the car counts as standing),
        ``min_inliers`` (30), ``corridor_half_width_m`` (1.75, half a 3.5 m lane),
        ``corridor_range_heights`` (12, the corridor's far end in camera heights),
        ``max_tilt_deg`` (3), ``ransac_threshold_px`` (1), ``speed_check`` (True: a
        step whose speed jumps by more than a quarter from the median of the last trusted
        steps is refitted from that speed, and borrows it when the refit disagrees too;
        False integrates every step's own scale), ``rng`` (0).

    Notes
    -----
    :meth:`step` takes one frame and returns the increment from the previous frame;
    :attr:`pitch_deg` and :attr:`roll_deg` are the running estimates. :meth:`start`
    holds a frame as the keyframe with a given previous step (resuming a sequence), and
    :meth:`checkpoint` / :meth:`restore` save and return to the running state.
    :meth:`tracking_image`, :meth:`corners`, :meth:`tracks`, :meth:`pose_from_tracks`
    and :meth:`robot_increment` are the steps of one frame pair, for diagnostics that
    swap one of them (another tracker, say) and keep the rest.
    """

    def __init__(self, camera: Any, space: str = "gray", **options: Any) -> None:
        if space not in SPACES:
            raise ValueError(f"space must be one of {', '.join(SPACES)}, got {space!r}")
        unknown = set(options) - set(EPIPOLAR_DEFAULTS)
        if unknown:
            raise ValueError(f"method 'epipolar' takes no option {sorted(unknown)[0]!r}; "
                             f"it takes {', '.join(EPIPOLAR_DEFAULTS)}")
        o = {**EPIPOLAR_DEFAULTS, **options}
        for attr in ("fx", "fy", "cx", "cy", "width", "height", "height_m", "pitch_deg"):
            if not hasattr(camera, attr):
                raise ValueError(f"camera must be a visnav.geometry.Camera, got {type(camera).__name__}")
        self.camera = camera
        self.space = space
        self.K = np.asarray(camera.K, float)
        self.shape = (int(camera.height), int(camera.width))
        self.estimate_pitch = bool(o["estimate_pitch"])
        self.max_corners = check_int(o["max_corners"], "max_corners", minimum=20)
        self.corner_quality = check_positive(o["corner_quality"], "corner_quality")
        self.min_parallax_px = check_positive(o["min_parallax_px"], "min_parallax_px", allow_zero=True)
        self.min_inliers = check_int(o["min_inliers"], "min_inliers", minimum=8)
        self.half_width_m = check_positive(o["corridor_half_width_m"], "corridor_half_width_m")
        self.range_heights = check_positive(o["corridor_range_heights"], "corridor_range_heights")
        self.max_tilt = math.radians(check_positive(o["max_tilt_deg"], "max_tilt_deg"))
        self.threshold_px = check_positive(o["ransac_threshold_px"], "ransac_threshold_px")
        self.rng = np.random.default_rng(o["rng"])
        self.max_pixels = check_int(o["max_pixels"], "max_pixels", minimum=100)
        self.speed_check = bool(o["speed_check"])
        self._normals: list[np.ndarray] = []
        self._n = _normal_from_angles(math.radians(float(camera.pitch_deg)), 0.0)
        self._key: _Keyframe | None = None
        self._m_prev: np.ndarray | None = None
        self._gap_prev = 1
        self._frames = 0
        self._fails = 0
        self._corridor_mask = np.zeros(self.shape, bool)
        self._corridor_levels: list[np.ndarray] = []
        self.observations: list[GroundObservation] = []
        self._inliers: np.ndarray | None = None
        self._speeds: list[float] = []  # |m| per frame of the last trusted steps
        self._weak = 0  # steps in a row whose scale was borrowed
        self._tracked = np.zeros((0, 2))

    # ----------------------------------------------------------------- running ground
    @property
    def normal(self) -> np.ndarray:
        """Running ground normal (unit, pointing down, camera frame)."""
        return self._n.copy()

    @property
    def pitch_deg(self) -> float:
        """Running estimate of the camera's downward pitch, degrees."""
        return math.degrees(_angles_from_normal(self._n)[0])

    @property
    def pitch_known(self) -> bool:
        """Whether :attr:`pitch_deg` is given, or estimated from at least one frame pair."""
        return not self.estimate_pitch or bool(self._normals)

    @property
    def roll_deg(self) -> float:
        """Running estimate of the camera's roll, degrees."""
        return math.degrees(_angles_from_normal(self._n)[1])

    def _update_normal(self, n: np.ndarray) -> None:
        if not self.estimate_pitch:
            return
        self._normals.append(n)
        med = np.median(np.array(self._normals), axis=0)
        self._n = med / np.linalg.norm(med)

    # ----------------------------------------------------------------- pieces
    def tracking_image(self, frame: np.ndarray, name: str = "frame") -> np.ndarray:
        """The (H, W) uint8 image of ``frame`` that corners are found and tracked on.

        Parameters
        ----------
        frame : (H, W, 3) uint8 RGB or (H, W) gray
            One frame of the camera's size.
        name : str
            Names the frame in the error message.

        Returns
        -------
        (H, W) uint8
            ``frame`` in the odometry's ``space`` (itself for a uint8 gray frame in
            ``"gray"``).

        Raises
        ------
        ValueError
            If the frame is not of the camera's size.
        """
        arr = np.asarray(frame)
        if self.space == "gray" and arr.dtype == np.uint8 and arr.ndim == 2:
            img = arr  # already what the trackers take
        else:
            img = prepare_image(frame, self.space)
        if img.shape != self.shape:
            raise ValueError(f"{name} is {img.shape[0]}x{img.shape[1]} but the camera is "
                             f"{self.shape[0]}x{self.shape[1]}; every frame must have the camera's size")
        return img if img.dtype == np.uint8 else _to_u8(img)

    def corners(self, img: np.ndarray) -> np.ndarray:
        """Shi-Tomasi corners of a tracking image, as the keyframe holds them.

        Parameters
        ----------
        img : (H, W) uint8
            From :meth:`tracking_image`.

        Returns
        -------
        (N, 2) float32
            Pixel ``(x, y)`` of at most ``max_corners`` corners with quality
            ``corner_quality``, at least ``max(3, W / 120)`` px apart.
        """
        min_dist = max(3.0, self.shape[1] / 120.0)
        p = cv2.goodFeaturesToTrack(img, self.max_corners, self.corner_quality, min_dist, blockSize=5)
        return np.zeros((0, 2), np.float32) if p is None else p.reshape(-1, 2).astype(np.float32)

    def _pyramid(self, img: np.ndarray) -> tuple:
        f = img.astype(np.float32) / np.float32(255.0)
        levels = [f]
        for _ in range(len(_LEVEL_SCALES) - 1):
            g = levels[0]
            levels.insert(0, cv2.resize(g, (g.shape[1] // 2, g.shape[0] // 2), interpolation=cv2.INTER_AREA))
        return tuple(_Level.of(cv2.GaussianBlur(x, (0, 0), 1.0)) for x in levels)

    def _keyframe(self, img: np.ndarray, index: int, pyr: tuple | None = None,
                  pts: np.ndarray | None = None) -> _Keyframe:
        """A keyframe of ``img``: its corners are ``pts`` (the ones tracked into it) or found afresh."""
        pts = self.corners(img) if pts is None else np.asarray(pts, np.float32).reshape(-1, 2)
        return _Keyframe(img, pts, self._pyramid(img) if pyr is None else pyr, index)

    def _corridor(self) -> np.ndarray:
        """(H, W) bool: pixels whose ray meets the ground inside the corridor ahead.

        The corridor is the ground rectangle from half a camera height to
        ``corridor_range_heights`` heights ahead and ``corridor_half_width_m`` to either
        side, under the running ground normal, drawn as its image polygon.
        """
        h = float(self.camera.height_m)
        fwd, left, up = self._robot_axes()
        corners = [(x, y) for x, y in ((0.5 * h, -self.half_width_m), (0.5 * h, self.half_width_m),
                                       (self.range_heights * h, self.half_width_m),
                                       (self.range_heights * h, -self.half_width_m))]
        X = np.array([x * fwd + y * left - h * up for x, y in corners])
        if np.any(X[:, 2] <= 1e-6):
            return np.zeros(self.shape, bool)
        uv = (X @ self.K.T)[:, :2] / X[:, 2:3]
        mask = np.zeros(self.shape, np.uint8)
        # Fixed-point polygon (4 fractional bits), clipped by OpenCV to the image.
        cv2.fillConvexPoly(mask, np.round(uv * 16).astype(np.int32), 1, lineType=cv2.LINE_8, shift=4)
        return mask.astype(bool)

    def _set_corridor(self) -> None:
        self._corridor_mask = self._corridor()
        self._corridor_levels = []
        for lv in range(len(_LEVEL_SCALES)):
            rows, cols = self._pyramid_shape(lv)
            self._corridor_levels.append(cv2.resize(self._corridor_mask.astype(np.uint8), (cols, rows),
                                                    interpolation=cv2.INTER_NEAREST) > 0)

    def _pyramid_shape(self, lv: int) -> tuple[int, int]:
        rows, cols = self.shape
        for _ in range(len(_LEVEL_SCALES) - 1 - lv):
            rows, cols = rows // 2, cols // 2
        return rows, cols

    def _robot_axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Forward, left and up of the robot in the camera frame (from the running normal)."""
        n = self._n
        up = -n
        fwd = np.array([0.0, 0.0, 1.0]) - n * n[2]
        fwd /= np.linalg.norm(fwd)
        return fwd, np.cross(up, fwd), up

    def robot_increment(self, R: np.ndarray, t: np.ndarray, s: float = 1.0) -> np.ndarray:
        """The planar robot increment of a camera motion ``X1 = R X0 + s t``.

        Parameters
        ----------
        R : (3, 3) float
            Rotation from the first camera frame to the second.
        t : (3,) float
            Translation direction (camera frame).
        s : float
            Scale of ``t`` (metres per unit of ``t``).

        Returns
        -------
        (3,) float
            ``(dx, dy, dtheta)``: metres forward and left and radians counter-clockwise,
            in the robot frame that the running ground normal (:attr:`normal`) defines.
        """
        fwd, left, up = self._robot_axes()
        Rrc = np.vstack([fwd, left, up])
        d = Rrc @ (-R.T @ (s * t))
        M = Rrc @ R.T @ Rrc.T
        return np.array([d[0], d[1], math.atan2(M[1, 0], M[0, 0])])

    def tracks(self, key_img: np.ndarray, key_pts: np.ndarray, img: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Corners ``key_pts`` (N, 2) of ``key_img`` tracked into ``img`` by pyramidal
        Lucas-Kanade, kept where the backward track returns within a pixel: (a, b) (M, 2)."""
        p0 = np.asarray(key_pts, np.float32).reshape(-1, 2)
        if len(p0) == 0:
            return np.zeros((0, 2)), np.zeros((0, 2))
        p1, st, _ = cv2.calcOpticalFlowPyrLK(key_img, img, p0, None, **_LK)
        # The backward track starts where the keyframe's corner is, so it needs neither
        # the coarse levels nor many iterations: it only confirms the forward track (one
        # level below full resolution; at full resolution alone it let through tracks
        # that put a step of the synthetic test drives 5 % long).
        pb, st2, _ = cv2.calcOpticalFlowPyrLK(img, key_img, p1, p0.copy(),
                                              flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **_LK_BACK)
        ok = (st.ravel() == 1) & (st2.ravel() == 1) & (np.linalg.norm(pb - p0, axis=1) < 1.0)
        h, w = self.shape
        ok &= (p1[:, 0] >= 0) & (p1[:, 0] <= w - 1) & (p1[:, 1] >= 0) & (p1[:, 1] <= h - 1)
        return p0[ok].astype(float), p1[ok].astype(float)

    def _relative_pose(self, key: _Keyframe, img: np.ndarray):
        """(R, t, inliers, inlier share, planar m or None) from the keyframe to ``img``, or a reason."""
        if len(key.pts) < self.min_inliers:
            return f"only {len(key.pts)} corners in the keyframe"
        a, b = self.tracks(key.img, key.pts, img)
        if len(a) < self.min_inliers:
            return f"only {len(a)} corners tracked"
        self._inliers = None
        out = self.pose_from_tracks(a, b)
        self._tracked = b if self._inliers is None else b[self._inliers]
        return out

    def pose_from_tracks(self, a: np.ndarray, b: np.ndarray):
        """Relative pose from pixel correspondences ``a`` -> ``b`` (N, 2).

        Returns ``(R, t, inliers, inlier share, m)`` with ``X1 = R X0 + s t`` (``m`` the
        ground seed of a near-planar scene, else None), or a string saying why not.
        """
        a = np.asarray(a, float).reshape(-1, 2)
        b = np.asarray(b, float).reshape(-1, 2)
        if len(a) < self.min_inliers:
            return f"only {len(a)} correspondences"
        K = self.K
        x0 = np.c_[(a[:, 0] - K[0, 2]) / K[0, 0], (a[:, 1] - K[1, 2]) / K[1, 1]]
        x1 = np.c_[(b[:, 0] - K[0, 2]) / K[0, 0], (b[:, 1] - K[1, 2]) / K[1, 1]]
        f = 0.5 * (K[0, 0] + K[1, 1])
        parallax = float(np.median(np.linalg.norm(b - a, axis=1)))
        if parallax < self.min_parallax_px:
            return f"standing still (median flow {parallax:.2f} px)"
        seed = int(self.rng.integers(0, 2**31 - 1))
        cv2.setRNGSeed(seed)
        E, mask = cv2.findEssentialMat(x0, x1, np.eye(3), cv2.RANSAC, 0.999, self.threshold_px / f)
        if E is None or E.shape != (3, 3):
            return "no essential matrix fits the tracks"
        inl = mask.ravel() == 1
        if inl.sum() < self.min_inliers:
            return f"only {int(inl.sum())} tracks agree on one motion"
        # A scene that is (nearly) all ground fits one homography as well as the
        # essential matrix, which then has a second, wrong decomposition; there the
        # homography's decomposition with the normal nearest the running one is used.
        self._inliers = inl
        sub = _even(len(a), _MAX_FIT_POINTS)
        Hg, hmask = cv2.findHomography(a[sub], b[sub], cv2.RANSAC, self.threshold_px, maxIters=_H_ITERATIONS,
                                       confidence=0.99)
        if Hg is not None and hmask.sum() >= 0.9 * inl[sub].sum():
            planar = self._planar_pose(Hg)
            if planar is not None:
                R, t, m = planar
                # The decomposition is a start; the Sampson refinement of the calibrated
                # pose stays at the right one of the plane's two (they are far apart).
                hin = sub[hmask.ravel() == 1]
                R, t2 = refine_relative_pose(R, t, x0[hin], x1[hin], f)
                # A decomposition that moves the car out of the ground plane is the wrong one.
                if abs(float(t2 @ self._n)) <= _MAX_CLIMB_SIN:
                    return R, t2, int(inl.sum()), float(inl.mean()), m * float(np.sign(t2 @ t) or 1.0)
        use = np.flatnonzero(inl)
        use = use[_even(len(use), _MAX_FIT_POINTS)]
        _, R, t, _ = cv2.recoverPose(E, x0[use], x1[use], np.eye(3))
        R, t = refine_relative_pose(R, t.ravel(), x0[use], x1[use], f)
        if abs(float(t @ self._n)) > _MAX_CLIMB_SIN:
            return (f"the direction of travel leaves the ground by "
                    f"{math.degrees(math.asin(min(1.0, abs(float(t @ self._n))))):.0f} deg")
        return R, t, int(inl.sum()), float(inl.mean()), None

    def _planar_pose(self, Hg: np.ndarray):
        """(R, unit t, m) of the decomposition of a pixel homography whose plane normal is
        nearest the running ground normal; None when none points below the camera."""
        _, Rs, ts, ns = cv2.decomposeHomographyMat(Hg, self.K)
        best, best_cos = None, 0.0
        for R, t, n in zip(Rs, ts, ns):
            t, n = t.ravel(), n.ravel()
            # OpenCV's x2 ~ (R + t n^T / d) x1 with d = 1 is ours with m = n |t|, t unit.
            if n @ self._n < 0:
                n, t = -n, -t
            c = float(n @ self._n)
            if c > best_cos and np.linalg.norm(t) > 0:
                best, best_cos = (R, t / np.linalg.norm(t), n * np.linalg.norm(t)), c
        return best

    def _ground(self, key: _Keyframe, pyr: tuple, R: np.ndarray, t: np.ndarray,
                m0: np.ndarray, hold: bool) -> tuple[np.ndarray, int]:
        """Direct fit of m (H = R + t m^T) on the corridor, coarse to fine.

        Gauss-Newton on the Huber-weighted photometric residual with an affine brightness
        change, a step halved until the robust cost falls; ``hold`` fits only ``|m|``
        along the running normal.
        """
        m = np.asarray(m0, float).copy()
        n_fixed = self._n.copy()
        gain_bias = np.array([1.0, 0.0])
        used = 0
        for lv, (A, B) in enumerate(zip(key.pyr, pyr)):
            warp = _GroundWarp(A, B, self._level_K(lv), self._corridor_levels[lv], R, t, self.max_pixels)
            if warp.size < 50:
                raise _Held(f"only {warp.size} textured ground pixels in the corridor")
            cost, res, J, w, c = warp.evaluate(m, gain_bias, n_fixed if hold else None)
            # Fewer steps at the finer levels: the coarse ones have brought m close.
            for _ in range(_LEVEL_ITERATIONS[lv]):
                if res is None:
                    raise _Held("the ground corridor leaves the next frame")
                H_ = J.T @ (J * w[:, None])
                d = -np.linalg.solve(H_ + 1e-9 * np.trace(H_) * np.eye(len(H_)), J.T @ (w * res))
                dm = d[0] * n_fixed if hold else d[:3]
                for _ in range(5):
                    trial = warp.evaluate(m + dm, gain_bias + d[-2:], n_fixed if hold else None, c)
                    if trial[1] is not None and trial[0] <= cost:
                        break
                    dm, d = 0.5 * dm, 0.5 * d
                else:
                    break
                m, gain_bias = m + dm, gain_bias + d[-2:]
                cost, res, J, w, c = trial
                used = warp.size
                if np.abs(dm).max() < 1e-4 * np.linalg.norm(m):
                    break
        if not np.all(np.isfinite(m)) or float(np.linalg.norm(m)) == 0.0:
            raise _Held("the ground fit did not converge")
        return m, used

    def _level_K(self, lv: int) -> np.ndarray:
        s = _LEVEL_SCALES[lv]
        K = self.K.copy()
        K[0, 0] *= s
        K[1, 1] *= s
        K[0, 2] = (self.K[0, 2] + 0.5) * s - 0.5
        K[1, 2] = (self.K[1, 2] + 0.5) * s - 0.5
        return K

    # ----------------------------------------------------------------- resuming
    def start(self, frame: np.ndarray, previous_step_m: float | None = None, name: str = "frame") -> None:
        """Hold ``frame`` as the keyframe, as a running sequence would after a good step.

        Parameters
        ----------
        frame : (H, W, 3) or (H, W) array
            The keyframe, the camera's size.
        previous_step_m : float, optional
            Length of the step that ended at ``frame``, metres; it seeds the
            constant-speed guess of the next ground fit (None: no previous step, as at
            the start of a sequence).
        name : str
            What to call ``frame`` in an error message.
        """
        step_m = None if previous_step_m is None else check_positive(previous_step_m, "previous_step_m")
        img = self.tracking_image(frame, name)
        if _blank(img):
            raise ValueError(f"{name} is blank (no texture), so it cannot be a keyframe")
        index = self._frames
        self._frames += 1
        self._key = self._keyframe(img, index)
        self._set_corridor()
        self._fails = 0
        self._gap_prev = 1
        self._m_prev = None if step_m is None else (step_m / float(self.camera.height_m)) * self._n
        self._speeds = [] if step_m is None else [step_m / float(self.camera.height_m)]
        self._weak = 0

    def checkpoint(self) -> object:
        """The odometry's running state (keyframe, ground estimate, counters), to :meth:`restore`.

        The returned object is opaque; restoring it makes the next :meth:`step` repeat
        exactly what it would have done at the checkpoint (the random stream included).
        """
        return (self._key, self._corridor_mask, list(self._corridor_levels), self._m_prev, self._gap_prev,
                self._frames, self._fails, list(self._normals), self._n.copy(), len(self.observations),
                self.rng.bit_generator.state, list(self._speeds), self._weak)

    def restore(self, checkpoint: object) -> None:
        """Return to a state taken by :meth:`checkpoint` (the observations since are dropped)."""
        if not isinstance(checkpoint, tuple) or len(checkpoint) != 13:
            raise ValueError(f"checkpoint must come from EpipolarGroundOdometry.checkpoint(), "
                             f"got {type(checkpoint).__name__}")
        (self._key, self._corridor_mask, levels, self._m_prev, self._gap_prev, self._frames, self._fails,
         normals, n, n_obs, rng_state, speeds, self._weak) = checkpoint
        self._speeds = list(speeds)
        self._corridor_levels, self._normals, self._n = list(levels), list(normals), n.copy()
        del self.observations[n_obs:]
        self.rng.bit_generator.state = rng_state

    # ----------------------------------------------------------------- one frame
    def step(self, frame: np.ndarray, name: str = "frame") -> MotionEstimate | None:
        """Take the next frame; the increment from the previous frame (None for the first).

        A held step returns ``MotionEstimate.failed(reason)`` (zero increment) and keeps
        the keyframe, so the next frame is measured from the last good one.
        """
        img = self.tracking_image(frame, name)
        index = self._frames
        self._frames += 1
        if self._key is None:
            if _blank(img):
                return None if index == 0 else MotionEstimate.failed("blank frame (no texture)")
            self._key = self._keyframe(img, index)
            self._set_corridor()
            return None if index == 0 else MotionEstimate.failed("first textured frame (new keyframe)")
        if _blank(img):
            self.observations.append(GroundObservation(math.nan, math.nan, math.nan))
            return MotionEstimate.failed("blank frame (no texture)")
        key = self._key
        rel = self._relative_pose(key, img)
        if isinstance(rel, str):
            self.observations.append(GroundObservation(math.nan, math.nan, math.nan))
            self._fails = 0 if rel.startswith("standing") else self._fails + 1
            if rel.startswith("standing"):
                self._speeds = []  # a car that stood may start at any speed
            if len(key.pts) < self.min_inliers or self._fails >= 3:
                # The keyframe no longer connects to the images: start again from here.
                self._key = self._keyframe(img, index)
                self._m_prev = None
                self._speeds = []
                self._fails = 0
            return MotionEstimate.failed(rel)
        self._fails = 0
        R, t, inliers, frac, m_planar = rel
        pyr = self._pyramid(img)
        hold = not self.estimate_pitch
        try:
            if m_planar is not None:
                m0 = m_planar
            elif self._m_prev is not None:
                # Constant speed: a keyframe held for k frames is k steps behind.
                m0 = self._m_prev * ((index - key.index) / self._gap_prev)
            else:
                m0 = self._initial_m(key, pyr, R, t)
            if hold:
                m0 = float(np.linalg.norm(m0)) * self._n
            m, used = self._ground(key, pyr, R, t, m0, hold)
            if float(m @ self._n) < 0:
                # H = R + t m^T is the same with the signs of t and m both flipped; the
                # ground lies below the camera (m . n > 0), which settles the direction
                # of travel where the cheirality test of a near-planar scene cannot.
                m, t = -m, -t
            n = m / np.linalg.norm(m)
            strays = math.acos(float(np.clip(n @ self._n, -1, 1))) > self.max_tilt
            gap = index - key.index
            pred = (float(np.median(self._speeds[-_SPEED_WINDOW:])) * gap
                    if self._speeds and self.speed_check else None)
            if not hold and strays and len(self._normals) >= 3:
                # Refit the scale along the running normal, from the recent speed where
                # there is one (the strayed fit's own length is the suspect part).
                seed = pred if pred is not None else float(np.linalg.norm(m))
                m, used = self._ground(key, pyr, R, t, seed * self._n, True)
                hold = True
                if float(m @ self._n) < 0:
                    m, t = -m, -t
            borrowed = False
            if pred is not None and not _speed_agrees(float(np.linalg.norm(m)), pred):
                # A speed that jumps between frames is a fit gone to another minimum (a
                # car does not change speed by a quarter in a frame): refit from the
                # recent speed, and where that disagrees too, borrow it.
                try:
                    m2, used2 = self._ground(key, pyr, R, t, pred * self._n, True)
                    if float(m2 @ self._n) < 0:
                        m2 = -m2
                    ok2 = _speed_agrees(float(np.linalg.norm(m2)), pred)
                except _Held:
                    ok2 = False
                if ok2:
                    m, used, hold = m2, used2, True
                elif self._weak < _MAX_BORROWED:
                    m, hold, borrowed = pred * self._n, True, True
        except _Held as exc:
            self.observations.append(GroundObservation(math.nan, math.nan, math.nan))
            return MotionEstimate.failed(str(exc))
        if borrowed:
            self._weak += 1
        else:
            # Trusted (or, after too many borrowed steps in a row, taken as the new speed).
            if self._weak >= _MAX_BORROWED:
                self._speeds = []
            self._weak = 0
            self._speeds = (self._speeds + [float(np.linalg.norm(m)) / gap])[-_SPEED_WINDOW:]
        s = float(self.camera.height_m) * float(np.linalg.norm(m))
        n = m / np.linalg.norm(m)
        pitch, roll = _angles_from_normal(n)
        self.observations.append(GroundObservation(math.degrees(pitch), math.degrees(roll), s, used, hold,
                                                   borrowed))
        # The ground's tilt shows only through the parallax of a step: a turn on the spot
        # leaves m near zero and its direction arbitrary.
        if not hold and s > 0.03 * float(self.camera.height_m):
            self._update_normal(n)
            self._set_corridor()
        inc = self.robot_increment(R, t, s)
        self._m_prev, self._gap_prev = m, index - key.index
        kept = self._tracked if len(self._tracked) >= _KEEP_SHARE * self.max_corners else None
        self._key = self._keyframe(img, index, pyr, kept)
        return MotionEstimate(float(inc[0]), float(inc[1]), float(inc[2]), ok=True,
                              confidence=frac, inliers=inliers)

    def _initial_m(self, key: _Keyframe, pyr: tuple, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Seed for a ground fit with no previous step: the step length along the running
        normal that best aligns the coarsest corridor, searched from 0.02 to 3 camera
        heights."""
        warp = _GroundWarp(key.pyr[0], pyr[0], self._level_K(0), self._corridor_levels[0], R, t,
                           self.max_pixels)
        if warp.size < 50:
            raise _Held(f"only {warp.size} textured ground pixels in the corridor")
        ks = np.geomspace(0.02, 3.0, 32)
        costs = [warp.misfit(k * self._n) for k in ks]
        return float(ks[int(np.argmin(costs))]) * self._n


class _Held(Exception):
    """A frame pair that gives no ground estimate (caught inside the method)."""


def _epipolar_trajectory(frames: Iterable[np.ndarray], camera: Any, space: str,
                         progress: Callable[[int], None] | None, options: dict[str, Any]) -> Trajectory:
    vo = EpipolarGroundOdometry(camera, space, **options)
    estimates = _run_frames(frames, lambda i, frame: vo.step(frame, f"frame {i}"), progress)
    poses = _poses(estimates)
    # An estimate that never saw a step long enough to tilt the ground has no pitch to give.
    seen = vo.pitch_known
    return Trajectory(poses=poses, estimates=tuple(estimates), method="epipolar", space=space,
                      pitch_deg=vo.pitch_deg if seen else math.nan, roll_deg=vo.roll_deg if seen else math.nan,
                      observations=tuple(vo.observations))
