"""The bound of ``score_one``: an evaluation that stops once its score cannot exceed a bound.

The scan matcher's climb asks only whether a neighbour beats its best; it passes that best as the
bound and skips the rest of a neighbour that cannot. These tests hold the bound to what makes that
exact: a finished evaluation is the unbounded one to the last bit, a stopped one is below the bound,
one above the bound is never stopped, and a climb moves the same with the bound as without."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from test_laplace_proposal import _room
import kernel_calls as kc


@pytest.fixture(scope="module")
def room():
    from algorithms.kernels import scoring as sc

    maps, ranges, ca, sa, bidx, mp, pose = _room(N=2)
    beam = mp.copy()
    beam[sc.MODEL], beam[sc.ZSHORT], beam[sc.LSHORT], beam[sc.ZHIT] = sc.MODEL_BEAM, 0.1, 1.5, 0.85
    return maps, ranges, ca, sa, bidx, {"field": mp, "beam": beam}, pose


offsets = st.tuples(st.floats(-0.4, 0.4), st.floats(-0.4, 0.4), st.floats(-0.3, 0.3))


@settings(max_examples=60, deadline=None)
@given(off=offsets, model=st.sampled_from(["field", "beam"]), want=st.sampled_from([0.0, 1.0]),
       shift=st.floats(-30.0, 30.0))
def test_a_bounded_evaluation_is_the_unbounded_one_or_stops_below_the_bound(room, off, model, want, shift):
    from algorithms.kernels import scoring as sc

    maps, ranges, ca, sa, bidx, mps, pose = room
    mp = mps[model]
    x, y, th = pose[0] + off[0], pose[1] + off[1], pose[2] + off[2]
    full = kc.call_score_one(maps.pool, maps.table, 0, x, y, th, ranges, ca, sa, bidx, mp, want, sc.NO_BOUND)
    assert full[3] > 0
    score = full[0] if want else full[1]
    bound = score + shift
    got = kc.call_score_one(maps.pool, maps.table, 0, x, y, th, ranges, ca, sa, bidx, mp, want, bound)
    if got[3] < 0:  # stopped: the score could not exceed the bound
        assert score < bound
    else:
        assert got == full  # to the last bit
    if shift < -1e-6:  # a score above its bound is always finished
        assert got == full
    pmax = mp[sc.ZHIT] + mp[sc.ZRAND] + (mp[sc.ZSHORT] if model == "beam" else 0.0)
    if shift > 1e-6 and (not want or pmax <= 1.0):  # (checked every beam then, so at the last one at least)
        assert got[3] == -1


def test_a_neighbour_far_below_the_best_stops_early(room):
    """The bound does something: a pose far off the room's scan stops within its first beams (the
    test fails on a bound that is only checked at the end, or never)."""
    from algorithms.kernels import scoring as sc

    maps, ranges, ca, sa, bidx, mps, pose = room
    mp = mps["field"]
    best = kc.call_score_one(maps.pool, maps.table, 0, *pose, ranges, ca, sa, bidx, mp, 0.0, sc.NO_BOUND)[1]
    off = (pose[0] + 0.7, pose[1] - 0.6, pose[2] + 0.5)
    # a view of the first beams only: its score bounds what the whole scan could still reach
    for n in (len(bidx) // 2, len(bidx)):
        got = kc.call_score_one(maps.pool, maps.table, 0, *off, ranges, ca, sa, bidx[:n].copy(), mp, 0.0,
                                best * n / len(bidx))
        assert got[3] == -1
    # fewer beams scored than the scan has: the matched count it returns stops short of them all
    got = kc.call_score_one(maps.pool, maps.table, 0, *off, ranges, ca, sa, bidx, mp, 0.0, best)
    full = kc.call_score_one(maps.pool, maps.table, 0, *off, ranges, ca, sa, bidx, mp, 0.0, sc.NO_BOUND)
    assert got[3] == -1 and got[2] < full[2]


@pytest.mark.parametrize("ll_gain", [0.0, 1.0])
@pytest.mark.parametrize("step", [(0.1, 0.05), (0.0125, 0.00625)])
def test_a_climb_moves_the_same_with_the_bound_as_without(room, ll_gain, step):
    """``_climb`` bounds its neighbours unless it keeps their scores for the proposal's stencil
    (``track``): both ways it must take every move alike, to the last bit of the score."""
    from algorithms.kernels import scoring as sc

    maps, ranges, ca, sa, bidx, mps, pose = room
    mp = mps["field"]
    rng = np.random.default_rng(3)
    lo, hi = np.array([0.0, 0.0, -math.pi]), np.array([5.0, 6.0, math.pi])
    o0, o1, alphas = np.zeros(3), np.array([0.3, 0.0, 0.0]), np.array([0.05, 0.05, 0.05, 0.05])
    rot1, trans, rot2 = sc.decompose(o0, o1)
    stds = sc.motion_stds(rot1, trans, rot2, alphas)
    prev = pose - np.array([0.3, 0.0, 0.0])
    for _ in range(25):
        x, y, th = pose + rng.normal(0.0, [0.12, 0.12, 0.06])
        a_, sp, m, v = kc.call_score_one(maps.pool, maps.table, 0, x, y, th, ranges, ca, sa, bidx, mp, 1.0, sc.NO_BOUND)
        bl = sp
        if ll_gain > 0:
            bl = ll_gain * a_ + sc.log_motion_density(prev, np.array([x, y, th]), rot1, trans, rot2, *stds)
        out = []
        for track in (0.0, 1.0):
            stencil, known = np.zeros(7), np.zeros(7)
            stencil[6] = a_
            out.append(kc.call_climb(maps.pool, maps.table, 0, x, y, th, bl, m, v, ranges, ca, sa, bidx, mp, step[0],
                                      step[1], 5, lo, hi, ll_gain, prev, np.zeros(3), rot1, trans, rot2, *stds, track,
                                      stencil, known, np.zeros(6)))
        assert out[0] == out[1]
