"""Compiled (numba) kernel for the whole uint8 color stage in one pass over the frame.

Kept apart from :mod:`visnav.color` so the compiler is loaded only when the fast path
is first used. The kernel computes exactly the formulas of ``visnav.color``:

* L2 normalisation from the floored channel values (a 256-entry table);
* log-chromaticity ``c ln r + s ln b - (c + s) ln g`` as a sum of three tables;
* ``exp`` of it as a product of three tables ``r^c b^s g^-(c+s)`` (no ``exp`` per pixel);
* linear scaling of the exponential to 0..255 and OpenCV's histogram equalisation rule.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, fastmath=True, boundscheck=False, nogil=True)
def color_stage_u8(rgb, floored, ln_r, ln_g, ln_b, pow_r, pow_g, pow_b, want_l2, l2, inv, eq):  # pragma: no cover - compiled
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
    emin = math.exp(vmin)
    emax = math.exp(vmax)
    if emax - emin <= 1e-12 * max(1.0, emax):
        eq[:, :] = 0
        return
    a = 255.0 / (emax - emin)
    hist = np.zeros(256, np.int64)
    for i in range(rows):
        for j in range(cols):
            q = int((pow_r[rgb[i, j, 0]] * pow_g[rgb[i, j, 1]] * pow_b[rgb[i, j, 2]] - emin) * a + 0.5)
            q = min(max(q, 0), 255)
            eq[i, j] = q
            hist[q] += 1
    first = 0
    while hist[first] == 0:
        first += 1
    total = rows * cols
    if hist[first] == total:
        eq[:, :] = 0
        return
    lut = np.zeros(256, np.uint8)
    scale = 255.0 / (total - hist[first])
    acc = 0
    for k in range(first + 1, 256):
        acc += hist[k]
        lut[k] = min(int(acc * scale + 0.5), 255)
    for i in range(rows):
        for j in range(cols):
            eq[i, j] = lut[eq[i, j]]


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
