"""The arithmetic of the built-in pose optimisers (``algorithms.optimisers``: PSO and DE), one
kernel per iteration step.

The optimisers draw their random numbers from the run's Generator and call the fitness in Python
(any batched fitness works); these kernels only fuse what lies between: in numpy each iteration
was some fifteen small array operations, most of an optimiser's time on the paper's 20-beam
sensor. Every operation is numpy's, in numpy's order (no fast math: LLVM then fuses no multiply
into an add), so a swarm moves exactly as the numpy code moved it: same poses to the last bit
(tests/algorithms/test_swarm_kernels.py keeps that code as the reference).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ._jit import INNER

from .motion import _wrap


@njit(cache=True, **INNER)
def _clip(a, lo, hi):
    """``np.clip`` of one number: numpy's maximum, then minimum (NaN stays NaN, a tie keeps ``a``)."""
    m = a if (a >= lo or a != a) else lo
    return m if (m <= hi or m != m) else hi


@njit(cache=True, **INNER)
def argmax_first(f):
    """``np.argmax``: the first index of the largest value, or of the first NaN."""
    best = 0
    for i in range(f.shape[0]):
        v = f[i]
        if v != v:
            return i
        if v > f[best]:
            best = i
    return best


@njit(cache=True)
def pso_step(x, v, pbest, g, r1, r2, w, c1, c2, lo, hi):
    """One PSO move, in place: v = w v + c1 r1 (pbest - x) + c2 r2 (pbest[g] - x) (angle differences
    wrapped), then x = x + v with x, y clipped to [lo, hi] and theta wrapped."""
    for i in range(x.shape[0]):
        for k in range(3):
            d1 = pbest[i, k] - x[i, k]
            d2 = pbest[g, k] - x[i, k]
            if k == 2:
                d1 = _wrap(d1)
                d2 = _wrap(d2)
            v[i, k] = (w * v[i, k] + (c1 * r1[i, k]) * d1) + (c2 * r2[i, k]) * d2
        x[i, 0] = _clip(x[i, 0] + v[i, 0], lo[0], hi[0])
        x[i, 1] = _clip(x[i, 1] + v[i, 1], lo[1], hi[1])
        x[i, 2] = _wrap(x[i, 2] + v[i, 2])


@njit(cache=True)
def pso_keep_best(x, f, pbest, pbest_f):
    """Each member's best so far (a strictly higher fitness replaces it), in place; returns the
    index of the swarm's best (``np.argmax`` of ``pbest_f``)."""
    for i in range(x.shape[0]):
        if f[i] > pbest_f[i]:
            pbest_f[i] = f[i]
            for k in range(3):
                pbest[i, k] = x[i, k]
    return argmax_first(pbest_f)


@njit(cache=True)
def clashing_rows(r):
    """Which rows of the index triples ``r`` (n, 3) repeat an index."""
    out = np.empty(r.shape[0], dtype=np.bool_)
    for i in range(r.shape[0]):
        out[i] = r[i, 0] == r[i, 1] or r[i, 0] == r[i, 2] or r[i, 1] == r[i, 2]
    return out


@njit(cache=True)
def skip_own_index(r, idx):
    """In place: each index of row i at or above ``idx[i]`` moves up one, so row i never holds it."""
    for i in range(r.shape[0]):
        for k in range(3):
            if r[i, k] >= idx[i]:
                r[i, k] += 1


@njit(cache=True)
def de_trial(x, r, u, jrand, F, CR, lo, hi, trial):
    """DE/rand/1/bin trials into ``trial``: the mutant x[r0] + F (x[r1] - x[r2]) (angle difference
    wrapped) where ``u`` < CR or at the coordinate ``jrand``, the member's own value elsewhere; x, y
    clipped to [lo, hi] and theta wrapped."""
    for i in range(x.shape[0]):
        for k in range(3):
            d = x[r[i, 1], k] - x[r[i, 2], k]
            if k == 2:
                d = _wrap(d)
            m = x[r[i, 0], k] + F * d
            t = m if (u[i, k] < CR or k == jrand[i]) else x[i, k]
            if k == 2:
                trial[i, k] = _wrap(t)
            elif k == 0:
                trial[i, k] = _clip(t, lo[0], hi[0])
            else:
                trial[i, k] = _clip(t, lo[1], hi[1])


@njit(cache=True)
def de_select(x, f, trial, ft):
    """Greedy selection, in place: a trial at least as fit as its member replaces it."""
    for i in range(x.shape[0]):
        if ft[i] >= f[i]:
            f[i] = ft[i]
            for k in range(3):
                x[i, k] = trial[i, k]
