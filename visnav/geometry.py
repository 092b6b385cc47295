"""Ground-plane geometry: the pinhole camera and image <-> ground homographies.

Conventions
-----------
Image pixels are ``(u, v)``: ``u`` the column (right), ``v`` the row (down), in pixels,
with integer coordinates at pixel centres (OpenCV's convention).

Ground coordinates are metres in the robot frame: ``x`` forward, ``y`` left, origin on the
ground directly below the camera. The camera is ``height_m`` above the ground and tilted
down by ``pitch_deg`` from the horizontal, with no roll and no yaw relative to the robot.

Homographies act on column vectors: ``[x, y, 1]^T ~ H @ [u, v, 1]^T``. The thesis (eq 9)
writes the same transform with row vectors, ``[x y 1] = [u v 1] . T``, so ``T = H.T``.

Top-down rasters (:class:`GroundGrid`) are laid out as the robot sees the ground from
above, robot at the bottom centre looking up the page: row 0 is the farthest forward
(``x = x_max``), column 0 the farthest left (``y = y_max``).

SE(2) poses (``(x, y, theta)``, metres and radians) live in :mod:`visnav.se2`.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass
from typing import Any, Literal

import cv2
import numpy as np

from visnav._checks import check_int, check_positive

__all__ = [
    "Camera",
    "default_camera",
    "ground_homography",
    "image_homography",
    "apply_homography",
    "image_to_ground",
    "ground_to_image",
    "horizon_row",
    "HomographyFit",
    "fit_homography",
    "GroundGrid",
    "ground_grid",
    "GroundRaster",
    "warp_to_ground",
]


# --------------------------------------------------------------------------- camera


@dataclass(frozen=True)
class Camera:
    """A pinhole camera at a known height above flat ground, pitched down.

    Attributes
    ----------
    fx, fy : float
        Focal lengths in pixels.
    cx, cy : float
        Principal point in pixels (pixel centres at integers).
    height_m : float
        Height of the optical centre above the ground, metres.
    pitch_deg : float
        Downward tilt of the optical axis from the horizontal, degrees (0 = level,
        90 = looking straight down); must be in [0, 90).
    width, height : int
        Image size in pixels (the thesis works at 320 x 240).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    height_m: float
    pitch_deg: float
    width: int = 320
    height: int = 240

    def __post_init__(self) -> None:
        for name in ("fx", "fy", "height_m"):
            check_positive(getattr(self, name), name)
        check_int(self.width, "width", minimum=1)
        check_int(self.height, "height", minimum=1)
        for name, size in (("cx", self.width), ("cy", self.height)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) \
                    or not math.isfinite(v):
                raise ValueError(f"{name} must be a finite number, got {v!r}")
            # The principal point lies on the image (pixel centres 0..size-1, edges +-0.5).
            if not -0.5 <= v <= size - 0.5:
                raise ValueError(f"{name} must lie inside the image, -0.5 to {size - 0.5:g} "
                                 f"pixels for a size of {size}, got {v!r}")
        p = self.pitch_deg
        if not isinstance(p, (int, float, np.integer, np.floating)) or not (0.0 <= p < 90.0):
            raise ValueError(f"pitch_deg must be a number in [0, 90), got {p!r}")

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape ``(height, width)`` in pixels."""
        return (int(self.height), int(self.width))

    @property
    def K(self) -> np.ndarray:
        """(3, 3) float64 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def to_dict(self) -> dict[str, Any]:
        """The camera as a plain dict with keys fx, fy, cx, cy, height_m, pitch_deg, width, height."""
        d = asdict(self)
        for k in ("fx", "fy", "cx", "cy", "height_m", "pitch_deg"):
            d[k] = float(d[k])
        d["width"] = int(d["width"])
        d["height"] = int(d["height"])
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Camera":
        """Build a camera from a dict as written by :meth:`to_dict`."""
        if not isinstance(d, dict):
            raise ValueError(f"camera description must be a JSON object, got {type(d).__name__}")
        required = ("fx", "fy", "cx", "cy", "height_m", "pitch_deg")
        missing = [k for k in required if k not in d]
        if missing:
            raise ValueError(f"camera description is missing key {missing[0]!r}")
        kwargs: dict[str, Any] = {}
        for k in required + tuple(k for k in ("width", "height") if k in d):
            v = d[k]
            # A JSON number, not a string, bool or null: "fx": "277" is as wrong as "width": "320".
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ValueError(f"camera {k!r} must be a number, got {v!r}")
            kwargs[k] = float(v) if k in required else check_int(v, k, minimum=1)
        return cls(**kwargs)

    @classmethod
    def from_json(cls, path: str | os.PathLike) -> "Camera":
        """Read a camera from a JSON file with the keys of :meth:`to_dict`."""
        if not os.path.exists(path):
            raise FileNotFoundError(f"camera file {os.fspath(path)!r} does not exist")
        try:
            with open(path, encoding="utf-8") as fh:
                d = json.load(fh)
        except json.JSONDecodeError as exc:
            raise ValueError(f"camera file {os.fspath(path)!r} is not valid JSON: {exc.msg}") from None
        return cls.from_dict(d)

    def with_size(self, width: int, height: int) -> "Camera":
        """The same camera resampled to another image size (intrinsics scaled)."""
        sx, sy = width / self.width, height / self.height
        return Camera(
            fx=self.fx * sx, fy=self.fy * sy,
            cx=(self.cx + 0.5) * sx - 0.5, cy=(self.cy + 0.5) * sy - 0.5,
            height_m=self.height_m, pitch_deg=self.pitch_deg, width=width, height=height,
        )


