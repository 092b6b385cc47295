"""Compiled (numba) kernel for the whole uint8 color stage in one pass over the frame.

Kept apart from :mod:`visnav.color` so the compiler is loaded only when the fast path
is first used. The kernel computes exactly the formulas of ``visnav.color``:

* L2 normalisation from the floored channel values (a 256-entry table);
* log-chromaticity ``c ln r + s ln b - (c + s) ln g`` as a sum of three tables;
* histogram equalisation of it over :data:`visnav.color.EQUALIZE_LEVELS` levels with
  OpenCV's rule (equalisation depends only on the order of values, so equalising the
  exponential and equalising the projection itself are the same thing).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, fastmath=True, boundscheck=False, nogil=True)
def chroma_u8(rgb, ln_r, ln_g, ln_b, inv):  # pragma: no cover - compiled
    # The frame's min and max are left to numpy, whose reductions are vectorised (a
    # running min / max in this loop, or numba's own, costs more than the loop itself).
    rows, cols = rgb.shape[0], rgb.shape[1]
    for i in range(rows):
        for j in range(cols):
            inv[i, j] = ln_r[rgb[i, j, 0]] + ln_g[rgb[i, j, 1]] + ln_b[rgb[i, j, 2]]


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
