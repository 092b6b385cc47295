"""Compiled (numba) search loops behind :mod:`visnav.planning`: A* and D* Lite.

Kept apart from :mod:`visnav.planning` so the compiler is loaded only when a planner
first runs. Both searches work on the flat padded cost array of a grid (a one-cell
blocked border, so no neighbour index falls off the array) and compute each step's
cost when they need it, from the neighbour table below and the module convention of
:mod:`visnav.planning`: ``length * (cost[a] + cost[b]) / 2``, ``inf`` into a blocked
cell or diagonally past a blocked corner (A* also takes the other move models of
:func:`visnav.planning.astar`: 4-connected, another diagonal length, the cost of the
cell entered, corner cutting). The heuristic (octile distance times the
least cell cost) is also computed on demand, so per-cell state is a few flat arrays:

- A*: g (float64), heap position (int32) and one byte (parent direction and flags):
  13 bytes per cell beside the padded costs (8 bytes), laid out in square tiles and
  allocated unfilled, so that only the pages of cells the search reaches are touched
  (a zeroed flag byte marks a cell unreached); with whole-number f values the open
  list is a ring of buckets (:func:`astar_buckets`) and the heap positions go;
- D* Lite: g and rhs (float64), heap position (int32): 20 bytes per cell beside the
  padded costs.

D* Lite's open list is an indexed binary heap (decrease-key, no stale entries; it must
remove cells) over the open cells only, with keys compared lexicographically.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "SQRT2",
    "INF",
    "DROW",
    "DCOL",
    "HALF_LENGTH",
    "step_cost",
    "octile",
    "grow",
    "SEEN",
    "CLOSED",
    "QUEUED",
    "astar",
    "astar_buckets",
    "TILE_BITS",
    "BUCKETS",
    "G32_EXACT",
    "state_size",
    "trace",
    "dstar_update_vertex",
    "dstar_compute",
    "best_rhs",
    "dstar_cells_changed",
    "dstar_rekey",
    "dstar_extract",
]

SQRT2 = math.sqrt(2.0)

INF = np.inf

# The neighbour table: 8 steps (drow, dcol), straight ones first, and their lengths.
DROW = np.array([-1, 1, 0, 0, -1, -1, 1, 1], np.int64)
DCOL = np.array([0, 0, -1, 1, -1, 1, -1, 1], np.int64)
HALF_LENGTH = np.array([0.5, 0.5, 0.5, 0.5, 0.5 * SQRT2, 0.5 * SQRT2, 0.5 * SQRT2, 0.5 * SQRT2])


@njit(cache=True, inline="always")
def step_cost(pc, i, k, wp):  # pragma: no cover - compiled
    """Cost of the step from flat index ``i`` in direction ``k`` (inf if forbidden)."""
    dr, dc = DROW[k], DCOL[k]
    j = i + dr * wp + dc
    cj = pc[j]
    if cj == INF:
        return INF
    if dr != 0 and dc != 0 and (pc[i + dr * wp] == INF or pc[i + dc] == INF):
        return INF
    return (pc[i] + cj) * HALF_LENGTH[k]


@njit(cache=True, inline="always")
def octile(i, tr, tc, wp, scale):  # pragma: no cover - compiled
    dr = abs(i // wp - tr)
    dc = abs(i % wp - tc)
    if dr < dc:
        dr, dc = dc, dr
    return scale * (dr + (SQRT2 - 1.0) * dc)


# ----------------------------------------------------------------- indexed heap


@njit(cache=True, inline="always")
def _less(k1, k2, a, b):  # pragma: no cover - compiled
    return k1[a] < k1[b] or (k1[a] == k1[b] and k2[a] < k2[b])


@njit(cache=True)
def _sift_up(hv, k1, k2, pos, p):  # pragma: no cover - compiled
    """Move entry p up to its place (the entry is carried in a hole, not swapped)."""
    v, a, b = hv[p], k1[p], k2[p]
    while p > 0:
        q = (p - 1) >> 1
        if not (a < k1[q] or (a == k1[q] and b < k2[q])):
            break
        hv[p], k1[p], k2[p] = hv[q], k1[q], k2[q]
        pos[hv[p]] = p
        p = q
    hv[p], k1[p], k2[p] = v, a, b
    pos[v] = p


@njit(cache=True)
def _sift_down(hv, k1, k2, pos, p, size):  # pragma: no cover - compiled
    """Move entry p down to its place (the entry is carried in a hole, not swapped)."""
    v, a, b = hv[p], k1[p], k2[p]
    while True:
        c = 2 * p + 1
        if c >= size:
            break
        d = c + 1
        if d < size and _less(k1, k2, d, c):
            c = d
        if not (k1[c] < a or (k1[c] == a and k2[c] < b)):
            break
        hv[p], k1[p], k2[p] = hv[c], k1[c], k2[c]
        pos[hv[p]] = p
        p = c
    hv[p], k1[p], k2[p] = v, a, b
    pos[v] = p


@njit(cache=True)
def grow(hv, k1, k2):  # pragma: no cover - compiled
    n = hv.size * 2
    nv = np.empty(n, hv.dtype)
    n1 = np.empty(n, np.float64)
    n2 = np.empty(n, np.float64)
    nv[: hv.size] = hv
    n1[: hv.size] = k1
    n2[: hv.size] = k2
    return nv, n1, n2


@njit(cache=True, inline="always")
def _queue(hv, k1, k2, pos, size, v, a, b):  # pragma: no cover - compiled
    """Insert v with key (a, b) or change its key; returns the new size.

    The caller makes sure the heap has room (the loops below never reassign their
    arrays, which keeps them fast; they return to have them grown instead).
    """
    p = pos[v]
    if p < 0:
        p = size
        size += 1
        hv[p] = v
        pos[v] = p
        k1[p], k2[p] = a, b
        _sift_up(hv, k1, k2, pos, p)
    else:
        up = a < k1[p] or (a == k1[p] and b < k2[p])
        k1[p], k2[p] = a, b
        if up:
            _sift_up(hv, k1, k2, pos, p)
        else:
            _sift_down(hv, k1, k2, pos, p, size)
    return size


@njit(cache=True, inline="always")
def _dequeue(hv, k1, k2, pos, size, v):  # pragma: no cover - compiled
    """Remove v (queued) from the heap; returns the new size."""
    p = pos[v]
    size -= 1
    pos[v] = -1
    if p != size:
        hv[p], k1[p], k2[p] = hv[size], k1[size], k2[size]
        pos[hv[p]] = p
        _sift_up(hv, k1, k2, pos, p)
        _sift_down(hv, k1, k2, pos, pos[hv[p]], size)
    return size


# ----------------------------------------------------------------- A*


#: Flag bits of A*'s per-cell byte (the low 3 bits hold the direction of the step that
#: reached the cell): g holds a value (SEEN), the cell has been expanded (CLOSED), the
#: cell has an entry in the heap whose place ``pos`` holds (QUEUED). A zeroed byte
#: means "never reached", so the search's state arrays need no filling: only the
#: memory of the cells the search reaches is ever touched.
SEEN = 8
CLOSED = 16
QUEUED = 32

#: A*'s per-cell state is laid out in square tiles of 2**TILE_BITS cells a side (cell
#: by cell within a tile, tile by tile along the rows), so that a search front crossing
#: the grid touches a few pages per tile instead of a few per row.
TILE_BITS = 5
_TB = TILE_BITS
_TM = (1 << TILE_BITS) - 1


#: Buckets in the ring of :func:`astar_buckets` (f values the open list may span).
BUCKETS = 1 << 12


#: Largest g of :func:`astar_buckets` (float32 holds every whole multiple of 0.5 up to it).
G32_EXACT = float(2**22)


def state_size(hp, wp):
    """Cells of tiled A* state for an hp x wp padded grid."""
    return (((hp + _TM) >> _TB) * ((wp + _TM) >> _TB)) << (2 * _TB)


@njit(cache=True, inline="always")
def _sidx(r, c, ntc):  # pragma: no cover - compiled
    """Index of padded cell (r, c) in the tiled state (ntc tiles per row of tiles)."""
    return (((r >> _TB) * ntc + (c >> _TB)) << (2 * _TB)) | ((r & _TM) << _TB) | (c & _TM)


@njit(cache=True, inline="always")
def _cell(si, ntc):  # pragma: no cover - compiled
    """(r, c) of tiled state index si."""
    tile = si >> (2 * _TB)
    tr = tile // ntc
    return (tr << _TB) | ((si >> _TB) & _TM), ((tile - tr * ntc) << _TB) | (si & _TM)


@njit(cache=True, inline="always")
def _before(fa, ha, fb, hb):  # pragma: no cover - compiled
    return fa < fb or (fa == fb and ha < hb)


@njit(cache=True, inline="always")
def _heuristic(r, c, tr, tc, hscale, nk, c1):  # pragma: no cover - compiled
    """hscale * (octile distance with diagonal length 1 + c1), or Manhattan when 4-connected."""
    ar, ac = abs(r - tr), abs(c - tc)
    if nk == 4:
        return hscale * (ar + ac)
    return hscale * (ar + c1 * ac if ar >= ac else ac + c1 * ar)


@njit(cache=True, inline="always")
def _weight(ci, cj, k, enter, dlen):  # pragma: no cover - compiled
    """Cost of a step of direction k from a cell of cost ci into one of cost cj."""
    if enter:
        return cj if k < 4 else cj * dlen
    return (ci + cj) * (0.5 if k < 4 else 0.5 * dlen)


@njit(cache=True)
def _astar_run(pc, wp, ntc, t, hscale, nk, enter, cut, dlen, g, par, pos, hf, hh, hv, size, st, ns,
               expanded):  # pragma: no cover - compiled
    """The loop of :func:`astar`; returns (full, size, ns, expanded), full when an array needs room.

    Heap and stack entries are tiled state indices; ``t`` is the goal's flat index.
    """
    tr, tc = t // wp, t % wp
    c1 = dlen - 1.0
    cap, scap = hf.size - 8, st.size - 8
    while ns > 0 or size > 0:
        if size > cap or ns > scap:
            return True, size, ns, expanded
        if ns > 0:
            ns -= 1
            si = st[ns]
        else:
            si = hv[0]
            size -= 1
            if size > 0:  # pop: sift the last entry down from the hole at the root
                lf = hf[size]
                lh = hh[size]
                lv = hv[size]
                p = 0
                while True:
                    a = 2 * p + 1
                    if a >= size:
                        break
                    b = a + 1
                    if b < size and _before(hf[b], hh[b], hf[a], hh[a]):
                        a = b
                    if not _before(hf[a], hh[a], lf, lh):
                        break
                    hf[p] = hf[a]
                    hh[p] = hh[a]
                    hv[p] = hv[a]
                    pos[hv[p]] = p
                    p = a
                hf[p] = lf
                hh[p] = lh
                hv[p] = lv
                pos[lv] = p
            par[si] &= ~QUEUED
        if par[si] & CLOSED:
            continue  # an older entry of a cell already expanded
        par[si] |= CLOSED
        expanded += 1
        r, c = _cell(si, ntc)
        i = r * wp + c
        if i == t:
            break
        gi, ci = g[si], pc[i]
        fi = gi + _heuristic(r, c, tr, tc, hscale, nk, c1)
        for k in range(nk):
            dr, dc = DROW[k], DCOL[k]
            j = i + dr * wp + dc
            cj = pc[j]
            if cj == INF or (k >= 4 and not cut and (pc[i + dr * wp] == INF or pc[i + dc] == INF)):
                continue
            ng = gi + _weight(ci, cj, k, enter, dlen)
            sj = _sidx(r + dr, c + dc, ntc)
            pj = par[sj]
            if pj & SEEN and not ng < g[sj]:
                continue  # never improves a closed cell (consistent heuristic); else it reopens
            g[sj] = ng
            par[sj] = (pj & QUEUED) | SEEN | k
            hj = _heuristic(r + dr, c + dc, tr, tc, hscale, nk, c1)
            fj = ng + hj
            if fj <= fi:
                st[ns] = sj
                ns += 1
                continue
            if pj & QUEUED:
                p = pos[sj]
            else:
                p = size  # push: sift up from a hole at the end
                size += 1
                par[sj] |= QUEUED
            while p > 0:
                q = (p - 1) >> 1
                if not _before(fj, hj, hf[q], hh[q]):
                    break
                hf[p] = hf[q]
                hh[p] = hh[q]
                hv[p] = hv[q]
                pos[hv[p]] = p
                p = q
            hf[p] = fj
            hh[p] = hj
            hv[p] = sj
            pos[sj] = p
    return False, size, ns, expanded


@njit(cache=True)
def trace(par, wp, ntc, s, t):  # pragma: no cover - compiled
    """Flat indices of the path from s to t, following the parent steps back from t."""
    m = 1
    r, c = t // wp, t % wp
    j = t
    while j != s:
        k = par[_sidx(r, c, ntc)] & 7
        r -= DROW[k]
        c -= DCOL[k]
        j = r * wp + c
        m += 1
    path = np.empty(m, np.int64)
    r, c = t // wp, t % wp
    for q in range(m - 1, -1, -1):
        path[q] = r * wp + c
        if q:
            k = par[_sidx(r, c, ntc)] & 7
            r -= DROW[k]
            c -= DCOL[k]
    return path


@njit(cache=True)
def astar(pc, wp, s, t, hscale, nk, enter, cut, dlen, par):  # pragma: no cover - compiled
    """A* from flat index s to t. Returns (cost, expanded, path as flat indices from s).

    ``nk`` is 4 or 8 (the first nk steps of the neighbour table), ``enter`` chooses the
    step cost ``length * cost[b]`` over ``length * (cost[a] + cost[b]) / 2``, ``cut``
    allows a diagonal past a blocked corner, ``dlen`` is the diagonal's length.
    ``par`` is the zeroed per-cell byte (see :data:`SEEN`; :func:`state_size` cells,
    tiled, see :data:`TILE_BITS`), from the caller, whose calloc'd pages stay untouched
    until the search reaches them; g (float64) and the heap positions (int32) are
    allocated here unfilled (plain pages, faulted in only where the search goes; the
    flag byte says where they hold a value).

    The open list is an indexed binary heap of (f, h, cell) entries: a cell whose g
    improves moves up in place. Ties in f go to the smaller h (the deeper cell).
    A neighbour whose f is no more than that of the cell being expanded is itself a
    least-f cell (the heuristic is consistent, so f never falls along a step), so it
    goes on a stack that is expanded before the heap is touched again: on uniform
    ground, where f stays level along the way to the goal, many cells never enter the
    heap (a cell expanded from the stack may leave an entry in the heap, skipped when
    it surfaces).
    """
    ntc = (wp + _TM) >> _TB
    g = np.empty(par.size, np.float64)
    pos = np.empty(par.size, np.int32)
    cap = 1024
    hf = np.empty(cap, np.float64)
    hh = np.empty(cap, np.float64)
    hv = np.empty(cap, np.int64)
    st = np.empty(cap, np.int64)
    ss = _sidx(s // wp, s % wp, ntc)
    st[0] = ss
    g[ss] = 0.0
    par[ss] = SEEN
    size, ns, expanded = 0, 1, 0
    while True:
        # The search runs in a loop whose arrays are never reassigned (that keeps it
        # fast); it returns when the heap or the stack may not hold another expansion.
        full, size, ns, expanded = _astar_run(pc, wp, ntc, t, hscale, nk, enter, cut, dlen, g, par, pos, hf,
                                              hh, hv, size, st, ns, expanded)
        if not full:
            break
        if size + 8 > hf.size:
            cap = 2 * hf.size
            nf = np.empty(cap, np.float64)
            nf[:size] = hf[:size]
            hf = nf
            nh = np.empty(cap, np.float64)
            nh[:size] = hh[:size]
            hh = nh
            nv = np.empty(cap, np.int64)
            nv[:size] = hv[:size]
            hv = nv
        if ns + 8 > st.size:
            nst = np.empty(2 * st.size, np.int64)
            nst[:ns] = st[:ns]
            st = nst
    st_ = _sidx(t // wp, t % wp, ntc)
    if not par[st_] & CLOSED:
        return INF, expanded, np.empty(0, np.int64)
    return g[st_], expanded, trace(par, wp, ntc, s, t)


@njit(cache=True)
def _bucket_run(pc, wp, ntc, t, hscale, nk, enter, cut, dlen, unit, mask, g, par, head, ecell, enext, top,
                free, count, cur, expanded):  # pragma: no cover - compiled
    """The loop of :func:`astar_buckets`; returns (status, top, free, count, cur, expanded),
    status 0 when done, 1 when the entry pool needs room, 2 when an f value is no whole
    multiple of ``unit`` or lies a ring's length or more above the least (no bucket
    queue then: the caller uses the heap).

    Entries are tiled state indices; ``t`` is the goal's flat index.
    """
    tr, tc = t // wp, t % wp
    c1 = dlen - 1.0
    room = ecell.size - 8
    level_j = np.empty(8, np.int64)
    level_d = np.empty(8, np.int64)
    while count > 0:
        if top > room:
            return 1, top, free, count, cur, expanded
        b = cur & mask
        while head[b] < 0:
            cur += 1
            b = cur & mask
        e = head[b]
        head[b] = enext[e]
        si = ecell[e]
        enext[e] = free
        free = e
        count -= 1
        if par[si] & CLOSED:
            continue  # an older entry of a cell expanded from a cheaper one
        par[si] |= CLOSED
        expanded += 1
        r, c = _cell(si, ntc)
        i = r * wp + c
        if i == t:
            break
        gi, ci = np.float64(g[si]), pc[i]
        nlevel = 0
        for k in range(nk):
            dr, dc = DROW[k], DCOL[k]
            j = i + dr * wp + dc
            cj = pc[j]
            if cj == INF or (k >= 4 and not cut and (pc[i + dr * wp] == INF or pc[i + dc] == INF)):
                continue
            ng = gi + _weight(ci, cj, k, enter, dlen)
            sj = _sidx(r + dr, c + dc, ntc)
            pj = par[sj]
            if pj & SEEN and not ng < g[sj]:
                continue
            x = (ng + _heuristic(r + dr, c + dc, tr, tc, hscale, nk, c1)) / unit
            key = np.int64(x)
            if key != x or key - cur > mask or ng > G32_EXACT:
                return 2, top, free, count, cur, expanded
            g[sj] = ng
            par[sj] = SEEN | k
            if key <= cur:
                # f as low as the cell's own: expanded next; sorted below so that the
                # one nearest the goal (Euclidean) comes first
                ar, ac = r + dr - tr, c + dc - tc
                d2 = ar * ar + ac * ac
                q = nlevel
                while q > 0 and level_d[q - 1] < d2:
                    level_d[q] = level_d[q - 1]
                    level_j[q] = level_j[q - 1]
                    q -= 1
                level_d[q] = d2
                level_j[q] = sj
                nlevel += 1
                continue
            if free >= 0:
                e = free
                free = enext[e]
            else:
                e = top
                top += 1
            ecell[e] = sj
            b = key & mask
            enext[e] = head[b]
            head[b] = e
            count += 1
        b = cur & mask
        for q in range(nlevel):  # farthest first, so the nearest is on top of the list
            if free >= 0:
                e = free
                free = enext[e]
            else:
                e = top
                top += 1
            ecell[e] = level_j[q]
            enext[e] = head[b]
            head[b] = e
            count += 1
    return 0, top, free, count, cur, expanded


@njit(cache=True)
def astar_buckets(pc, wp, s, t, hscale, nk, enter, cut, dlen, unit, par):  # pragma: no cover
    """A* as :func:`astar` while every f value is a whole multiple of ``unit`` (whole-number
    costs, steps of one length): the open list is then a ring of buckets, one per value
    of f / unit (an O(1) queue instead of a heap), each a last-in first-out list, so
    among cells of equal f the newest, deepest one is expanded first (and of the cells
    one expansion adds at the same f, the one nearest the goal). A cell whose g improves
    is queued again and its older entry skipped when it comes up. State as in
    :func:`astar`, less the heap positions, and with g in float32 (4 bytes a cell):
    whole multiples of ``unit`` up to :data:`G32_EXACT` are exact there.

    Returns (ok, cost, expanded, path); ok is False, and the search abandoned, as soon
    as an f value is no whole multiple of ``unit`` or lies :data:`BUCKETS` or more above
    the least queued one (a step dearer than the ring holds), or a g exceeds
    :data:`G32_EXACT`.
    """
    ntc = (wp + _TM) >> _TB
    g = np.empty(par.size, np.float32)  # whole multiples of unit up to G32_EXACT: exact in float32
    head = np.full(BUCKETS, -1, np.int32)
    ecell = np.empty(1024, np.int32)
    enext = np.empty(1024, np.int32)
    ss = _sidx(s // wp, s % wp, ntc)
    g[ss] = 0.0
    par[ss] = SEEN
    x = _heuristic(s // wp, s % wp, t // wp, t % wp, hscale, nk, dlen - 1.0) / unit
    cur = np.int64(x)
    if cur != x:
        return False, INF, 0, np.empty(0, np.int64)
    ecell[0] = ss
    enext[0] = -1
    head[cur & (BUCKETS - 1)] = 0
    top, free, count, expanded = 1, -1, 1, 0
    while True:
        status, top, free, count, cur, expanded = _bucket_run(pc, wp, ntc, t, hscale, nk, enter, cut, dlen,
                                                              unit, BUCKETS - 1, g, par, head, ecell, enext,
                                                              top, free, count, cur, expanded)
        if status == 2:
            return False, INF, expanded, np.empty(0, np.int64)
        if status == 0:
            break
        ne = np.empty(2 * ecell.size, np.int32)
        ne[:top] = ecell[:top]
        ecell = ne
        nn = np.empty(2 * enext.size, np.int32)
        nn[:top] = enext[:top]
        enext = nn
    st_ = _sidx(t // wp, t % wp, ntc)
    if not par[st_] & CLOSED:
        return True, INF, expanded, np.empty(0, np.int64)
    return True, np.float64(g[st_]), expanded, trace(par, wp, ntc, s, t)


# ----------------------------------------------------------------- D* Lite


@njit(cache=True)
def dstar_update_vertex(pc, wp, g, rhs, pos, hv, k1, k2, size, v, sr, sc, hscale, km):  # pragma: no cover
    """Queue v with its key if inconsistent (g != rhs), else take it off; returns the size."""
    gv, rv = g[v], rhs[v]
    if gv != rv:
        m = gv if gv < rv else rv
        a = m + octile(v, sr, sc, wp, hscale) + km
        p = pos[v]
        if p < 0 or k1[p] != a or k2[p] != m:
            size = _queue(hv, k1, k2, pos, size, v, a, m)
    elif pos[v] >= 0:
        size = _dequeue(hv, k1, k2, pos, size, v)
    return size


@njit(cache=True)
def dstar_compute(pc, wp, g, rhs, pos, hv, k1, k2, size, s, t, hscale, km, full):  # pragma: no cover
    """ComputeShortestPath of the optimised D* Lite [Koenig & Likhachev 2002, Fig. 4].

    Returns (hv, k1, k2, size, expanded): the heap arrays are new when they had to grow.
    Keys are compared with a relative 1e-9 allowance in the stopping test, so that two
    keys equal in exact arithmetic but an ulp apart are still processed (processing
    more vertices is always safe).
    """
    expanded = 0
    while True:
        more, size, expanded = _dstar_run(pc, wp, g, rhs, pos, hv, k1, k2, size, s, t, hscale, km, full,
                                          expanded)
        if not more:
            return hv, k1, k2, size, expanded
        hv, k1, k2 = grow(hv, k1, k2)


@njit(cache=True)
def _dstar_run(pc, wp, g, rhs, pos, hv, k1, k2, size, s, t, hscale, km, full, expanded):  # pragma: no cover
    """The loop of :func:`dstar_compute`; returns (more, size, expanded), more when the
    heap may not hold another step's insertions (at most 9)."""
    sr, sc = s // wp, s % wp
    room = hv.size - 9
    while size > 0:
        if size > room:
            return True, size, expanded
        u = hv[0]
        a, b = k1[0], k2[0]
        gs, rs = g[s], rhs[s]
        ks = (gs if gs < rs else rs) + km
        if not full and a > ks + 1e-9 * (1.0 + ks) and not rs > gs:
            break
        gu, ru = g[u], rhs[u]
        m = gu if gu < ru else ru
        na = m + octile(u, sr, sc, wp, hscale) + km
        if a < na or (a == na and b < m):
            size = _queue(hv, k1, k2, pos, size, u, na, m)
            continue
        expanded += 1
        if gu > ru:  # overconsistent: settle u, offer it to its neighbours
            g[u] = ru
            size = _dequeue(hv, k1, k2, pos, size, u)
            for k in range(8):
                w = step_cost(pc, u, k, wp)
                if w == INF:
                    continue
                v = u + DROW[k] * wp + DCOL[k]
                x = w + ru
                if x < rhs[v] and v != t:
                    rhs[v] = x
                    size = dstar_update_vertex(pc, wp, g, rhs, pos, hv, k1, k2, size, v, sr, sc, hscale, km)
        else:  # underconsistent: raise u, re-derive whoever leaned on it
            g[u] = INF
            for k in range(8):
                w = step_cost(pc, u, k, wp)
                if w == INF:
                    continue
                v = u + DROW[k] * wp + DCOL[k]
                if v == t or rhs[v] != w + gu:
                    continue  # v's rhs did not come through u
                rhs[v] = best_rhs(pc, wp, g, v)
                size = dstar_update_vertex(pc, wp, g, rhs, pos, hv, k1, k2, size, v, sr, sc, hscale, km)
            size = dstar_update_vertex(pc, wp, g, rhs, pos, hv, k1, k2, size, u, sr, sc, hscale, km)
    return False, size, expanded


