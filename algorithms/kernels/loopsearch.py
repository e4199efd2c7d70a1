"""Correlative loop search: fit a scan to the *old* cells of a particle's map over a wide window.

A particle that comes back to a place it mapped long ago is off by the drift of the whole loop,
often by more than the hill-climbing matcher reaches (it follows the likelihood's gradient a
few tenths of a metre). These kernels search a whole window of translations and turns
exhaustively (the correlative matcher of Olson 2009, on a hit mask): every pose of the window is
scored by how many beam end points fall within ``hit`` of a cell first hit long ago (its
``STAMP`` below ``oldest``: a place the robot mapped before the path just driven).

- ``old_mask``: the old occupied cells (log-odds > 0, stamp < oldest) of one particle in a crop.
- ``old_fraction``: how many of a pose's beams end in a cell within ``hit`` cells of an old
  occupied cell, read from the tiles (no crop needed): the search's count for the unshifted scan.
- ``recent_only``: how many of a pose's beams end near an occupied cell of the particle's map but
  near no old one: what only the map made since ``oldest`` explains.
- ``correlate``: hit counts of every (turn, row shift, column shift) of a scan over a near-mask.
- ``dilate_square`` / ``dilate_disk``: a 0/1 mask grown by a square or a disk of cells (what
  ``scipy.ndimage.maximum_filter`` / ``binary_dilation`` give, the same cells, without their
  per-call generality: one pass of running counts, or the disk written around each set cell).
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from ._jit import PARALLEL

from .tilemap import LOGODDS, STAMP, TILE_MASK, TILE_SHIFT


@njit(cache=True, parallel=PARALLEL)
def old_mask(pool, table, p, i0, j0, h, w, rows, cols, oldest):
    """uint8 (h, w): 1 where cell (i0 + a, j0 + b) of particle p is occupied and was first hit at a
    stamp below ``oldest``; cells outside the map are 0."""
    out = np.zeros((h, w), dtype=np.uint8)
    b0 = max(0, -j0)
    b1 = min(w, cols - j0)
    for a in prange(h):
        i = i0 + a
        if i < 0 or i >= rows:
            continue
        li = i & TILE_MASK
        b = b0
        while b < b1:  # tile by tile along the row: the shared unknown tile (0) holds no cell
            j = j0 + b
            t = table[p, i >> TILE_SHIFT, j >> TILE_SHIFT]
            end = min(b1, b + (TILE_MASK + 1) - (j & TILE_MASK))
            if t != 0:
                for bb in range(b, end):
                    lj = (j0 + bb) & TILE_MASK
                    if pool[t, LOGODDS, li, lj] > 0 and pool[t, STAMP, li, lj] < oldest:
                        out[a, bb] = 1
            b = end
    return out


@njit(cache=True)
def dilate_square(mask, r):
    """uint8 (h, w): 1 where a set cell of the 0/1 ``mask`` lies within ``r`` cells in both axes,
    cells outside the mask unset (``scipy.ndimage.maximum_filter(mask, size=2 * r + 1,
    mode="constant")``): running counts of set cells along each row, then down each column."""
    h, w = mask.shape
    rows = np.zeros((h, w), dtype=np.uint8)
    for i in range(h):
        n = 0
        for j in range(min(r, w)):
            n += mask[i, j] != 0
        for j in range(w):
            if j + r < w:
                n += mask[i, j + r] != 0
            if j - r - 1 >= 0:
                n -= mask[i, j - r - 1] != 0
            rows[i, j] = 1 if n > 0 else 0
    out = np.zeros((h, w), dtype=np.uint8)
    cnt = np.zeros(w, dtype=np.int64)
    for i in range(min(r, h)):
        for j in range(w):
            cnt[j] += rows[i, j]
    for i in range(h):
        if i + r < h:
            for j in range(w):
                cnt[j] += rows[i + r, j]
        if i - r - 1 >= 0:
            for j in range(w):
                cnt[j] -= rows[i - r - 1, j]
        for j in range(w):
            out[i, j] = 1 if cnt[j] > 0 else 0
    return out


@njit(cache=True)
def dilate_disk(mask, hit):
    """uint8 (h, w): 1 within ``hit`` cells, centre to centre, of a set cell of the 0/1 ``mask``
    (``scipy.ndimage.binary_dilation`` by the structure ``di^2 + dj^2 <= hit^2``, borders unset)."""
    h, w = mask.shape
    k = int(np.ceil(hit))
    h2 = hit * hit
    out = np.zeros((h, w), dtype=np.uint8)
    for i in range(h):
        for j in range(w):
            if mask[i, j] == 0:
                continue
            for a in range(max(-k, -i), min(k, h - 1 - i) + 1):
                for b in range(max(-k, -j), min(k, w - 1 - j) + 1):
                    if a * a + b * b <= h2:
                        out[i + a, j + b] = 1
    return out


@njit(cache=True)
def old_fraction(pool, table, p, x, y, th, ranges, ca, sa, bidx, ox, oy, res, rows, cols, max_range, min_range,
                 hit, oldest):
    """(beams whose end point's cell lies within ``hit`` cells, centre to centre, of an old occupied
    cell, valid beams) of the pose (x, y, th) in particle p's map: what ``correlate`` counts for
    the unshifted scan on the old cells dilated by ``hit``. Beams at or beyond ``max_range`` or
    below ``min_range`` are not valid."""
    c = np.cos(th)
    s = np.sin(th)
    h2 = hit * hit
    r_cells = int(np.floor(hit))
    n = 0
    v = 0
    for kk in range(bidx.shape[0]):
        k = bidx[kk]
        r = ranges[k]
        if r >= max_range or r < min_range or r != r:
            continue
        v += 1
        cj = int(np.floor((x + r * (c * ca[k] - s * sa[k]) - ox) / res))
        ci = int(np.floor((y + r * (s * ca[k] + c * sa[k]) - oy) / res))
        found = False
        for di in range(-r_cells, r_cells + 1):
            i = ci + di
            if found:
                break
            if i < 0 or i >= rows:
                continue
            for dj in range(-r_cells, r_cells + 1):
                j = cj + dj
                if j < 0 or j >= cols or di * di + dj * dj > h2:
                    continue
                t = table[p, i >> TILE_SHIFT, j >> TILE_SHIFT]
                li = i & TILE_MASK
                lj = j & TILE_MASK
                if pool[t, LOGODDS, li, lj] > 0 and pool[t, STAMP, li, lj] < oldest:
                    found = True
                    break
        if found:
            n += 1
    return n, v


@njit(cache=True)
def recent_only(pool, table, p, x, y, th, ranges, ca, sa, bidx, ox, oy, res, rows, cols, max_range, min_range,
                hit, oldest):
    """Beams of the pose (x, y, th) whose end point's cell lies within ``hit`` cells of an occupied
    cell of particle p's map and of no old one (stamp below ``oldest``): the beams only the map
    made since then explains, as ``old_fraction`` counts them (the same cells and validity)."""
    c = np.cos(th)
    s = np.sin(th)
    h2 = hit * hit
    r_cells = int(np.floor(hit))
    m = 0
    for kk in range(bidx.shape[0]):
        k = bidx[kk]
        r = ranges[k]
        if r >= max_range or r < min_range or r != r:
            continue
        cj = int(np.floor((x + r * (c * ca[k] - s * sa[k]) - ox) / res))
        ci = int(np.floor((y + r * (s * ca[k] + c * sa[k]) - oy) / res))
        old = False
        new = False
        for di in range(-r_cells, r_cells + 1):
            i = ci + di
            if old:
                break
            if i < 0 or i >= rows:
                continue
            for dj in range(-r_cells, r_cells + 1):
                j = cj + dj
                if j < 0 or j >= cols or di * di + dj * dj > h2:
                    continue
                t = table[p, i >> TILE_SHIFT, j >> TILE_SHIFT]
                li = i & TILE_MASK
                lj = j & TILE_MASK
                if pool[t, LOGODDS, li, lj] > 0:
                    if pool[t, STAMP, li, lj] < oldest:
                        old = True
                        break
                    new = True
        if new and not old:
            m += 1
    return m


@njit(cache=True, parallel=PARALLEL)
def correlate(near, i0, j0, ox, oy, res, x, y, th, ranges, ca, sa, bidx, max_range, min_range, reach, stride,
              turn_step, turns):
    """Hit counts (2 turns + 1, 2 reach + 1, 2 reach + 1) int32 of the scan from (x, y, th) turned by
    (a - turns) x ``turn_step`` rad about (x, y) and shifted by ((di - reach) stride, (dj - reach)
    stride) cells (rows in y, columns in x): how many end points fall on a set cell of ``near``,
    the crop of the map (origin (ox, oy)) whose cell (0, 0) is the map's cell (i0, j0). End points
    whose shifted window leaves the crop count only where it is inside.

    With ``stride`` k > 1, ``turn_step`` k times the fine one and ``near`` dilated by a further
    hit + 3 cells (``coarse_radius``), each count bounds the fine counts of every pose within
    (k - 1) / 2 cells and half a coarse turn of it: the search's branch-and-bound test."""
    H, W = near.shape
    nt = 2 * turns + 1
    S = 2 * reach + 1
    counts = np.zeros((nt, S, S), dtype=np.int32)
    for a in prange(nt):
        t = th + (a - turns) * turn_step
        c = np.cos(t)
        s = np.sin(t)
        for kk in range(bidx.shape[0]):
            k = bidx[kk]
            r = ranges[k]
            if r >= max_range or r < min_range or r != r:
                continue
            cj = int(np.floor((x + r * (c * ca[k] - s * sa[k]) - ox) / res)) - j0
            ci = int(np.floor((y + r * (s * ca[k] + c * sa[k]) - oy) / res)) - i0
            for di in range(S):
                ii = ci + (di - reach) * stride
                if ii < 0 or ii >= H:
                    continue
                row = near[ii]
                for dj in range(S):
                    jj = cj + (dj - reach) * stride
                    if 0 <= jj < W and row[jj]:
                        counts[a, di, dj] += 1
    return counts


