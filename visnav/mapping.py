"""View maps built from path masks and poses (thesis 4.5.2, Figs 6-7, 13 and 16).

For every frame the path mask (or cost map) is warped to a top-down raster of the ground
in front of the robot (:func:`visnav.geometry.warp_to_ground`, thesis eq 9 and Fig 6),
that raster, zero-padded, is rotated and shifted by the robot's pose, and the result is
OR-ed into a global binary map (or, for a cost map, added and divided by the number of
observations of each cell). The global map grows in zero-padded chunks whenever the
robot's view leaves it. The starting pose is ``(0, 0, 0)`` unless poses say otherwise.

Layout
------
World coordinates are metres in the frame of the start pose (x forward at the start, y
left). Map cell ``(row, col)`` has its centre at ``x = origin[0] + col * m``,
``y = origin[1] - row * m`` (``m = m_per_cell``): the start heading points right and +y
points up the page, as a map is drawn.
"""

from __future__ import annotations

import math
import os
from typing import Any, Literal

import cv2
import numpy as np

from visnav._checks import check_array, check_int, check_positive
from visnav.geometry import Camera, GroundGrid, ground_grid, horizon_row, image_to_ground, warp_to_ground
from visnav.se2 import transform_points_unchecked

__all__ = ["RENDER_COLORS", "ViewMap", "WorldGrid", "range_weight", "render_map", "scale_bar_length", "view_extent"]


def view_extent(camera: Camera, max_range_m: float | None = None) -> tuple[float, float, float, float]:
    """Ground rectangle ``(x_min, x_max, y_min, y_max)`` (metres) mapped from each frame.

    Forward it spans the ground region of :func:`visnav.geometry.ground_grid` (bottom row
    to a third of the way up from the horizon, at most ``max_range_m``); sideways, the
    full width seen at its far edge. Cells outside the image are simply not observed.
    """
    g = ground_grid(camera, max_range_m=max_range_m)
    x0, x1 = g.extent_m[0], g.extent_m[1]
    # Lateral reach at the far edge: the ground seen by the image's side columns there.
    v = float(np.clip(camera.cy + camera.fy * math.tan(
        math.atan2(camera.height_m, x1) - math.radians(camera.pitch_deg)), horizon_row(camera) + 1,
        camera.height - 1))
    side = image_to_ground(camera, np.array([[0.0, v], [camera.width - 1.0, v]]))
    half = float(np.max(np.abs(side[:, 1]))) if np.all(np.isfinite(side)) else (x1 - x0)
    return (x0, x1, -half, half)


def range_weight(camera: Camera, scale_m: float) -> np.ndarray:
    """(H, W) float32 weight of each pixel's observation by the distance of the ground it
    sees: ``1 / (1 + (d / scale_m)^2)`` (d metres along the ground from the camera's foot),
    0 at and above the horizon.

    A pixel far away covers more ground and is more often wrong about small things on
    it (a rock, a puddle), so a cost map built with these weights (:meth:`ViewMap.add`)
    lets near views outvote far ones.
    """
    scale = check_positive(scale_m, "scale_m")
    v, u = np.mgrid[0:camera.height, 0:camera.width]
    g = np.asarray(image_to_ground(camera, np.c_[u.ravel(), v.ravel()].astype(float), above_horizon="nan"))
    d = np.hypot(g[:, 0], g[:, 1]).reshape(camera.shape)
    with np.errstate(invalid="ignore"):
        w = 1.0 / (1.0 + (d / scale) ** 2)
    return np.where(np.isfinite(w), w, 0.0).astype(np.float32)


