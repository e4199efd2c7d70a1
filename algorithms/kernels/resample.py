"""Resampling kernels."""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def low_variance(weights, u0):
    """Low-variance (systematic) resampling: indices (N,) drawn in proportion to ``weights``.

    ``weights`` must be normalised; ``u0`` is one uniform draw in [0, 1)."""
    N = weights.shape[0]
    idx = np.empty(N, dtype=np.int64)
    step = 1.0 / N
    c = weights[0]
    i = 0
    for m in range(N):
        u = (u0 + m) * step
        while u > c and i < N - 1:
            i += 1
            c += weights[i]
        idx[m] = i
    return idx
