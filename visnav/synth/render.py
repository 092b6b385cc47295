"""Rendering one frame from light: ground radiance -> camera -> 8-bit sRGB.

How a frame is made (and why it is fast)
----------------------------------------
1. **Once per (world, lighting, sensor)** the sensor's response to every material is
   integrated over wavelength, ``sum(reflectance x irradiance x sensitivity)``, for each
   of its two reflectance variants, under sun and under sky separately (:func:`material_responses`).
   Cell by cell the ground's linear radiance is then
   ``albedo * (sky_response + sun_visibility * sun_response)`` with the responses mixed
   between the two variants by the ``mix`` texture. The raster and a Gaussian pyramid of
   it (the mip-map that stops far ground from aliasing) are cached on the world.
2. **Once per camera** every pixel below the horizon is back-projected onto the ground
   with :func:`visnav.geometry.ground_homography`, with its footprint on the ground
   (which pyramid level to read).
3. **Per frame** the ground points are moved to the world by the SE(2) pose and the
   pyramid is sampled with ``cv2.remap`` (trilinear between levels), a periodic sub-cell
   detail texture adds albedo grain close to the camera, haze fades distant ground
   toward the horizon sky; pixels above the horizon get a sky gradient and a distant
   tree line (foliage under the same sun and sky, 150 m away through the haze).
4. **The camera**: exposure (auto: mean ground level 0.2), shot and read noise, white
   balance (grey world, fixed for a 5500 K reference, or none), sRGB encoding, optional
   JPEG (in memory, ``cv2.imencode``).

Radiances are in a relative unit in which a white Lambertian surface under irradiance
``E`` has radiance ``E`` (the common factor 1/pi is dropped), and a uniform sky of
irradiance ``E_sky`` has radiance ``E_sky``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Literal

import cv2
import numpy as np

from visnav._checks import check_int, check_positive
from visnav.geometry import Camera, default_camera, ground_homography, horizon_row
from visnav.se2 import relative, transform_points_unchecked
from visnav.synth.lighting import Lighting
from visnav.synth.spectra import MATERIALS, Sensor, linear_to_srgb, planck, reflectance
from visnav.synth.world import World

__all__ = ["Capture", "Frame", "render_frame", "material_responses", "ground_radiance",
           "invariant_angle", "camera_rays", "world_cells"]

_LEVELS = 6  # pyramid levels: 3 cm cells up to ~1 m cells


@dataclass(frozen=True)
class Capture:
    """How the camera turns light into an 8-bit image.

    Attributes
    ----------
    exposure : "auto" or float
        ``"auto"`` scales linear radiance so the mean ground pixel reads 0.2 (of full
        scale); a number is a fixed multiplier on the radiance.
    white_balance : {"grey-world", "fixed", "none"}
        Per-channel gains after noise: grey-world equalises the ground's channel means;
        fixed makes a white surface neutral under a 5500 K Planckian; none keeps raw.
    noise : bool
        Add photon shot noise and read noise.
    full_well_e : float
        Electrons at full scale (sets the shot-noise level: sigma = sqrt(v / full_well)).
    read_noise_e : float
        Read noise, electrons RMS.
    jpeg_quality : int or None
        Re-encode through JPEG at this quality (1..100); None for none.
    """

    exposure: Any = "auto"
    white_balance: Literal["grey-world", "fixed", "none"] = "fixed"
    noise: bool = True
    full_well_e: float = 6000.0
    read_noise_e: float = 6.0
    jpeg_quality: int | None = None

    def __post_init__(self) -> None:
        if not (self.exposure == "auto" or isinstance(self.exposure, (int, float)) and not isinstance(self.exposure, bool)):
            raise ValueError(f"exposure must be 'auto' or a positive number, got {self.exposure!r}")
        if self.exposure != "auto":
            check_positive(self.exposure, "exposure")
        if self.white_balance not in ("grey-world", "fixed", "none"):
            raise ValueError(f"white_balance must be 'grey-world', 'fixed' or 'none', got {self.white_balance!r}")
        check_positive(self.full_well_e, "full_well_e")
        check_positive(self.read_noise_e, "read_noise_e", allow_zero=True)
        if self.jpeg_quality is not None:
            q = check_int(self.jpeg_quality, "jpeg_quality", minimum=1)
            if q > 100:
                raise ValueError(f"jpeg_quality must be within 1..100, got {self.jpeg_quality!r}")

    def describe(self) -> dict:
        """Plain-dict summary for metadata files."""
        return {"exposure": self.exposure, "white_balance": self.white_balance, "noise": self.noise,
                "full_well_e": self.full_well_e, "read_noise_e": self.read_noise_e,
                "jpeg_quality": self.jpeg_quality}


@dataclass(frozen=True, eq=False)
class Frame:
    """One rendered frame with its ground truth.

    Attributes
    ----------
    rgb : (H, W, 3) uint8
        The camera's sRGB image (after noise, white balance and JPEG if any).
    linear : (H, W, 3) float32 or None
        Linear sensor response after exposure, before noise, clipping, white balance,
        sRGB and JPEG (None when not kept). Values are >= 0 and mostly below 1.
    path_mask : (H, W) bool
        Pixels whose ground point lies on the world's path raster (nearest cell).
    shadow_mask : (H, W) bool
        Ground pixels in cast shadow (sun visibility < 0.5); all False without sun.
    ground_mask : (H, W) bool
        Pixels below the horizon (seeing the ground).
    pose : (3,) float64
        Camera (robot) pose in the world: x, y metres, theta radians.
    start_pose : (3,) float64
        The reference pose for :attr:`relative_pose` (the sequence's first pose).
    homography : (3, 3) float64
        Image -> ground (robot frame) homography (:func:`visnav.geometry.ground_homography`).
    camera : Camera
    lighting : Lighting
    sensor : str
        Sensor name.
    exposure : float
        Multiplier applied to radiance.
    wb_gains : (3,) float64
        White-balance gains applied.
    world : World
        The world rendered (shared, not copied), for truth maps
        (:func:`visnav.synth.path_map`).
    """

    rgb: np.ndarray
    linear: np.ndarray | None
    path_mask: np.ndarray
    shadow_mask: np.ndarray
    ground_mask: np.ndarray
    pose: np.ndarray
    start_pose: np.ndarray
    homography: np.ndarray
    camera: Camera
    lighting: Lighting
    sensor: str
    exposure: float
    wb_gains: np.ndarray
    world: World | None = field(default=None, repr=False)

    @property
    def relative_pose(self) -> np.ndarray:
        """(3,) pose in the start pose's frame (x forward, y left of the start)."""
        return relative(self.start_pose, self.pose)


# --------------------------------------------------------------------------- physics


def material_responses(materials: tuple[str, ...], lighting: Lighting, sensor: Sensor) -> np.ndarray:
    """Sensor response of every material variant under the sky and under the sun.

    Parameters
    ----------
    materials : tuple of str
    lighting : Lighting
    sensor : Sensor

    Returns
    -------
    (M, 2, 2, 3) float64
        ``[material, variant, source, channel]`` with source 0 = sky, 1 = sun.
    """
    sky, sun = lighting.sky_spectrum(), lighting.sun_spectrum()
    out = np.zeros((len(materials), 2, 2, 3))
    for i, m in enumerate(materials):
        for v in (0, 1):
            r = reflectance(m, v)
            out[i, v, 0] = sensor.response(r * sky)
            out[i, v, 1] = sensor.response(r * sun)
    return out


def invariant_angle(sensor: Sensor, method: Literal["wien", "fit"] = "wien",
                    temperatures_k: tuple[float, float] = (2500.0, 10000.0)) -> float:
    """Projection angle (degrees, in [0, 180)) at which eq 2 is illuminant-invariant.

    ``log_chroma(rgb, theta) = cos(theta) ln(R/G) + sin(theta) ln(B/G)`` does not change
    with the colour temperature of a Planckian illuminant at this theta.

    Parameters
    ----------
    sensor : Sensor
    method : {"wien", "fit"}
        ``"wien"``: from the peak wavelengths under Wien's approximation, exact for delta
        sensors (``tan(theta) = (1/lg - 1/lr) / (1/lb - 1/lg)``, see
        :func:`visnav.color.angle_from_peaks`). ``"fit"``: numerically, from a grey
        surface's log-chromaticity under Planckians (Planck's law, not Wien's) across
        ``temperatures_k``, seen by the sensor's actual curves (the principal direction
        of the points, rotated by 90 deg); use it for broad-band sensors.

    Returns
    -------
    float
    """
    from visnav.color import angle_from_peaks

    if method == "wien":
        lr, lg, lb = sensor.peaks_nm
        return float(angle_from_peaks(lb, lg, lr))
    if method != "fit":
        raise ValueError(f"method must be 'wien' or 'fit', got {method!r}")
    t0, t1 = (check_positive(t, "temperatures_k") for t in temperatures_k)
    if not t1 > t0:
        raise ValueError(f"temperatures_k must be increasing, got {temperatures_k!r}")
    inv_t = np.linspace(1.0 / t1, 1.0 / t0, 41)
    resp = np.array([sensor.response(planck(1.0 / it)) for it in inv_t])
    chi = np.column_stack([np.log(resp[:, 0] / resp[:, 1]), np.log(resp[:, 2] / resp[:, 1])])
    chi -= chi.mean(axis=0)
    _, _, vt = np.linalg.svd(chi, full_matrices=False)
    e = vt[0]
    return float(math.degrees(math.atan2(e[0], -e[1])) % 180.0)


def _prepared(world: World, lighting: Lighting, sensor: Sensor) -> dict:
    key = ("radiance", lighting, sensor.key)
    cache = world._cache
    if key in cache:
        return cache[key]
    resp = material_responses(world.materials, lighting, sensor).astype(np.float32)
    mat = world.material
    mix = world.mix[..., None]
    sky = resp[mat, 0, 0] * (1 - mix) + resp[mat, 1, 0] * mix
    sun = resp[mat, 0, 1] * (1 - mix) + resp[mat, 1, 1] * mix
    vis = world.sun_visibility(lighting)
    L = (world.albedo[..., None] * (sky + vis[..., None] * sun)).astype(np.float32)
    pyr = [L]
    for _ in range(_LEVELS - 1):
        pyr.append(cv2.pyrDown(pyr[-1]))
    sky_rgb = sensor.response(lighting.sky_spectrum()).astype(np.float32)
    detail_amp = np.array([MATERIALS[m].contrast for m in world.materials], np.float32)
    # Distant tree line: foliage (a darkened grass reflectance) under the sky and a
    # share of the sun (its sunlit and shaded sides averaged), seen through haze.
    leaf = 0.45 * reflectance("grass", 0)
    foliage = sensor.response(leaf * (lighting.sky_spectrum() + 0.4 * lighting.sun_spectrum()))
    t_far = math.exp(-3.0 * _TREELINE_M / lighting.visibility_m)
    horizon = sky_rgb * (1.5 if lighting.has_sun else 1.0 / 1.8)
    trees = (foliage * t_far + horizon * (1 - t_far)).astype(np.float32)
    entry = {"pyramid": pyr, "mean": L.reshape(-1, 3).mean(axis=0), "sky": sky_rgb, "vis": vis,
             "detail_amp": detail_amp, "trees": trees}
    # Keep at most a few lightings per world: the rasters are tens of MB each.
    old = [k for k in cache if isinstance(k, tuple) and k and k[0] == "radiance"]
    for k in old[:-3]:
        del cache[k]
    cache[key] = entry
    return entry


def ground_radiance(world: World, lighting: Lighting, sensor: Sensor) -> np.ndarray:
    """(rows, cols, 3) float32 linear radiance of the world's ground (sensor channels)."""
    return _prepared(world, lighting, sensor)["pyramid"][0]


# --------------------------------------------------------------------------- camera rays


@lru_cache(maxsize=16)
def camera_rays(camera: Camera) -> dict:
    """Where each pixel's ray meets the ground, and what the renderer needs of it (cached).

    Returns
    -------
    dict of (H, W) arrays
        ``ground`` (bool, below the horizon), ``x, y`` (robot-frame ground point, metres;
        0 for sky), ``foot`` (ground footprint of the pixel, metres), ``dist`` (camera to
        ground point, metres), ``elev`` (ray elevation above the horizontal, radians), and
        ``H`` the (3, 3) pixel-to-ground homography.
    """
    H, W = camera.shape
    Hg = ground_homography(camera)
    hz = horizon_row(camera)
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    ground = v > hz + 0.05

    def project(uu: np.ndarray, vv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        w = Hg[2, 0] * uu + Hg[2, 1] * vv + Hg[2, 2]
        w = np.where(np.abs(w) > 1e-12, w, 1e-12)
        return (Hg[0, 0] * uu + Hg[0, 1] * vv + Hg[0, 2]) / w, (Hg[1, 0] * uu + Hg[1, 1] * vv + Hg[1, 2]) / w

    vg = np.where(ground, v, H)  # placeholder rows for sky pixels keep the arithmetic finite
    x, y = project(u, vg)
    # Footprint: ground distance between neighbouring pixel centres (the larger axis).
    vlo = np.maximum(vg - 0.5, hz + 0.02)
    x0, y0 = project(u, vlo)
    x1, y1 = project(u, vg + 0.5)
    fv = np.hypot(x1 - x0, y1 - y0) / np.maximum(vg + 0.5 - vlo, 1e-6)
    xa, ya = project(u - 0.5, vg)
    xb, yb = project(u + 0.5, vg)
    fu = np.hypot(xb - xa, yb - ya)
    foot = np.where(ground, np.maximum(fu, fv), 1e6)
    dist = np.sqrt(x ** 2 + y ** 2 + camera.height_m ** 2)
    # Elevation of each pixel's ray above the horizontal (for the sky gradient).
    p = math.radians(camera.pitch_deg)
    yn = (v - camera.cy) / camera.fy
    xn = (u - camera.cx) / camera.fx
    rz = -math.cos(p) * yn - math.sin(p)
    elev = np.arcsin(np.clip(rz / np.sqrt(1 + xn ** 2 + yn ** 2), -1, 1))
    return {"ground": ground, "x": np.where(ground, x, 0.0), "y": np.where(ground, y, 0.0),
            "foot": foot, "dist": np.where(ground, dist, 1e6), "elev": elev, "H": Hg}


def world_cells(rays: dict, pose: np.ndarray, world: World) -> tuple[np.ndarray, np.ndarray]:
    """Fractional ``(row, col)`` (H, W each) of the world raster cell each pixel sees from ``pose``."""
    XY = transform_points_unchecked(pose, np.stack([rays["x"], rays["y"]], axis=-1))
    X, Y = XY[..., 0], XY[..., 1]
    g = world.grid
    r = (g.extent_m[1] - X) / g.m_per_cell - 0.5
    col = (g.extent_m[3] - Y) / g.m_per_cell - 0.5
    return r, col


_DETAIL_TEXEL_M = 0.006  # detail texture sample spacing, metres (tile: 512 x 6 mm = 3.07 m)


@lru_cache(maxsize=8)
def _detail_tile(seed: int) -> np.ndarray:
    # Periodic band-limited noise (1/f amplitude between ~1.2 cm and ~12 cm), made by
    # filtering white noise in the Fourier domain so the tile wraps seamlessly.
    n = 512
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 17]))
    white = rng.standard_normal((n, n))
    f = np.fft.fftfreq(n)
    k = np.hypot(f[:, None], f[None, :]) / _DETAIL_TEXEL_M  # cycles per metre
    band = np.where((k > 8.0) & (k < 80.0), 1.0 / np.maximum(k, 1e-9), 0.0)
    tile = np.real(np.fft.ifft2(np.fft.fft2(white) * band))
    tile = (tile - tile.mean()) / tile.std()
    out = tile.astype(np.float32)
    out.setflags(write=False)
    return out