class ViewMap:
    """A global top-down map of the path, grown frame by frame.

    Parameters
    ----------
    camera : visnav.geometry.Camera
        The camera whose masks are added.
    m_per_cell : float
        Map resolution, metres per cell.
    kind : {"binary", "cost"}
        ``"binary"``: a cell is path once any observation says so (OR). ``"cost"``: the
        mean of the observed values (added and normalised by the observation count).
    extent_m : (x_min, x_max, y_min, y_max), optional
        Ground rectangle of each frame that is mapped (default :func:`view_extent`).
    chunk_cells : int
        The map grows by multiples of this many cells on the side the robot leaves by.

    Attributes
    ----------
    origin : (2,) float ndarray
        World ``(x, y)`` of the centre of cell (0, 0), metres.
    frames : int
        Frames added so far.
    dirty_m : (x_min, x_max, y_min, y_max) or None
        World rectangle (metres) holding every cell the last :meth:`add` changed, so a
        consumer can refresh only what a frame touched; None before the first frame.

    Examples
    --------
    >>> from visnav.geometry import default_camera
    >>> cam = default_camera()
    >>> vm = ViewMap(cam, m_per_cell=0.05)
    >>> vm.add(np.ones(cam.shape, bool), (0.0, 0.0, 0.0))
    >>> bool(vm.grid.any())
    True
    """

    def __init__(
        self,
        camera: Camera,
        m_per_cell: float = 0.05,
        *,
        kind: Literal["binary", "cost"] = "binary",
        extent_m: tuple[float, float, float, float] | None = None,
        chunk_cells: int = 128,
    ) -> None:
        if kind not in ("binary", "cost"):
            raise ValueError(f"kind must be 'binary' or 'cost', got {kind!r}")
        self.camera = camera
        self.m_per_cell = check_positive(m_per_cell, "m_per_cell")
        self.kind = kind
        self.extent_m = tuple(float(e) for e in (extent_m if extent_m is not None else view_extent(camera)))
        GroundGrid(self.extent_m, self.m_per_cell)  # validates the extent
        self.chunk_cells = check_int(chunk_cells, "chunk_cells", minimum=1)
        self.origin = np.zeros(2)
        self._sum = np.zeros((0, 0), np.float32)  # OR (binary) or summed values (cost)
        self._sumsq = np.zeros((0, 0), np.float32)  # summed squared values (cost)
        self._count = np.zeros((0, 0), np.float32)  # observations per cell
        self.frames = 0
        self.dirty_m: tuple[float, float, float, float] | None = None

    # ------------------------------------------------------------------ coordinates

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) of the map."""
        return self._count.shape  # type: ignore[return-value]

    def world_to_cell(self, xy: Any) -> np.ndarray:
        """World points (N, 2) metres -> fractional cells (N, 2) as ``(row, col)``."""
        p = np.asarray(xy, dtype=float)
        single = p.ndim == 1
        p = p.reshape(-1, 2)
        rc = np.stack([(self.origin[1] - p[:, 1]) / self.m_per_cell,
                       (p[:, 0] - self.origin[0]) / self.m_per_cell], axis=1)
        return rc[0] if single else rc

    def cell_to_world(self, rc: Any) -> np.ndarray:
        """Cells (N, 2) as ``(row, col)`` -> world points (N, 2) metres (cell centres)."""
        q = np.asarray(rc, dtype=float)
        single = q.ndim == 1
        q = q.reshape(-1, 2)
        xy = np.stack([self.origin[0] + q[:, 1] * self.m_per_cell,
                       self.origin[1] - q[:, 0] * self.m_per_cell], axis=1)
        return xy[0] if single else xy

    @property
    def bounds_m(self) -> tuple[float, float, float, float]:
        """World ``(x_min, x_max, y_min, y_max)`` covered by the map's cells (edges)."""
        rows, cols = self.shape
        m = self.m_per_cell
        return (self.origin[0] - m / 2, self.origin[0] + (cols - 0.5) * m,
                self.origin[1] - (rows - 0.5) * m, self.origin[1] + m / 2)

    # ------------------------------------------------------------------ contents

    @property
    def observed(self) -> np.ndarray:
        """(rows, cols) bool: cells seen by at least one frame."""
        return self._count > 0

    @property
    def count(self) -> np.ndarray:
        """(rows, cols) float32: observations of each cell."""
        return self._count.copy()

    @property
    def grid(self) -> np.ndarray:
        """The map: bool path cells (binary) or float32 mean cost in [0, 1] (cost)."""
        if self.kind == "binary":
            return self._sum > 0
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self._count > 0, self._sum / np.where(self._count > 0, self._count, 1), 0
                            ).astype(np.float32)

    def sample(self, xy: Any) -> tuple[np.ndarray, np.ndarray]:
        """The map at world points, from the nearest cell of each.

        Parameters
        ----------
        xy : (N, 2) array_like
            World points, metres.

        Returns
        -------
        values : (N,) float32
            :attr:`grid`'s value there (1.0 / 0.0 for a binary map; the mean for a cost
            map), 0 where the cell was never observed or lies outside the map.
        seen : (N,) bool
            Whether the cell was observed.
        """
        values, counts = self.sample_counts(xy)
        return values, counts > 0

    def sample_spread(self, xy: Any) -> np.ndarray:
        """(N,) float32: the standard deviation of a cost map's observations at world points
        (weighted like the mean; 0 where unseen, outside the map, or for a binary map).

        Ground whose views disagree (some frames call it path, some not) has a large
        spread; ground every view agrees on has none."""
        rc = np.rint(self.world_to_cell(np.asarray(xy, float).reshape(-1, 2))).astype(np.int64)
        rows, cols = self.shape
        inside = (rc[:, 0] >= 0) & (rc[:, 0] < rows) & (rc[:, 1] >= 0) & (rc[:, 1] < cols)
        out = np.zeros(len(rc), np.float32)
        if self.kind != "cost":
            return out
        r, c = rc[inside, 0], rc[inside, 1]
        cnt = self._count[r, c]
        n = np.where(cnt > 0, cnt, 1)
        mean = self._sum[r, c] / n
        var = np.maximum(self._sumsq[r, c] / n - mean * mean, 0)
        out[inside] = np.where(cnt > 0, np.sqrt(var), 0)
        return out

    def sample_counts(self, xy: Any) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`sample` with the observation count (summed weights) of each cell.

        Returns
        -------
        values : (N,) float32
            As :meth:`sample`.
        counts : (N,) float32
            :attr:`count` there (0 where unseen or outside the map).
        """
        rc = np.rint(self.world_to_cell(np.asarray(xy, float).reshape(-1, 2))).astype(np.int64)
        rows, cols = self.shape
        inside = (rc[:, 0] >= 0) & (rc[:, 0] < rows) & (rc[:, 1] >= 0) & (rc[:, 1] < cols)
        r, c = rc[inside, 0], rc[inside, 1]
        counts = np.zeros(len(rc), np.float32)
        values = np.zeros(len(rc), np.float32)
        cnt = self._count[r, c]
        counts[inside] = cnt
        if self.kind == "binary":
            values[inside] = self._sum[r, c] > 0
        else:
            values[inside] = np.where(cnt > 0, self._sum[r, c] / np.where(cnt > 0, cnt, 1), 0)
        return values, counts

    def to_uint8(self) -> np.ndarray:
        """The map as 8-bit: 255 = path (binary), or the cost scaled to 0..255."""
        g = self.grid
        if g.dtype == bool:
            return g.astype(np.uint8) * 255
        return np.clip(np.round(g * 255.0), 0, 255).astype(np.uint8)

    def to_png(self, path: str | os.PathLike) -> None:
        """Write the map as an 8-bit PNG (atomically), row 0 at the top (+y)."""
        from visnav.image import save_png

        if self.frames == 0:
            raise ValueError("the view map is empty: add at least one frame before writing it")
        save_png(path, self.to_uint8())

    # ------------------------------------------------------------------ building

    def _ensure(self, rows: tuple[float, float], cols: tuple[float, float]) -> None:
        """Grow the map (zero padding, in chunks) to hold the given cell ranges."""
        m = self.m_per_cell
        if self._count.size == 0:
            # First frame: the map starts as the frame's footprint, rounded out to chunks.
            r0, c0 = math.floor(rows[0]) - 1, math.floor(cols[0]) - 1
            self.origin = self.origin + np.array([c0 * m, -r0 * m])
            n_r = math.ceil(rows[1]) + 2 - r0
            n_c = math.ceil(cols[1]) + 2 - c0
            ch = self.chunk_cells
            shape = (ch * math.ceil(n_r / ch), ch * math.ceil(n_c / ch))
            self._sum = np.zeros(shape, np.float32)
            self._sumsq = np.zeros(shape, np.float32)
            self._count = np.zeros(shape, np.float32)
            return
        R, C = self.shape
        ch = self.chunk_cells
        top = max(0, math.ceil((-math.floor(rows[0]) + 1) / ch)) * ch
        left = max(0, math.ceil((-math.floor(cols[0]) + 1) / ch)) * ch
        bottom = max(0, math.ceil((math.ceil(rows[1]) + 2 - R) / ch)) * ch
        right = max(0, math.ceil((math.ceil(cols[1]) + 2 - C) / ch)) * ch
        if top or left or bottom or right:
            pad = ((top, bottom), (left, right))
            self._sum = np.pad(self._sum, pad)
            self._sumsq = np.pad(self._sumsq, pad)
            self._count = np.pad(self._count, pad)
            self.origin = self.origin + np.array([-left * m, top * m])

    def add(self, observation: np.ndarray, pose: Any, weight: np.ndarray | None = None) -> None:
        """Add one frame's path mask (or cost map) seen from ``pose``.

        Parameters
        ----------
        observation : (H, W) bool mask, or float values in [0, 1]
            Image-space data of the camera's size. A cost map (``kind="cost"``) averages
            whatever values it is given (e.g. :func:`visnav.segment.cost_map`, 0 = surely
            path), a mask counting as 0 / 1; a binary map takes float values >= 0.5 as
            path (a probability of path, not a cost). uint8 input is read as 0..255.
        pose : (3,) array_like
            ``(x, y, theta)`` of the robot in the world frame, metres and radians.
        weight : (H, W) float array, optional
            Cost maps only: how much each pixel's value counts (>= 0; default 1
            everywhere). A cell's value is then the weighted mean of its observations and
            :attr:`count` holds the summed weights (see :func:`range_weight`).
        """
        vals = self._values(observation)
        w = None
        if weight is not None:
            if self.kind != "cost":
                raise ValueError("weight is for cost maps only (kind='cost'), got a binary map")
            w = np.asarray(weight, dtype=np.float32)
            if w.shape != self.camera.shape or not np.all(np.isfinite(w)) or np.any(w < 0):
                raise ValueError(f"weight must be finite values >= 0 of shape {self.camera.shape}, "
                                 f"got shape {w.shape}")
        proj = self._project(vals, pose, grow=True, weight=w)
        r0, r1, c0, c1, seen, chunk, wchunk = proj
        # Step 4: OR (binary) or add (cost) into the global map.
        win_sum = self._sum[r0:r1, c0:c1]
        win_cnt = self._count[r0:r1, c0:c1]
        if self.kind == "binary":
            win_sum[seen & (chunk > 0.5)] = 1.0
            win_cnt[seen] += 1.0
        elif wchunk is None:
            v = chunk[seen]
            win_sum[seen] += v
            self._sumsq[r0:r1, c0:c1][seen] += v * v
            win_cnt[seen] += 1.0
        else:
            v, wv = chunk[seen], wchunk[seen]
            win_sum[seen] += v * wv
            self._sumsq[r0:r1, c0:c1][seen] += v * v * wv
            win_cnt[seen] += wv
        self.frames += 1
        m = self.m_per_cell
        (xa, ya), (xb, yb) = self.cell_to_world(np.array([[r1 - 1, c0], [r0, c1 - 1]], float))
        self.dirty_m = (xa - m / 2, xb + m / 2, ya - m / 2, yb + m / 2)

    def disagreement(self, observation: np.ndarray, poses: Any) -> tuple[np.ndarray, np.ndarray]:
        """How far a frame is from the map if it were seen from each of ``poses`` (cost
        maps only; nothing is added).

        The frame is projected as :meth:`add` would and compared with the map's means on
        the cells both cover. A frame placed at the pose it was truly seen from agrees
        with a map built from well-placed frames better than one placed turned or
        shifted, which is what an odometry check can use
        (:meth:`visnav.navigation.Navigator.align_heading`).

        Parameters
        ----------
        observation : (H, W) bool mask, or float values in [0, 1]
        poses : (3,) or (K, 3) array_like
            ``(x, y, theta)`` in the world frame, metres and radians.

        Returns
        -------
        mean_abs : (K,) float ndarray
            Mean absolute difference between the frame's values and the map's means on
            the cells both cover (nan where there are none).
        cells : (K,) int ndarray
            How many cells that is.
        """
        if self.kind != "cost":
            raise ValueError("disagreement needs a cost map (kind='cost'), got a binary map")
        P = np.asarray(poses, dtype=float)
        P = P.reshape(1, -1) if P.ndim == 1 else P
        if P.ndim != 2 or P.shape[1] != 3:
            raise ValueError(f"poses must be a (3,) or (K, 3) array, got shape {np.shape(poses)}")
        out = np.full(len(P), np.nan)
        cells = np.zeros(len(P), np.int64)
        if self.frames == 0:
            return out, cells
        raster = self._raster(self._values(observation))
        for k, pose in enumerate(P):
            proj = self._project(raster, pose, grow=False, weight=None)
            if proj is None:
                continue
            r0, r1, c0, c1, seen, chunk, _ = proj
            cnt = self._count[r0:r1, c0:c1]
            both = seen & (cnt > 0)
            cells[k] = int(np.count_nonzero(both))
            if cells[k]:
                mean = self._sum[r0:r1, c0:c1][both] / cnt[both]
                out[k] = float(np.mean(np.abs(chunk[both] - mean)))
        return out, cells

    def _values(self, observation: np.ndarray) -> np.ndarray:
        """An observation as float32 values in [0, 1] (checked against the camera)."""
        obs = np.asarray(observation)
        if obs.ndim != 2 or obs.shape != self.camera.shape:
            raise ValueError(f"observation must be a ({self.camera.shape[0]}, {self.camera.shape[1]}) "
                             f"mask or cost map matching the camera, got shape {obs.shape}")
        if obs.dtype == bool:
            vals = obs.astype(np.float32)
        elif np.issubdtype(obs.dtype, np.floating):
            if not np.all(np.isfinite(obs)):
                raise ValueError("observation must hold finite values, got a NaN or inf")
            vals = np.clip(obs.astype(np.float32), 0.0, 1.0)
        elif np.issubdtype(obs.dtype, np.integer):
            vals = (obs > 0).astype(np.float32) if obs.max(initial=0) <= 1 else \
                np.clip(obs.astype(np.float32) / 255.0, 0, 1)
        else:
            raise ValueError(f"observation must be bool, integer or float, got dtype {obs.dtype}")
        if self.kind == "binary":
            vals = (vals >= 0.5).astype(np.float32)
        return vals

    def _raster(self, vals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Step 1 (eq 9, Fig 6): perspective correction of a frame's values to a top-down
        raster in metres; ``(values, valid)`` float32."""
        raster = warp_to_ground(vals, self.camera, self.extent_m, self.m_per_cell,
                                interpolation="nearest" if self.kind == "binary" else "linear")
        return np.asarray(raster.data, np.float32), raster.valid.astype(np.float32)

    def _project(self, vals: np.ndarray | tuple[np.ndarray, np.ndarray], pose: Any, *, grow: bool,
                 weight: np.ndarray | None):
        """A frame's values (and weights) in the map's cells: ``(r0, r1, c0, c1, seen,
        values, weights)`` for the window ``[r0:r1, c0:c1]``, growing the map to hold it
        when ``grow`` (else clipped to the map; None when nothing of it is inside).
        ``vals`` is the frame's values, or their :meth:`_raster`."""
        p = np.asarray(pose, dtype=float).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"pose must be three finite numbers (x, y, theta), got {pose!r}")
        data, valid = vals if isinstance(vals, tuple) else self._raster(vals)
        # Step 2: the raster's footprint in the world, so the map can grow to hold it.
        x0, x1, y0, y1 = self.extent_m
        world = transform_points_unchecked(p, np.array([[x0, y0], [x0, y1], [x1, y0], [x1, y1]]))
        c, s = math.cos(p[2]), math.sin(p[2])
        # Cells are addressed at their centres; an outer margin of one cell covers edges.
        rc = self.world_to_cell(world)
        if grow:
            self._ensure((rc[:, 0].min(), rc[:, 0].max()), (rc[:, 1].min(), rc[:, 1].max()))
            rc = self.world_to_cell(world)
        r0 = max(0, math.floor(rc[:, 0].min()) - 1)
        c0 = max(0, math.floor(rc[:, 1].min()) - 1)
        r1 = min(self.shape[0], math.ceil(rc[:, 0].max()) + 2)
        c1 = min(self.shape[1], math.ceil(rc[:, 1].max()) + 2)
        if r1 <= r0 or c1 <= c0:
            return None
        # Step 3 (Fig 7): rotate and shift the raster by the pose into that window. The
        # affine map takes window (col, row) -> world -> robot frame -> raster (col, row).
        m = self.m_per_cell
        ox, oy = self.cell_to_world(np.array([r0, c0], float))
        A = np.array([[m, 0.0, ox], [0.0, -m, oy], [0.0, 0.0, 1.0]])
        Pinv = np.array([[c, s, -(c * p[0] + s * p[1])], [-s, c, s * p[0] - c * p[1]], [0, 0, 1.0]])
        B = np.array([[0.0, -1.0 / m, y1 / m - 0.5], [-1.0 / m, 0.0, x1 / m - 0.5], [0, 0, 1.0]])
        M = (B @ Pinv @ A)[:2]
        size = (c1 - c0, r1 - r0)
        interp = cv2.INTER_NEAREST if self.kind == "binary" else cv2.INTER_LINEAR
        flags = interp | cv2.WARP_INVERSE_MAP
        # A cost cell counts only where its bilinear footprint lies wholly inside the
        # raster, so values at the view's edge are not diluted by the zeros outside it.
        seen = cv2.warpAffine(valid, M, size, flags=flags, borderMode=cv2.BORDER_CONSTANT,
                              borderValue=0) > (0.5 if self.kind == "binary" else 0.999)
        chunk = cv2.warpAffine(data, M, size, flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        wchunk = None
        if weight is not None:
            wr = warp_to_ground(weight, self.camera, self.extent_m, self.m_per_cell, interpolation="linear")
            wchunk = cv2.warpAffine(np.asarray(wr.data, np.float32), M, size, flags=flags,
                                    borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        return r0, r1, c0, c1, seen, chunk, wchunk

    def add_sequence(self, observations: Any, poses: Any) -> "ViewMap":
        """Add every frame of a sequence (masks and poses in step); returns ``self``."""
        P = np.asarray(poses, dtype=float)
        if P.ndim != 2 or P.shape[1] != 3:
            raise ValueError(f"poses must be a (T, 3) array, got shape {P.shape}")
        n = 0
        for i, obs in enumerate(observations):
            if i >= len(P):
                raise ValueError(f"more observations than poses ({len(P)})")
            self.add(obs, P[i])
            n += 1
        if n != len(P):
            raise ValueError(f"got {n} observations for {len(P)} poses")
        return self


# ---------------------------------------------------------------------- rendering

#: Colours (RGB) of :func:`render_map`.
RENDER_COLORS = {
    "path": (255, 255, 255), "seen": (96, 96, 96), "unseen": (24, 24, 24),
    "track": (30, 120, 255), "start": (0, 200, 0), "end": (230, 0, 0),
    "band": (235, 235, 235), "ink": (0, 0, 0), "plan": (255, 140, 0),
}
_BAND_PX = 44       # height of the legend strip under the map
_MIN_WIDTH_PX = 480  # the legend needs this much width
_MARGIN_PX = 10


def scale_bar_length(width_m: float) -> float:
    """The scale bar's length for a map ``width_m`` metres wide: the largest 1-2-5 length
    (..., 0.5, 1, 2, 5, 10, ... m) not over a quarter of the width.

    Parameters
    ----------
    width_m : float
        Width of the drawn map, metres (> 0).

    Returns
    -------
    float
        Metres.
    """
    w = check_positive(width_m, "width_m") / 4.0
    exp = math.floor(math.log10(w))
    best = 10.0 ** exp
    for f in (2.0, 5.0, 10.0):
        if f * 10.0 ** exp <= w * (1 + 1e-9):
            best = f * 10.0 ** exp
    return best


def _metres(v: float) -> str:
    return f"{v:g} m" if v >= 0.01 else f"{v * 1000:g} mm"


def render_map(
    view_map: ViewMap,
    poses: Any,
    *,
    px_per_cell: int | None = None,
    scale_bar_m: float | None = None,
    plan_xy: Any = None,
) -> np.ndarray:
    """An RGB picture of a view map with the track, its start and end, and a scale bar.

    The map keeps the layout of :class:`ViewMap` (x forward at the start points right,
    +y up), cropped to the observed cells and the poses with a 4-cell margin. Cells:
    path white, observed non-path gray (a cost map's mean cost from gray to white),
    never observed dark. The track is a blue line through the poses'
    positions, the start (the world origin when the poses start at ``(0, 0, 0)``) a
    green disc with an arrow along its heading, the end a red disc. A light strip under
    the map holds a black scale bar with its length in metres, the resolution and a
    legend.

    Parameters
    ----------
    view_map : ViewMap
        A map with at least one frame added.
    poses : (T, 3) array_like
        The robot's ``(x, y, theta)`` per frame, metres and radians, in the map's world
        frame; T >= 1.
    px_per_cell : int, optional
        Pixels per map cell (nearest-neighbour enlargement). Default: the smallest
        factor (at most 8) making the picture's longer side at least 480 pixels.
    scale_bar_m : float, optional
        Length of the scale bar, metres. Default :func:`scale_bar_length` of the
        drawn width. The bar spans ``round(scale_bar_m / m_per_cell * px_per_cell)``
        pixels.
    plan_xy : (K, 2) array_like, optional
        A planned path (world metres), drawn as an orange line; the canvas holds it.

    Returns
    -------
    (H, W, 3) uint8 ndarray
        RGB; ``H`` is the drawn map's height plus a 44-pixel legend strip.

    Raises
    ------
    ValueError
        When ``view_map`` is not a non-empty :class:`ViewMap`, ``poses`` is not a finite
        (T, 3) array, or the scale bar would not fit in the picture.
    """
    if not isinstance(view_map, ViewMap):
        raise ValueError(f"view_map must be a ViewMap, got {type(view_map).__name__}")
    if view_map.frames == 0:
        raise ValueError("the view map is empty: add at least one frame before rendering it")
    P = check_array(poses, "poses", (None, 3))
    if len(P) == 0:
        raise ValueError("poses must hold at least one (x, y, theta) row, got shape (0, 3)")
    m = view_map.m_per_cell
    rc = view_map.world_to_cell(P[:, :2])
    plan_rc = None
    if plan_xy is not None:
        plan = check_array(plan_xy, "plan_xy", (None, 2))
        plan_rc = view_map.world_to_cell(plan) if len(plan) else None
    r0, r1, c0, c1 = _canvas_bounds(view_map.observed, rc if plan_rc is None else np.vstack([rc, plan_rc]))
    R, C = r1 - r0, c1 - c0
    if px_per_cell is None:
        k = int(min(8, max(1, math.ceil(480 / max(R, C)))))
    else:
        k = check_int(px_per_cell, "px_per_cell", minimum=1)
    img = _map_picture(view_map, (r0, r1, c0, c1), k)
    # The track, in pixels (cell centres at (i + 0.5) k - 0.5).
    px = np.stack([(rc[:, 1] - c0 + 0.5) * k - 0.5, (rc[:, 0] - r0 + 0.5) * k - 0.5], axis=1)
    if plan_rc is not None and len(plan_rc) > 1:
        ppx = np.stack([(plan_rc[:, 1] - c0 + 0.5) * k - 0.5, (plan_rc[:, 0] - r0 + 0.5) * k - 0.5], axis=1)
        cv2.polylines(img, [np.round(ppx * 16).astype(np.int32).reshape(-1, 1, 2)], False, RENDER_COLORS["plan"],
                      max(2, k // 2 + 1), cv2.LINE_AA, shift=4)
    _draw_track(img, px, P[0, 2], k)
    bar_m = scale_bar_length(img.shape[1] / k * m) if scale_bar_m is None else check_positive(scale_bar_m, "scale_bar_m")
    return np.concatenate([img, _legend(img.shape[1], k, m, bar_m)], axis=0)


def _canvas_bounds(observed: np.ndarray, rc: np.ndarray, pad: int = 4) -> tuple[int, int, int, int]:
    """Cell rows ``r0:r1`` and columns ``c0:c1`` of the canvas: the observed cells and every
    pose (``rc`` (T, 2) fractional cells), with a margin of ``pad`` cells."""
    seen_r, seen_c = np.flatnonzero(observed.any(axis=1)), np.flatnonzero(observed.any(axis=0))
    r0 = min(int(seen_r[0]), math.floor(rc[:, 0].min())) - pad
    r1 = max(int(seen_r[-1]), math.ceil(rc[:, 0].max())) + pad + 1
    c0 = min(int(seen_c[0]), math.floor(rc[:, 1].min())) - pad
    c1 = max(int(seen_c[-1]), math.ceil(rc[:, 1].max())) + pad + 1
    return r0, r1, c0, c1


def _map_picture(view_map: ViewMap, bounds: tuple[int, int, int, int], k: int) -> np.ndarray:
    """(R k, max(C k, 480), 3) uint8: the canvas's cells drawn ``k`` pixels each, unseen
    dark, seen gray to path white (:data:`RENDER_COLORS`), padded right to the legend's width."""
    r0, r1, c0, c1 = bounds
    R, C = r1 - r0, c1 - c0
    rows, cols = view_map.shape
    obs = view_map.observed
    c = RENDER_COLORS
    shade = np.full(obs.shape, -1.0, np.float32)  # -1 unseen, else 0 (seen) .. 1 (path)
    shade[obs] = view_map.grid.astype(np.float32)[obs]
    # The map's cells inside the canvas (the canvas may reach past the map's edges).
    win = np.full((R, C), -1.0, np.float32)
    sr0, sr1, sc0, sc1 = max(r0, 0), min(r1, rows), max(c0, 0), min(c1, cols)
    win[sr0 - r0:sr1 - r0, sc0 - c0:sc1 - c0] = shade[sr0:sr1, sc0:sc1]
    cells = np.empty((R, C, 3), np.uint8)
    cells[:] = c["unseen"]
    seen, path = np.asarray(c["seen"], np.float32), np.asarray(c["path"], np.float32)
    inside = win >= 0
    cells[inside] = np.round(seen + win[inside][:, None] * (path - seen)).astype(np.uint8)
    img = cv2.resize(cells, (C * k, R * k), interpolation=cv2.INTER_NEAREST)
    W = max(C * k, _MIN_WIDTH_PX)
    if W > C * k:
        img = np.concatenate([img, np.full((R * k, W - C * k, 3), c["unseen"], np.uint8)], axis=1)
    return np.ascontiguousarray(img)


def _draw_track(img: np.ndarray, px: np.ndarray, heading0: float, k: int) -> None:
    """Draw the track through pixels ``px`` (T, 2) on ``img`` in place (4 fractional bits),
    with the end dot, the start dot and an arrow along the start heading ``heading0`` (rad)."""
    c = RENDER_COLORS
    fixed = np.round(px * 16).astype(np.int32)
    thick = max(3, k)
    if len(px) > 1:
        cv2.polylines(img, [fixed.reshape(-1, 1, 2)], False, c["track"], thick, cv2.LINE_AA, shift=4)
    radius = max(5, 2 * thick)
    cv2.circle(img, tuple(fixed[-1]), radius * 16, c["end"], -1, cv2.LINE_AA, shift=4)
    cv2.circle(img, tuple(fixed[0]), radius * 16, c["start"], -1, cv2.LINE_AA, shift=4)
    heading = np.array([math.cos(heading0), -math.sin(heading0)]) * 4 * radius
    cv2.arrowedLine(img, tuple(int(v) for v in np.round(px[0])),
                    tuple(int(v) for v in np.round(px[0] + heading)), c["start"], 2, cv2.LINE_AA,
                    tipLength=0.3)


def _legend(W: int, k: int, m: float, bar_m: float) -> np.ndarray:
    """(44, W, 3) uint8 legend strip: a scale bar of ``bar_m`` metres, the resolution and
    the marker key (when it fits); ``ValueError`` when the bar does not fit."""
    c = RENDER_COLORS
    band = np.empty((_BAND_PX, W, 3), np.uint8)
    band[:] = c["band"]
    bar_px = int(round(bar_m / m * k))
    if bar_px < 1 or bar_px > W - 2 * _MARGIN_PX:
        raise ValueError(f"scale_bar_m {bar_m:g} m is {bar_px} pixels at {m:g} m per cell and {k} pixels "
                         f"per cell; it must fit in the {W}-pixel-wide picture")
    font, ink = cv2.FONT_HERSHEY_SIMPLEX, c["ink"]
    x0, y0 = _MARGIN_PX, 8
    band[y0:y0 + 6, x0:x0 + bar_px] = ink
    cv2.putText(band, f"{_metres(bar_m)}  ({_metres(m)}/cell)", (x0, 34), font, 0.45, ink, 1, cv2.LINE_AA)
    x = max(x0 + bar_px + 20, 200)
    if x + 240 <= W:
        cv2.circle(band, (x, 15), 5, c["start"], -1, cv2.LINE_AA)
        cv2.putText(band, "start (origin)", (x + 9, 20), font, 0.45, ink, 1, cv2.LINE_AA)
        cv2.circle(band, (x + 130, 15), 5, c["end"], -1, cv2.LINE_AA)
        cv2.putText(band, "end", (x + 139, 20), font, 0.45, ink, 1, cv2.LINE_AA)
        cv2.line(band, (x + 175, 15), (x + 195, 15), c["track"], 3, cv2.LINE_AA)
        cv2.putText(band, "track", (x + 201, 20), font, 0.45, ink, 1, cv2.LINE_AA)
        cv2.putText(band, "white: path, gray: seen, dark: unseen", (x, 37), font, 0.38, ink, 1, cv2.LINE_AA)
    return band


class WorldGrid:
    """A fixed grid of cells in the world frame, onto which a :class:`ViewMap` is resampled
    for planning.

    Row 0 lies at the largest ``y`` and column 0 at the smallest ``x`` (north-up, as the
    view map), so cell ``(r, c)`` has its centre at ``x = x_min + (c + 0.5) m`` and
    ``y = y_max - (r + 0.5) m``. Unlike the view map the grid does not grow by itself: a
    planner's cells keep their meaning until :meth:`grown` extends the grid on request
    (when the robot nears its edge; see :meth:`growth_to_hold`), which shifts every
    cell by the rows and columns added above and to the left.

    Parameters
    ----------
    extent_m : (x_min, x_max, y_min, y_max)
        World rectangle to cover, metres; the grid may overhang it by less than a cell.
    m_per_cell : float
        Cell size, metres.
    """

    def __init__(self, extent_m: tuple[float, float, float, float], m_per_cell: float):
        x0, x1, y0, y1 = (float(v) for v in extent_m)
        if not all(math.isfinite(v) for v in (x0, x1, y0, y1)) or not (x1 > x0 and y1 > y0):
            raise ValueError(f"extent_m must be finite with x_max > x_min and y_max > y_min, got {extent_m!r}")
        self.m_per_cell = check_positive(m_per_cell, "m_per_cell")
        self.x0, self.y1 = x0, y1
        self.shape = (int(math.ceil((y1 - y0) / self.m_per_cell)), int(math.ceil((x1 - x0) / self.m_per_cell)))

    def grown(self, top: int = 0, bottom: int = 0, left: int = 0, right: int = 0) -> "WorldGrid":
        """This grid extended by rows (above: larger y; below) and columns (left: smaller
        x; right), same cell size; cell ``(r, c)`` of this grid is ``(r + top, c + left)``
        of the new one."""
        counts = [check_int(v, name, minimum=0) for v, name in
                  ((top, "top"), (bottom, "bottom"), (left, "left"), (right, "right"))]
        out = object.__new__(WorldGrid)
        out.m_per_cell = self.m_per_cell
        out.x0 = self.x0 - counts[2] * self.m_per_cell
        out.y1 = self.y1 + counts[0] * self.m_per_cell
        out.shape = (self.shape[0] + counts[0] + counts[1], self.shape[1] + counts[2] + counts[3])
        return out

    def growth_to_hold(self, xy: Any, margin_m: float, step_m: float = 0.0) -> tuple[int, int, int, int]:
        """Rows and columns to add (top, bottom, left, right) so that every point lies at
        least ``margin_m`` inside the grid.

        Parameters
        ----------
        xy : (K, 2) or (2,) array_like
            World points, metres.
        margin_m : float
            Least distance from a point to the grid's edge, metres (>= 0).
        step_m : float, optional
            Grow a side by at least this much once it must grow (>= 0), so a robot
            driving out of the grid makes it grow now and then rather than every step.

        Returns
        -------
        (top, bottom, left, right) : tuple of int
            All zero when the points are already inside with the margin.
        """
        pts = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if not np.isfinite(pts).all():
            raise ValueError("xy must be finite")
        margin = check_positive(margin_m, "margin_m", allow_zero=True)
        step = check_positive(step_m, "step_m", allow_zero=True)
        m = self.m_per_cell
        x1, y0 = self.x0 + self.shape[1] * m, self.y1 - self.shape[0] * m
        need = (pts[:, 1].max() + margin - self.y1, y0 - (pts[:, 1].min() - margin),
                self.x0 - (pts[:, 0].min() - margin), pts[:, 0].max() + margin - x1)
        return tuple(int(math.ceil(max(d, step) / m - 1e-9)) if d > 0 else 0 for d in need)  # type: ignore

    def cell(self, xy: Any) -> tuple[int, int]:
        """The ``(row, col)`` of the cell holding world point ``xy``, clamped to the grid."""
        m = self.m_per_cell
        r = int(math.floor((self.y1 - float(xy[1])) / m))
        c = int(math.floor((float(xy[0]) - self.x0) / m))
        return (min(max(r, 0), self.shape[0] - 1), min(max(c, 0), self.shape[1] - 1))

    def xy(self, cells: Any) -> np.ndarray:
        """World ``(x, y)`` (K, 2) of the centres of cells ``(row, col)`` (K, 2)."""
        cells = np.asarray(cells, float).reshape(-1, 2)
        m = self.m_per_cell
        return np.stack([self.x0 + (cells[:, 1] + 0.5) * m, self.y1 - (cells[:, 0] + 0.5) * m], 1)

    def cells_in(self, rect_m: tuple[float, float, float, float]) -> tuple[slice, slice]:
        """Rows and columns of the cells whose centres may fall in a world rectangle
        ``(x_min, x_max, y_min, y_max)`` (one cell of slack on each side)."""
        x0, x1, y0, y1 = rect_m
        m = self.m_per_cell
        r0 = max(0, int(math.floor((self.y1 - y1) / m)) - 1)
        r1 = min(self.shape[0], int(math.ceil((self.y1 - y0) / m)) + 1)
        c0 = max(0, int(math.floor((x0 - self.x0) / m)) - 1)
        c1 = min(self.shape[1], int(math.ceil((x1 - self.x0) / m)) + 1)
        return slice(r0, max(r0, r1)), slice(c0, max(c0, c1))

    def resample(self, view_map: ViewMap, rows: slice = slice(None), cols: slice = slice(None)
                 ) -> tuple[np.ndarray, np.ndarray]:
        """The view map at the centres of a block of cells (nearest view-map cell).

        Parameters
        ----------
        view_map : ViewMap
        rows, cols : slice
            The block (default: the whole grid).

        Returns
        -------
        values : (R, C) float32
            The map there (1 / 0 for a binary map, the mean for a cost map), 0 where unseen.
        seen : (R, C) bool
            Whether that view-map cell was observed.
        """
        values, counts = self.resample_counts(view_map, rows, cols)
        return values, counts > 0

    def resample_spread(self, view_map: ViewMap, rows: slice = slice(None), cols: slice = slice(None)
                        ) -> np.ndarray:
        """(R, C) float32: :meth:`ViewMap.sample_spread` at the centres of a block of cells."""
        rr, cc = np.meshgrid(np.arange(*rows.indices(self.shape[0])), np.arange(*cols.indices(self.shape[1])),
                             indexing="ij")
        return view_map.sample_spread(self.xy(np.stack([rr.ravel(), cc.ravel()], axis=1))).reshape(rr.shape)

    def resample_counts(self, view_map: ViewMap, rows: slice = slice(None), cols: slice = slice(None)
                        ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`resample` with the view map's observation count (summed weights) per cell:
        ``values`` (R, C) float32 and ``counts`` (R, C) float32 (0 where unseen)."""
        rr, cc = np.meshgrid(np.arange(*rows.indices(self.shape[0])), np.arange(*cols.indices(self.shape[1])),
                             indexing="ij")
        values, counts = view_map.sample_counts(self.xy(np.stack([rr.ravel(), cc.ravel()], axis=1)))
        return values.reshape(rr.shape), counts.reshape(rr.shape)
