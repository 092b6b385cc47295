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
def color_stage_u8(rgb, floored, ln_r, ln_g, ln_b, want_l2, l2, inv, eq, levels, scratch):  # pragma: no cover - compiled
    rows, cols = rgb.shape[0], rgb.shape[1]
    vmin = np.inf
    vmax = -np.inf
    for i in range(rows):
        for j in range(cols):
            r = rgb[i, j, 0]
            g = rgb[i, j, 1]
            b = rgb[i, j, 2]
            if want_l2:
                fr = floored[r]
                fg = floored[g]
                fb = floored[b]
                k = 1.0 / math.sqrt(fr * fr + fg * fg + fb * fb)
                l2[i, j, 0] = fr * k
                l2[i, j, 1] = fg * k
                l2[i, j, 2] = fb * k
            v = ln_r[r] + ln_g[g] + ln_b[b]
            inv[i, j] = v
            if v < vmin:
                vmin = v
            if v > vmax:
                vmax = v
    total = rows * cols
    if vmax - vmin <= 1e-9:
        eq[:, :] = 0
        return
    a = (levels - 1) / (vmax - vmin)
    hist = np.zeros(levels, np.int64)
    for i in range(rows):
        for j in range(cols):
            q = int((inv[i, j] - vmin) * a + 0.5)
            q = min(max(q, 0), levels - 1)
            scratch[i, j] = q
            hist[q] += 1
    lut = equalization_lut(hist, total)
    for i in range(rows):
        for j in range(cols):
            eq[i, j] = lut[scratch[i, j]]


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
def l2_u8(rgb, floored, out):  # pragma: no cover - compiled
    rows, cols = rgb.shape[0], rgb.shape[1]
    for i in range(rows):
        for j in range(cols):
            fr = floored[rgb[i, j, 0]]
            fg = floored[rgb[i, j, 1]]
            fb = floored[rgb[i, j, 2]]
            k = 1.0 / math.sqrt(fr * fr + fg * fg + fb * fb)
            out[i, j, 0] = fr * k
            out[i, j, 1] = fg * k
            out[i, j, 2] = fb * k
