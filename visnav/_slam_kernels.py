"""Compiled (numba) loops behind :class:`visnav.slam.FastSLAM`'s landmark store.

Kept apart from :mod:`visnav.slam` so the compiler is loaded only when a filter first
updates landmarks. The store (``slam._LandmarkStore``) keeps landmark EKFs in blocks of
``B`` slots: ``est`` (n_blocks, B, 6) float64 holds each slot's mean (2) and covariance
(4, row-major), ``seen`` (n_blocks, B) bool its use flag and ``desc`` (n_blocks, B) int64
its descriptor row (a (0, B) array when descriptors are not used); ``table`` (P, nb)
says which pool block each particle's block is, ``ref`` how many particles share each
pool block, and ``free[:n_free]`` lists unused pool blocks.

Writes are copy on write, one pair at a time: a particle writing to a block it shares
first takes a free block, copies the shared one into it and points its table entry
there, so the last sharer to write keeps the original. A loop that finds no free block
for a copy stops and returns where it stopped; the caller grows the pool and calls it
again from there (``start``), which continues exactly where it left off.

The EKF and the landmark initialisation are the formulas of :mod:`visnav.slam`
(``range_bearing_*`` / ``ground_plane_*`` predictions and Jacobians, ``_ekf_update``'s
Joseph form, ``G^-1 R G^-T`` for a new landmark), written out per pair in the same
operation order, so the results equal the vectorised numpy ones to round-off.
``kind`` selects the model: 0 range-bearing, 1 ground plane (``exponent``, ``scale``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "RANGE_BEARING",
    "GROUND_PLANE",
    "claim",
    "claim_pairs",
    "short",
    "update_known",
    "update_pairs",
    "recount",
]

RANGE_BEARING = 0
GROUND_PLANE = 1

_MIN_RANGE = 1e-9
_LOG_TWO_PI = math.log(2.0 * math.pi)
_PI = math.pi
_TWO_PI = 2.0 * math.pi


@njit(cache=True, inline="always")
def claim(table, ref, est, seen, desc, free, n_free, p, b):  # pragma: no cover - compiled
    """Pool block that particle ``p`` may write its block ``b`` in; returns (block, n_free)."""
    s = table[p, b]
    if ref[s] > 1:
        n_free -= 1
        t = free[n_free]
        est[t] = est[s]
        seen[t] = seen[s]
        if desc.shape[0]:
            desc[t] = desc[s]
        ref[s] -= 1
        ref[t] = 1
        table[p, b] = t
        s = t
    return s, n_free


@njit(cache=True, inline="always")
def short(table, ref, n_free, p, b):  # pragma: no cover - compiled
    """Whether writing particle ``p``'s block ``b`` needs a copy and no block is free."""
    return n_free == 0 and ref[table[p, b]] > 1


@njit(cache=True)
def claim_pairs(table, ref, est, seen, desc, free, n_free, p, j, B, out, start):  # pragma: no cover - compiled
    """Writable pool block ``out[k]`` of each (p[k], landmark j[k]), from pair ``start`` on.

    Returns ``(stop, n_free)``: ``stop < p.size`` when the free blocks ran out there.
    """
    for k in range(start, p.size):
        b = j[k] // B
        if short(table, ref, n_free, p[k], b):
            return k, n_free
        out[k], n_free = claim(table, ref, est, seen, desc, free, n_free, p[k], b)
    return p.size, n_free


@njit(cache=True, inline="always")
def _wrap(a):  # pragma: no cover - compiled
    return (a + _PI) % _TWO_PI - _PI


@njit(cache=True, inline="always")
def _predict(kind, exponent, scale, px, py, c, s, mx, my):  # pragma: no cover - compiled
    """Predicted observation (z0, z1) and landmark Jacobian (h00, h01, h10, h11)."""
    dx = mx - px
    dy = my - py
    fwd = c * dx + s * dy
    left = -s * dx + c * dy
    rng = math.hypot(fwd, left)
    bearing = math.atan2(left, fwd)
    q = max(dx * dx + dy * dy, _MIN_RANGE * _MIN_RANGE)
    rho = math.sqrt(q)
    h00, h01 = dx / rho, dy / rho
    h10, h11 = -dy / q, dx / q
    if kind == RANGE_BEARING:
        return rng, bearing, h00, h01, h10, h11
    rr = max(rng, _MIN_RANGE)
    r = (rr / scale) ** (1.0 / exponent)
    g = r / (exponent * rr)
    return r, -bearing, h00 * g, h01 * g, -h10, -h11