def default_camera(width: int = 320, height: int = 240, hfov_deg: float = 60.0,
                   height_m: float = 1.0, pitch_deg: float = 20.0) -> Camera:
    """The project's standard robot camera.

    60 degrees horizontal field of view on a 320 x 240 image (square pixels), 1.0 m above
    the ground, pitched 20 degrees down: the bottom row sees the ground about 1.06 m
    ahead and the horizon lies at row ~18.6, so the upper 8 % of the frame is sky.

    Returns
    -------
    Camera
    """
    width = check_int(width, "width", minimum=1)
    height = check_int(height, "height", minimum=1)
    hfov = check_positive(hfov_deg, "hfov_deg")
    if hfov >= 180:
        raise ValueError(f"hfov_deg must be < 180, got {hfov_deg!r}")
    f = (width / 2.0) / math.tan(math.radians(hfov) / 2.0)
    return Camera(fx=f, fy=f, cx=(width - 1) / 2.0, cy=(height - 1) / 2.0,
                  height_m=height_m, pitch_deg=pitch_deg, width=width, height=height)


def _rotation_cam_to_robot(camera: Camera) -> np.ndarray:
    # Columns: the camera's right, down and forward axes expressed in the robot frame
    # (x forward, y left, z up).
    p = math.radians(camera.pitch_deg)
    s, c = math.sin(p), math.cos(p)
    return np.array([[0.0, -s, c], [-1.0, 0.0, 0.0], [0.0, -c, -s]])


def image_homography(camera: Camera) -> np.ndarray:
    """Homography from ground coordinates (x, y, 1) to image pixels (u, v, 1).

    Returns
    -------
    (3, 3) float64, normalised so that ``H[2, 2] == 1`` when that entry is non-zero.
    """
    R = _rotation_cam_to_robot(camera)
    # A ground point P = (x, y, 0); P - C = (x, y, -h) = M @ (x, y, 1).
    M = np.diag([1.0, 1.0, -camera.height_m])
    G = camera.K @ R.T @ M
    return G / G[2, 2] if abs(G[2, 2]) > 1e-12 else G