@njit(cache=True)
def correlate_bounded(near, i0, j0, ox, oy, res, x, y, th, ranges, ca, sa, bidx, max_range, min_range, reach,
                      turn_step, turns, bound, stride, floor):
    """``correlate``'s fine counts (stride 1), computed only for the poses whose coarse bound (the
    ``correlate`` of stride ``stride`` (odd), ``bound``) is at least ``floor``; the others read 0.
    Each pruned pose's count is at most its bound, so below ``floor``: every count that reaches it
    is the full search's, and so are the maximum and its plateau wherever the maximum reaches it.
    The loop search asks for a best pose of at least ``need`` beaten by none elsewhere within the
    uniqueness margin; with ``floor`` = need - margin its decision is the full search's, at the
    cost of the poses a loop can still be at (away from loops, a few in a thousand)."""
    H, W = near.shape
    nt = 2 * turns + 1
    S = 2 * reach + 1
    counts = np.zeros((nt, S, S), dtype=np.int32)
    turns_c = (bound.shape[0] - 1) // 2
    reach_c = (bound.shape[1] - 1) // 2
    half = stride // 2
    B = bidx.shape[0]
    ci = np.empty(B, dtype=np.int64)
    cj = np.empty(B, dtype=np.int64)
    for a in range(nt):
        ac = (a - turns + half + stride * turns_c) // stride  # the coarse turn within half a coarse step
        any_live = False
        for dic in range(bound.shape[1]):
            for djc in range(bound.shape[2]):
                if bound[ac, dic, djc] >= floor:
                    any_live = True
                    break
            if any_live:
                break
        if not any_live:
            continue
        t = th + (a - turns) * turn_step
        c = np.cos(t)
        s = np.sin(t)
        nb = 0
        for kk in range(B):
            k = bidx[kk]
            r = ranges[k]
            if r >= max_range or r < min_range or r != r:
                continue
            cj[nb] = int(np.floor((x + r * (c * ca[k] - s * sa[k]) - ox) / res)) - j0 - reach
            ci[nb] = int(np.floor((y + r * (s * ca[k] + c * sa[k]) - oy) / res)) - i0 - reach
            nb += 1
        for di in range(S):
            dic = (di - reach + half + stride * reach_c) // stride
            for dj in range(S):
                djc = (dj - reach + half + stride * reach_c) // stride
                if bound[ac, dic, djc] < floor:
                    continue
                n = 0
                for b in range(nb):
                    ii = ci[b] + di
                    jj = cj[b] + dj
                    if 0 <= ii < H and 0 <= jj < W and near[ii, jj]:
                        n += 1
                counts[a, di, dj] = n
    return counts


def coarse_radius(hit, far_turn):
    """Cells by which a coarse search's mask is dilated beyond the old cells (``correlate``): a fine
    pose within one cell per axis and half a coarse turn of a coarse one moves an end point by
    under sqrt 2 cells of shift plus ``far_turn`` cells of turn at the farthest beam, and each of
    the two end point cells is floored (under sqrt 2 more); the fine mask is dilated by ``hit``."""
    return int(np.ceil(hit + far_turn + 2.0 * np.sqrt(2.0)))
