"""Color models of thesis 4.1: L2 normalisation (eq 1) and log-chromaticity projection (eq 2).

Conventions
-----------
* Input is an RGB array (H, W, 3): uint8 (0..255), uint16 (0..65535) or float in [0, 1].
  uint8 input takes a fast path through 256-entry lookup tables and OpenCV kernels;
  other dtypes take a float32 numpy path that computes the same formulas.
* **Zero-valued channels.** A logarithm or a division by a zero channel is undefined, so
  every channel value is floored at half a quantisation step before use: ``0.5 / 255``
  for uint8, ``0.5 / 65535`` for uint16 and :data:`FLOAT_FLOOR` for float input. Thus a
  black pixel (0, 0, 0) L2-normalises to the neutral (1, 1, 1) / sqrt(3), and its
  log-chromaticity is 0. No function here returns NaN or inf for finite input.
* Angles are in degrees; ``theta_deg = 43.58`` (Li et al., the thesis's choice) is the
  default invariant direction.
* **Names.** :func:`log_chroma` is the float projection of eq 2; :func:`invariant_image`
  is the *invariant image* (that projection, exp and equalised), which the image space
  ``"invariant"`` of :mod:`visnav.features` and :mod:`visnav.motion` means. The detector
  named ``"invariant"`` (:func:`visnav.segment.detect_path`, also ``"thesis"``) is
  another thing: the thesis's colour-invariant path detector (README, "What
  "invariant" names").

References
----------
.. [1] Finlayson, Hordley, Lu, Drew, "On the removal of shadows from images", PAMI 2006.
.. [2] Finlayson, Drew, Lu, "Entropy minimization for shadow removal", IJCV 2009.
.. [3] Maddern et al., "Illumination invariant imaging: applications in robust
       vision-based localisation, mapping and classification for autonomous vehicles",
       ICRA Workshop 2014.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import cv2
import numpy as np

from visnav import thesis as _thesis
from visnav._checks import check_int, check_rgb
from visnav._color_tables import FLOORED_U8, SQUARED_U8, chroma_tables

# The compiled kernels (visnav._color_kernels) are imported on first use, so importing
# this module loads no compiler.

__all__ = [
    "THESIS_THETA_DEG",
    "FLOAT_FLOOR",
    "AngleEstimate",
    "alpha_from_angle",
    "alpha_from_peaks",
    "angle_from_alpha",
    "angle_from_peaks",
    "calibrate_angle",
    "measurable_chroma",
    "robust_log_chroma",
    "noise_level",
    "equalize",
    "EQUALIZE_LEVELS",
    "ColorStage",
    "color_stage",
    "grayscale",
    "invariant_image",
    "l2_normalize",
    "log_chroma",
    "log_chroma_coordinates",
]

#: The projection direction the thesis uses (degrees), after Li et al.
THESIS_THETA_DEG = _thesis.value("theta_deg")

#: Floor applied to float channel values before division or logarithm.
FLOAT_FLOOR = 0.5 / 255.0

#: Levels the log-chroma projection is quantised to before histogram equalisation.
EQUALIZE_LEVELS = 4096

# BT.601 luma weights, as MATLAB's rgb2gray and OpenCV's RGB2GRAY use.
_LUMA = np.array([0.299, 0.587, 0.114], dtype=np.float32)



def _floored_float(rgb: np.ndarray) -> np.ndarray:
    """Channels as float32 in (0, 1], floored at half a quantisation step."""
    if rgb.dtype == np.uint8:
        return np.maximum(rgb.astype(np.float32), 0.5) / 255.0
    if rgb.dtype == np.uint16:
        return np.maximum(rgb.astype(np.float32), 0.5) / 65535.0
    if np.issubdtype(rgb.dtype, np.integer):
        raise ValueError(f"rgb integer input must be uint8 or uint16, got {rgb.dtype}")
    f = rgb.astype(np.float32, copy=False)
    if not np.all(np.isfinite(f)):
        raise ValueError("rgb holds NaN or infinite values")
    lo, hi = float(f.min()), float(f.max())
    if lo < 0.0 or hi > 1.0:
        raise ValueError(f"rgb float input must lie in [0, 1], got values from {lo:.4g} to {hi:.4g}")
    return np.maximum(f, np.float32(FLOAT_FLOOR))


def grayscale(rgb: np.ndarray) -> np.ndarray:
    """Luma of an RGB image (BT.601 weights), the thesis's "grayscale intensity image".

    Parameters
    ----------
    rgb : (H, W, 3) array_like, uint8, uint16 or float in [0, 1]

    Returns
    -------
    gray : (H, W) float32 ndarray in [0, 1]
    """
    arr = check_rgb(rgb, "rgb")
    if arr.dtype == np.uint8:
        out = cv2.transform(arr.astype(np.float32), (_LUMA / 255.0).reshape(1, 3))
        return out.reshape(arr.shape[:2])
    f = _floored_float(arr) if arr.dtype != np.uint8 else arr
    return (f @ _LUMA).astype(np.float32)


def l2_normalize(rgb: np.ndarray) -> np.ndarray:
    """Divide each pixel's (r, g, b) by its Euclidean norm (thesis eq 1).

    Every pixel then has unit "intensity" in the L2 sense; a uniform scaling of the
    light (shadow of the same colour temperature, exposure) leaves the output unchanged.

    Parameters
    ----------
    rgb : (H, W, 3) array_like, uint8, uint16 or float in [0, 1]

    Returns
    -------
    normalized : (H, W, 3) float32 ndarray, each pixel of unit L2 norm, values in (0, 1].
        Zero channels are floored first (see the module notes): black maps to
        (1, 1, 1) / sqrt(3).
    """
    arr = check_rgb(rgb, "rgb")
    if arr.dtype == np.uint8:
        from visnav._color_kernels import l2_u8

        out = np.empty(arr.shape, np.float32)
        l2_u8(np.ascontiguousarray(arr), FLOORED_U8, SQUARED_U8, out)
        return out
    f = _floored_float(arr)
    sq = cv2.multiply(f, f)
    norm = cv2.sqrt(cv2.transform(sq, np.ones((1, 3), np.float32)))
    inv = cv2.divide(1.0, norm)
    return cv2.multiply(f, cv2.merge([inv, inv, inv]))


def log_chroma_coordinates(rgb: np.ndarray) -> np.ndarray:
    """Per-pixel log-chromaticities (ln(r/g), ln(b/g)), zero channels floored.

    Returns
    -------
    chi : (H, W, 2) float32 ndarray
    """
    arr = check_rgb(rgb, "rgb")
    f = np.log(_floored_float(arr))
    return np.stack([f[..., 0] - f[..., 1], f[..., 2] - f[..., 1]], axis=-1).astype(np.float32)


def _projection_weights(theta_deg: float) -> tuple[float, float]:
    t = float(theta_deg)
    if not math.isfinite(t):
        raise ValueError(f"theta_deg must be a finite angle in degrees, got {theta_deg!r}")
    r = math.radians(t)
    return math.cos(r), math.sin(r)


def log_chroma(rgb: np.ndarray, theta_deg: float = THESIS_THETA_DEG) -> np.ndarray:
    """The log-chromaticity projection of thesis eq 2.

    ``inv = cos(theta) ln(r / g) + sin(theta) ln(b / g)``. Under Planckian light seen by
    narrow-band sensors a surface's (ln r/g, ln b/g) moves along one direction as the
    colour temperature changes; projecting orthogonally to it (at the right theta)
    removes the illuminant, and with it most of a cast shadow.

    Parameters
    ----------
    rgb : (H, W, 3) array_like, uint8, uint16 or float in [0, 1]
    theta_deg : float
        Projection direction in degrees (default 43.58, the thesis's value).

    Returns
    -------
    inv : (H, W) float32 ndarray
        Finite everywhere (zero channels floored; see the module notes). For uint8 input
        the values lie within +-(|cos| + |sin|) ln(510).
    """
    arr = check_rgb(rgb, "rgb")
    c, s = _projection_weights(theta_deg)
    if arr.dtype == np.uint8:
        # inv = c ln r + s ln b - (c + s) ln g: one table per channel, then a channel sum.
        lut = np.stack(chroma_tables(c, s), axis=-1)
        per_channel = cv2.LUT(arr, lut.reshape(1, 256, 3))
        return cv2.transform(per_channel, np.ones((1, 3), np.float32)).reshape(arr.shape[:2])
    f = np.log(_floored_float(arr))
    return (c * (f[..., 0] - f[..., 1]) + s * (f[..., 2] - f[..., 1])).astype(np.float32)


@dataclass(frozen=True)
class ColorStage:
    """Every color model of one frame, as :func:`color_stage` returns them.

    Attributes
    ----------
    l2 : (H, W, 3) float32 ndarray
        :func:`l2_normalize` of the frame.
    chroma : (H, W) float32 ndarray
        :func:`log_chroma` of the frame (the raw projection, eq 2).
    invariant : (H, W) uint8 ndarray
        :func:`invariant_image` of the frame.
    theta_deg : float
        The projection direction used.
    """

    l2: np.ndarray
    chroma: np.ndarray
    invariant: np.ndarray
    theta_deg: float
    _scratch: np.ndarray | None = field(default=None, repr=False, compare=False)


def _run_stage_u8(arr: np.ndarray, theta_deg: float, want_l2: bool, out: "ColorStage | None" = None):
    from visnav._color_kernels import chroma_u8, equalize_range, l2_u8

    arr = np.ascontiguousarray(arr)
    rows, cols = arr.shape[:2]
    ln_r, ln_g, ln_b = chroma_tables(*_projection_weights(theta_deg))
    reuse = out is not None and out.chroma.shape == (rows, cols)
    l2 = None
    if want_l2:
        l2 = out.l2 if reuse else np.empty((rows, cols, 3), np.float32)
        l2_u8(arr, FLOORED_U8, SQUARED_U8, l2)
    inv = out.chroma if reuse else np.empty((rows, cols), np.float32)
    lo, hi = chroma_u8(arr, ln_r, ln_g, ln_b, inv)
    lo, hi = float(lo), float(hi)
    eq = out.invariant if reuse else np.empty((rows, cols), np.uint8)
    if hi - lo > 1e-6:
        scratch = _scratch(out if reuse else None, (rows, cols))
        equalize_range(inv, lo, hi, EQUALIZE_LEVELS, scratch, eq)
    else:
        eq[:] = 0
    return l2, inv, eq


def _scratch(out: "ColorStage | None", shape: tuple[int, int]) -> np.ndarray:
    """The (H, W) uint16 quantisation buffer of the equalisation: the one kept with a
    reused result (so a video loop allocates nothing per frame), else a new one."""
    if out is None:
        return np.empty(shape, np.uint16)
    buf = out._scratch
    if buf is None or buf.shape != shape:
        buf = np.empty(shape, np.uint16)
        object.__setattr__(out, "_scratch", buf)
    return buf


def color_stage(rgb: np.ndarray, theta_deg: float = THESIS_THETA_DEG,
                out: ColorStage | None = None) -> ColorStage:
    """The whole color stage of thesis 4.1 for one frame: L2, log-chroma, invariant image.

    For uint8 input this runs compiled loops over the frame (lookup tables over the 256
    levels), which give the same values as calling :func:`l2_normalize`,
    :func:`log_chroma` and :func:`invariant_image` separately.

    Parameters
    ----------
    rgb : (H, W, 3) array_like, uint8, uint16 or float in [0, 1]
    theta_deg : float
        Projection direction in degrees.
    out : ColorStage, optional
        The result for a previous frame of the same size: its arrays are overwritten
        and returned (uint8 input only), which saves allocating about 1.4 MB per frame in
        a video loop. Ignored when the size differs.

    Returns
    -------
    ColorStage
    """
    arr = check_rgb(rgb, "rgb")
    if arr.dtype == np.uint8:
        l2, inv, eq = _run_stage_u8(arr, theta_deg, True, out)
        kept = out._scratch if out is not None and out.chroma.shape == inv.shape else None
        return ColorStage(l2, inv, eq, float(theta_deg), kept)
    return ColorStage(l2_normalize(arr), log_chroma(arr, theta_deg), invariant_image(arr, theta_deg),
                      float(theta_deg))


def invariant_image(rgb: np.ndarray, theta_deg: float = THESIS_THETA_DEG) -> np.ndarray:
    """The thesis's viewable invariant image: exp of eq 2, then histogram equalisation.

    Histogram equalisation depends only on the order of the values, and ``exp`` keeps
    that order, so the exponential needs no computing: the projection itself is
    quantised to :data:`EQUALIZE_LEVELS` levels between its minimum and maximum in the
    frame and equalised to 0..255 with OpenCV's rule. (Quantising the exponential
    linearly to 256 levels instead, as a literal reading would, lets the few brightest
    outliers take most of the range and leaves a near-binary image.) Equal invariant
    values within a frame always give equal output values.

    Parameters
    ----------
    rgb : (H, W, 3) array_like, uint8, uint16 or float in [0, 1]
    theta_deg : float
        Projection direction in degrees.

    Returns
    -------
    image : (H, W) uint8 ndarray
        A constant frame (every pixel the same invariant) gives all zeros.
    """
    arr = check_rgb(rgb, "rgb")
    if arr.dtype == np.uint8:
        return _run_stage_u8(arr, theta_deg, False)[2]
    return equalize(log_chroma(arr, theta_deg))


def equalize(values: np.ndarray, levels: int | None = None) -> np.ndarray:
    """Histogram-equalise a float image to uint8 over ``levels`` linear bins of its range.

    Parameters
    ----------
    values : (H, W) float ndarray, finite
    levels : int, optional
        Quantisation levels between the minimum and the maximum (default
        :data:`EQUALIZE_LEVELS`).

    Returns
    -------
    (H, W) uint8 ndarray; all zeros for a constant image.
    """
    v = np.asarray(values, dtype=np.float64)
    n = EQUALIZE_LEVELS if levels is None else check_int(levels, "levels", minimum=2)
    if not np.all(np.isfinite(v)):
        raise ValueError("values to equalise must be finite, got NaN or inf")
    lo, hi = float(v.min()), float(v.max())
    if hi - lo <= 1e-6:
        return np.zeros(v.shape, np.uint8)
    q = np.clip(((v - lo) * ((n - 1) / (hi - lo)) + 0.5).astype(np.int64), 0, n - 1)
    hist = np.bincount(q.ravel(), minlength=n)
    from visnav._color_kernels import equalization_lut

    return equalization_lut(hist, q.size)[q]


# ----------------------------------------------------------------------------------------
# The invariant direction from sensor peaks, Maddern's alpha, and from data.


def alpha_from_angle(theta_deg: float) -> float:
    """Maddern et al.'s alpha for a projection angle: ``tan(theta) = alpha / (1 - alpha)``.

    Maddern's invariant ``ln G - alpha ln B - (1 - alpha) ln R`` equals eq 2 up to the
    factor ``-(cos + sin)``, so ``alpha = sin / (sin + cos)``. The thesis's 43.58 deg is
    alpha = 0.4876.
    """
    c, s = _projection_weights(theta_deg)
    if abs(s + c) < 1e-12:
        raise ValueError(f"theta_deg = {theta_deg} has no finite alpha (sin + cos = 0)")
    return s / (s + c)


def angle_from_alpha(alpha: float) -> float:
    """Projection angle in degrees, in [0, 180), from Maddern's alpha (inverse of
    :func:`alpha_from_angle`)."""
    a = float(alpha)
    if not math.isfinite(a):
        raise ValueError(f"alpha must be finite, got {alpha!r}")
    return math.degrees(math.atan2(a, 1.0 - a)) % 180.0


def alpha_from_peaks(lambda_b: float, lambda_g: float, lambda_r: float) -> float:
    """Maddern's alpha from the sensors' peak wavelengths: ``1/lg = a/lb + (1-a)/lr``."""
    lb, lg, lr = (float(v) for v in (lambda_b, lambda_g, lambda_r))
    if not (0 < lb < lg < lr):
        raise ValueError(
            "peak wavelengths must satisfy 0 < lambda_b < lambda_g < lambda_r, "
            f"got {lambda_b}, {lambda_g}, {lambda_r}"
        )
    return (1.0 / lg - 1.0 / lr) / (1.0 / lb - 1.0 / lr)


def angle_from_peaks(lambda_b: float, lambda_g: float, lambda_r: float) -> float:
    """Invariant direction (degrees) for narrow-band sensors peaking at the given
    wavelengths (any one unit, e.g. nm), under the Wien approximation to Planck's law.

    With delta sensors the log-chromaticity of a surface under a Planckian of
    temperature T is ``const - (c2 / T) (1/lr - 1/lg, 1/lb - 1/lg)``; eq 2 is invariant
    when (cos, sin) is orthogonal to that direction:
    ``tan(theta) = (1/lg - 1/lr) / (1/lb - 1/lg)``.
    """
    return angle_from_alpha(alpha_from_peaks(lambda_b, lambda_g, lambda_r))


@dataclass(frozen=True)
class AngleEstimate:
    """An invariant direction estimated from data.

    Attributes
    ----------
    theta_deg : float
        The estimate, in [0, 180) degrees.
    std_deg : float
        Bootstrap standard deviation of the estimate (degrees): the confidence measure;
        small is confident.
    confidence : float
        0..1: how distinct the optimum is (entropy: depth of the minimum relative to the
        curve's range; shadow: 1 - spread of the lit-to-shadow shifts relative to their
        length).
    method : str
        ``"entropy"`` or ``"shadow"``.
    angles_deg, scores : ndarray
        The searched angles and the criterion at each (entropy in bits); empty for
        ``"shadow"``.
    """

    theta_deg: float
    std_deg: float
    confidence: float
    method: str
    angles_deg: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    scores: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)


def _as_pixels(images_or_pixels) -> np.ndarray:
    """Stack RGB images or (N, 3) pixel arrays into one (N, 3) float32 array in (0, 1]."""
    items = images_or_pixels
    if isinstance(items, np.ndarray):
        items = [items]
    chunks = []
    for i, item in enumerate(items):
        a = np.asarray(item)
        if a.ndim == 2 and a.shape[1] == 3:
            a = a.reshape(-1, 1, 3)
        a = check_rgb(a, f"images_or_pixels[{i}]")
        chunks.append(_floored_float(a).reshape(-1, 3))
    if not chunks:
        raise ValueError("images_or_pixels is empty; give at least one RGB image or (N, 3) pixel array")
    return np.concatenate(chunks, axis=0)


def _entropy_curve(chi: np.ndarray, angles_deg: np.ndarray) -> np.ndarray:
    """Shannon entropy (bits) of the 1-D projection at each angle, Scott's-rule bins on the
    middle 90% of the data (Finlayson, Drew & Lu 2009)."""
    rad = np.radians(angles_deg)
    proj = chi @ np.stack([np.cos(rad), np.sin(rad)])  # (N, A)
    lo, hi = np.percentile(proj, [5, 95], axis=0)
    out = np.empty(len(angles_deg))
    n = proj.shape[0]
    for j in range(len(angles_deg)):
        x = proj[:, j]
        x = x[(x >= lo[j]) & (x <= hi[j])]
        sd = x.std()
        if sd <= 0 or x.size < 2:
            out[j] = 0.0
            continue
        width = 3.5 * sd * n ** (-1.0 / 3.0)
        bins = max(1, int(math.ceil((hi[j] - lo[j]) / width)))
        counts = np.bincount(np.minimum(((x - lo[j]) / width).astype(np.int64), bins - 1), minlength=bins)
        p = counts[counts > 0] / x.size
        out[j] = float(-(p * np.log2(p)).sum())
    return out


def calibrate_angle(
    images_or_pixels,
    *,
    method: str = "entropy",
    shadow_pixels=None,
    step_deg: float = 1.0,
    max_pixels: int = 20000,
    n_bootstrap: int = 20,
    rng=None,
) -> AngleEstimate:
    """Estimate the invariant direction theta (degrees) from data.

    Parameters
    ----------
    images_or_pixels : (H, W, 3) array, (N, 3) array, or a sequence of these
        RGB data (uint8, uint16 or float in [0, 1]). For ``method="shadow"`` these are the
        pixels of surfaces in direct light.
    method : {"entropy", "shadow"}
        ``"entropy"``: the angle whose projection has the least entropy (Finlayson, Drew &
        Lu 2009): a shadow-free projection collapses each surface to one value.
        ``"shadow"``: from the same surfaces lit and in shadow: the mean log-chromaticity
        shift from lit to shadow is the illuminant direction; theta is orthogonal to it.
    shadow_pixels : array or sequence, optional
        Required for ``"shadow"``: the same surfaces in shadow.
    step_deg : float
        Angle grid step for ``"entropy"``.
    max_pixels : int
        Pixels used (a seeded random subset when there are more).
    n_bootstrap : int
        Bootstrap resamples for ``std_deg`` (0 disables it: std_deg = 0).
    rng : {numpy.random.Generator, int, None}
        Source of the subset and bootstrap draws.

    Returns
    -------
    AngleEstimate
    """
    rng = np.random.default_rng(rng)
    max_pixels = check_int(max_pixels, "max_pixels", minimum=10)
    n_bootstrap = check_int(n_bootstrap, "n_bootstrap", minimum=0)
    if method not in ("entropy", "shadow"):
        raise ValueError(f"method must be 'entropy' or 'shadow', got {method!r}")
    chi = _chromaticity_sample(images_or_pixels, max_pixels, rng)
    if method == "shadow":
        if shadow_pixels is None:
            raise ValueError("method='shadow' needs shadow_pixels: the same surfaces in shadow")
        return _calibrate_shadow(chi, _chromaticity_sample(shadow_pixels, max_pixels, rng), n_bootstrap, rng)
    step = float(step_deg)
    if not (0 < step <= 45):
        raise ValueError(f"step_deg must be in (0, 45], got {step_deg!r}")
    return _calibrate_entropy(chi, np.arange(0.0, 180.0, step), n_bootstrap, rng)


def _chromaticity_sample(images_or_pixels, max_pixels: int, rng: np.random.Generator) -> np.ndarray:
    """(N, 2) float64 ``(ln R/G, ln B/G)`` of at most ``max_pixels`` pixels drawn without
    replacement (all of them when there are fewer)."""
    px = _as_pixels(images_or_pixels)
    if px.shape[0] > max_pixels:
        px = px[rng.choice(px.shape[0], max_pixels, replace=False)]
    lp = np.log(px)
    return np.stack([lp[:, 0] - lp[:, 1], lp[:, 2] - lp[:, 1]], axis=1).astype(np.float64)


def _shadow_angle(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Invariant angle (degrees) orthogonal to the mean shift from lit ``a`` to shadowed
    ``b`` chromaticities, and the confidence ``1 - spread / shift`` (floored at 0)."""
    d = b.mean(axis=0) - a.mean(axis=0)
    length = float(np.hypot(*d))
    if length < 1e-9:
        raise ValueError("lit and shadow pixels have the same mean log-chromaticity; "
                         "no illuminant direction can be found")
    # The invariant direction is orthogonal to the illuminant shift d.
    theta = math.degrees(math.atan2(d[0], -d[1])) % 180.0
    spread = float(np.hypot(*(a.std(axis=0) / math.sqrt(len(a)) + b.std(axis=0) / math.sqrt(len(b)))))
    return theta, max(0.0, 1.0 - spread / length)


