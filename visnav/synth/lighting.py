"""Daylight: a Planckian sun plus a Planckian sky, by time of day and weather.

The model is deliberately simple and stated in full:

* The sun rises at 06:00 due east and sets at 18:00 due west, peaking at
  :data:`NOON_ELEVATION_DEG` due south at 12:00 (a northern-hemisphere day). In the world
  frame +x is east and +y north, so the sun's azimuth (counter-clockwise from +x) runs
  from 0 deg at dawn through -90 deg at noon to -180 deg at dusk.
* Sun colour temperature rises from ~2600 K at the horizon to ~5800 K high in the sky:
  ``T_sun = 2600 + 3400 (1 - exp(-elevation / 20 deg))`` (4430 K at 07:00, 5830 K at noon).
* Direct sun irradiance on the (horizontal) ground is ``sin(elevation) exp(-tau / sin(elevation))``
  (Beer-Lambert through an air mass ``1 / sin(elevation)``, optical depth ``tau``).
* The sky is a diffuse Planckian, bluer than the sun (9000-15000 K when clear), with an
  irradiance that grows with the sun's elevation. Cast shadows receive the sky only.
* Weather: ``"clear"`` (tau 0.12), ``"hazy"`` (tau 0.45, a paler 7500-10000 K sky, more
  diffuse light, 400 m visibility), ``"overcast"`` (no direct sun at all, hence no cast
  shadows; a 6800 K sky, 1500 m visibility).

Irradiances are relative: spectra are normalised to unit illuminance (see
:func:`visnav.synth.spectra.planck`), so ``sun_irradiance`` and ``sky_irradiance`` are
illuminances in the same arbitrary unit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from visnav._checks import check_positive
from visnav.synth.spectra import planck

__all__ = ["Lighting", "WEATHERS", "NOON_ELEVATION_DEG"]

#: Weather presets understood by :meth:`Lighting.at`.
WEATHERS = ("clear", "hazy", "overcast")

#: Sun elevation at 12:00, degrees.
NOON_ELEVATION_DEG = 60.0


@dataclass(frozen=True)
class Lighting:
    """Illumination of the ground: direct sun plus diffuse sky.

    Attributes
    ----------
    sun_temperature_k, sky_temperature_k : float
        Colour temperatures of the two Planckian sources, kelvin.
    sun_irradiance, sky_irradiance : float
        Illuminance each source delivers to horizontal ground (relative units); a
        ``sun_irradiance`` of 0 means no direct sun and no cast shadows.
    sun_elevation_deg, sun_azimuth_deg : float
        Sun direction: elevation above the horizon and azimuth counter-clockwise from
        the world +x axis (east), degrees.
    visibility_m : float
        Meteorological visibility: ground radiance fades into the horizon sky with
        transmittance ``exp(-3 d / visibility_m)`` at distance ``d``.
    time_of_day : float or None
        Hours (6 < t < 18) when made by :meth:`at`.
    weather : str
        ``"clear"``, ``"hazy"``, ``"overcast"`` or ``"custom"``.
    """

    sun_temperature_k: float
    sky_temperature_k: float
    sun_irradiance: float
    sky_irradiance: float
    sun_elevation_deg: float = 45.0
    sun_azimuth_deg: float = -90.0
    visibility_m: float = 8000.0
    time_of_day: float | None = None
    weather: str = "custom"

    def __post_init__(self) -> None:
        check_positive(self.sun_temperature_k, "sun_temperature_k")
        check_positive(self.sky_temperature_k, "sky_temperature_k")
        check_positive(self.sun_irradiance, "sun_irradiance", allow_zero=True)
        check_positive(self.sky_irradiance, "sky_irradiance")
        check_positive(self.visibility_m, "visibility_m")
        e = float(self.sun_elevation_deg)
        if not (0.0 < e <= 90.0):
            raise ValueError(f"sun_elevation_deg must be in (0, 90], got {self.sun_elevation_deg!r}")
        if not math.isfinite(float(self.sun_azimuth_deg)):
            raise ValueError(f"sun_azimuth_deg must be finite, got {self.sun_azimuth_deg!r}")

    @classmethod
    def at(cls, time_of_day: float = 12.0, weather: str = "clear") -> "Lighting":
        """Daylight at a time of day (hours, 6 < t < 18) in a given weather.

        Parameters
        ----------
        time_of_day : float
            Local solar time in hours; 12.0 is noon.
        weather : {"clear", "hazy", "overcast"}

        Returns
        -------
        Lighting
        """
        try:
            t = float(time_of_day)
        except (TypeError, ValueError):
            raise ValueError(f"time_of_day must be a number of hours, got {time_of_day!r}") from None
        if not (6.0 < t < 18.0):
            raise ValueError(f"time_of_day must lie strictly between 6 and 18 hours (daylight), got {time_of_day!r}")
        if weather not in WEATHERS:
            raise ValueError(f"weather must be one of {', '.join(WEATHERS)}, got {weather!r}")
        phase = math.pi * (t - 6.0) / 12.0
        elev = max(NOON_ELEVATION_DEG * math.sin(phase), 0.5)
        az = -math.degrees(phase)  # 0 at dawn (east), -90 at noon (south), -180 at dusk
        se = math.sin(math.radians(elev))
        t_sun = 2600.0 + 3400.0 * (1.0 - math.exp(-elev / 20.0))
        if weather == "clear":
            tau, t_sky, sky, vis = 0.12, 9000.0 + 6000.0 * se, 0.06 + 0.16 * se, 8000.0
            sun = se * math.exp(-tau / se)
        elif weather == "hazy":
            tau, t_sky, sky, vis = 0.45, 7500.0 + 2500.0 * se, 0.10 + 0.28 * se, 400.0
            sun = se * math.exp(-tau / se)
        else:
            t_sky, sky, vis = 6800.0, 0.05 + 0.30 * se, 1500.0
            sun = 0.0
        return cls(sun_temperature_k=t_sun, sky_temperature_k=t_sky, sun_irradiance=sun,
                   sky_irradiance=sky, sun_elevation_deg=elev, sun_azimuth_deg=az,
                   visibility_m=vis, time_of_day=t, weather=weather)

    @property
    def has_sun(self) -> bool:
        """Whether direct sun (and so cast shadow) is present."""
        return self.sun_irradiance > 0.0

    def sun_spectrum(self) -> np.ndarray:
        """(L,) spectral irradiance of the direct sun on the ground."""
        return self.sun_irradiance * planck(self.sun_temperature_k)

    def sky_spectrum(self) -> np.ndarray:
        """(L,) spectral irradiance of the diffuse sky on the ground."""
        return self.sky_irradiance * planck(self.sky_temperature_k)

    def shadow_direction(self) -> np.ndarray:
        """(2,) unit vector in the world frame along which shadows fall (away from the sun)."""
        a = math.radians(self.sun_azimuth_deg)
        return -np.array([math.cos(a), math.sin(a)])

    def describe(self) -> dict:
        """Plain-dict summary for metadata files."""
        return {
            "time_of_day": self.time_of_day,
            "weather": self.weather,
            "sun_temperature_k": round(self.sun_temperature_k, 1),
            "sky_temperature_k": round(self.sky_temperature_k, 1),
            "sun_irradiance": round(self.sun_irradiance, 5),
            "sky_irradiance": round(self.sky_irradiance, 5),
            "sun_elevation_deg": round(self.sun_elevation_deg, 3),
            "sun_azimuth_deg": round(self.sun_azimuth_deg, 3),
            "visibility_m": self.visibility_m,
        }
