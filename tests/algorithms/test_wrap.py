"""The kernels' angle wrap: its branches for an angle within a turn of the range give, to the bit,
what ``(a + pi) % (2 pi) - pi`` (pi for -pi) gives, so every trajectory stays as it was."""
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from tests.algorithms.kernel_calls import call_wrap_many


@njit
def _modulo_wrap_many(a):
    out = a.copy()
    for i in range(a.shape[0]):
        x = (a[i] + np.pi) % (2.0 * np.pi) - np.pi
        out[i] = np.pi if x == -np.pi else x
    return out


def _same_bits(a):
    a = np.asarray(a, dtype=float)
    got, want = call_wrap_many(a), _modulo_wrap_many(a)
    same = (got.view(np.int64) == want.view(np.int64)) | (np.isnan(got) & np.isnan(want))
    return same, got, want


def test_the_wrap_is_the_modulo_to_the_bit_at_every_edge():
    edges = []
    for k in range(-6, 7):  # 80 floats about each multiple of pi, where the branches meet
        for direction in (math.inf, -math.inf):
            e = k * math.pi
            for _ in range(40):
                edges.append(e)
                e = math.nextafter(e, direction)
    edges += [0.0, -0.0, 5e-324, -5e-324, 1e-300, 1e300, -1e300, math.inf, -math.inf, math.nan]
    same, got, want = _same_bits(edges)
    assert same.all(), list(zip(np.array(edges)[~same], got[~same], want[~same]))
    inside = np.isfinite(got)
    assert (got[inside] > -math.pi).all() and (got[inside] <= math.pi).all()


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(allow_nan=False, allow_infinity=False, min_value=-1e6, max_value=1e6), min_size=1, max_size=50))
def test_the_wrap_is_the_modulo_to_the_bit(values):
    same, got, want = _same_bits(values)
    assert same.all(), list(zip(np.array(values)[~same], got[~same], want[~same]))
