"""Measurement likelihoods of poses against particles' own tiled maps, scan matching, proposal.

Model parameters travel as one float64 array ``mp`` (indices below), built by
``algorithms.grid_fastslam.GridFastSLAM.reset``.

Two measurement models:
- likelihood field (default): each beam end point is scored by its distance to the nearest
  occupied cell (log-odds > 0) within a window of ``win`` cells, ``p = z_hit exp(-d^2 / 2 s^2) +
  z_rand``; a beam with no occupied cell in its window is unmatched and scores ``z_rand``, the
  field's limit for a far obstacle;
- beam model (Probabilistic Robotics ch. 6.2): the expected range is ray cast in the particle's
  map and the measured range scored by the hit / short / max / random mixture.
No-return beams (r >= max_range) and beams below min_range are skipped by both. NaN ranges must
be refused before they get here: ``score_one`` is compiled with fastmath.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from ._jit import INNER, PARALLEL

from .motion import _wrap, decompose, log_motion_density, motion_stds
from .raycast import dda_init, dda_step
from .swarm import de_select, de_trial, pso_keep_best, pso_step
from .tilemap import HITS, LOGODDS, STAMP, SUM_X, SUM_Y, TILE_MASK, TILE_SHIFT, tile_get

# indices into the model parameter array; OLDEST > 0: only cells first hit at a stamp below it count
(OX, OY, RES, ROWS, COLS, MAXR, MINR, SIGMA, ZHIT, ZRAND, WIN, MODEL, ZSHORT, LSHORT, GAIN, SUBCELL, FRONT,
 OLDEST) = range(18)
N_PARAMS = 18
MODEL_FIELD = 0
MODEL_BEAM = 1
_FAR = 1e30  # 'no occupied cell in the window' (finite: these kernels use fastmath)
MAX_WINDOW = 16
FRONT_STEP = 1.4142135623730951  # cells back along the beam to the cell that must be free
NO_BOUND = -1e300  # score_one's ``bound`` off (finite: fastmath)


@njit(cache=True, fastmath=True, **INNER)  # as it always compiled, inheriting score_one's
def _cast_tiles(pool, table, p, x, y, c, s, mp):
    ox, oy, res = mp[OX], mp[OY], mp[RES]
    rows, cols = int(mp[ROWS]), int(mp[COLS])
    max_range = mp[MAXR]
    px = (x - ox) / res
    py = (y - oy) / res
    i, j, step_i, step_j, tmx, tmy, tdx, tdy = dda_init(px, py, c, s)
    if tile_get(pool, table, p, i, j, rows, cols) > 0:
        return 0.0
    maxc = max_range / res
    while True:
        t, i, j, tmx, tmy = dda_step(i, j, step_i, step_j, tmx, tmy, tdx, tdy)
        if t >= maxc:
            return max_range
        if i < -1 or j < -1 or i > rows or j > cols:
            return max_range
        if tile_get(pool, table, p, i, j, rows, cols) > 0:
            return t * res


@njit(cache=True, fastmath=True, **INNER)
def _front_free(pool, table, p, i, j, ux, uy, rows, cols):
    """Whether the cell one diagonal step (sqrt 2 cells) before cell (i, j) along the beam direction
    (ux, uy) is not occupied: a beam can only end on a surface it sees from the free side."""
    fi = int(np.floor(i + 0.5 - FRONT_STEP * uy))
    fj = int(np.floor(j + 0.5 - FRONT_STEP * ux))
    if fi < 0 or fj < 0 or fi >= rows or fj >= cols:
        return True
    t = table[np.uint64(p), np.uint64(fi >> TILE_SHIFT), np.uint64(fj >> TILE_SHIFT)]
    return pool[np.uint64(t), np.uint64(LOGODDS), np.uint64(fi & TILE_MASK), np.uint64(fj & TILE_MASK)] <= 0


@njit(cache=True, fastmath=True, **INNER)
def _cell_d2(pool, table, p, i, j, fx, fy, subcell, oldest):
    """Squared distance (cells) from (fx, fy) to occupied cell (i, j), or _FAR when it is not (or,
    with ``oldest`` > 0, when it was first hit at a stamp of ``oldest`` or later).

    The indices are unsigned (every one is in range here): numba then compiles no negative-index
    wrap for them, a tenth of a likelihood evaluation."""
    t = np.uint64(table[np.uint64(p), np.uint64(i >> TILE_SHIFT), np.uint64(j >> TILE_SHIFT)])
    li = np.uint64(i & TILE_MASK)
    lj = np.uint64(j & TILE_MASK)
    if pool[t, np.uint64(LOGODDS), li, lj] <= 0:
        return _FAR
    if oldest > 0 and pool[t, np.uint64(STAMP), li, lj] >= oldest:
        return _FAR
    if subcell:
        n = pool[t, np.uint64(HITS), li, lj]
        mx = j + (pool[t, np.uint64(SUM_X), li, lj] / n if n > 0 else 0.5)
        my = i + (pool[t, np.uint64(SUM_Y), li, lj] / n if n > 0 else 0.5)
    else:
        mx = j + 0.5
        my = i + 0.5
    ddx = mx - fx
    ddy = my - fy
    return ddx * ddx + ddy * ddy


@njit(cache=True, fastmath=True, **INNER)
def _nearest_d2(pool, table, p, ci, cj, fx, fy, w, rows, cols, ux, uy, subcell, front, oldest=0.0):
    """Squared distance (cells) from the end point (fx, fy) to the nearest occupied cell (log-odds
    > 0) in the (2w+1)^2 window around cell (ci, cj), or _FAR when there is none.

    A cell's position is the mean of the end points that hit it (``subcell``; GMapping's cells do
    the same), which removes the map's discretisation from the score, or its centre. With
    ``front`` a cell counts only when the cell before it along the beam (ux, uy) is not occupied,
    so a beam is never matched to the far side of a wall or to the inside of a thick one.

    The window is searched in square rings outward from (ci, cj). Every point of a cell in ring r
    lies at least r - 1 + m cells from the end point (m: its distance to the nearest side of its
    own cell), so once the best distance is below that bound no outer ring can beat it and the
    search stops: the result is the window's minimum, at the cost of the few rings around the end
    point where the map has a wall (a wide matching window costs little more than a narrow one)."""
    best = _FAR
    ox = fx - cj
    oy = fy - ci
    m = min(min(ox, 1.0 - ox), min(oy, 1.0 - oy))
    for r in range(w + 1):
        lb = r - 1 + m - 1e-6
        if lb > 0 and best < lb * lb:
            break
        if r == 0:
            if 0 <= ci < rows and 0 <= cj < cols:
                d2 = _cell_d2(pool, table, p, ci, cj, fx, fy, subcell, oldest)
                if d2 < best and (not front or _front_free(pool, table, p, ci, cj, ux, uy, rows, cols)):
                    best = d2
            continue
        j_lo = max(cj - r, 0)
        j_hi = min(cj + r, cols - 1)
        for i in (ci - r, ci + r):  # the ring's bottom and top rows
            if i < 0 or i >= rows:
                continue
            for j in range(j_lo, j_hi + 1):
                d2 = _cell_d2(pool, table, p, i, j, fx, fy, subcell, oldest)
                if d2 < best and (not front or _front_free(pool, table, p, i, j, ux, uy, rows, cols)):
                    best = d2
        i_lo = max(ci - r + 1, 0)
        i_hi = min(ci + r - 1, rows - 1)
        for j in (cj - r, cj + r):  # its left and right columns, corners excluded
            if j < 0 or j >= cols:
                continue
            for i in range(i_lo, i_hi + 1):
                d2 = _cell_d2(pool, table, p, i, j, fx, fy, subcell, oldest)
                if d2 < best and (not front or _front_free(pool, table, p, i, j, ux, uy, rows, cols)):
                    best = d2
    return best


@njit(cache=True, fastmath=True, **INNER)
def score_one(pool, table, p, x, y, th, ranges, ca, sa, bidx, mp, want_log, bound):
    """(log-likelihood, sum of per-beam probabilities, matched beams, valid beams) of one pose.

    With ``want_log`` 0.0 the log-likelihood is not computed (returned as 0). It is a float, never
    a bool or a default: every caller then gets the one compiled version (a literal ``False``, a
    bool variable and an omitted argument were three, each compiled in full).

    With ``bound`` above ``NO_BOUND`` the evaluation stops as soon as the score can no longer exceed
    it, every beam left counted at the largest likelihood a beam can have, and returns -1 valid
    beams: the log-likelihood is bounded with ``want_log`` (where a beam's likelihood is at most 1:
    not the beam model's with its short-reading term over it), the sum of the beams' probabilities
    without. A hill climb that only needs to know whether a neighbour beats its best skips the rest
    of a neighbour that cannot (the scores it does finish, and so every move, are unchanged). The
    stop leaves a margin of 1e-9 of the bound for the rounding of the caller's own comparison."""
    ox, oy, res = mp[OX], mp[OY], mp[RES]
    rows, cols = int(mp[ROWS]), int(mp[COLS])
    max_range, min_range = mp[MAXR], mp[MINR]
    sigma = mp[SIGMA]
    z_hit, z_rand = mp[ZHIT], mp[ZRAND]
    w = int(mp[WIN])
    subcell = mp[SUBCELL] != 0
    front = mp[FRONT] != 0
    oldest = mp[OLDEST]
    inv2s2 = 0.5 / (sigma * sigma)
    c = np.cos(th)
    s = np.sin(th)
    ll = 0.0
    prod = 1.0
    sp = 0.0
    matched = 0
    valid = 0
    beam = mp[MODEL] == MODEL_BEAM
    want = want_log != 0.0
    nb = bidx.shape[0]
    pmax = z_hit + z_rand + (mp[ZSHORT] if beam else 0.0)  # a beam's largest likelihood
    # the log-likelihood is bounded where no beam can raise it (pmax <= 1): then the stop is a test
    # of the running product against exp(lim - ll), one comparison a beam and no logarithm
    cut = bound > 0.5 * NO_BOUND and (not want or pmax <= 1.0)
    lim = bound - 1e-9 * (1.0 + abs(bound))
    thr = np.exp(min(lim, 700.0)) if cut and want else 0.0
    for kk in range(nb):
        k = np.uint64(bidx[kk])  # a valid beam index (unsigned: no negative-index wrap)
        r = ranges[k]
        if r >= max_range or r < min_range or r != r:
            continue
        valid += 1
        bc = c * ca[k] - s * sa[k]
        bs = s * ca[k] + c * sa[k]
        if beam:
            zs = _cast_tiles(pool, table, p, x, y, bc, bs, mp)
            d = r - zs
            pr = z_hit * np.exp(-d * d * inv2s2)
            if zs < max_range:
                matched += 1
            if r < zs:
                pr += mp[ZSHORT] * np.exp(-mp[LSHORT] * r)
            pr += z_rand
        else:
            fx = (x + r * bc - ox) / res
            fy = (y + r * bs - oy) / res
            ci = int(np.floor(fy))
            cj = int(np.floor(fx))
            best = _nearest_d2(pool, table, p, ci, cj, fx, fy, w, rows, cols, bc, bs, subcell, front, oldest)
            if best < _FAR:
                matched += 1
                pr = z_hit * np.exp(-best * res * res * inv2s2) + z_rand
            else:
                pr = z_rand  # the field's limit for an obstacle far away
        if want:
            # one log per many beams: the running product stays far from underflow (pr >= z_rand
            # in the field model; renormalised well before the double range ends otherwise)
            prod *= pr
            if prod < 1e-150:
                ll += np.log(prod)
                prod = 1.0
                if cut:
                    if lim - ll > 700.0:  # exp would overflow: ll alone is far below the bound
                        return 0.0, 0.0, matched, -1
                    thr = np.exp(lim - ll)
        sp += pr
        if cut:
            if want:
                if prod < thr:
                    return 0.0, 0.0, matched, -1
            elif sp + (nb - 1 - kk) * pmax < lim:
                return 0.0, 0.0, matched, -1
    if want:
        ll += np.log(prod)
    return ll, sp, matched, valid


@njit(cache=True, parallel=PARALLEL)
def score_poses(pool, table, owners, poses, ranges, ca, sa, bidx, mp, want_log=True):
    """Score M poses (M, 3), pose m in the map of particle ``owners[m]``.

    Returns (loglik (M,) (zeros unless ``want_log``), sumprob (M,), matched fraction (M,))."""
    M = poses.shape[0]
    ll = np.empty(M)
    sp = np.empty(M)
    fr = np.empty(M)
    for m in prange(M):
        a, b, c, v = score_one(pool, table, owners[m], poses[m, 0], poses[m, 1], poses[m, 2],
                               ranges, ca, sa, bidx, mp, 1.0 if want_log else 0.0, NO_BOUND)
        ll[m] = a
        sp[m] = b
        fr[m] = c / v if v > 0 else 0.0
    return ll, sp, fr


@njit(cache=True, **INNER)
def _score_swarm(pool, table, x, ranges, ca, sa, bidx, mp, want_log, f):
    """``score_poses`` of swarm member m in particle m's own map, into ``f``: the log-likelihood
    with ``want_log`` (1.0), else the sum of the beams' probabilities."""
    for m in range(x.shape[0]):
        a, b, _, _ = score_one(pool, table, m, x[m, 0], x[m, 1], x[m, 2], ranges, ca, sa, bidx, mp, want_log,
                               NO_BOUND)
        f[m] = a if want_log != 0.0 else b


@njit(cache=True)
def pso_scored(pool, table, ranges, ca, sa, bidx, mp, want_log, x, v, pbest, pbest_f, g, r, w, c1, c2, lo, hi):
    """The PSO iterations of ``algorithms.optimisers.PSO`` with this module's fitness, in one call:
    for each ``r[it]`` (its two random arrays r1, r2), ``pso_step``, the moved members scored in
    their own particles' maps, ``pso_keep_best``. In place on x, v, pbest, pbest_f; returns the
    swarm's best index. The same kernels in the same order as the Python loop, so the same poses
    to the last bit; only the Python between them is gone (an iteration on the paper's 20-beam
    sensor was mostly that)."""
    f = np.empty(x.shape[0])
    for it in range(r.shape[0]):
        pso_step(x, v, pbest, g, r[it, 0], r[it, 1], w, c1, c2, lo, hi)
        _score_swarm(pool, table, x, ranges, ca, sa, bidx, mp, want_log, f)
        g = pso_keep_best(x, f, pbest, pbest_f)
    return g


@njit(cache=True)
def de_scored(pool, table, ranges, ca, sa, bidx, mp, want_log, x, f, r, u, jrand, F, CR, lo, hi, trial, ft):
    """One DE iteration of ``algorithms.optimisers.DifferentialEvolution`` with this module's
    fitness: ``de_trial``, the trials scored in their members' maps (into ``ft``), ``de_select``.
    (The partners' draws stay in Python: they redraw clashing rows from the run's Generator.)"""
    de_trial(x, r, u, jrand, F, CR, lo, hi, trial)
    _score_swarm(pool, table, trial, ranges, ca, sa, bidx, mp, want_log, ft)
    de_select(x, f, trial, ft)


@njit(cache=True, **INNER)
def _clamp_pose(x, y, lo, hi):
    if x < lo[0]:
        x = lo[0]
    elif x > hi[0]:
        x = hi[0]
    if y < lo[1]:
        y = lo[1]
    elif y > hi[1]:
        y = hi[1]
    return x, y


@njit(cache=True, **INNER)
def _climb(pool, table, p, bx, by, bt, bl, bm, bv, ranges, ca, sa, use, mp, sxy, sth, max_iter, lo, hi,
           ll_gain, prev_p, pose, rot1, trans, rot2, s_r1, s_t, s_r2, track, stencil, known, tmp):
    """Up to ``max_iter`` hill-climbing moves of +-sxy in x, y or +-sth in theta from (bx, by, bt),
    whose score is ``bl`` (``bm`` of ``bv`` beams matched), each to the best of the six neighbours
    while it scores higher. The score is the sum of the beams' likelihoods, or with ``ll_gain`` > 0
    ``ll_gain`` x log-likelihood + log p(pose | prev_p, odometry). Returns the pose and its score.

    With ``track`` (1.0) the climb keeps the log-likelihoods of the returned pose's six neighbours
    that it has scored: ``stencil[mv]`` for the pose moved by move ``mv`` (0 / 1: +- sxy in x, 2 / 3:
    in y, 4 / 5: +- sth in theta), ``known[mv]`` 1.0 where that is set; ``stencil[6]`` (given, and
    kept up to date) is the log-likelihood of the pose itself. ``tmp`` (6,) is work space."""
    use_prior = ll_gain > 0
    want = 1.0 if (use_prior or track != 0.0) else 0.0
    back = -1  # the move undoing the last accepted one: it returns to a pose that scored less
    for _it in range(max_iter):
        improved = False
        cx, cy, ct = bx, by, bt
        took = -1
        best_mv = -1
        clamped = 0  # bit mv: move mv was clamped to the map (its pose is not the stencil's)
        for mv in range(6):
            if mv == back:
                continue
            x, y, t = cx, cy, ct
            if mv == 0:
                x += sxy
            elif mv == 1:
                x -= sxy
            elif mv == 2:
                y += sxy
            elif mv == 3:
                y -= sxy
            elif mv == 4:
                t = _wrap(t + sth)
            else:
                t = _wrap(t - sth)
            xc, yc = _clamp_pose(x, y, lo, hi)
            if xc != x or yc != y:
                clamped |= 1 << mv
            lm = 0.0
            if use_prior:
                pose[0] = xc
                pose[1] = yc
                pose[2] = t
                lm = log_motion_density(prev_p, pose, rot1, trans, rot2, s_r1, s_t, s_r2)
            bound = NO_BOUND  # only whether it beats bl matters, unless the stencil keeps its score
            if track == 0.0 and bl > 0.5 * NO_BOUND and bl < -0.5 * NO_BOUND:
                bound = (bl - lm) / ll_gain if use_prior else bl
            a_, l, m, v = score_one(pool, table, p, xc, yc, t, ranges, ca, sa, use, mp, want, bound)
            tmp[mv] = a_
            if v < 0:  # stopped: cannot beat bl
                continue
            if use_prior:
                l = ll_gain * a_ + lm
            if l > bl:
                bl, bm, bv = l, m, v
                bx, by, bt = xc, yc, t
                improved = True
                best_mv = mv
                took = mv if (xc == x and yc == y) else -2  # a clamped move is not undone
        if track != 0.0:
            if improved:  # the new pose's neighbours are unknown but the one back to the old pose
                centre = stencil[6]
                stencil[6] = tmp[best_mv]
                known[:] = 0.0
                if took >= 0:
                    stencil[took ^ 1] = centre
                    known[took ^ 1] = 1.0
            else:  # a clamped neighbour is not the stencil's: left unknown
                for mv in range(6):
                    if mv != back and not (clamped >> mv) & 1:
                        stencil[mv] = tmp[mv]
                        known[mv] = 1.0
        if not improved:
            break
        back = took ^ 1 if took >= 0 else -1  # 0 <-> 1, 2 <-> 3, 4 <-> 5
    return bx, by, bt, bl, bm, bv


@njit(cache=True, **INNER)
def _levels(pool, table, p, bx, by, bt, ranges, ca, sa, bidx, coarse_bidx, level_mp, step_xy, step_th, levels,
            max_iter, lo, hi, ll_gain, prev_p, pose, rot1, trans, rot2, s_r1, s_t, s_r2, track, stencil, known, tmp):
    """The matcher's levels from (bx, by, bt): a climb per level, the steps halved after each. With
    ``track`` the last level's climb keeps its stencil (``_climb``)."""
    use_prior = ll_gain > 0
    sxy = step_xy
    sth = step_th
    bl, bm, bv = -np.inf, 0, 0
    known[:] = 0.0
    for lvl in range(levels):
        last = lvl == levels - 1
        use = bidx if last else coarse_bidx
        mp = level_mp[lvl]
        tr = track if last else 0.0
        if lvl == 0 or last or level_mp[lvl, WIN] != level_mp[lvl - 1, WIN]:
            want = 1.0 if (use_prior or tr != 0.0) else 0.0
            a_, bl, bm, bv = score_one(pool, table, p, bx, by, bt, ranges, ca, sa, use, mp, want, NO_BOUND)
            stencil[6] = a_
            if use_prior:
                pose[0] = bx
                pose[1] = by
                pose[2] = bt
                bl = ll_gain * a_ + log_motion_density(prev_p, pose, rot1, trans, rot2, s_r1, s_t, s_r2)
        bx, by, bt, bl, bm, bv = _climb(pool, table, p, bx, by, bt, bl, bm, bv, ranges, ca, sa, use, mp, sxy, sth,
                                        max_iter, lo, hi, ll_gain, prev_p, pose, rot1, trans, rot2, s_r1, s_t, s_r2,
                                        tr, stencil, known, tmp)
        sxy *= 0.5
        sth *= 0.5
    if track != 0.0:
        known[6] = 1.0
    return bx, by, bt, bl, bm, bv


@njit(cache=True, parallel=PARALLEL)
def scan_match(pool, table, start, ranges, ca, sa, bidx, coarse_bidx, level_mp, step_xy, step_th, levels, max_iter,
               lo, hi, prev, o0, o1, alphas, ll_gain, loop_mp, loop_iter, loop_min_frac, loop_ratio, track, stencil,
               known):
    """Hill-climbing scan matcher (as GMapping's): from each start pose (N, 3) try +-step in x, y
    and theta in particle p's own map, keep the best, halve the steps ``levels`` times. With
    ``ll_gain`` 0 the score is GMapping's: the sum of the beams' likelihoods. With ``ll_gain`` > 0 it
    is ``ll_gain`` x log-likelihood + log p(pose | prev[p], odometry o0 -> o1) (noise ``alphas``):
    the mode of the FastSLAM 2.0 proposal rather than of the likelihood alone. The coarse levels score the beams
    ``coarse_bidx``; the last level scores ``bidx``. Level ``l`` scores with the model parameters
    ``level_mp[l]``, so the coarse levels can use a wider window and sigma (a wider basin) and the
    last one the measurement model itself.

    With ``loop_mp``'s window > 0 (model parameters; window 0: off) the matcher also tries a loop
    hypothesis: up to ``loop_iter`` moves at the first level's steps that fit the scan, in
    ``loop_mp``'s wide window, to the cells its ``OLDEST`` stamp admits (the map of a place seen
    long ago), then the levels from there. It is tried only when some coarse beam finds an old cell
    at the start and at least ``loop_min_frac`` of them find one after the moves, and it replaces the
    plain match only when, under the measurement model itself (the last level's parameters, old
    cells only), it fits the old cells better, at least ``loop_min_frac`` of the beams find one, and
    that is over ``loop_ratio`` times as many beams as the plain match explains by them: a particle that has come
    back to a place it mapped before, further off than the narrow levels reach, snaps to it; one
    that tracks the old map already keeps its match.

    With ``track`` (1.0) the last level's log-likelihoods about each matched pose are written into
    ``stencil`` (N, 7) and ``known`` (N, 7) (``_climb``: the proposal's stencil, ``laplace_proposal``);
    with 0.0 they are not touched (and may be of any number of rows).

    Returns (matched poses (N, 3), score (N,), matched-beam fraction (N,))."""
    N = start.shape[0]
    out = np.empty_like(start)
    best_ll = np.empty(N)
    frac = np.empty(N)
    if ll_gain > 0:
        rot1, trans, rot2 = decompose(o0, o1)
        s_r1, s_t, s_r2 = motion_stds(rot1, trans, rot2, alphas)
    else:
        rot1, trans, rot2, s_r1, s_t, s_r2 = 0.0, 0.0, 0.0, 1.0, 1.0, 1.0
    loop = loop_mp[WIN] > 0 and loop_iter > 0
    fine_old = level_mp[levels - 1].copy()  # the measurement model, old cells only
    fine_old[OLDEST] = loop_mp[OLDEST]
    # work rows per particle (allocating inside the parallel loop would serialise it): the plain
    # match's stencil, the loop hypothesis's, and the climb's scratch
    work = np.zeros((N, 4, 7))
    for p in prange(N):
        pose = np.empty(3)
        st_a, kn_a, st_b, kn_b = work[p, 0], work[p, 1], work[p, 2], work[p, 3]
        tmp = st_b[:6]  # scratch for the plain match (st_b is only used after it)
        sx, sy, st = start[p, 0], start[p, 1], start[p, 2]
        bx, by, bt, bl, bm, bv = _levels(pool, table, p, sx, sy, st, ranges, ca, sa, bidx, coarse_bidx, level_mp,
                                         step_xy, step_th, levels, max_iter, lo, hi, ll_gain, prev[p], pose,
                                         rot1, trans, rot2, s_r1, s_t, s_r2, track, st_a, kn_a, tmp)
        if loop:
            _, l0, m0, v0 = score_one(pool, table, p, sx, sy, st, ranges, ca, sa, coarse_bidx, loop_mp, 0.0, NO_BOUND)
            if m0 > 0:
                lx, ly, lt, _, m1, v1 = _climb(pool, table, p, sx, sy, st, l0, m0, v0, ranges, ca, sa, coarse_bidx,
                                               loop_mp, step_xy, step_th, loop_iter, lo, hi, 0.0, prev[p], pose,
                                               rot1, trans, rot2, s_r1, s_t, s_r2, 0.0, st_b, kn_b, tmp)
                if v1 > 0 and m1 >= loop_min_frac * v1:
                    tmp2 = np.empty(6)
                    cx, cy, ct, cl, cm, cv = _levels(pool, table, p, lx, ly, lt, ranges, ca, sa, bidx, coarse_bidx,
                                                     level_mp, step_xy, step_th, levels, max_iter, lo, hi, ll_gain,
                                                     prev[p], pose, rot1, trans, rot2, s_r1, s_t, s_r2, track,
                                                     st_b, kn_b, tmp2)
                    _, old_b, mb, _ = score_one(pool, table, p, bx, by, bt, ranges, ca, sa, bidx, fine_old, 0.0, NO_BOUND)
                    _, old_c, mc, vc = score_one(pool, table, p, cx, cy, ct, ranges, ca, sa, bidx, fine_old, 0.0, NO_BOUND)
                    if old_c > old_b and mc >= loop_min_frac * vc and loop_ratio * mb < mc:
                        bx, by, bt, bl, bm, bv = cx, cy, ct, cl, cm, cv
                        for k in range(7):  # element loops: an array-to-array slice assignment costs seconds of compile
                            st_a[k] = st_b[k]
                            kn_a[k] = kn_b[k]
        if track != 0.0:
            for k in range(7):
                stencil[p, k] = st_a[k]
                known[p, k] = kn_a[k]
        out[p, 0] = bx
        out[p, 1] = by
        out[p, 2] = bt
        best_ll[p] = bl
        frac[p] = bm / bv if bv > 0 else 0.0
    return out, best_ll, frac


@njit(cache=True, **INNER)
def _max1(a):
    """The largest element of the 1-d array ``a`` (NaN when one is NaN), as ``a.max()``: a loop
    compiles in a fraction of the time of numpy's reduction."""
    m = a[0]
    for k in range(1, a.shape[0]):
        v = a[k]
        if m != m:
            break
        if v > m or v != v:
            m = v
    return m


@njit(cache=True, **INNER)
def _chol3(a, L):
    """Cholesky factor of the 3 x 3 matrix ``a``, written into ``L``."""
    L[:] = 0.0
    for i in range(3):
        for j in range(i + 1):
            s = a[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                L[i, i] = np.sqrt(max(s, 1e-18))
            else:
                L[i, j] = s / L[j, j]


@njit(cache=True, parallel=PARALLEL)
def gaussian_proposal(pool, table, prev, matched, ok, fallback, z_samp, z_new, prop_sigma,
                      ranges, ca, sa, bidx, mp, o0, o1, alphas, lo, hi, at_mode=False):
    """FastSLAM 2.0 / GMapping proposal around the matched pose.

    For particle p with ``ok[p]``: draw K poses s_k = matched + prop_sigma * z_samp[p, k], weight
    each by motion density x measurement likelihood, fit a Gaussian (mean, covariance) to the
    weighted samples and draw the new pose from it (with ``z_new[p]``). The importance weight is the
    Monte Carlo estimate of p(z | x_{t-1}, u) = mean_k p(z|s_k) p(s_k|x_{t-1},u) / q(s_k), so it
    stays comparable with the fallback, where the pose is the motion-model sample ``fallback[p]``
    and the weight its measurement likelihood.

    With ``at_mode`` the particle keeps the matched pose itself (GMapping does) and the samples
    only weigh it. With a likelihood sharper than the samples' spacing (a sensor precise to a
    fraction of a cell) the fitted Gaussian measures the spacing, not the posterior, and a draw
    from it adds a random walk of about a centimetre and a few tenths of a degree per update.

    Returns (new poses (N, 3), log weight increment (N,), proposal covariance trace (N,))."""
    N = prev.shape[0]
    K = z_samp.shape[1]
    gain = mp[GAIN]
    rot1, trans, rot2 = decompose(o0, o1)
    s_r1, s_t, s_r2 = motion_stds(rot1, trans, rot2, alphas)
    out = np.empty_like(prev)
    logw = np.empty(N)
    spread = np.zeros(N)
    log_q_norm = -np.log(prop_sigma[0] * prop_sigma[1] * prop_sigma[2]) - 1.5 * np.log(2.0 * np.pi)
    # work arrays, one row per particle (allocating inside the parallel loop would serialise it)
    samp_all = np.empty((N, K, 3))
    lk_all = np.empty((N, K))
    lw_all = np.empty((N, K))
    w_all = np.empty((N, K))
    mean_all = np.empty((N, 3))
    cov_all = np.empty((N, 3, 3))
    d_all = np.empty((N, 3))
    L_all = np.empty((N, 3, 3))
    for p in prange(N):
        if not ok[p]:
            x, y, t = fallback[p, 0], fallback[p, 1], fallback[p, 2]
            l, _, _, _ = score_one(pool, table, p, x, y, t, ranges, ca, sa, bidx, mp, 1.0, NO_BOUND)
            out[p, 0] = x
            out[p, 1] = y
            out[p, 2] = t
            logw[p] = gain * l
            continue
        samp = samp_all[p]
        lk = lk_all[p]
        lw = lw_all[p]
        for k in range(K):
            x = matched[p, 0] + prop_sigma[0] * z_samp[p, k, 0]
            y = matched[p, 1] + prop_sigma[1] * z_samp[p, k, 1]
            x, y = _clamp_pose(x, y, lo, hi)
            t = _wrap(matched[p, 2] + prop_sigma[2] * z_samp[p, k, 2])
            samp[k, 0] = x
            samp[k, 1] = y
            samp[k, 2] = t
            l, _, _, _ = score_one(pool, table, p, x, y, t, ranges, ca, sa, bidx, mp, 1.0, NO_BOUND)
            lm = log_motion_density(prev[p], samp[k], rot1, trans, rot2, s_r1, s_t, s_r2)
            lq = log_q_norm - 0.5 * (z_samp[p, k, 0] ** 2 + z_samp[p, k, 1] ** 2 + z_samp[p, k, 2] ** 2)
            lk[k] = gain * l + lm
            lw[k] = lk[k] - lq
        mx = _max1(lk)
        wsum = 0.0
        w = w_all[p]
        for k in range(K):
            w[k] = np.exp(lk[k] - mx)
            wsum += w[k]
        mean = mean_all[p]
        mean[:] = 0.0
        for k in range(K):
            mean[0] += w[k] * samp[k, 0]
            mean[1] += w[k] * samp[k, 1]
            mean[2] += w[k] * _wrap(samp[k, 2] - matched[p, 2])
        for a in range(3):
            mean[a] /= wsum
        cov = cov_all[p]
        cov[:] = 0.0
        d = d_all[p]
        for k in range(K):
            d[0] = samp[k, 0] - mean[0]
            d[1] = samp[k, 1] - mean[1]
            d[2] = _wrap(samp[k, 2] - matched[p, 2]) - mean[2]
            for a in range(3):
                for b in range(3):
                    cov[a, b] += w[k] * d[a] * d[b]
        for a in range(3):
            for b in range(3):
                cov[a, b] /= wsum
        for a in range(3):
            cov[a, a] += 1e-12
        L = L_all[p]
        _chol3(cov, L)
        nx = mean[0] + L[0, 0] * z_new[p, 0]
        ny = mean[1] + L[1, 0] * z_new[p, 0] + L[1, 1] * z_new[p, 1]
        nt = mean[2] + L[2, 0] * z_new[p, 0] + L[2, 1] * z_new[p, 1] + L[2, 2] * z_new[p, 2]
        nx, ny = _clamp_pose(nx, ny, lo, hi)
        if at_mode:
            out[p, 0] = matched[p, 0]
            out[p, 1] = matched[p, 1]
            out[p, 2] = matched[p, 2]
        else:
            out[p, 0] = nx
            out[p, 1] = ny
            out[p, 2] = _wrap(matched[p, 2] + nt)
        mw = _max1(lw)
        acc = 0.0
        for k in range(K):
            acc += np.exp(lw[k] - mw)
        logw[p] = mw + np.log(acc / K)
        spread[p] = cov[0, 0] + cov[1, 1]
    return out, logw, spread


@njit(cache=True, parallel=PARALLEL)
def laplace_proposal(pool, table, prev, matched, ok, fallback, stencil, known, h, z_new, ranges, ca, sa, bidx, mp,
                     o0, o1, alphas, lo, hi, at_mode):
    """The FastSLAM 2.0 proposal by Laplace's method, from the scan matcher's own last evaluations.

    For particle p with ``ok[p]``, f(s) = gain x log p(z | s) + log p(s | prev[p], u) is read on the
    axis stencil about the matched pose m: m and m +- ``h`` along x, y and theta (the matcher's last
    steps). ``stencil[p]`` / ``known[p]`` hold the log-likelihoods the matcher scored there (its last
    level's climb ends by scoring them: ``scan_match``'s ``track``); the missing ones are scored here.
    Per axis, the second difference gives the curvature k (at least the motion prior's own, so an
    axis the scan says nothing about is bounded by the prior): the proposal is the Gaussian of mean
    m and variance 1 / k per axis, and the importance weight its integral, the Laplace estimate
    exp(f(m)) prod sqrt(2 pi / k) of p(z | x_{t-1}, u) = int p(z | s) p(s | x_{t-1}, u) ds. It is
    centred on the match, not shifted by a Newton step: over a stencil of a fraction of a cell the
    slope of a likelihood field measures the field's roughness, and a shift by it (even clipped to
    one step) sent the paper's sensor's PSO runs astray in scene_2's corridor. Only ``at_mode``
    (where the matcher seeks the likelihood's mode, without the prior) does the weight take the
    slope, as the integral of the parabola about a point off its top (a shift of at most one step):
    without it Intel seed 4 lost its way. With ``at_mode`` the particle keeps m
    (GMapping; as ``gaussian_proposal``) and the Gaussian only weighs it; otherwise the new pose is
    drawn from it with ``z_new[p]``. Without a match (``ok[p]`` false) the pose is ``fallback[p]``
    (the motion-model or optimiser's sample) and the weight its measurement likelihood, as in
    ``gaussian_proposal``.

    Returns (new poses (N, 3), log weight increment (N,), the proposal's x + y variance (N,))."""
    N = prev.shape[0]
    gain = mp[GAIN]
    rot1, trans, rot2 = decompose(o0, o1)
    s_r1, s_t, s_r2 = motion_stds(rot1, trans, rot2, alphas)
    out = np.empty_like(prev)
    logw = np.empty(N)
    spread = np.zeros(N)
    work = np.empty((N, 2, 3))  # per particle: a pose and the variance per axis
    for p in prange(N):
        if not ok[p]:
            x, y, t = fallback[p, 0], fallback[p, 1], fallback[p, 2]
            l, _, _, _ = score_one(pool, table, p, x, y, t, ranges, ca, sa, bidx, mp, 1.0, NO_BOUND)
            out[p, 0] = x
            out[p, 1] = y
            out[p, 2] = t
            logw[p] = gain * l
            continue
        pose = work[p, 0]
        var = work[p, 1]
        x0, y0, t0 = matched[p, 0], matched[p, 1], matched[p, 2]
        if known[p, 6] != 0.0:
            l0 = stencil[p, 6]
        else:
            l0, _, _, _ = score_one(pool, table, p, x0, y0, t0, ranges, ca, sa, bidx, mp, 1.0, NO_BOUND)
        pose[0] = x0
        pose[1] = y0
        pose[2] = t0
        m0 = log_motion_density(prev[p], pose, rot1, trans, rot2, s_r1, s_t, s_r2)
        f0 = gain * l0 + m0
        acc = f0
        for a in range(3):
            fp = 0.0
            fm = 0.0
            mpl = 0.0
            mmi = 0.0
            for sgn in range(2):
                mv = 2 * a + sgn  # the matcher's move: 0 / 1 +-x, 2 / 3 +-y, 4 / 5 +-theta
                x, y, t = x0, y0, t0
                if mv == 0:
                    x += h[0]
                elif mv == 1:
                    x -= h[0]
                elif mv == 2:
                    y += h[1]
                elif mv == 3:
                    y -= h[1]
                elif mv == 4:
                    t = _wrap(t + h[2])
                else:
                    t = _wrap(t - h[2])
                xc, yc = _clamp_pose(x, y, lo, hi)
                if known[p, mv] != 0.0:
                    l = stencil[p, mv]
                else:
                    l, _, _, _ = score_one(pool, table, p, xc, yc, t, ranges, ca, sa, bidx, mp, 1.0, NO_BOUND)
                pose[0] = xc
                pose[1] = yc
                pose[2] = t
                lm = log_motion_density(prev[p], pose, rot1, trans, rot2, s_r1, s_t, s_r2)
                if sgn == 0:
                    fp = gain * l + lm
                    mpl = lm
                else:
                    fm = gain * l + lm
                    mmi = lm
            hh = h[a]
            k_prior = -(mpl - 2.0 * m0 + mmi) / (hh * hh)
            k = -(fp - 2.0 * f0 + fm) / (hh * hh)
            if not k > k_prior:  # (also where a value is not finite)
                k = k_prior
            if not k > 1e-9:
                k = 1e-9
            if at_mode:
                # the match is the likelihood's mode, off the posterior's by the prior's pull: the
                # integral about it takes the slope (a shift of at most one step)
                g = (fp - fm) / (2.0 * hh)
                if g != g:
                    g = 0.0
                s = min(max(g / k, -hh), hh)
                acc += g * s - 0.5 * k * s * s + 0.5 * np.log(2.0 * np.pi / k)
            else:
                acc += 0.5 * np.log(2.0 * np.pi / k)
            var[a] = 1.0 / k
        logw[p] = acc
        spread[p] = var[0] + var[1]
        if at_mode:
            out[p, 0] = x0
            out[p, 1] = y0
            out[p, 2] = t0
        else:
            nx, ny = _clamp_pose(x0 + np.sqrt(var[0]) * z_new[p, 0], y0 + np.sqrt(var[1]) * z_new[p, 1], lo, hi)
            out[p, 0] = nx
            out[p, 1] = ny
            out[p, 2] = _wrap(t0 + np.sqrt(var[2]) * z_new[p, 2])
    return out, logw, spread
