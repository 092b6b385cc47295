"""Compiled (numba) kernels behind :mod:`visnav.motion`: the block matcher's search and
the epipolar-ground method's photometric ground residuals (:func:`ground_residuals`).

Kept apart from :mod:`visnav.motion` so the compiler is loaded only when block or
epipolar odometry first runs. One call of :func:`block_search` searches every block of a
pass: for each block it computes the sum of squared differences (SSD) between the block
and every placement in its search window of the previous view, takes the minimum, keeps it only when it
is distinct (well below the surface's mean) and refines it to a sub-cell position by a
parabola through its neighbours in each direction.

The SSD is summed directly in float64 (OpenCV's ``matchTemplate`` forms it from a
correlation and window sums in float32, which loses the small values near a good
match that the parabola refinement reads). The innermost loop runs over independent
sums the compiler vectorises (the column offsets of a wide window, or a block's
columns for a narrow one); every sum is still added up in one fixed order, so results
do not depend on the machine.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["block_search", "ground_residuals"]


@njit(cache=True, inline="always")
def _parabola(fm, f0, fp):  # pragma: no cover - compiled
    """Offset in [-0.5, 0.5] of the extremum of the parabola through three samples."""
    den = fm - 2.0 * f0 + fp
    if not den > 0:
        return 0.0
    return min(0.5, max(-0.5, 0.5 * (fm - fp) / den))


@njit(cache=True)
def block_search(prev, cur, blocks, origins, n_rows, n_cols, bs, found, ok):  # pragma: no cover - compiled
    """Find each block of ``cur`` in its window of ``prev``.

    Parameters
    ----------
    prev : (H, W) float32
        Searched view (padded with a value no image takes).
    cur : (h, w) float32
        View the blocks are cut from.
    blocks : (N, 2) int64
        Top-left ``(row, col)`` of each ``bs`` x ``bs`` block in ``cur``.
    origins : (N, 2) int64
        Top-left of each block's search window in ``prev``.
    n_rows, n_cols : int
        Placements searched per window: rows and columns.
    found : (N, 2) float64, out
        Sub-cell top-left of the best placement, relative to the window origin.
    ok : (N,) bool, out
        Whether the block's window lies inside ``prev`` and its minimum is distinct.
    """
    ssd = np.empty((n_rows, n_cols))
    tpl = np.empty((bs, bs))
    win = np.empty((n_rows + bs - 1, n_cols + bs - 1))
    lane = np.empty(bs)
    for k in range(blocks.shape[0]):
        r, c = blocks[k, 0], blocks[k, 1]
        r0, c0 = origins[k, 0], origins[k, 1]
        ok[k] = False
        if r0 < 0 or c0 < 0 or r0 + n_rows + bs - 1 > prev.shape[0] or c0 + n_cols + bs - 1 > prev.shape[1]:
            continue
        for i in range(bs):
            for j in range(bs):
                tpl[i, j] = cur[r + i, c + j]
        for i in range(n_rows + bs - 1):
            for j in range(n_cols + bs - 1):
                win[i, j] = prev[r0 + i, c0 + j]
        if n_cols >= bs:
            # Wide windows: the column offsets innermost, one run of sums per window row.
            ssd[:, :] = 0.0
            for dr in range(n_rows):
                for i in range(bs):
                    for j in range(bs):
                        t = tpl[i, j]
                        for dc in range(n_cols):
                            d = win[dr + i, dc + j] - t
                            ssd[dr, dc] += d * d
        else:
            # Narrow windows: per placement, one partial sum per block column, then their sum.
            for dr in range(n_rows):
                for dc in range(n_cols):
                    for j in range(bs):
                        lane[j] = 0.0
                    for i in range(bs):
                        for j in range(bs):
                            d = win[dr + i, dc + j] - tpl[i, j]
                            lane[j] += d * d
                    v = 0.0
                    for j in range(bs):
                        v += lane[j]
                    ssd[dr, dc] = v
        lo = ssd[0, 0]
        mr, mc = 0, 0
        total = 0.0
        for dr in range(n_rows):
            for dc in range(n_cols):
                v = ssd[dr, dc]
                total += v
                if v < lo:
                    lo, mr, mc = v, dr, dc
        # Distinct: the minimum well below the surface's mean (not a flat or ambiguous one).
        if not lo < 0.5 * (total / (n_rows * n_cols)):
            continue
        sr = _parabola(ssd[mr - 1, mc], lo, ssd[mr + 1, mc]) if 0 < mr < n_rows - 1 else 0.0
        sc = _parabola(ssd[mr, mc - 1], lo, ssd[mr, mc + 1]) if 0 < mc < n_cols - 1 else 0.0
        found[k, 0] = mr + sr
        found[k, 1] = mc + sc
        ok[k] = True
    return found, ok


@njit(cache=True)
def ground_residuals(B, Bx, By, y, Ry, ia, t, m, gain, bias, fx, fy, cx, cy, n_fixed, hold, res, J):  # pragma: no cover - compiled
    """Photometric residuals and Jacobian of the ground fit ``H = R + t m^T``.

    Parameters
    ----------
    B, Bx, By : (H, W) float32
        Next frame's image and its d/du, d/dv, sampled bilinearly.
    y, Ry : (N, 3) float64
        The keyframe pixels' normalised rays and their rotation ``R y``.
    ia : (N,) float64
        The keyframe pixels' grey levels.
    t, m : (3,) float64
        Unit translation and the ground vector being fitted.
    gain, bias : float
        Affine brightness change.
    fx, fy, cx, cy : float
        Intrinsics of the level.
    n_fixed : (3,) float64
        The normal held when ``hold`` (then only ``|m|`` is fitted).
    res : (N,) float64, out
        Residuals of the pixels that land inside the next frame, first ``count`` entries.
    J : (N, 5) float64, out
        Their Jacobian rows: d/dm (3 columns; 1 when ``hold``), then d/dgain, d/dbias.

    Returns
    -------
    count : int
        Pixels inside the next frame (with positive depth).
    """
    h, w = B.shape[0], B.shape[1]
    k = 0
    for i in range(y.shape[0]):
        s = y[i, 0] * m[0] + y[i, 1] * m[1] + y[i, 2] * m[2]
        q0 = Ry[i, 0] + s * t[0]
        q1 = Ry[i, 1] + s * t[1]
        q2 = Ry[i, 2] + s * t[2]
        if not q2 > 0:
            continue
        u = fx * q0 / q2 + cx
        v = fy * q1 / q2 + cy
        if not (u >= 0.0 and v >= 0.0 and u <= w - 1 and v <= h - 1):
            continue
        x0 = min(int(u), w - 2)
        y0 = min(int(v), h - 2)
        ax = u - x0
        ay = v - y0
        b00 = (1.0 - ax) * (1.0 - ay)
        b01 = ax * (1.0 - ay)
        b10 = (1.0 - ax) * ay
        b11 = ax * ay
        ib = b00 * B[y0, x0] + b01 * B[y0, x0 + 1] + b10 * B[y0 + 1, x0] + b11 * B[y0 + 1, x0 + 1]
        gx = b00 * Bx[y0, x0] + b01 * Bx[y0, x0 + 1] + b10 * Bx[y0 + 1, x0] + b11 * Bx[y0 + 1, x0 + 1]
        gy = b00 * By[y0, x0] + b01 * By[y0, x0 + 1] + b10 * By[y0 + 1, x0] + b11 * By[y0 + 1, x0 + 1]
        res[k] = ib - (gain * ia[i] + bias)
        # d(pixel)/dq times dq/dm = t y^T: one scalar per pixel times y.
        g = (gx * fx * t[0] + gy * fy * t[1]) / q2 - (gx * fx * q0 + gy * fy * q1) * t[2] / (q2 * q2)
        if hold:
            J[k, 0] = g * (y[i, 0] * n_fixed[0] + y[i, 1] * n_fixed[1] + y[i, 2] * n_fixed[2])
            J[k, 1] = -ia[i]
            J[k, 2] = -1.0
        else:
            J[k, 0] = g * y[i, 0]
            J[k, 1] = g * y[i, 1]
            J[k, 2] = g * y[i, 2]
            J[k, 3] = -ia[i]
            J[k, 4] = -1.0
        k += 1
    return k