@njit(cache=True)
def best_rhs(pc, wp, g, v):  # pragma: no cover - compiled
    best = INF
    for k in range(8):
        w = step_cost(pc, v, k, wp)
        if w != INF:
            x = w + g[v + DROW[k] * wp + DCOL[k]]
            if x < best:
                best = x
    return best


@njit(cache=True)
def dstar_cells_changed(pc, wp, g, rhs, pos, hv, k1, k2, size, cells, t, s, hscale, km):  # pragma: no cover
    """Re-derive rhs of ``cells`` (flat indices whose outgoing steps changed) and requeue.

    Returns (hv, k1, k2, size); the heap arrays are new when they had to grow.
    """
    while hv.size < size + cells.size:
        hv, k1, k2 = grow(hv, k1, k2)
    size = _cells_changed(pc, wp, g, rhs, pos, hv, k1, k2, size, cells, t, s, hscale, km)
    return hv, k1, k2, size


@njit(cache=True)
def _cells_changed(pc, wp, g, rhs, pos, hv, k1, k2, size, cells, t, s, hscale, km):  # pragma: no cover
    sr, sc = s // wp, s % wp
    for q in range(cells.size):
        u = cells[q]
        if u != t:
            rhs[u] = best_rhs(pc, wp, g, u)
        size = dstar_update_vertex(pc, wp, g, rhs, pos, hv, k1, k2, size, u, sr, sc, hscale, km)
    return size