@lru_cache(maxsize=16)
def _frame_plan(camera: Camera, m_per_cell: float) -> dict:
    rays = camera_rays(camera)
    ground = rays["ground"]
    foot = rays["foot"]
    level = np.clip(np.log2(np.maximum(foot, 1e-9) / m_per_cell) - 0.5, 0, _LEVELS - 1)
    levels = {}
    for lv in range(_LEVELS):
        w = np.maximum(0.0, 1.0 - np.abs(level - lv)) * ground
        rows = np.nonzero(w.max(axis=1) > 0)[0]
        if len(rows):
            a, b = int(rows[0]), int(rows[-1]) + 1
            levels[lv] = (a, b, np.ascontiguousarray(w[a:b, :, None].astype(np.float32)))
    wd = np.clip(np.log2(m_per_cell / np.maximum(foot, 1e-9)) / np.log2(m_per_cell / _DETAIL_TEXEL_M), 0, 1)
    wd = np.where(ground, wd, 0.0)
    rows = np.nonzero(wd.max(axis=1) > 0)[0]
    detail = (int(rows[0]), int(rows[-1]) + 1, wd[rows[0]:rows[-1] + 1, :, None].astype(np.float32)) \
        if len(rows) else (0, 0, np.zeros((0, camera.width, 1), np.float32))
    return {"levels": levels, "detail": detail, "ground3": ground[..., None]}