@njit(cache=True, inline="always")
def _ekf(est, s, o, z0, z1, kind, exponent, scale, px, py, c, sn, r00, r01, r11):  # pragma: no cover
    """Kalman update of slot (s, o) by observation (z0, z1); returns the new 6 values and the log likelihood."""
    mx, my = est[s, o, 0], est[s, o, 1]
    a, b, d = est[s, o, 2], est[s, o, 3], est[s, o, 5]
    zh0, zh1, h00, h01, h10, h11 = _predict(kind, exponent, scale, px, py, c, sn, mx, my)
    n0 = z0 - zh0
    n1 = _wrap(z1 - zh1)
    p00, p01 = h00 * a + h01 * b, h00 * b + h01 * d
    p10, p11 = h10 * a + h11 * b, h10 * b + h11 * d
    s00 = p00 * h00 + p01 * h01 + r00
    s01 = p00 * h10 + p01 * h11 + r01
    s11 = p10 * h10 + p11 * h11 + r11
    det = s00 * s11 - s01 * s01
    inv = 1.0 / det
    k00 = (p00 * s11 - p10 * s01) * inv
    k01 = (p10 * s00 - p00 * s01) * inv
    k10 = (p01 * s11 - p11 * s01) * inv
    k11 = (p11 * s00 - p01 * s01) * inv
    m0 = mx + k00 * n0 + k01 * n1
    m1 = my + k10 * n0 + k11 * n1
    a00 = 1.0 - (k00 * h00 + k01 * h10)
    a01 = -(k00 * h01 + k01 * h11)
    a10 = -(k10 * h00 + k11 * h10)
    a11 = 1.0 - (k10 * h01 + k11 * h11)
    q00, q01 = a00 * a + a01 * b, a00 * b + a01 * d
    q10, q11 = a10 * a + a11 * b, a10 * b + a11 * d
    kr00, kr01 = k00 * r00 + k01 * r01, k00 * r01 + k01 * r11
    kr10, kr11 = k10 * r00 + k11 * r01, k10 * r01 + k11 * r11
    c00 = q00 * a00 + q01 * a01 + kr00 * k00 + kr01 * k01
    c11 = q10 * a10 + q11 * a11 + kr10 * k10 + kr11 * k11
    c01 = 0.5 * (q00 * a10 + q01 * a11 + kr00 * k10 + kr01 * k11
                 + q10 * a00 + q11 * a01 + kr10 * k00 + kr11 * k01)
    d2 = (n0 * (s11 * n0 - s01 * n1) + n1 * (s00 * n1 - s01 * n0)) * inv
    ll = -0.5 * d2 - 0.5 * math.log(det) - _LOG_TWO_PI
    return m0, m1, c00, c01, c11, ll


@njit(cache=True, inline="always")
def _initial(z0, z1, kind, exponent, scale, px, py, th, c, sn, r00, r01, r10, r11):  # pragma: no cover
    """Mean and covariance ``G^-1 R G^-T`` of a landmark first seen at (z0, z1)."""
    if kind == RANGE_BEARING:
        rho, bearing = z0, z1
    else:
        rho, bearing = scale * max(z0, 0.0) ** exponent, -z1
    a = th + bearing
    mx = px + rho * math.cos(a)
    my = py + rho * math.sin(a)
    _, _, g00, g01, g10, g11 = _predict(kind, exponent, scale, px, py, c, sn, mx, my)
    det = g00 * g11 - g01 * g10
    i00, i01, i10, i11 = g11 / det, -g01 / det, -g10 / det, g00 / det
    t00, t01 = i00 * r00 + i01 * r10, i00 * r01 + i01 * r11
    t10, t11 = i10 * r00 + i11 * r10, i10 * r01 + i11 * r11
    s00 = t00 * i00 + t01 * i01
    s01 = t00 * i10 + t01 * i11
    s10 = t10 * i00 + t11 * i01
    s11 = t10 * i10 + t11 * i11
    return mx, my, 0.5 * (s00 + s00), 0.5 * (s01 + s10), 0.5 * (s11 + s11)


@njit(cache=True, inline="always")
def _put(est, s, o, m0, m1, c00, c01, c11):  # pragma: no cover - compiled
    est[s, o, 0] = m0
    est[s, o, 1] = m1
    est[s, o, 2] = c00
    est[s, o, 3] = c01
    est[s, o, 4] = c01
    est[s, o, 5] = c11


@njit(cache=True, inline="always")
def _touch(table, ref, est, seen, ids, B, p):  # pragma: no cover - compiled
    """Read what particle ``p``'s update will read, so its cache misses overlap.

    The update of one pair chains three dependent reads (table, reference count,
    landmark slot), each likely a cache miss in a large map; these reads have no
    dependants, so the processor issues many at once, and the update that follows
    finds the lines in cache. Returns a sum of what was read.
    """
    acc = 0.0
    for m in range(ids.size):
        j = ids[m]
        b = j // B
        s = table[p, b]
        o = j - b * B
        acc += est[s, o, 0] + ref[s] + seen[s, o]
    return acc