@njit(cache=True)
def dstar_rekey(wp, g, rhs, pos, hv, k1, k2, size, s, hscale):  # pragma: no cover - compiled
    """Recompute every queued key from start s with km = 0, then restore the heap order."""
    sr, sc = s // wp, s % wp
    for p in range(size):
        v = hv[p]
        m = g[v] if g[v] < rhs[v] else rhs[v]
        k1[p], k2[p] = m + octile(v, sr, sc, wp, hscale), m
    for p in range(size // 2 - 1, -1, -1):
        _sift_down(hv, k1, k2, pos, p, size)


@njit(cache=True)
def dstar_extract(pc, wp, g, s, t, max_steps):  # pragma: no cover - compiled
    """Walk from s by least step cost + g, at most max_steps steps (or to t).

    Returns (flat indices, their total step cost, ok); ok is False when the walk does
    not make g fall strictly (a stale g that could send it in a circle).
    """
    out = np.empty(min(max_steps, pc.size) + 1, np.int64)
    out[0] = s
    m = 1
    u = s
    total = 0.0
    while u != t and m <= max_steps:
        best, bv, bw = INF, -1, INF
        for k in range(8):
            w = step_cost(pc, u, k, wp)
            if w == INF:
                continue
            v = u + DROW[k] * wp + DCOL[k]
            x = w + g[v]
            if x < best:
                best, bv, bw = x, v, w
        if bv < 0 or not g[bv] < g[u] and u != s:
            return out[:m], total, False
        total += bw
        out[m] = bv
        m += 1
        u = bv
    return out[:m], total, True
