"""Spectra: Planck illuminants, surface reflectances, camera sensitivities.

Everything is sampled on :data:`WAVELENGTHS_NM`, 400..700 nm every 1 nm. Integrals are
sums times the 1 nm step.

Surface reflectances are smooth spectra fitted once (and cached) to a known sRGB colour
under a 6504 K Planckian seen by the CIE 1931 observer (the multi-lobe Gaussian fit of
Wyman, Sloan and Shirley [1]): the fit minimises colour error plus a curvature penalty
with reflectance bounded to [0.01, 0.95], so each material is a plausible, smooth,
non-negative spectrum whose colour under daylight is the named one.

References
----------
.. [1] Wyman, Sloan, Shirley, "Simple analytic approximations to the CIE XYZ color
       matching functions", JCGT 2(2), 2013.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from visnav._checks import check_positive

__all__ = [
    "WAVELENGTHS_NM",
    "C2_NM_K",
    "planck",
    "cie_xyz_cmf",
    "srgb_to_linear",
    "linear_to_srgb",
    "Material",
    "MATERIALS",
    "PATH_MATERIALS",
    "VERGE_MATERIALS",
    "reflectance",
    "Sensor",
]

#: Wavelength samples, nm (400..700 every 1 nm).
WAVELENGTHS_NM = np.arange(400.0, 701.0, 1.0)

#: Second radiation constant h c / k_B, in nm K.
C2_NM_K = 1.438777e7

_C1 = 3.741771852e-16  # 2 pi h c^2, W m^2 (only its ratio matters after normalisation)


def planck(temperature_k: float, wavelengths_nm: np.ndarray = WAVELENGTHS_NM,
           normalise: bool = True) -> np.ndarray:
    """Black-body spectral power (Planck's law) at a colour temperature.

    Parameters
    ----------
    temperature_k : float
        Colour temperature, kelvin (> 0).
    wavelengths_nm : (L,) array
        Wavelengths, nm.
    normalise : bool
        If True the spectrum is scaled to unit illuminance (its integral against the CIE
        ``y`` function is 1), so that the colour temperature does not change brightness.

    Returns
    -------
    (L,) float64 relative spectral power.
    """
    T = check_positive(temperature_k, "temperature_k")
    lam = np.asarray(wavelengths_nm, dtype=np.float64)
    lam_m = lam * 1e-9
    # expm1 keeps the small-argument end exact; the large-argument end cannot overflow
    # for visible light above ~300 K.
    x = np.minimum(C2_NM_K / (lam * T), 700.0)
    spd = _C1 / (lam_m ** 5 * np.expm1(x))
    if normalise:
        y = cie_xyz_cmf(lam)[1]
        spd = spd / float(np.sum(spd * y))
    return spd


def _lobe(lam: np.ndarray, mu: float, s1: float, s2: float) -> np.ndarray:
    s = np.where(lam < mu, s1, s2)
    return np.exp(-0.5 * ((lam - mu) / s) ** 2)


def cie_xyz_cmf(wavelengths_nm: np.ndarray = WAVELENGTHS_NM) -> np.ndarray:
    """CIE 1931 2-degree colour matching functions, analytic multi-lobe fit [1].

    Returns
    -------
    (3, L) float64: x-bar, y-bar, z-bar.
    """
    lam = np.asarray(wavelengths_nm, dtype=np.float64)
    x = 1.056 * _lobe(lam, 599.8, 37.9, 31.0) + 0.362 * _lobe(lam, 442.0, 16.0, 26.7) \
        - 0.065 * _lobe(lam, 501.1, 20.4, 26.2)
    y = 0.821 * _lobe(lam, 568.8, 46.9, 40.5) + 0.286 * _lobe(lam, 530.9, 16.3, 31.1)
    z = 1.217 * _lobe(lam, 437.0, 11.8, 36.0) + 0.681 * _lobe(lam, 459.0, 26.0, 13.8)
    return np.stack([x, y, z])


_XYZ_TO_SRGB = np.array([[3.2406, -1.5372, -0.4986],
                         [-0.9689, 1.8758, 0.0415],
                         [0.0557, -0.2040, 1.0570]])


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """Decode sRGB values in [0, 1] to linear light (IEC 61966-2-1)."""
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c: np.ndarray) -> np.ndarray:
    """Encode linear values in [0, 1] as sRGB in [0, 1] (IEC 61966-2-1)."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


# --------------------------------------------------------------------------- materials


@dataclass(frozen=True)
class Material:
    """A ground material: two reflectance variants and its texture statistics.

    Attributes
    ----------
    name : str
    srgb : (3,) uint8-like
        Colour of the main variant under daylight.
    srgb_alt : (3,) uint8-like
        Colour of the second variant (dry grass, damp dirt, ...); texture mixes the two.
    contrast : float
        Standard deviation of log-albedo from fractal texture (0.1 = +-10 %).
    grain_m : float
        Finest texture scale, metres (pebbles, grass blades, asphalt aggregate).
    mix : float
        How far texture mixes toward ``srgb_alt`` (0..1).
    """

    name: str
    srgb: tuple[int, int, int]
    srgb_alt: tuple[int, int, int]
    contrast: float = 0.15
    grain_m: float = 0.05
    mix: float = 0.5


# Colours are typical sRGB renderings of each surface in daylight.
MATERIALS: dict[str, Material] = {
    m.name: m
    for m in [
        Material("dirt", (128, 100, 74), (104, 78, 58), contrast=0.14, grain_m=0.04, mix=0.6),
        Material("asphalt", (78, 78, 80), (60, 61, 64), contrast=0.10, grain_m=0.02, mix=0.4),
        Material("concrete", (158, 155, 146), (136, 134, 128), contrast=0.08, grain_m=0.03, mix=0.4),
        Material("gravel", (142, 132, 116), (112, 106, 98), contrast=0.22, grain_m=0.03, mix=0.8),
        Material("brick", (156, 82, 60), (128, 70, 56), contrast=0.12, grain_m=0.05, mix=0.5),
        Material("grass", (76, 116, 44), (128, 128, 62), contrast=0.20, grain_m=0.03, mix=0.6),
        Material("mulch", (96, 66, 44), (72, 52, 38), contrast=0.22, grain_m=0.04, mix=0.6),
        Material("sand", (194, 174, 134), (176, 154, 116), contrast=0.08, grain_m=0.03, mix=0.4),
        Material("rock", (118, 116, 112), (96, 92, 88), contrast=0.18, grain_m=0.05, mix=0.5),
        Material("water", (46, 54, 62), (58, 60, 62), contrast=0.05, grain_m=0.10, mix=0.3),
    ]
}

#: Materials a path may be made of.
PATH_MATERIALS = ("dirt", "asphalt", "concrete", "gravel", "brick")
#: Materials beside a path.
VERGE_MATERIALS = ("grass", "mulch", "sand")
#: Obstacles lying on a path (not traversable).
OBSTACLE_MATERIALS = ("rock", "water")


@lru_cache(maxsize=None)
def _fit_reflectance(srgb: tuple[int, int, int]) -> np.ndarray:
    from scipy.optimize import lsq_linear

    lam = np.arange(400.0, 701.0, 10.0)  # coarse knots, interpolated to 1 nm afterwards
    E = planck(6504.0, lam)
    cmf = cie_xyz_cmf(lam)
    white = float(np.sum(E * cmf[1]))
    A = _XYZ_TO_SRGB @ (cmf * E) / white  # (3, 31): reflectance -> linear sRGB
    target = srgb_to_linear(np.asarray(srgb, dtype=np.float64) / 255.0)
    n = len(lam)
    D = np.diff(np.eye(n), n=2, axis=0)  # curvature penalty keeps the spectrum smooth
    lam_reg = 0.02
    M = np.vstack([A / np.maximum(target[:, None], 0.02), lam_reg * D])
    b = np.concatenate([target / np.maximum(target, 0.02), np.zeros(len(D))])
    res = lsq_linear(M, b, bounds=(0.01, 0.95), method="bvls")
    return np.interp(WAVELENGTHS_NM, lam, res.x)


def reflectance(material: str | Material, variant: int = 0) -> np.ndarray:
    """Reflectance spectrum of a material on :data:`WAVELENGTHS_NM`.

    Parameters
    ----------
    material : str or Material
        A name from :data:`MATERIALS` or a Material.
    variant : {0, 1}
        0 for the main colour, 1 for the alternative colour texture mixes in.

    Returns
    -------
    (L,) float64 reflectance in [0.01, 0.95].
    """
    m = _material(material)
    if variant not in (0, 1):
        raise ValueError(f"variant must be 0 or 1, got {variant!r}")
    srgb = m.srgb if variant == 0 else m.srgb_alt
    return _fit_reflectance(tuple(int(c) for c in srgb)).copy()


def _material(material: str | Material) -> Material:
    if isinstance(material, Material):
        return material
    if material not in MATERIALS:
        raise ValueError(f"material must be one of {', '.join(MATERIALS)}, got {material!r}")
    return MATERIALS[material]


# --------------------------------------------------------------------------- sensors


@dataclass(frozen=True)
class Sensor:
    """Camera spectral sensitivities (R, G, B) on :data:`WAVELENGTHS_NM`.

    Each channel is normalised to unit integral, so a delta sensor reads the spectrum's
    value at its wavelength.

    Attributes
    ----------
    name : str
        ``"narrow"``, ``"broad"`` or a custom name.
    peaks_nm : (3,) tuple of float
        Peak wavelengths of R, G, B, nm.
    widths_nm : (3,) tuple of float
        Gaussian standard deviations, nm (0 = a delta at the peak).
    curves : (3, L) float64
        The sensitivities.
    """

    name: str
    peaks_nm: tuple[float, float, float]
    widths_nm: tuple[float, float, float]
    curves: np.ndarray = field(repr=False, compare=False)

    @property
    def key(self) -> tuple:
        """Hashable identity used to cache precomputed responses."""
        return (self.name, self.peaks_nm, self.widths_nm)

    @classmethod
    def gaussian(cls, peaks_nm: tuple[float, float, float], widths_nm: tuple[float, float, float],
                 name: str = "custom") -> "Sensor":
        """Sensor with Gaussian channels; a width of 0 makes that channel a delta.

        Parameters
        ----------
        peaks_nm : (R, G, B) peak wavelengths, nm, within 400..700.
        widths_nm : (R, G, B) standard deviations, nm (>= 0).
        """
        peaks = tuple(float(p) for p in peaks_nm)
        widths = tuple(float(w) for w in widths_nm)
        if len(peaks) != 3 or len(widths) != 3:
            raise ValueError(f"peaks_nm and widths_nm must have 3 values (R, G, B), got {peaks_nm!r} and {widths_nm!r}")
        for p in peaks:
            if not (400.0 <= p <= 700.0):
                raise ValueError(f"peaks_nm must lie within 400..700 nm, got {peaks_nm!r}")
        for w in widths:
            if not (math.isfinite(w) and w >= 0):
                raise ValueError(f"widths_nm must be finite and >= 0, got {widths_nm!r}")
        lam = WAVELENGTHS_NM
        curves = np.zeros((3, len(lam)))
        for k, (p, w) in enumerate(zip(peaks, widths)):
            if w == 0:
                # A delta: linear interpolation weights between the two nearest samples.
                i = min(int(np.floor(p - lam[0])), len(lam) - 2)
                f = (p - lam[i])
                curves[k, i] = 1.0 - f
                curves[k, i + 1] = f
            else:
                g = np.exp(-0.5 * ((lam - p) / w) ** 2)
                curves[k] = g / g.sum()
        curves.setflags(write=False)
        return cls(name=name, peaks_nm=peaks, widths_nm=widths, curves=curves)  # type: ignore[arg-type]

    @classmethod
    def narrowband(cls, peaks_nm: tuple[float, float, float] = (610.0, 540.0, 450.0),
                   width_nm: float = 0.0) -> "Sensor":
        """Ideal narrow-band sensor: deltas (``width_nm=0``) at 610 / 540 / 450 nm."""
        w = float(width_nm)
        return cls.gaussian(peaks_nm, (w, w, w), name="narrow")

    @classmethod
    def broadband(cls) -> "Sensor":
        """Broad, overlapping Gaussian channels approximating a consumer CMOS camera.

        R 600 nm (sd 32), G 535 nm (sd 38), B 455 nm (sd 28).
        """
        return cls.gaussian((600.0, 535.0, 455.0), (32.0, 38.0, 28.0), name="broad")

    @classmethod
    def named(cls, name: str) -> "Sensor":
        """``"narrow"`` or ``"broad"``."""
        if name == "narrow":
            return cls.narrowband()
        if name == "broad":
            return cls.broadband()
        raise ValueError(f"sensor must be 'narrow' or 'broad', got {name!r}")

    def response(self, spectrum: np.ndarray) -> np.ndarray:
        """Linear (R, G, B) response to radiance spectra.

        Parameters
        ----------
        spectrum : (..., L) array
            Spectral radiance on :data:`WAVELENGTHS_NM` (e.g. reflectance x illuminant).

        Returns
        -------
        (..., 3) float64.
        """
        s = np.asarray(spectrum, dtype=np.float64)
        if s.shape[-1] != len(WAVELENGTHS_NM):
            raise ValueError(f"spectrum must have {len(WAVELENGTHS_NM)} samples on its last axis, got shape {s.shape}")
        return s @ self.curves.T