def ground_homography(camera: Camera) -> np.ndarray:
    """Homography from image pixels (u, v, 1) to ground coordinates (x, y, 1), metres.

    This is the thesis's eq 9 perspective correction (with column vectors: the thesis's
    ``T`` is this matrix transposed), computed from the camera model instead of fitted.

    Parameters
    ----------
    camera : Camera

    Returns
    -------
    (3, 3) float64 ``H`` with ``[x, y, 1]^T ~ H @ [u, v, 1]^T`` and ``H[2, 2] == 1`` when
    that entry is non-zero. Valid only for pixels below :func:`horizon_row`.

    Examples
    --------
    >>> cam = default_camera()
    >>> xy = image_to_ground(cam, [[cam.cx, cam.height - 1]])
    >>> bool(1.0 < xy[0, 0] < 1.1)
    True
    """
    H = np.linalg.inv(image_homography(camera))
    return H / H[2, 2] if abs(H[2, 2]) > 1e-12 else H


def horizon_row(camera: Camera) -> float:
    """Image row (possibly fractional or negative) of the horizon line.

    Pixels with ``v <= horizon_row(camera)`` see the sky, not the ground.
    """
    return float(camera.cy - camera.fy * math.tan(math.radians(camera.pitch_deg)))


def _as_points(pts: Any, name: str) -> tuple[np.ndarray, bool]:
    arr = np.asarray(pts, dtype=np.float64)
    single = arr.ndim == 1
    if single:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must be an array of shape (N, 2) or (2,), got shape {np.shape(pts)}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must hold finite values, got NaN or inf")
    return arr, single


def apply_homography(H: np.ndarray, pts: Any) -> tuple[np.ndarray, np.ndarray]:
    """Apply a homography to 2-D points.

    Parameters
    ----------
    H : (3, 3) array_like
    pts : (N, 2) array_like

    Returns
    -------
    out : (N, 2) float64
        Mapped points; rows whose homogeneous scale ``w`` is zero (points mapped to
        infinity) are NaN.
    ok : (N,) bool
        Where ``w`` is non-zero. The sign of ``w`` is not meaningful for a homography
        known up to scale: use :func:`horizon_row` to tell ground from sky.
    """
    H = np.asarray(H, dtype=np.float64)
    if H.shape != (3, 3):
        raise ValueError(f"H must have shape (3, 3), got {H.shape}")
    p, _ = _as_points(pts, "pts")
    q = p @ H[:, :2].T + H[:, 2]
    w = q[:, 2]
    ok = np.abs(w) > 1e-12
    out = np.full((len(p), 2), np.nan)
    out[ok] = q[ok, :2] / w[ok, None]
    return out, ok


def image_to_ground(camera: Camera, uv: Any,
                    above_horizon: Literal["raise", "nan"] = "raise") -> np.ndarray:
    """Back-project image pixels onto the ground plane.

    Parameters
    ----------
    camera : Camera
    uv : (N, 2) or (2,) array_like
        Pixel coordinates ``(u, v)``.
    above_horizon : {"raise", "nan"}
        What to do with pixels at or above the horizon, which see no ground: raise a
        ``ValueError`` (default), or return NaN for those rows.

    Returns
    -------
    (N, 2) or (2,) float64 ground points ``(x, y)`` in metres (x forward, y left).
    """
    pts, single = _as_points(uv, "uv")
    if above_horizon not in ("raise", "nan"):
        raise ValueError(f"above_horizon must be 'raise' or 'nan', got {above_horizon!r}")
    hz = horizon_row(camera)
    sky = pts[:, 1] <= hz + 1e-9
    if above_horizon == "raise" and np.any(sky):
        raise ValueError(
            f"uv holds {int(sky.sum())} pixel(s) at or above the horizon (row {hz:.2f}), "
            "which do not see the ground")
    out, _ = apply_homography(ground_homography(camera), pts)
    out[sky] = np.nan
    return out[0] if single else out


