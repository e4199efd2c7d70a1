"""Python entry points for the kernels only other kernels call.

Those are compiled without a Python wrapper (``algorithms.kernels._jit.INNER``), so a test calls
each through a kernel of its own that takes the same arguments and returns what it returns."""
from numba import njit

from algorithms.kernels import motion
from algorithms.kernels import scoring as sc


@njit
def call_score_one(*args):
    return sc.score_one(*args)


@njit
def call_climb(*args):
    return sc._climb(*args)


@njit
def call_max1(a):
    return sc._max1(a)


@njit
def call_wrap_many(a):
    out = a.copy()
    for i in range(a.shape[0]):
        out[i] = motion._wrap(a[i])
    return out
