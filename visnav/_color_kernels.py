"""The colour lookup tables and the compiled (numba) kernels of the uint8 colour stage.

One home for both, used by :mod:`visnav.color` and :mod:`visnav.segment`. The kernels
compute exactly the formulas of ``visnav.color``:

* L2 normalisation from the floored channel values (a 256-entry table);
* log-chromaticity ``c ln r + s ln b - (c + s) ln g`` as a sum of three tables;
* histogram equalisation of it over :data:`visnav.color.EQUALIZE_LEVELS` levels with
  OpenCV's rule (equalisation depends only on the order of values, so equalising the
  exponential and equalising the projection itself are the same thing);
* the two band tests of :func:`visnav.segment.detect_path` (L2 components and
  log-chromaticity inside per-channel bounds) without storing the float images.

The tables live in :mod:`visnav._color_tables` (numpy only) and are re-exported here.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "LEVELS_U8",
    "LN_U8",
    "FLOORED_U8",
    "SQUARED_U8",
    "INV_SQUARED_U8",
    "chroma_tables",
    "chroma_u8",
    "equalize_range",
    "equalization_lut",
    "l2_u8",
    "path_bands_u8",
]

from visnav._color_tables import (  # noqa: F401 - the tables, re-exported beside the kernels
    FLOORED_U8,
    INV_SQUARED_U8,
    LEVELS_U8,
    LN_U8,
    SQUARED_U8,
    chroma_tables,
)


@njit(cache=True, fastmath=True, boundscheck=False, nogil=True)
def chroma_u8(rgb, ln_r, ln_g, ln_b, inv):  # pragma: no cover - compiled
    """Log-chromaticity of a C-contiguous (H, W, 3) uint8 frame into ``inv``; returns its
    (min, max). The three table loads per pixel keep the loop scalar, so the running
    min / max cost nothing beside them (a second pass over ``inv`` would)."""
    f = rgb.reshape(-1)
    v = inv.reshape(-1)
    lo = np.float32(np.inf)
    hi = np.float32(-np.inf)
    for p in range(v.size):
        x = ln_r[f[3 * p]] + ln_g[f[3 * p + 1]] + ln_b[f[3 * p + 2]]
        v[p] = x
        lo = min(lo, x)
        hi = max(hi, x)
    return lo, hi


@njit(cache=True, fastmath=True, boundscheck=False, nogil=True)
def equalize_range(values, vmin, vmax, levels, scratch, eq):  # pragma: no cover - compiled
    """Quantise ``values`` to ``levels`` bins over [vmin, vmax] and equalise into ``eq``."""
    fv = values.ravel()
    fs = scratch.ravel()
    fe = eq.ravel()
    n = fv.size
    a = np.float32((levels - 1) / (vmax - vmin))
    off = np.float32(0.5) - np.float32(vmin) * a
    top = levels - 1
    for p in range(n):
        q = np.int32(fv[p] * a + off)
        fs[p] = min(max(q, 0), top)
    hist = np.zeros(levels, np.int64)
    for p in range(n):
        hist[fs[p]] += 1
    lut = equalization_lut(hist, n)
    for p in range(n):
        fe[p] = lut[fs[p]]


@njit(cache=True, boundscheck=False, nogil=True)
def equalization_lut(hist, total):  # pragma: no cover - compiled
    """OpenCV's equalisation rule over any number of levels, to 0..255: the lowest occupied
    level maps to 0, level k to round(255 * (cdf(k) - cdf(lowest)) / (total - cdf(lowest)))."""
    levels = hist.shape[0]
    lut = np.zeros(levels, np.uint8)
    first = 0
    while hist[first] == 0:
        first += 1
    if hist[first] == total:
        return lut
    scale = 255.0 / (total - hist[first])
    acc = 0
    for k in range(first + 1, levels):
        acc += hist[k]
        lut[k] = min(int(acc * scale + 0.5), 255)
    return lut


@njit(cache=True, fastmath=True, boundscheck=False, nogil=True)
def l2_u8(rgb, floored, squared, out):  # pragma: no cover - compiled
    # float32 throughout: mixing in float64 (math.sqrt, Python floats) halves the speed.
    rows, cols = rgb.shape[0], rgb.shape[1]
    one = np.float32(1.0)
    for i in range(rows):
        for j in range(cols):
            r = rgb[i, j, 0]
            g = rgb[i, j, 1]
            b = rgb[i, j, 2]
            k = one / np.sqrt(squared[r] + squared[g] + squared[b])
            out[i, j, 0] = floored[r] * k
            out[i, j, 1] = floored[g] * k
            out[i, j, 2] = floored[b] * k


@njit(cache=True, fastmath=True, boundscheck=False, nogil=True)
def path_bands_u8(rgb, floored, ln_r, ln_g, ln_b, lo2, hi2, lo_c, hi_c, l2m, chm, comb):  # pragma: no cover
    """L2 band test into ``l2m``, log-chroma band test into ``chm``, both into ``comb``.

    ``lo2 = max(lo, 0)^2`` and ``hi2 = sign(hi) hi^2`` are the squared L2 bounds per
    channel; ``lo_c, hi_c`` the log-chroma bounds. Outputs are (H, W) uint8 0 / 1.
    """
    rows, cols = rgb.shape[0], rgb.shape[1]
    for i in range(rows):
        for j in range(cols):
            r = rgb[i, j, 0]
            g = rgb[i, j, 1]
            b = rgb[i, j, 2]
            fr = floored[r]
            fg = floored[g]
            fb = floored[b]
            # lo <= f / n <= hi without a square root: the components are > 0, so
            # compare squares (lo2 = max(lo, 0)^2, so a negative bound always holds).
            # Bitwise & on comparisons (no short-circuit) lets the loop vectorise.
            n2 = fr * fr + fg * fg + fb * fb
            ok1 = ((fr * fr >= lo2[0] * n2) & (fr * fr <= hi2[0] * n2)
                   & (fg * fg >= lo2[1] * n2) & (fg * fg <= hi2[1] * n2)
                   & (fb * fb >= lo2[2] * n2) & (fb * fb <= hi2[2] * n2))
            v = ln_r[r] + ln_g[g] + ln_b[b]
            ok2 = (v >= lo_c) & (v <= hi_c)
            l2m[i, j] = ok1
            chm[i, j] = ok2
            comb[i, j] = ok1 & ok2