def ground_to_image(camera: Camera, xy: Any,
                    behind: Literal["raise", "nan"] = "raise") -> np.ndarray:
    """Project ground points into the image.

    Parameters
    ----------
    camera : Camera
    xy : (N, 2) or (2,) array_like
        Ground points ``(x, y)`` in metres, robot frame.
    behind : {"raise", "nan"}
        What to do with points behind the camera's image plane: raise (default) or NaN.

    Returns
    -------
    (N, 2) or (2,) float64 pixel coordinates ``(u, v)`` (possibly outside the image).
    """
    pts, single = _as_points(xy, "xy")
    if behind not in ("raise", "nan"):
        raise ValueError(f"behind must be 'raise' or 'nan', got {behind!r}")
    R = _rotation_cam_to_robot(camera)
    P = np.column_stack([pts, np.full(len(pts), -camera.height_m)])
    depth = P @ R[:, 2]  # distance along the optical axis
    bad = depth <= 1e-9
    if behind == "raise" and np.any(bad):
        raise ValueError(f"xy holds {int(bad.sum())} point(s) behind the camera")
    out, _ = apply_homography(image_homography(camera), pts)
    out[bad] = np.nan
    return out[0] if single else out


# --------------------------------------------------------------------------- fitting


@dataclass(frozen=True)
class HomographyFit:
    """Result of :func:`fit_homography`.

    Attributes
    ----------
    H : (3, 3) float64
        Maps ``src`` to ``dst``: ``dst ~ H @ src``; normalised to ``H[2, 2] == 1``.
    inliers : (N,) bool
        Correspondences within ``threshold`` of the model (all True for ``"lsq"``).
    rms : float
        Root-mean-square transfer error over the inliers, in ``dst`` units.
    iterations : int
        RANSAC samples drawn (0 for ``"lsq"``).
    """

    H: np.ndarray
    inliers: np.ndarray
    rms: float
    iterations: int

    @property
    def n_inliers(self) -> int:
        """Number of inlier correspondences."""
        return int(self.inliers.sum())


def _normaliser(p: np.ndarray) -> np.ndarray:
    # Hartley normalisation: centroid to the origin, mean distance sqrt(2).
    c = p.mean(axis=-2, keepdims=True)
    d = np.sqrt(((p - c) ** 2).sum(axis=-1)).mean(axis=-1)
    s = np.sqrt(2.0) / np.maximum(d, 1e-12)
    T = np.zeros(p.shape[:-2] + (3, 3))
    T[..., 0, 0] = s
    T[..., 1, 1] = s
    T[..., 0, 2] = -s * c[..., 0, 0]
    T[..., 1, 2] = -s * c[..., 0, 1]
    T[..., 2, 2] = 1.0
    return T