@njit(cache=True)
def update_known(poses, z, ids, table, ref, est, seen, desc, free, n_free, count, B, kind, exponent, scale,
                 R, loglik, n_new, start):  # pragma: no cover - compiled
    """Fold observations ``z`` (M, 2) of landmarks ``ids`` (M,) into every particle.

    Pairs are taken particle by particle, ``k = p * M + m``, from ``start`` on. A
    landmark the particle has seen gets an EKF update and adds its log likelihood to
    ``loglik[p]`` (in observation order); an unseen one is initialised from the
    observation, marked seen and counted in ``n_new[p]`` and ``count[p]``. Returns
    ``(stop, n_free, sink)``: ``stop < P * M`` when the free blocks ran out at pair
    ``stop`` (grow the pool and call again from there); ``sink`` is the sum the reads
    ahead (:func:`_touch`) computed, returned only so they are not optimised away.
    """
    r00, r01, r10, r11 = R[0, 0], R[0, 1], R[1, 0], R[1, 1]
    M = ids.size
    P = poses.shape[0]
    sink = _touch(table, ref, est, seen, ids, B, start // M) if start // M < P else 0.0
    for p in range(start // M, P):
        if p + 1 < P:
            sink += _touch(table, ref, est, seen, ids, B, p + 1)
        px, py, th = poses[p, 0], poses[p, 1], poses[p, 2]
        c, sn = math.cos(th), math.sin(th)
        for m in range(start % M if p == start // M else 0, M):
            j = ids[m]
            b = j // B
            o = j - b * B
            if short(table, ref, n_free, p, b):
                return p * M + m, n_free, sink
            s = table[p, b]
            if seen[s, o]:
                m0, m1, c00, c01, c11, ll = _ekf(est, s, o, z[m, 0], z[m, 1], kind, exponent, scale,
                                                 px, py, c, sn, r00, r01, r11)
                loglik[p] += ll
            else:
                m0, m1, c00, c01, c11 = _initial(z[m, 0], z[m, 1], kind, exponent, scale, px, py, th, c, sn,
                                                 r00, r01, r10, r11)
                n_new[p] += 1
                count[p] += 1
            s, n_free = claim(table, ref, est, seen, desc, free, n_free, p, b)
            _put(est, s, o, m0, m1, c00, c01, c11)
            seen[s, o] = True
    return P * M, n_free, sink


@njit(cache=True)
def update_pairs(poses, z, pp, mm, jj, table, ref, est, seen, desc, free, n_free, count, B, kind, exponent, scale,
                 R, loglik, new, start):  # pragma: no cover - compiled
    """Landmark ``jj[k]`` of particle ``pp[k]`` and observation ``z[mm[k]]``, from pair ``start`` on.

    ``new=False``: an EKF update, adding each log likelihood to ``loglik[pp[k]]`` in the
    order of the pairs. ``new=True``: an initialisation from the observation, marking
    the slot seen and counting it in ``count``. Returns ``(stop, n_free)`` as
    :func:`update_known`.
    """
    r00, r01, r10, r11 = R[0, 0], R[0, 1], R[1, 0], R[1, 1]
    for k in range(start, pp.size):
        p, m, j = pp[k], mm[k], jj[k]
        b = j // B
        o = j - b * B
        if short(table, ref, n_free, p, b):
            return k, n_free
        px, py, th = poses[p, 0], poses[p, 1], poses[p, 2]
        c, sn = math.cos(th), math.sin(th)
        if new:
            m0, m1, c00, c01, c11 = _initial(z[m, 0], z[m, 1], kind, exponent, scale, px, py, th, c, sn,
                                             r00, r01, r10, r11)
        else:
            m0, m1, c00, c01, c11, ll = _ekf(est, table[p, b], o, z[m, 0], z[m, 1], kind, exponent, scale,
                                             px, py, c, sn, r00, r01, r11)
            loglik[p] += ll
        s, n_free = claim(table, ref, est, seen, desc, free, n_free, p, b)
        _put(est, s, o, m0, m1, c00, c01, c11)
        if new and not seen[s, o]:
            seen[s, o] = True
            count[p] += 1
    return pp.size, n_free


@njit(cache=True)
def recount(table, n_pool):  # pragma: no cover - compiled
    """Reference count of every pool block from the table; (n_pool,) int64."""
    ref = np.zeros(n_pool, np.int64)
    for p in range(table.shape[0]):
        for b in range(table.shape[1]):
            ref[table[p, b]] += 1
    return ref