_SKY_CACHE: dict = {}
_TREELINE_M = 150.0  # distance of the tree line on the horizon, metres


@lru_cache(maxsize=8)
def _treeline_profile(seed: int) -> tuple[np.ndarray, np.ndarray]:
    # Tree-line height (radians above the horizon) as a periodic function of azimuth:
    # a random Fourier series, clipped so that gaps (open horizon) appear.
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 19]))
    k = np.arange(1, 61)
    amp = rng.normal(0, 1, (2, len(k))) / k ** 0.8
    az = np.linspace(0, 2 * math.pi, 2048, endpoint=False)
    prof = (amp[0] @ np.cos(np.outer(k, az)) + amp[1] @ np.sin(np.outer(k, az)))
    prof = prof / prof.std()
    h = np.radians(np.clip(0.9 + 0.8 * prof, 0.0, None)).astype(np.float32)
    shade = (0.8 + 0.2 * np.tanh(np.roll(prof, 7) - prof)).astype(np.float32)  # crowns lit unevenly
    return h, shade


def _draw_treeline(lin: np.ndarray, rays: dict, camera: Camera, pose: np.ndarray, seed: int,
                   trees: np.ndarray) -> None:
    h, shade = _treeline_profile(seed)
    n = len(h)
    u = np.arange(camera.width, dtype=np.float64)
    az = pose[2] + np.arctan2(camera.cx - u, camera.fx)  # left of the optical axis = larger azimuth
    idx = (np.mod(az, 2 * math.pi) / (2 * math.pi) * n).astype(np.int64) % n
    top = h[idx][None, :]
    sky = ~rays["ground"]
    mask = sky & (rays["elev"] < top)
    if mask.any():
        col = np.broadcast_to(shade[idx][None, :], mask.shape)[mask]
        lin[mask] = trees[None, :] * col[:, None]