def _dlt(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Normalised DLT on stacks: src, dst (..., N, 2) -> H (..., 3, 3)."""
    Ts, Td = _normaliser(src), _normaliser(dst)
    s = src @ np.swapaxes(Ts[..., :2, :2], -1, -2) + Ts[..., None, :2, 2]
    d = dst @ np.swapaxes(Td[..., :2, :2], -1, -2) + Td[..., None, :2, 2]
    x, y = s[..., 0], s[..., 1]
    X, Y = d[..., 0], d[..., 1]
    one, zero = np.ones_like(x), np.zeros_like(x)
    r1 = np.stack([-x, -y, -one, zero, zero, zero, X * x, X * y, X], axis=-1)
    r2 = np.stack([zero, zero, zero, -x, -y, -one, Y * x, Y * y, Y], axis=-1)
    A = np.concatenate([r1, r2], axis=-2)
    _, _, vt = np.linalg.svd(A)
    Hn = vt[..., -1, :].reshape(vt.shape[:-2] + (3, 3))
    H = np.linalg.inv(Td) @ Hn @ Ts
    scale = H[..., 2:3, 2:3]
    scale = np.where(np.abs(scale) > 1e-12, scale, 1.0)
    return H / scale


def _transfer_error(H: np.ndarray, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Euclidean transfer error |H src - dst| for H (..., 3, 3), points (N, 2) -> (..., N)."""
    q = src @ np.swapaxes(H[..., :, :2], -1, -2) + H[..., None, :, 2]
    w = q[..., 2]
    w = np.where(np.abs(w) > 1e-12, w, np.nan)
    proj = q[..., :2] / w[..., None]
    err = np.sqrt(((proj - dst) ** 2).sum(axis=-1))
    return np.where(np.isfinite(err), err, np.inf)


def fit_homography(src: Any, dst: Any, method: Literal["lsq", "ransac"] = "lsq",
                   threshold: float = 3.0, rng: np.random.Generator | int | None = None,
                   max_iters: int = 2000, confidence: float = 0.999,
                   batch: int = 64) -> HomographyFit:
    """Fit a homography ``dst ~ H @ src`` by normalised DLT, optionally inside RANSAC.

    Parameters
    ----------
    src, dst : (N, 2) array_like
        Corresponding points, N >= 4.
    method : {"lsq", "ransac"}
        ``"lsq"``: one least-squares DLT over all points (Hartley-normalised).
        ``"ransac"``: minimal 4-point samples scored by transfer error, the best
        consensus set refitted by least squares (twice, re-selecting inliers).
    threshold : float
        RANSAC inlier threshold on the transfer error, in ``dst`` units.
    rng : numpy Generator or int, optional
        Randomness for RANSAC's samples.
    max_iters : int
        Upper bound on RANSAC samples; the bound adapts to the inlier ratio found.
    confidence : float
        Probability of drawing at least one all-inlier sample, in (0, 1).
    batch : int
        Samples solved together per vectorised step.

    Returns
    -------
    HomographyFit

    Raises
    ------
    ValueError
        On mismatched shapes, fewer than 4 points, non-finite values, or an unknown method.
    """
    rng = np.random.default_rng(rng)
    s, _ = _as_points(src, "src")
    d, _ = _as_points(dst, "dst")
    if s.shape != d.shape:
        raise ValueError(f"src and dst must have the same shape, got {s.shape} and {d.shape}")
    n = len(s)
    if n < 4:
        raise ValueError(f"src and dst need at least 4 correspondences, got {n}")
    if method not in ("lsq", "ransac"):
        raise ValueError(f"method must be 'lsq' or 'ransac', got {method!r}")
    if method == "lsq":
        H = _dlt(s, d)
        err = _transfer_error(H, s, d)
        inl = np.ones(n, bool)
        return HomographyFit(H=H, inliers=inl, rms=float(np.sqrt(np.mean(err ** 2))), iterations=0)

    thr = check_positive(threshold, "threshold")
    max_iters = check_int(max_iters, "max_iters", minimum=1)
    batch = check_int(batch, "batch", minimum=1)
    conf = float(confidence)
    if not (0.0 < conf < 1.0):
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")

    H, done = _ransac_search(s, d, thr, max_iters, batch, conf, rng)
    H, inl = _refit_on_inliers(H, s, d, thr)
    err = _transfer_error(H, s, d)
    rms = float(np.sqrt(np.mean(err[inl] ** 2))) if inl.any() else float("inf")
    return HomographyFit(H=H, inliers=inl, rms=rms, iterations=done)


def _ransac_search(s: np.ndarray, d: np.ndarray, thr: float, max_iters: int, batch: int, conf: float,
                   rng: np.random.Generator) -> tuple[np.ndarray, int]:
    """RANSAC over minimal 4-point samples in batches: the best homography and the samples drawn.

    The best sample has the most inliers (transfer error below ``thr``), ties broken by
    the truncated squared error (MSAC-style); the number of samples needed for
    confidence ``conf`` is updated from the best inlier ratio.
    """
    n = len(s)
    best_count, best_H, best_score = -1, None, np.inf
    needed, done = max_iters, 0
    while done < min(needed, max_iters):
        k = min(batch, max_iters - done)
        # Four distinct indices per sample: argsort of random keys, vectorised.
        idx = np.argsort(rng.random((k, n)), axis=1)[:, :4]
        Hs = _dlt(s[idx], d[idx])
        err = _transfer_error(Hs, s, d)
        inl = err < thr
        counts = inl.sum(axis=1)
        # Break ties by the truncated squared error (MSAC-style), so the best is stable.
        score = np.where(inl, err ** 2, thr ** 2).sum(axis=1)
        j = int(np.lexsort((score, -counts))[0])
        if counts[j] > best_count or (counts[j] == best_count and score[j] < best_score):
            best_count, best_H, best_score = int(counts[j]), Hs[j], float(score[j])
            ratio = best_count / n
            if ratio >= 1.0:
                needed = 0
            elif ratio > 0:
                needed = int(math.ceil(math.log(1 - conf) / math.log(max(1 - ratio ** 4, 1e-12))))
        done += k
    assert best_H is not None
    return best_H, done


def _refit_on_inliers(H: np.ndarray, s: np.ndarray, d: np.ndarray, thr: float) -> tuple[np.ndarray, np.ndarray]:
    """Refit ``H`` by DLT on its inliers (up to twice, while the inlier set does not shrink)."""
    inl = _transfer_error(H, s, d) < thr
    for _ in range(2):
        if inl.sum() < 4:
            break
        H_ref = _dlt(s[inl], d[inl])
        inl_ref = _transfer_error(H_ref, s, d) < thr
        if inl_ref.sum() < inl.sum():
            break
        H, inl = H_ref, inl_ref
    return H, inl


# --------------------------------------------------------------------------- top-down


@dataclass(frozen=True)
class GroundGrid:
    """A regular top-down grid over the ground, robot at the bottom centre looking up.

    Cell ``(r, c)`` has its centre at ``x = x_max - (r + 0.5) * m_per_cell`` and
    ``y = y_max - (c + 0.5) * m_per_cell`` (metres).

    Attributes
    ----------
    extent_m : (x_min, x_max, y_min, y_max)
        Metres covered (x forward, y left).
    m_per_cell : float
        Cell size in metres.
    """

    extent_m: tuple[float, float, float, float]
    m_per_cell: float

    def __post_init__(self) -> None:
        ext = tuple(float(e) for e in self.extent_m)
        if len(ext) != 4 or not all(math.isfinite(e) for e in ext):
            raise ValueError(f"extent_m must be 4 finite numbers (x_min, x_max, y_min, y_max), got {self.extent_m!r}")
        if not (ext[1] > ext[0] and ext[3] > ext[2]):
            raise ValueError(f"extent_m must have x_max > x_min and y_max > y_min, got {self.extent_m!r}")
        object.__setattr__(self, "extent_m", ext)
        object.__setattr__(self, "m_per_cell", check_positive(self.m_per_cell, "m_per_cell"))

    @property
    def shape(self) -> tuple[int, int]:
        """Raster shape ``(rows, cols)``."""
        x0, x1, y0, y1 = self.extent_m
        return (max(1, int(round((x1 - x0) / self.m_per_cell))),
                max(1, int(round((y1 - y0) / self.m_per_cell))))

    def to_cell(self, xy: Any) -> np.ndarray:
        """Ground points (N, 2) metres -> fractional cell coordinates (N, 2) as (row, col)."""
        p, single = _as_points(xy, "xy")
        r = (self.extent_m[1] - p[:, 0]) / self.m_per_cell - 0.5
        c = (self.extent_m[3] - p[:, 1]) / self.m_per_cell - 0.5
        out = np.column_stack([r, c])
        return out[0] if single else out

    def to_ground(self, rc: Any) -> np.ndarray:
        """Cell coordinates (N, 2) as (row, col) -> ground points (N, 2) metres."""
        q, single = _as_points(rc, "rc")
        x = self.extent_m[1] - (q[:, 0] + 0.5) * self.m_per_cell
        y = self.extent_m[3] - (q[:, 1] + 0.5) * self.m_per_cell
        out = np.column_stack([x, y])
        return out[0] if single else out

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) float64 arrays ``x`` and ``y`` of every cell centre, metres."""
        rows, cols = self.shape
        x = self.extent_m[1] - (np.arange(rows) + 0.5) * self.m_per_cell
        y = self.extent_m[3] - (np.arange(cols) + 0.5) * self.m_per_cell
        return np.broadcast_to(x[:, None], (rows, cols)), np.broadcast_to(y[None, :], (rows, cols))


def ground_grid(
    camera: Any,
    m_per_cell: float | None = None,
    *,
    max_range_m: float | None = None,
    lateral: float = 0.0,
    cells: int = 96,
) -> GroundGrid:
    """A ground rectangle seen by ``camera``, for top-down views.

    The rectangle starts at the ground distance of the bottom image row and reaches
    forward to the ground seen a third of the way from the horizon (or the image top)
    down to the bottom row, at most ``max_range_m``. Sideways it spans the width seen on
    the bottom row (``lateral=0``: every cell inside the image), the width seen at its
    far edge (``lateral=1``: the near corners fall outside the image), or in between.

    Parameters
    ----------
    camera : Camera
        Intrinsics, height and pitch.
    m_per_cell : float, optional
        Cell size in metres; by default the depth of the rectangle gets ``cells`` cells.
    max_range_m : float, optional
        Farthest forward distance, metres.
    lateral : float
        Width between the bottom row's (0) and the far edge's (1).
    cells : int
        Cells along the depth when ``m_per_cell`` is not given.

    Returns
    -------
    GroundGrid
    """
    cells = check_int(cells, "cells", minimum=8)
    lateral = check_positive(lateral, "lateral", allow_zero=True)
    if lateral > 1:
        raise ValueError(f"lateral must be in [0, 1], got {lateral!r}")
    H = ground_homography(camera)
    width, height = int(camera.width), int(camera.height)
    v_horizon = horizon_row(camera)
    v_bottom = height - 1.0
    if not v_horizon < v_bottom:
        raise ValueError("camera does not see the ground at the bottom of the image; check pitch_deg")
    v_far = max(0.0, v_horizon + (v_bottom - v_horizon) / 3.0)
    pts, _ = apply_homography(H, np.array([[0.0, v_bottom], [width - 1.0, v_bottom],
                                         [(width - 1) / 2.0, v_bottom], [(width - 1) / 2.0, v_far],
                                         [0.0, v_far], [width - 1.0, v_far]]))
    if not np.all(np.isfinite(pts)):
        raise ValueError("camera does not see the ground at the bottom of the image; check pitch_deg")
    x_near = float(pts[2, 0])
    x_far = float(pts[3, 0])
    if max_range_m is not None:
        x_far = min(x_far, check_positive(max_range_m, "max_range_m"))
    half_near = 0.5 * abs(float(pts[0, 1] - pts[1, 1]))
    half_far = 0.5 * abs(float(pts[4, 1] - pts[5, 1])) * (x_far / float(pts[3, 0]))
    half = (1.0 - lateral) * half_near + lateral * max(half_far, half_near)
    y_centre = 0.5 * float(pts[0, 1] + pts[1, 1])
    if not (x_far > x_near and half > 0):
        raise ValueError(f"camera sees no ground rectangle (near {x_near:.3g} m, far {x_far:.3g} m)")
    if m_per_cell is None:
        m_per_cell = (x_far - x_near) / cells
    m = check_positive(m_per_cell, "m_per_cell")
    return GroundGrid((x_near, x_far, y_centre - half, y_centre + half), m)


@dataclass(frozen=True)
class GroundRaster:
    """A top-down raster of what the camera sees, from :func:`warp_to_ground`.

    Attributes
    ----------
    data : (rows, cols) or (rows, cols, C) array
        Warped values (bool for masks, float32 for linear interpolation, else input dtype);
        0 / False outside ``valid``.
    valid : (rows, cols) bool
        Cells that fall inside the image and below the horizon.
    grid : GroundGrid
        Where each cell lies on the ground.
    """

    data: np.ndarray
    valid: np.ndarray
    grid: GroundGrid


def warp_to_ground(image_or_mask: Any, camera: Camera,
                   extent_m: tuple[float, float, float, float] = (0.0, 6.0, -3.0, 3.0),
                   m_per_cell: float = 0.02,
                   interpolation: Literal["auto", "nearest", "linear"] = "auto",
                   homography: np.ndarray | None = None) -> GroundRaster:
    """Warp an image, mask or cost map to a top-down ground raster (thesis Fig 6).

    Parameters
    ----------
    image_or_mask : (H, W) or (H, W, C) array
        Image-space data of the camera's size. Boolean input is treated as a mask.
    camera : Camera
    extent_m : (x_min, x_max, y_min, y_max)
        Ground area to cover, metres in the robot frame.
    m_per_cell : float
        Cell size, metres.
    interpolation : {"auto", "nearest", "linear"}
        ``"auto"`` is nearest for bool / integer data (masks, labels) and linear for float
        data (cost maps, images).
    homography : (3, 3) array, optional
        Image-to-ground homography to use instead of the camera's analytic one (e.g. a
        fitted one).

    Returns
    -------
    GroundRaster
        ``data`` is bool for bool input with nearest sampling, float32 for linear sampling,
        otherwise the input's dtype.
    """
    arr = np.asarray(image_or_mask)
    if arr.ndim not in (2, 3) or arr.shape[:2] != camera.shape:
        raise ValueError(f"image_or_mask must have shape {camera.shape} (+ channels) to match the camera, got {arr.shape}")
    if interpolation not in ("auto", "nearest", "linear"):
        raise ValueError(f"interpolation must be 'auto', 'nearest' or 'linear', got {interpolation!r}")
    grid = GroundGrid(tuple(extent_m), m_per_cell)  # type: ignore[arg-type]
    is_bool = arr.dtype == bool
    if interpolation == "auto":
        interpolation = "linear" if np.issubdtype(arr.dtype, np.floating) else "nearest"
    Hg = ground_homography(camera) if homography is None else np.asarray(homography, np.float64)
    if Hg.shape != (3, 3):
        raise ValueError(f"homography must have shape (3, 3), got {Hg.shape}")
    G = np.linalg.inv(Hg)
    # A homography is known up to scale (and sign): orient G so that w > 0 in front of the
    # camera, taking the bottom-centre pixel as certainly seeing the ground.
    probe = Hg @ np.array([camera.cx, camera.height - 1.0, 1.0])
    G = G * (1.0 if probe[2] > 0 else -1.0)
    x, y = grid.centres()
    q0 = G[0, 0] * x + G[0, 1] * y + G[0, 2]
    q1 = G[1, 0] * x + G[1, 1] * y + G[1, 2]
    w = G[2, 0] * x + G[2, 1] * y + G[2, 2]
    front = w > 1e-12
    ws = np.where(front, w, 1.0)
    u = np.where(front, q0 / ws, -1e6)
    v = np.where(front, q1 / ws, -1e6)
    H, W = camera.shape
    hz = horizon_row(camera) if homography is None else -np.inf
    valid = front & (u >= -0.5) & (u <= W - 0.5) & (v >= -0.5) & (v <= H - 0.5) & (v > hz)
    mapx = np.clip(u, -2, W + 1).astype(np.float32)
    mapy = np.clip(v, -2, H + 1).astype(np.float32)
    if interpolation == "nearest":
        src = arr.astype(np.uint8) if is_bool else arr
        src = src if src.dtype != np.int64 else src.astype(np.int32)
        # nearest: round to the pixel whose centre is closest, matching remap's own rule
        out = cv2.remap(np.ascontiguousarray(src), mapx, mapy, cv2.INTER_NEAREST,
                        borderMode=cv2.BORDER_REPLICATE)
        if is_bool:
            out = out.astype(bool)
        elif out.dtype != arr.dtype:
            out = out.astype(arr.dtype)  # int64 labels went through int32
    else:
        src = np.ascontiguousarray(arr.astype(np.float32))
        out = cv2.remap(src, mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    out = np.asarray(out)
    if out.ndim == 2 and arr.ndim == 3:
        out = out[:, :, None]
    zero = np.zeros((), out.dtype)
    out = np.where(valid[..., None] if out.ndim == 3 else valid, out, zero)
    return GroundRaster(data=out, valid=valid, grid=grid)