def _calibrate_shadow(chi: np.ndarray, chi_s: np.ndarray, n_bootstrap: int,
                      rng: np.random.Generator) -> AngleEstimate:
    """:func:`calibrate_angle` by ``method="shadow"``, with its bootstrap spread."""
    theta, conf = _shadow_angle(chi, chi_s)
    boots = []
    for _ in range(n_bootstrap):
        ia = rng.integers(0, len(chi), len(chi))
        # Equal-length sets are taken as pairs (pixel i lit and in shadow): resample pairs.
        ib = ia if len(chi_s) == len(chi) else rng.integers(0, len(chi_s), len(chi_s))
        boots.append(_shadow_angle(chi[ia], chi_s[ib])[0])
    return AngleEstimate(theta, _circular_std_deg(boots, theta), conf, "shadow")


def _calibrate_entropy(chi: np.ndarray, angles: np.ndarray, n_bootstrap: int,
                       rng: np.random.Generator) -> AngleEstimate:
    """:func:`calibrate_angle` by ``method="entropy"`` over ``angles``, with its bootstrap spread."""

    def best(c: np.ndarray) -> tuple[float, np.ndarray]:
        h = _entropy_curve(c, angles)
        return float(angles[int(np.argmin(h))]), h

    theta, curve = best(chi)
    span = float(curve.max() - curve.min())
    conf = 0.0 if span <= 0 else float((np.median(curve) - curve.min()) / span)
    boots = [best(chi[rng.integers(0, len(chi), len(chi))])[0] for _ in range(n_bootstrap)]
    return AngleEstimate(theta, _circular_std_deg(boots, theta), conf, "entropy", angles, curve)


