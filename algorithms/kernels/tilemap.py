"""Copy-on-write tiled log-odds grids, one per particle, sharing unchanged tiles.

Layout: ``pool`` (P, 5, T, T) float32 holds tile contents, five channels per cell: the log-odds
(``LOGODDS``), the sums of the beam end points' positions inside the cell (``SUM_X``, ``SUM_Y``,
in cell units from the cell's lower-left corner) and the number of end points (``HITS``), so that
the measurement model can use the mean end point of a cell rather than its centre (as GMapping's
cells do), and the stamp of the scan whose end point hit the cell first (``STAMP``: the robot's
odometry travel then, in metres), so that a matcher can tell the map of a place the particle has
come back to from the map it has just made; ``table`` (N, TY, TX) int32 maps each
particle's tile slot to a pool tile; ``refcnt`` (P,) counts table references. Tile 0 is the shared
"unknown" tile (all zeros) and is never written. A particle may write a tile only when it is its
sole owner (refcnt == 1); otherwise the tile is copied first. Writing happens in three phases so
that particles update in parallel without racing on the free list:

1. ``mark_cow`` (parallel): which of its tiles each particle's scan will touch that it does not
   own alone.
2. ``assign_cow``: give each such slot a private copy (slots planned serially, in proportion to
   tiles, not cells; the copies made in parallel).
3. ``integrate_scans`` (parallel): add the log-odds of each beam's free cells and hit cell.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from ._jit import INNER, PARALLEL

from .raycast import dda_init

TILE_SHIFT = 4
TILE = 1 << TILE_SHIFT
TILE_MASK = TILE - 1
LOGODDS, SUM_X, SUM_Y, HITS, STAMP = 0, 1, 2, 3, 4
CHANNELS = 5


@njit(cache=True, fastmath=False, **INNER)
def tile_get(pool, table, p, i, j, rows, cols):
    if i < 0 or j < 0 or i >= rows or j >= cols:
        return np.float32(0.0)
    return pool[table[p, i >> TILE_SHIFT, j >> TILE_SHIFT], LOGODDS, i & TILE_MASK, j & TILE_MASK]


@njit(cache=True, **INNER)
def _beam_length(r, max_range, usable_range):
    """Length (m) to trace and whether the beam ends in a hit."""
    if r >= max_range or r != r:
        return min(usable_range, max_range), False
    if r > usable_range:
        return usable_range, False
    return r, True


@njit(cache=True, parallel=PARALLEL)
def mark_cow(table, refcnt, poses, ranges, ca, sa, ox, oy, res, rows, cols, max_range,
             usable_range, min_range, need):
    """Set need[p, ti, tj] where particle p's scan touches a tile it does not own alone.

    The beams are traced at tile resolution (a tile is crossed by a segment exactly when one of
    its cells is), so this costs a sixteenth of the cell traversal. Returns the count per particle.
    """
    N = poses.shape[0]
    B = ranges.shape[0]
    TY = table.shape[1]
    TX = table.shape[2]
    tres = res * TILE
    counts = np.zeros(N, dtype=np.int64)
    for p in prange(N):
        c = np.cos(poses[p, 2])
        s = np.sin(poses[p, 2])
        px = (poses[p, 0] - ox) / tres
        py = (poses[p, 1] - oy) / tres
        cnt = 0
        for b in range(B):
            r = ranges[b]
            if r < min_range:
                continue
            length, hit = _beam_length(r, max_range, usable_range)
            dist = length / tres
            bc = c * ca[b] - s * sa[b]
            bs = s * ca[b] + c * sa[b]
            ti, tj, step_i, step_j, tmx, tmy, tdx, tdy = dda_init(px, py, bc, bs)
            while True:  # Amanatides & Woo at tile resolution, start and end tile included
                if ti >= 0 and tj >= 0 and ti < TY and tj < TX and not need[p, ti, tj]:
                    t = table[p, ti, tj]
                    if t == 0 or refcnt[t] > 1:
                        need[p, ti, tj] = True
                        cnt += 1
                if tmx < tmy:
                    if tmx > dist:
                        break
                    tj += step_j
                    tmx += tdx
                else:
                    if tmy > dist:
                        break
                    ti += step_i
                    tmy += tdy
        counts[p] = cnt
    return counts


@njit(cache=True)
def _plan_cow(table, refcnt, need, free_stack, nfree, src, dst):
    """Serial part of ``assign_cow``: pick a free tile for every needed slot, fix the tables and
    reference counts, and list the copies (src[k] -> dst[k]). Returns (copies, new free count)."""
    N, TY, TX = table.shape
    n = 0
    for p in range(N):
        for ti in range(TY):
            for tj in range(TX):
                if not need[p, ti, tj]:
                    continue
                need[p, ti, tj] = False
                s = table[p, ti, tj]
                if s != 0 and refcnt[s] == 1:
                    continue  # the other sharers copied it already: this one owns it now
                nfree -= 1
                d = free_stack[nfree]
                if s != 0:
                    refcnt[s] -= 1
                refcnt[d] = 1
                table[p, ti, tj] = d
                src[n] = s
                dst[n] = d
                n += 1
    return n, nfree


@njit(cache=True, parallel=PARALLEL)
def _copy_tiles(pool, src, dst, n):
    # element by element: an array assignment compiles numba's shape-mismatch error path (its
    # string formatting), several seconds of a first run for a copy of known shape. One flat loop
    # over a tile's cells and channels (the pool is C-contiguous: a tile is one run of memory)
    # rather than three nested ones: the same values, a fifth less time (`scene_2`, `fastslam-de`,
    # 100 particles: 1.44-1.47 -> 1.18-1.21 s of a run's copies).
    flat = pool.reshape(pool.shape[0], -1)
    m = flat.shape[1]
    for k in prange(n):
        d = dst[k]
        s = src[k]
        for e in range(m):
            flat[d, e] = flat[s, e]


def assign_cow(pool, table, refcnt, need, free_stack, nfree, total):
    """Give every needed slot (``total`` of them at most) a private copy of its tile; returns the
    new free count. The slots are planned serially (one free list), the tiles copied in parallel."""
    src = np.empty(max(total, 1), dtype=np.int32)
    dst = np.empty(max(total, 1), dtype=np.int32)
    n, nfree = _plan_cow(table, refcnt, need, free_stack, nfree, src, dst)
    _copy_tiles(pool, src, dst, n)
    return nfree


@njit(cache=True, parallel=PARALLEL)
def integrate_scans(pool, table, refcnt, poses, ranges, ca, sa, ox, oy, res, rows, cols, max_range,
                    usable_range, min_range, l_free, l_occ, l_min, l_max, stamp=0.0):
    """Add one scan to each particle's grid at its pose: free cells along beams, the hit cell; a
    cell hit for the first time gets ``stamp``.

    One Amanatides & Woo traversal per beam (every cell the segment crosses), walked in runs: inside a
    tile the cell index is tile-local and the tile is looked up once per run, so the inner loop
    only steps and writes. A tile the particle does not own alone is never written; cells outside
    the map are skipped (one at a time, so re-entering the map is seen)."""
    N = poses.shape[0]
    B = ranges.shape[0]
    for p in prange(N):
        c = np.cos(poses[p, 2])
        s = np.sin(poses[p, 2])
        px = (poses[p, 0] - ox) / res
        py = (poses[p, 1] - oy) / res
        for b in range(B):
            r = ranges[b]
            if r < min_range:
                continue
            length, hit = _beam_length(r, max_range, usable_range)
            dist = length / res
            l_end = l_occ if hit else l_free
            ca_ = c * ca[b] - s * sa[b]
            sa_ = s * ca[b] + c * sa[b]
            i, j, step_i, step_j, tmx, tmy, tdx, tdy = dda_init(px, py, ca_, sa_)
            while True:  # one run of cells in one tile (or one cell outside the map)
                li = i & TILE_MASK
                lj = j & TILE_MASK
                inside = i >= 0 and j >= 0 and i < rows and j < cols
                if inside:
                    t = table[p, i >> TILE_SHIFT, j >> TILE_SHIFT]
                    ok = t != 0 and refcnt[t] == 1
                    li_hi = min(TILE_MASK, rows - 1 - (i - li))  # the map may end inside the tile
                    lj_hi = min(TILE_MASK, cols - 1 - (j - lj))
                else:
                    t = 0
                    ok = False
                    li_hi = -1  # leave the run after one step
                    lj_hi = -1
                ended = False
                while True:
                    last = (tmx if tmx < tmy else tmy) > dist
                    if ok:
                        v = pool[t, LOGODDS, li, lj] + (l_end if last else l_free)
                        pool[t, LOGODDS, li, lj] = min(max(v, l_min), l_max)
                        if last and hit:  # the end point's position inside its cell
                            pool[t, SUM_X, li, lj] += min(max(px + dist * ca_ - j, 0.0), 1.0)
                            pool[t, SUM_Y, li, lj] += min(max(py + dist * sa_ - i, 0.0), 1.0)
                            if pool[t, HITS, li, lj] == 0:
                                pool[t, STAMP, li, lj] = stamp
                            pool[t, HITS, li, lj] += 1.0
                    if last:
                        ended = True
                        break
                    if tmx < tmy:
                        j += step_j
                        tmx += tdx
                        lj += step_j
                        if lj < 0 or lj > lj_hi:
                            break
                    else:
                        i += step_i
                        tmy += tdy
                        li += step_i
                        if li < 0 or li > li_hi:
                            break
                if ended:
                    break


@njit(cache=True)
def resample_tables(table, refcnt, idx, free_stack, nfree):
    """New tables for particles ``idx`` (copies of slot indices, tiles shared); frees orphans."""
    N, TY, TX = table.shape
    M = idx.shape[0]
    new = np.empty((M, TY, TX), dtype=table.dtype)
    for m in range(M):
        for ti in range(TY):
            for tj in range(TX):
                t = table[idx[m], ti, tj]
                new[m, ti, tj] = t
                if t != 0:
                    refcnt[t] += 1
    for p in range(N):
        for ti in range(TY):
            for tj in range(TX):
                t = table[p, ti, tj]
                if t != 0:
                    refcnt[t] -= 1
                    if refcnt[t] == 0:
                        free_stack[nfree] = t
                        nfree += 1
    return new, nfree


@njit(cache=True, parallel=PARALLEL)
def dense_of(pool, table, p, rows, cols, channel=LOGODDS):
    """One channel of particle p's grid (rows, cols) as a dense float32 array (default: log-odds)."""
    out = np.empty((rows, cols), dtype=np.float32)
    for i in prange(rows):
        for j in range(cols):
            out[i, j] = pool[table[p, i >> TILE_SHIFT, j >> TILE_SHIFT], channel, i & TILE_MASK, j & TILE_MASK]
    return out
