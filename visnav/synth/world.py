"""The synthetic world: a flat ground map with a path, textures, obstacles and shadow casters.

The world is a square of ``size_m`` metres centred on the origin, rasterised on a
:class:`visnav.geometry.GroundGrid` (row 0 at ``x = +size/2``, column 0 at ``y = +size/2``:
the map reads with +x up the page and +y to the left, so a path laid along +x runs up).
World +x is east and +y north (see :mod:`visnav.synth.lighting`).

Rasters (all (rows, cols)):

``material``  uint8 index into :attr:`World.materials`
``albedo``    float32 multiplicative brightness texture (log-normal around 1)
``mix``       float32 0..1 weight of each material's second reflectance variant
``path``      bool: traversable path (obstacles excluded) -- the truth map
``obstacle``  bool: rocks and puddles lying on the path

Shadow casters (trees, poles, buildings) stand beside the path; they are not drawn
(the world is flat ground only), but their shadows are, through
:meth:`World.sun_visibility`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import cv2
import numpy as np

from visnav._checks import check_int, check_positive
from visnav.geometry import GroundGrid
from visnav.synth.lighting import Lighting
from visnav.synth.spectra import MATERIALS, OBSTACLE_MATERIALS, PATH_MATERIALS, VERGE_MATERIALS

__all__ = ["LAYOUTS", "Caster", "World", "make_world", "fractal_noise"]

#: Path layouts understood by :func:`make_world`.
LAYOUTS = ("straight", "curved", "winding", "fork")

Layout = Literal["straight", "curved", "winding", "fork"]

_MARGIN_M = 3.0  # the main path starts and ends this far inside the world's edge
_MIN_TURN_RADIUS_M = 5.0  # tightest bend of a generated centre line (the fork branch: 1/0.02 = 50 m)


@dataclass(frozen=True)
class Caster:
    """Something standing beside the path that casts a shadow on the ground.

    Attributes
    ----------
    kind : {"tree", "pole", "building"}
    x, y : float
        Base centre in the world, metres.
    height_m : float
        Total height (trees: top of the canopy).
    radius_m : float
        Trunk or pole radius; for buildings half the footprint's length.
    canopy_m : float
        Tree canopy radius (trees only); for buildings half the footprint's width.
    angle : float
        Building footprint orientation, radians (buildings only).
    """

    kind: str
    x: float
    y: float
    height_m: float
    radius_m: float
    canopy_m: float = 0.0
    angle: float = 0.0


@dataclass(frozen=True, eq=False)
class World:
    """A generated world (see the module notes for the rasters' meaning).

    Attributes
    ----------
    seed : int
    layout : str
    grid : GroundGrid
        Where each raster cell lies in the world frame.
    materials : tuple of str
        Material names indexed by the ``material`` raster.
    material, albedo, mix, path, obstacle : (rows, cols) arrays
    canopy : (rows, cols) float32
        Fractal field 0..1 used to dapple tree shadows (leaf gaps).
    centreline : (N, 2) float64
        The main path's centre line in the world frame, metres, from start to end.
    branches : tuple of (M, 2) arrays
        Other centre lines (the fork's branch).
    path_width_m : float
        Nominal path width.
    path_material, verge_material : str
    casters : tuple of Caster
    """

    seed: int
    layout: str
    grid: GroundGrid
    materials: tuple[str, ...]
    material: np.ndarray = field(repr=False)
    albedo: np.ndarray = field(repr=False)
    mix: np.ndarray = field(repr=False)
    path: np.ndarray = field(repr=False)
    obstacle: np.ndarray = field(repr=False)
    canopy: np.ndarray = field(repr=False)
    centreline: np.ndarray = field(repr=False)
    branches: tuple = field(repr=False)
    path_width_m: float
    path_material: str
    verge_material: str
    casters: tuple = field(repr=False)
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __getstate__(self) -> dict:
        # Pickle (e.g. to Dask workers) without the cached radiance rasters.
        state = dict(self.__dict__)
        state["_cache"] = {}
        return state

    @property
    def size_m(self) -> float:
        """Side of the square world, metres."""
        return self.grid.extent_m[1] - self.grid.extent_m[0]

    @property
    def m_per_cell(self) -> float:
        """Raster cell size, metres."""
        return self.grid.m_per_cell

    @property
    def path_length_m(self) -> float:
        """Arc length of the main centre line, metres."""
        return float(np.sum(np.hypot(*np.diff(self.centreline, axis=0).T)))

    def sample_path(self, xy_world: np.ndarray) -> np.ndarray:
        """Truth path at world points (N, 2): nearest cell, False outside the world."""
        rc = self.grid.to_cell(np.asarray(xy_world, dtype=np.float64).reshape(-1, 2))
        r = np.floor(rc[:, 0] + 0.5).astype(np.int64)
        c = np.floor(rc[:, 1] + 0.5).astype(np.int64)
        rows, cols = self.grid.shape
        ok = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
        out = np.zeros(len(rc), bool)
        out[ok] = self.path[r[ok], c[ok]]
        return out

    def sun_visibility(self, lighting: Lighting) -> np.ndarray:
        """Fraction of the direct sun reaching each ground cell, 0..1, (rows, cols) float32.

        1 everywhere when ``lighting`` has no direct sun. Cached per sun direction.
        """
        if not lighting.has_sun:
            return np.ones(self.grid.shape, np.float32)
        key = ("sunvis", round(lighting.sun_elevation_deg, 6), round(lighting.sun_azimuth_deg, 6))
        if key not in self._cache:
            old = [k for k in self._cache if isinstance(k, tuple) and k and k[0] == "sunvis"]
            for k in old[:-7]:  # keep the 8 most recent sun directions (7 MB each at 40 m / 3 cm)
                del self._cache[k]
            self._cache[key] = _sun_visibility(self, lighting.sun_elevation_deg, lighting.sun_azimuth_deg)
        return self._cache[key]


# --------------------------------------------------------------------------- noise


def fractal_noise(shape: tuple[int, int], m_per_cell: float, scales_m: tuple[float, ...],
                  rng: np.random.Generator, persistence: float = 0.6) -> np.ndarray:
    """Seeded multi-scale value noise, zero mean and unit standard deviation.

    Each octave is a grid of Gaussian values ``scale`` metres apart, upsampled bicubically;
    octave ``k`` (coarse to fine) has amplitude ``persistence ** k``.

    Returns
    -------
    (rows, cols) float32
    """
    rows, cols = shape
    out = np.zeros(shape, np.float32)
    for k, scale in enumerate(sorted(scales_m, reverse=True)):
        step = max(scale / m_per_cell, 1.0)
        gr = int(math.ceil(rows / step)) + 3
        gc = int(math.ceil(cols / step)) + 3
        g = rng.standard_normal((gr, gc)).astype(np.float32)
        if step <= 1.0:
            layer = g[:rows, :cols]
        else:
            up = cv2.resize(g, (int(round(gc * step)), int(round(gr * step))), interpolation=cv2.INTER_CUBIC)
            o = int(step)
            layer = up[o:o + rows, o:o + cols]
        out += np.float32(persistence ** k) * layer
    out -= out.mean()
    sd = float(out.std())
    return out / np.float32(sd if sd > 0 else 1.0)


# --------------------------------------------------------------------------- layout


def _centrelines(layout: str, size_m: float, rng: np.random.Generator) -> tuple[np.ndarray, list[np.ndarray]]:
    half = size_m / 2.0 - _MARGIN_M
    x = np.arange(-half, half + 1e-9, 0.05)
    branches: list[np.ndarray] = []
    if layout == "straight":
        slope = math.tan(math.radians(rng.uniform(-3.0, 3.0)))
        y = rng.uniform(-0.5, 0.5) + slope * x
    elif layout in ("curved", "fork"):
        amp = rng.uniform(0.08, 0.14) * size_m
        period = rng.uniform(0.7, 1.1) * size_m
        phase = rng.uniform(0, 2 * math.pi)
        # A sinusoid's sharpest bend has curvature amp (2 pi / period)^2: keep its radius
        # >= _MIN_TURN_RADIUS_M, as a robot's path would be.
        amp = min(amp, (period / (2 * math.pi)) ** 2 / _MIN_TURN_RADIUS_M)
        y = amp * (np.sin(2 * math.pi * x / period + phase) - math.sin(2 * math.pi * x[0] / period + phase))
    else:  # winding
        a1, a2 = rng.uniform(0.06, 0.1) * size_m, rng.uniform(0.01, 0.02) * size_m
        p1, p2 = rng.uniform(0.5, 0.8) * size_m, rng.uniform(0.3, 0.45) * size_m
        f1, f2 = rng.uniform(0, 2 * math.pi, 2)
        bend = a1 * (2 * math.pi / p1) ** 2 + a2 * (2 * math.pi / p2) ** 2
        scale = min(1.0, 1.0 / (_MIN_TURN_RADIUS_M * bend))
        y = scale * (a1 * np.sin(2 * math.pi * x / p1 + f1) + a2 * np.sin(2 * math.pi * x / p2 + f2))
        y = y - y[0]
    y = np.clip(y, -half, half)
    main = np.column_stack([x, y])
    if layout == "fork":
        i0 = int(len(x) * rng.uniform(0.35, 0.5))
        d = main[i0 + 1] - main[i0 - 1]
        heading = math.atan2(d[1], d[0]) + rng.choice([-1.0, 1.0]) * math.radians(rng.uniform(28.0, 40.0))
        turn = rng.uniform(-0.02, 0.02)  # curvature, 1/m
        pts = [main[i0]]
        h = heading
        while True:
            p = pts[-1] + 0.05 * np.array([math.cos(h), math.sin(h)])
            if np.any(np.abs(p) > half):
                break
            pts.append(p)
            h += turn * 0.05
        branches.append(np.array(pts))
    return main, branches


def _to_px(grid: GroundGrid, xy: np.ndarray) -> np.ndarray:
    # OpenCV drawing wants (col, row) integer points; 4 fractional bits keep sub-cell accuracy.
    rc = grid.to_cell(xy)
    return np.round(rc[:, ::-1] * 16).astype(np.int32)


def _distance_to_lines(grid: GroundGrid, lines: list[np.ndarray]) -> np.ndarray:
    canvas = np.full(grid.shape, 255, np.uint8)
    for line in lines:
        cv2.polylines(canvas, [_to_px(grid, line)], False, 0, thickness=1, lineType=cv2.LINE_8, shift=4)
    return cv2.distanceTransform(canvas, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * np.float32(grid.m_per_cell)


def _blob(canvas: np.ndarray, grid: GroundGrid, centre: np.ndarray, radius_m: float,
          rng: np.random.Generator, value: int = 1) -> None:
    # An irregular blob: a polygon whose radius wobbles smoothly with angle.
    n = 24
    ang = np.linspace(0, 2 * math.pi, n, endpoint=False)
    k = np.arange(1, 4)
    coef = rng.normal(0, 0.12, (3, 2)) / k[:, None]
    wob = 1 + (coef[:, 0:1] * np.cos(k[:, None] * ang) + coef[:, 1:2] * np.sin(k[:, None] * ang)).sum(0)
    elong = rng.uniform(0.6, 1.0)
    rot = rng.uniform(0, math.pi)
    px = radius_m * wob * np.cos(ang)
    py = radius_m * wob * np.sin(ang) * elong
    pts = np.column_stack([centre[0] + px * math.cos(rot) - py * math.sin(rot),
                           centre[1] + px * math.sin(rot) + py * math.cos(rot)])
    cv2.fillPoly(canvas, [_to_px(grid, pts)], value, lineType=cv2.LINE_8, shift=4)


def _arclength(line: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(line, axis=0).T))])


def _point_at(line: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray]:
    """Point and unit tangent at arc length s along a polyline."""
    sl = _arclength(line)
    s = float(np.clip(s, 0, sl[-1]))
    p = np.array([np.interp(s, sl, line[:, 0]), np.interp(s, sl, line[:, 1])])
    i = int(np.clip(np.searchsorted(sl, s), 1, len(line) - 1))
    t = line[i] - line[i - 1]
    return p, t / max(np.hypot(*t), 1e-12)


def _place_obstacles(material: np.ndarray, path_area: np.ndarray, grid: GroundGrid, main: np.ndarray,
                     sl: np.ndarray, width: float, materials: tuple, per_10m: float,
                     rng: np.random.Generator) -> np.ndarray:
    """Rocks and puddles on the path, never in the first 4 m (where the robot starts).

    Writes their materials into ``material``; returns the (rows, cols) uint8 obstacle map.
    """
    shape = grid.shape
    obstacle = np.zeros(shape, np.uint8)
    n_obst = int(rng.poisson(per_10m * sl[-1] / 10.0))
    for _ in range(n_obst):
        s = rng.uniform(4.0, sl[-1])
        p, t = _point_at(main, s)
        nrm = np.array([-t[1], t[0]])
        is_rock = rng.random() < 0.5
        radius = rng.uniform(0.12, 0.3) if is_rock else rng.uniform(0.25, 0.6)
        p = p + nrm * rng.uniform(-0.3, 0.3) * width
        canvas = np.zeros(shape, np.uint8)
        _blob(canvas, grid, p, radius, rng)
        hit = (canvas > 0) & path_area
        obstacle[hit] = 1
        material[hit] = materials.index("rock" if is_rock else "water")
    return obstacle


def _textures(material: np.ndarray, grid: GroundGrid, materials: tuple,
              rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Albedo at several scales (per-material contrast and grain), chroma mix and canopy."""
    shape, res = grid.shape, grid.m_per_cell
    coarse = fractal_noise(shape, res, (2.0, 0.8, 0.3), rng)
    fine = fractal_noise(shape, res, (0.12, 0.06, max(0.03, 1.5 * res)), rng)
    contrast = np.array([MATERIALS[m].contrast for m in materials], np.float32)[material]
    grain = np.array([MATERIALS[m].grain_m for m in materials], np.float32)[material]
    fine_w = np.clip(0.08 / grain, 0.5, 2.5) / 2.5  # finer-grained materials: more fine texture
    log_alb = contrast * (0.6 * coarse + 0.8 * fine_w * fine)
    albedo = np.exp(log_alb - 0.5 * contrast ** 2).astype(np.float32)
    mixn = fractal_noise(shape, res, (1.5, 0.5, 0.15), rng)
    mix_amt = np.array([MATERIALS[m].mix for m in materials], np.float32)[material]
    mix = np.clip(0.5 + 0.35 * mixn, 0.0, 1.0) * mix_amt
    canopy = np.clip(0.5 + 0.4 * fractal_noise(shape, res, (0.6, 0.25, 0.1), rng), 0.0, 1.0)
    return albedo, mix, canopy


def _place_casters(main: np.ndarray, lines: list, sl: np.ndarray, width: float, per_10m: float,
                   rng: np.random.Generator) -> list[Caster]:
    """Trees, poles and buildings beside the path, their bases clear of every path."""
    casters: list[Caster] = []
    n_cast = int(rng.poisson(per_10m * sl[-1] / 10.0))
    tries = 0
    while len(casters) < n_cast and tries < 20 * max(n_cast, 1):
        tries += 1
        s = rng.uniform(0.0, sl[-1])
        p, t = _point_at(main, s)
        nrm = np.array([-t[1], t[0]]) * rng.choice([-1.0, 1.0])
        u = rng.random()
        if u < 0.55:
            canopy_r = rng.uniform(1.2, 2.8)
            off = 0.5 * width + rng.uniform(1.0, 5.0)
            c = p + nrm * off
            cand = Caster("tree", float(c[0]), float(c[1]), height_m=float(rng.uniform(4.0, 9.0)),
                          radius_m=float(rng.uniform(0.12, 0.3)), canopy_m=float(canopy_r))
            clear = 0.4
        elif u < 0.85:
            off = 0.5 * width + rng.uniform(0.4, 2.0)
            c = p + nrm * off
            cand = Caster("pole", float(c[0]), float(c[1]), height_m=float(rng.uniform(2.5, 6.0)),
                          radius_m=float(rng.uniform(0.04, 0.1)))
            clear = 0.2
        else:
            half_l, half_w = rng.uniform(2.0, 5.0), rng.uniform(1.5, 3.0)
            off = 0.5 * width + half_w + rng.uniform(2.0, 5.0)
            c = p + nrm * off
            cand = Caster("building", float(c[0]), float(c[1]), height_m=float(rng.uniform(3.0, 8.0)),
                          radius_m=float(half_l), canopy_m=float(half_w),
                          angle=float(math.atan2(t[1], t[0]) + rng.normal(0, 0.15)))
            clear = math.hypot(half_l, half_w)
        # Keep the caster's base off every path.
        if np.min(np.hypot(*(np.vstack(lines) - c).T)) < 0.5 * width + clear:
            continue
        casters.append(cand)
    return casters


def make_world(seed: int = 0, layout: Layout = "curved", size_m: float = 40.0,
               m_per_cell: float = 0.03, path_material: str | None = None,
               verge_material: str | None = None, path_width_m: float | None = None,
               obstacles_per_10m: float = 1.0, casters_per_10m: float = 3.0) -> World:
    """Generate a world deterministically from a seed.

    Parameters
    ----------
    seed : int
        Everything random in the world follows from this.
    layout : {"straight", "curved", "winding", "fork"}
        Shape of the path's centre line (which runs roughly along +x, starting
        3 m inside the world's west edge; no bend is tighter than a 5 m radius).
    size_m : float
        Side of the square world, metres (>= 12).
    m_per_cell : float
        Raster resolution, metres (0.01..0.1; 0.02-0.05 is sensible).
    path_material, verge_material : str, optional
        From :data:`~visnav.synth.spectra.PATH_MATERIALS` /
        :data:`~visnav.synth.spectra.VERGE_MATERIALS`; chosen from the seed if omitted.
    path_width_m : float, optional
        Nominal path width; drawn from 1.2..2.0 m if omitted.
    obstacles_per_10m : float
        Rocks and puddles on the path per 10 m of path (none in the first 4 m).
    casters_per_10m : float
        Trees, poles and buildings beside the path per 10 m of path.

    Returns
    -------
    World
    """
    seed = check_int(seed, "seed", minimum=0)
    if layout not in LAYOUTS:
        raise ValueError(f"layout must be one of {', '.join(LAYOUTS)}, got {layout!r}")
    size_m = check_positive(size_m, "size_m")
    if size_m < 12.0:
        raise ValueError(f"size_m must be at least 12 metres, got {size_m!r}")
    res = check_positive(m_per_cell, "m_per_cell")
    if not (0.01 <= res <= 0.1):
        raise ValueError(f"m_per_cell must lie within 0.01..0.1 metres, got {m_per_cell!r}")
    if path_material is not None and path_material not in PATH_MATERIALS:
        raise ValueError(f"path_material must be one of {', '.join(PATH_MATERIALS)}, got {path_material!r}")
    if verge_material is not None and verge_material not in VERGE_MATERIALS:
        raise ValueError(f"verge_material must be one of {', '.join(VERGE_MATERIALS)}, got {verge_material!r}")
    check_positive(obstacles_per_10m, "obstacles_per_10m", allow_zero=True)
    check_positive(casters_per_10m, "casters_per_10m", allow_zero=True)

    ss = np.random.SeedSequence([seed, LAYOUTS.index(layout)])
    r_layout, r_tex, r_obst, r_cast = (np.random.default_rng(s) for s in ss.spawn(4))

    half = size_m / 2.0
    grid = GroundGrid((-half, half, -half, half), res)
    shape = grid.shape
    if shape[0] * shape[1] > 16_000_000:
        raise ValueError(f"size_m / m_per_cell = {size_m:g} / {res:g} makes {shape[0]} x {shape[1]} cells; "
                         "at most 4000 x 4000 are allowed (use larger cells or a smaller world)")

    pm = path_material or str(r_layout.choice(PATH_MATERIALS))
    vm = verge_material or str(r_layout.choice(VERGE_MATERIALS))
    vm2 = str(r_layout.choice([m for m in VERGE_MATERIALS if m != vm]))
    width = float(path_width_m) if path_width_m is not None else float(r_layout.uniform(1.2, 2.0))
    check_positive(width, "path_width_m")

    main, branches = _centrelines(layout, size_m, r_layout)
    lines = [main] + branches

    # Path = within a half width (wobbling at two scales) of any centre line.
    dist = _distance_to_lines(grid, lines)
    wob_lo = fractal_noise(shape, res, (4.0, 2.0), r_tex)
    wob_hi = fractal_noise(shape, res, (0.3, 0.1), r_tex)
    path_area = dist <= (0.5 * width) * (1.0 + 0.08 * wob_lo) + 0.03 * wob_hi

    materials = (pm, vm, vm2) + OBSTACLE_MATERIALS
    material = np.where(path_area, 0, 1).astype(np.uint8)
    patches = fractal_noise(shape, res, (3.0, 1.2, 0.4), r_tex)
    material[(~path_area) & (patches > 1.1)] = 2

    sl = _arclength(main)
    obstacle = _place_obstacles(material, path_area, grid, main, sl, width, materials, obstacles_per_10m, r_obst)
    albedo, mix, canopy = _textures(material, grid, materials, r_tex)
    casters = _place_casters(main, lines, sl, width, casters_per_10m, r_cast)

    path = path_area & (obstacle == 0)
    for a in (material, albedo, mix, path, obstacle, canopy, main):
        a.setflags(write=False)
    return World(seed=seed, layout=layout, grid=grid, materials=materials, material=material,
                 albedo=albedo, mix=mix.astype(np.float32), path=path, obstacle=obstacle.astype(bool),
                 canopy=canopy.astype(np.float32), centreline=main, branches=tuple(branches),
                 path_width_m=width, path_material=pm, verge_material=vm, casters=tuple(casters))


# --------------------------------------------------------------------------- shadows


def _sun_visibility(world: World, elevation_deg: float, azimuth_deg: float) -> np.ndarray:
    grid = world.grid
    shape = grid.shape
    a = math.radians(azimuth_deg)
    d = -np.array([math.cos(a), math.sin(a)])  # shadows fall away from the sun
    cot = 1.0 / math.tan(math.radians(max(elevation_deg, 1.0)))
    max_len = 60.0
    hard = np.zeros(shape, np.uint8)  # opaque shadow (trunks, poles, buildings)
    leafy = np.zeros(shape, np.uint8)   # canopy shadow, dappled below
    px_m = 1.0 / grid.m_per_cell
    for c in world.casters:
        base = np.array([c.x, c.y])
        if c.kind == "pole" or c.kind == "tree":
            top_h = c.height_m if c.kind == "pole" else max(c.height_m - 1.6 * c.canopy_m, 1.0)
            tip = base + d * min(top_h * cot, max_len)
            thick = max(1, int(round(2 * c.radius_m * px_m)))
            pts = _to_px(grid, np.vstack([base, tip]))
            cv2.line(hard, tuple(int(v) for v in pts[0]), tuple(int(v) for v in pts[1]), 255, thickness=thick, lineType=cv2.LINE_AA, shift=4)
        if c.kind == "tree":
            hc = c.height_m - c.canopy_m
            centre = base + d * min(hc * cot, max_len)
            # A sphere's shadow on the ground: an ellipse stretched by 1/sin(elevation)
            # along the shadow direction.
            stretch = min(1.0 / math.sin(math.radians(max(elevation_deg, 1.0))), 6.0)
            ax_major = c.canopy_m * stretch * px_m
            ax_minor = c.canopy_m * px_m
            ctr = grid.to_cell(centre)[::-1]
            # Direction in (col, row) pixel space: col ~ -y, row ~ -x.
            ang = math.degrees(math.atan2(-d[0], -d[1]))
            cv2.ellipse(leafy, ((float(ctr[0]), float(ctr[1])), (2 * ax_major, 2 * ax_minor), ang), 255,
                        thickness=-1, lineType=cv2.LINE_AA)
        if c.kind == "building":
            ca, sa = math.cos(c.angle), math.sin(c.angle)
            L, W = c.radius_m, c.canopy_m
            corners = np.array([[L, W], [L, -W], [-L, -W], [-L, W]])
            foot = np.column_stack([c.x + corners[:, 0] * ca - corners[:, 1] * sa,
                                    c.y + corners[:, 0] * sa + corners[:, 1] * ca])
            moved = foot + d * min(c.height_m * cot, max_len)
            hull = cv2.convexHull(_to_px(grid, np.vstack([foot, moved])).reshape(-1, 1, 2))
            cv2.fillConvexPoly(hard, hull, 255, lineType=cv2.LINE_AA, shift=4)
    # Dappled canopy: leaf gaps let 0..40 % of the sun through.
    leaf = (leafy.astype(np.float32) / 255.0) * (0.6 + 0.4 * world.canopy)
    occl = np.maximum(hard.astype(np.float32) / 255.0, np.clip(leaf, 0, 1))
    # Penumbra: the sun's 0.5 deg disc blurs edges by ~1 cm per metre of caster height;
    # a fixed ~5 cm blur is a fair average for these casters.
    sigma = max(0.05 / grid.m_per_cell, 0.5)
    occl = cv2.GaussianBlur(occl, (0, 0), sigma)
    vis = np.clip(1.0 - occl, 0.0, 1.0).astype(np.float32)
    vis.setflags(write=False)
    return vis