def _circular_std_deg(samples: Sequence[float], centre: float) -> float:
    """Std of angles defined modulo 180 degrees, measured around ``centre``."""
    if len(samples) == 0:
        return 0.0
    d = (np.asarray(samples, dtype=float) - centre + 90.0) % 180.0 - 90.0
    return float(np.sqrt(np.mean(d**2)))


# ----------------------------------------------------------------------------------------
# An invariant for real cameras: chroma only where it is measurable, smoothed before the
# projection.


def measurable_chroma(rgb: np.ndarray, dark: float = 0.04, saturated: float = 0.98) -> np.ndarray:
    """Pixels whose chromaticity a camera measures: no channel dark or clipped.

    A channel near 0 makes ``ln(r / g)`` a ratio of noise (and of JPEG rounding); a
    channel at full scale has lost its true value. Either way the pixel's
    log-chromaticity says nothing about the surface.

    Parameters
    ----------
    rgb : (H, W, 3) array_like, uint8, uint16 or float in [0, 1]
    dark : float
        Least channel value, as a fraction of full scale, in [0, 1).
    saturated : float
        Greatest channel value, as a fraction of full scale, in (dark, 1].

    Returns
    -------
    (H, W) bool ndarray
        True where every channel lies within ``[dark, saturated]``.
    """
    arr = check_rgb(rgb, "rgb")
    dark, saturated = float(dark), float(saturated)
    if not (0.0 <= dark < saturated <= 1.0):
        raise ValueError(f"need 0 <= dark < saturated <= 1, got dark={dark!r}, saturated={saturated!r}")
    if arr.dtype == np.uint8:
        lo, hi = math.ceil(dark * 255.0), math.floor(saturated * 255.0)
        return (arr.min(axis=2) >= lo) & (arr.max(axis=2) <= hi)
    f = _floored_float(arr)
    return (f.min(axis=2) >= dark) & (f.max(axis=2) <= saturated)