def _sky_terms(camera: Camera, lighting: Lighting, sensor_key: tuple,
               sky_rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    # Per (camera, lighting, sensor): haze transmittance t, the airlight term to add to
    # t-attenuated ground radiance, and the sky image for pixels above the horizon.
    key = (camera, lighting, sensor_key)
    hit = _SKY_CACHE.get(key)
    if hit is not None:
        return hit
    elev = np.maximum(camera_rays(camera)["elev"], 0.0)
    if lighting.has_sun:
        grad = 0.7 + 0.8 * np.exp(-np.degrees(elev) / 10.0)
        air = sky_rgb * np.float32(1.5)  # the horizon sky
    else:
        grad = (1.0 + 2.0 * np.sin(elev)) / 1.8
        air = sky_rgb * np.float32(1.0 / 1.8)
    grad = grad.astype(np.float32)[..., None]
    t = _haze(camera, lighting.visibility_m)
    out = (t, (air * (1 - t)).astype(np.float32), (grad * sky_rgb).astype(np.float32))
    if len(_SKY_CACHE) >= 32:
        _SKY_CACHE.pop(next(iter(_SKY_CACHE)))
    _SKY_CACHE[key] = out
    return out


@lru_cache(maxsize=32)
def _haze(camera: Camera, visibility_m: float) -> np.ndarray:
    d = camera_rays(camera)["dist"]
    return np.exp(-3.0 * d / visibility_m).astype(np.float32)[..., None]


# --------------------------------------------------------------------------- frame


def _as_pose(pose: Any, name: str = "pose") -> np.ndarray:
    p = np.asarray(pose, dtype=np.float64)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be a finite (x, y, theta) pose of shape (3,), got {pose!r}")
    return p


def render_frame(world: World, pose: Any, camera: Camera | None = None,
                 lighting: Lighting | None = None, sensor: Sensor | None = None,
                 capture: Capture | None = None, rng: np.random.Generator | int | None = None,
                 start_pose: Any = None, keep_linear: bool = True) -> Frame:
    """Render what the camera at ``pose`` sees of ``world`` under ``lighting``.

    Parameters
    ----------
    world : World
    pose : (3,) array_like
        Robot pose in the world (x, y metres; theta radians, 0 = facing +x).
    camera : Camera, optional
        Defaults to :func:`visnav.geometry.default_camera`.
    lighting : Lighting, optional
        Defaults to ``Lighting.at(12.0, "clear")``.
    sensor : Sensor, optional
        Defaults to ``Sensor.broadband()``.
    capture : Capture, optional
        Exposure, noise, white balance, JPEG; defaults to ``Capture()``.
    rng : numpy Generator or int, optional
        Randomness for the sensor noise (the only random step).
    start_pose : (3,) array_like, optional
        Reference for :attr:`Frame.relative_pose`; defaults to ``pose``.
    keep_linear : bool
        Keep the linear image in :attr:`Frame.linear`.

    Returns
    -------
    Frame
    """
    rng = np.random.default_rng(rng)
    if not isinstance(world, World):
        raise ValueError(f"world must be a World from make_world, got {type(world).__name__}")
    pose = _as_pose(pose)
    start = pose.copy() if start_pose is None else _as_pose(start_pose, "start_pose")
    camera = camera or default_camera()
    lighting = lighting or Lighting.at(12.0, "clear")
    sensor = sensor or Sensor.broadband()
    capture = capture or Capture()

    prep = _prepared(world, lighting, sensor)
    rays = camera_rays(camera)
    ground = rays["ground"]
    r, c = world_cells(rays, pose, world)

    plan = _frame_plan(camera, world.m_per_cell)
    ri = np.floor(r + 0.5).astype(np.int64)
    ci = np.floor(c + 0.5).astype(np.int64)
    rows, cols = world.grid.shape
    inside = ground & (ri >= 0) & (ri < rows) & (ci >= 0) & (ci < cols)
    ri, ci = ri[inside], ci[inside]

    lin = _sample_pyramid(prep, plan, r, c, camera.shape)
    _add_detail(lin, plan, prep, world, pose, rays, inside, ri, ci)
    _add_sky(lin, plan, prep, camera, lighting, sensor, rays, pose, world.seed)

    path_mask = np.zeros(camera.shape, bool)
    path_mask[inside] = world.path[ri, ci]
    shadow_mask = np.zeros(camera.shape, bool)
    if lighting.has_sun:
        shadow_mask[inside] = prep["vis"][ri, ci] < 0.5

    rgb, k, gains, lin_exposed = _capture(lin, ground, sensor, capture, rng)
    return Frame(rgb=rgb, linear=lin_exposed if keep_linear else None, path_mask=path_mask,
                 shadow_mask=shadow_mask, ground_mask=ground.copy(), pose=pose, start_pose=start,
                 homography=rays["H"].copy(), camera=camera, lighting=lighting, sensor=sensor.name,
                 exposure=k, wb_gains=gains, world=world)


def _sample_pyramid(prep: dict, plan: dict, r: np.ndarray, c: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(H, W, 3) float32 linear radiance: trilinear mip-mapped sampling of the radiance
    pyramid at world cells ``(r, c)``, each level only over the band of rows whose
    footprint needs it."""
    lin = np.zeros(shape + (3,), np.float32)
    border = tuple(float(v) for v in prep["mean"])
    for lv, (a, b, w) in plan["levels"].items():
        f = 2.0 ** lv
        mx = ((c[a:b] + 0.5) / f - 0.5).astype(np.float32)
        my = ((r[a:b] + 0.5) / f - 0.5).astype(np.float32)
        samp = cv2.remap(prep["pyramid"][lv], mx, my, cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=border)
        lin[a:b] += w * samp
    return lin


def _add_detail(lin: np.ndarray, plan: dict, prep: dict, world: World, pose: np.ndarray, rays: dict,
                inside: np.ndarray, ri: np.ndarray, ci: np.ndarray) -> None:
    """Sub-cell detail, in place: a periodic fine albedo texture in world coordinates,
    faded out where the pixel footprint grows past the world's cell size (the pyramid
    then carries the texture)."""
    a, b, wd = plan["detail"]
    if b <= a:
        return
    tile = _detail_tile(world.seed)
    n = tile.shape[0]
    XY = transform_points_unchecked(pose, np.stack([rays["x"][a:b], rays["y"][a:b]], axis=-1))
    X, Y = XY[..., 0], XY[..., 1]
    dx = np.mod(-Y / _DETAIL_TEXEL_M, n).astype(np.float32)
    dy = np.mod(-X / _DETAIL_TEXEL_M, n).astype(np.float32)
    det = cv2.remap(tile, dx, dy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    amp = np.zeros(lin.shape[:2], np.float32)
    amp[inside] = prep["detail_amp"][world.material[ri, ci]]
    lin[a:b] *= np.exp(wd[..., 0] * amp[a:b] * det)[..., None]


def _add_sky(lin: np.ndarray, plan: dict, prep: dict, camera: Camera, lighting: Lighting, sensor: Sensor,
             rays: dict, pose: np.ndarray, seed: int) -> None:
    """Sky and haze, in place: the sky illuminant's colour, brighter toward the horizon
    (clear / hazy) or toward the zenith (overcast, CIE overcast sky 1 + 2 sin(elevation));
    distant ground fades into the horizon sky; then the treeline."""
    t, air_term, sky_img = _sky_terms(camera, lighting, sensor.key, prep["sky"])
    lin *= t
    lin += air_term
    np.copyto(lin, sky_img, where=~plan["ground3"])
    _draw_treeline(lin, rays, camera, pose, seed, prep["trees"])


_SRGB_LUT = np.round(linear_to_srgb(np.arange(65536) / 65535.0) * 255.0).astype(np.uint8)


def _capture(lin: np.ndarray, ground: np.ndarray, sensor: Sensor, capture: Capture,
             rng: np.random.Generator) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    sel = (ground if ground.any() else np.ones(ground.shape, bool)).astype(np.uint8)
    if capture.exposure == "auto":
        m = float(np.mean(cv2.mean(lin, sel)[:3]))
        k = 0.2 / m if m > 0 else 1.0
    else:
        k = float(capture.exposure)
    v = lin * np.float32(k)
    exposed = v
    if capture.noise:
        fw = np.float32(capture.full_well_e)
        sd = np.sqrt(np.maximum(v, 0) / fw + np.float32((capture.read_noise_e / capture.full_well_e) ** 2))
        v = v + sd * rng.standard_normal(v.shape, dtype=np.float32)
    v = np.clip(v, 0.0, 1.0)
    if capture.white_balance == "grey-world":
        means = np.array(cv2.mean(v, sel)[:3], dtype=np.float64)
        gains = means[1] / np.maximum(means, 1e-9)
    elif capture.white_balance == "fixed":
        ref = sensor.response(planck(5500.0))
        gains = ref[1] / ref
    else:
        gains = np.ones(3)
    v = np.clip(v * gains.astype(np.float32), 0.0, 1.0)
    rgb = _SRGB_LUT[(v * 65535.0 + 0.5).astype(np.uint16)]
    if capture.jpeg_quality is not None:
        ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                               [cv2.IMWRITE_JPEG_QUALITY, int(capture.jpeg_quality)])
        if not ok:  # pragma: no cover - OpenCV encodes any uint8 RGB image
            raise ValueError("JPEG encoding failed")
        rgb = cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    return np.ascontiguousarray(rgb), k, gains, exposed
