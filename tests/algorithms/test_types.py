"""algorithms.types: wrap_angle's one-number path gives the array path's numbers, bit for bit."""
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from algorithms.types import wrap_angle

EDGES = [0.0, -0.0, math.pi, -math.pi, 2 * math.pi, -2 * math.pi, 3 * math.pi, -3 * math.pi,
         math.nextafter(math.pi, 4.0), math.nextafter(-math.pi, -4.0), math.nextafter(-math.pi, 0.0),
         1e300, -1e300, 5e-324, -5e-324]


def _same(a, b):
    return (math.isnan(a) and math.isnan(b)) or (a == b and math.copysign(1.0, a) == math.copysign(1.0, b))


def _check(values):
    values = np.asarray(values, dtype=float)
    arr = wrap_angle(values)  # the array path
    for v, w in zip(values, arr):
        one = wrap_angle(float(v))
        assert type(one) is float and _same(one, float(w)), (v, one, w)
        assert _same(wrap_angle(np.float64(v)), float(w))
        assert -math.pi < one <= math.pi or not math.isfinite(v)


def test_wrap_angle_of_one_number_matches_the_array_path_at_the_edges():
    k = np.arange(-50, 51, dtype=float)
    _check(EDGES + list(k * math.pi) + list(k * math.pi / 2) + list(np.nextafter(k * math.pi, math.inf))
           + list(np.nextafter(k * math.pi, -math.inf)))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(allow_nan=False, allow_infinity=False, min_value=-1e9, max_value=1e9), min_size=1, max_size=50))
def test_wrap_angle_of_one_number_matches_the_array_path(values):
    _check(values)