def _normalized_blur(values: np.ndarray, weight: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """Gaussian normalised convolution: the weighted local mean and the local weight."""
    num = cv2.GaussianBlur(values * weight, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)
    den = cv2.GaussianBlur(weight, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)
    return num / np.maximum(den, np.float32(1e-6)), den


def robust_log_chroma(
    rgb: np.ndarray,
    theta_deg: float = THESIS_THETA_DEG,
    *,
    dark: float = 0.04,
    saturated: float = 0.98,
    smoothing: str = "gaussian",
    sigma_px: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """The log-chromaticity projection (eq 2) computed only where chroma is measurable.

    1. Pixels with a dark or clipped channel (:func:`measurable_chroma`) get no vote.
    2. The projection of the others is smoothed, before anything else uses it, by a
       Gaussian normalised convolution of ``sigma_px`` (masked pixels excluded from
       the average), or by a bilateral filter on the log-chromaticities (edge
       preserving: it averages JPEG's 8x8 chroma blocks and sensor noise but not
       across a colour edge).
    3. Masked pixels are filled from the valid pixels around them (normalised
       convolution at ``4 * sigma_px``, at least 4 px), and wherever no valid pixel is
       near, with the median of the valid ones.

    Parameters
    ----------
    rgb : (H, W, 3) array_like, uint8, uint16 or float in [0, 1]
    theta_deg : float
        Projection direction in degrees.
    dark, saturated : float
        Channel limits as fractions of full scale (see :func:`measurable_chroma`).
    smoothing : {"gaussian", "bilateral", "none"}
    sigma_px : float
        Spatial scale of the smoothing, pixels (> 0).

    Returns
    -------
    projection : (H, W) float32 ndarray
        Finite everywhere; a frame with no measurable pixel is all zeros.
    valid : (H, W) bool ndarray
        The measurable pixels.
    """
    arr = check_rgb(rgb, "rgb")
    valid = measurable_chroma(arr, dark, saturated)
    if smoothing not in ("gaussian", "bilateral", "none"):
        raise ValueError(f"smoothing must be 'gaussian', 'bilateral' or 'none', got {smoothing!r}")
    sigma = float(sigma_px)
    if not (math.isfinite(sigma) and sigma > 0):
        raise ValueError(f"sigma_px must be a positive number of pixels, got {sigma_px!r}")
    if not valid.any():
        return np.zeros(arr.shape[:2], np.float32), valid
    w = valid.astype(np.float32)
    keep = valid
    if smoothing == "bilateral":
        chi = log_chroma_coordinates(arr)
        chi[~valid] = np.median(chi[valid], axis=0)  # refilled below; keeps them from making edges
        # Range sigma 0.1 in ln units: about 10 % chromaticity, wider than JPEG's chroma
        # rounding, narrower than the step between two materials.
        chi3 = np.dstack([chi, np.zeros(chi.shape[:2], np.float32)])  # OpenCV filters 1 or 3 channels
        chi = cv2.bilateralFilter(chi3, d=-1, sigmaColor=0.1, sigmaSpace=sigma)[..., :2]
        c, s = _projection_weights(theta_deg)
        proj = log_chroma(arr, theta_deg)
        smooth = (c * chi[..., 0] + s * chi[..., 1]).astype(np.float32)
    else:
        proj = log_chroma(arr, theta_deg)
        smooth = proj
        if smoothing == "gaussian":
            smooth, local = _normalized_blur(proj, w, sigma)
            keep = local > 0.2  # enough measurable neighbours for the local mean
    fill, weight = _normalized_blur(proj, w, max(4.0, 4.0 * sigma))
    fill = np.where(weight > 1e-3, fill, np.float32(np.median(proj[valid])))
    return np.where(keep, smooth, fill).astype(np.float32), valid


def noise_level(img: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Pixel noise of a single-channel image relative to its spread (Immerkaer 1996).

    The noise standard deviation is estimated from the mean absolute response to the
    difference of two Laplacians (``[[1, -2, 1], [-2, 4, -2], [1, -2, 1]]``), which
    cancels smooth image structure: ``sigma = sqrt(pi / 2) / 6 * mean |I * N|``. It is
    divided by the spread of the image (its 5th to 95th percentile range), so a value
    of 0.05 means the noise is 5 % of the image's working range, whatever its units.

    Parameters
    ----------
    img : (H, W) array, any real dtype
    mask : (H, W) bool array, optional
        Pixels to count (a pixel counts when its whole 3x3 neighbourhood is inside).

    Returns
    -------
    float
        >= 0; 0 for a constant image or an empty mask.
    """
    a = np.asarray(img, np.float32)
    if a.ndim != 2 or min(a.shape) < 3:
        raise ValueError(f"img must be a 2-D image of at least 3x3 pixels, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("img must hold finite values, got NaN or inf")
    kernel = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)
    resp = np.abs(cv2.filter2D(a, cv2.CV_32F, kernel, borderType=cv2.BORDER_REFLECT))
    inner = np.zeros(a.shape, bool)
    inner[1:-1, 1:-1] = True
    if mask is not None:
        m = np.asarray(mask, bool)
        if m.shape != a.shape:
            raise ValueError(f"mask must have the image's shape {a.shape}, got {m.shape}")
        inner &= cv2.erode(m.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    if not inner.any():
        return 0.0
    lo, hi = np.percentile(a[inner], [5.0, 95.0])
    if not hi - lo > 1e-9:
        return 0.0
    sigma = math.sqrt(math.pi / 2.0) / 6.0 * float(resp[inner].mean())
    return sigma / float(hi - lo)
