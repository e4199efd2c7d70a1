"""The Laplace proposal (kernels.scoring.laplace_proposal) and the stencil the scan matcher keeps
for it: the stencil is the log-likelihood about the matched pose, tracking it changes no match, and
the weight is the integral the Monte Carlo proposal estimates with many samples."""
import math

import numpy as np
import pytest

from algorithms import ESTIMATORS
from algorithms.tilemaps import TiledMaps
from algorithms.types import MapSpec
from bench.data.simulate import dataset_for
import kernel_calls as kc

BOX = (0.5, 0.5, 4.5, 5.5)  # a room's walls: x0, y0, x1, y1


def _box_ranges(x, y, th, ang):
    """Ranges from (x, y, th) to the walls of BOX along the beams ``ang``."""
    x0, y0, x1, y1 = BOX
    c, s = np.cos(th + ang), np.sin(th + ang)
    with np.errstate(divide="ignore"):
        tx = np.where(c > 0, (x1 - x) / c, (x0 - x) / c)
        ty = np.where(s > 0, (y1 - y) / s, (y0 - y) / s)
    return np.minimum(np.abs(tx), np.abs(ty))


def _room(N=4, sigma=0.15):
    """N particle maps of the room, each from one scan taken at (2, 3, 0), and the model parameters
    (recorded data's sigma: a Gaussian of 0.15 m on 0.05 m cells)."""
    from algorithms.kernels import scoring as sc

    spec = MapSpec(0.05, (0.0, 0.0), (120, 100))
    maps = TiledMaps(spec, N, math.log(0.35 / 0.65), math.log(0.9 / 0.1))
    ang = np.linspace(-math.pi, math.pi, 180, endpoint=False)
    ca, sa = np.cos(ang), np.sin(ang)
    pose = np.array([2.0, 3.0, 0.0])
    ranges = _box_ranges(*pose, ang)
    maps.integrate(np.repeat(pose[None], N, 0), ranges, ca, sa, 10.0, 10.0, 0.0)
    mp = np.zeros(sc.N_PARAMS)
    mp[sc.OX], mp[sc.OY], mp[sc.RES] = 0.0, 0.0, 0.05
    mp[sc.ROWS], mp[sc.COLS] = 120, 100
    mp[sc.MAXR], mp[sc.SIGMA], mp[sc.ZHIT], mp[sc.ZRAND], mp[sc.WIN], mp[sc.GAIN] = 10.0, sigma, 0.95, 0.05, 3, 1.0
    mp[sc.SUBCELL] = 1.0
    bidx = np.arange(0, 180, 2)
    return maps, ranges, ca, sa, bidx, mp, pose


def _match(maps, ranges, ca, sa, bidx, mp, start, prev, track, ll_gain=0.0):
    from algorithms.kernels import scoring as sc

    N = len(start)
    level_mp = np.tile(mp, (4, 1))
    stencil, known = np.zeros((N, 7)), np.zeros((N, 7))
    lo, hi = np.array([0.0, 0.0, -math.pi]), np.array([5.0, 6.0, math.pi])
    m, _, frac = sc.scan_match(maps.pool, maps.table, start, ranges, ca, sa, bidx, bidx[::3].copy(), level_mp, 0.1,
                               0.05, 4, 5, lo, hi, prev, np.zeros(3), np.array([0.3, 0.0, 0.0]),
                               np.array([0.05, 0.05, 0.05, 0.05]), ll_gain, np.zeros(sc.N_PARAMS), 0, 0.5, 4.0, track,
                               stencil, known)
    return m, frac, stencil, known


def test_the_matchers_stencil_is_the_log_likelihood_about_its_match_and_tracking_changes_no_match():
    from algorithms.kernels import scoring as sc

    maps, ranges, ca, sa, bidx, mp, pose = _room(N=6)
    rng = np.random.default_rng(3)
    start = pose + rng.normal(0, [0.05, 0.05, 0.02], (6, 3))
    prev = start - [0.3, 0.0, 0.0]
    m0, f0, _, _ = _match(maps, ranges, ca, sa, bidx, mp, start, prev, 0.0)
    m1, f1, stencil, known = _match(maps, ranges, ca, sa, bidx, mp, start, prev, 1.0)
    np.testing.assert_array_equal(m0, m1)
    np.testing.assert_array_equal(f0, f1)
    assert (known[:, 6] == 1).all()
    assert known[:, :6].sum() >= 0.5 * known[:, :6].size  # most climbs end by scoring every neighbour
    h = np.array([0.1, 0.1, 0.05]) / 8
    moves = np.zeros((7, 3))
    for mv in range(6):
        moves[mv, mv // 2] = h[mv // 2] * (1 if mv % 2 == 0 else -1)
    for p in range(6):
        poses = m1[p] + moves
        ll, _, _ = sc.score_poses(maps.pool, maps.table, np.full(7, p, dtype=np.int64), poses, ranges, ca, sa, bidx, mp,
                                  True)
        have = known[p] == 1
        np.testing.assert_allclose(stencil[p, have], ll[have], rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("ll_gain, at_mode", [(0.5, False), (0.0, True)], ids=["drawn", "at-mode"])
def test_the_laplace_weight_is_the_integral_that_many_samples_estimate(ll_gain, at_mode):
    """In a room (every direction constrained), at the matcher's poses, the Laplace estimate of p(z | x_{t-1}, u) agrees
    with the Monte Carlo one of 4000 samples to within a fraction of a nat, the particles' weights
    differ as the samples' do, and a draw is centred on the matched pose with the Gaussian's spread."""
    from algorithms.kernels import scoring as sc

    N = 3
    maps, ranges, ca, sa, bidx, mp, pose = _room(N=N)
    start = np.repeat(pose[None], N, 0) + [[0.0, 0.0, 0.0], [0.04, -0.03, 0.02], [-0.03, 0.02, -0.015]]
    prev = start - [0.3, 0.0, 0.0]
    # each where the matcher puts it: at the mode of likelihood^0.5 x motion prior where the proposal
    # is drawn, at the likelihood's own mode where the particle keeps its match (the weight then
    # takes the slope toward the prior)
    matched, _, stencil, known = _match(maps, ranges, ca, sa, bidx, mp, start, prev, 1.0, ll_gain=ll_gain)
    ok = np.ones(N, dtype=np.bool_)
    o0, o1, alphas = np.zeros(3), np.array([0.3, 0.0, 0.0]), np.array([0.05, 0.05, 0.05, 0.05])
    lo, hi = np.array([0.0, 0.0, -math.pi]), np.array([5.0, 6.0, math.pi])
    h = np.array([0.1, 0.1, 0.05]) / 8
    rng = np.random.default_rng(0)
    _, w_lap, var = sc.laplace_proposal(maps.pool, maps.table, prev, matched, ok, matched, stencil, known, h,
                                        np.zeros((N, 3)), ranges, ca, sa, bidx, mp, o0, o1, alphas, lo, hi, at_mode)
    z_new = rng.standard_normal((N, 3))
    drawn, _, _ = sc.laplace_proposal(maps.pool, maps.table, prev, matched, ok, matched, np.zeros((N, 7)),
                                      np.zeros((N, 7)), h, z_new, ranges, ca, sa, bidx, mp, o0, o1, alphas, lo, hi,
                                      False)
    centred, _, _ = sc.laplace_proposal(maps.pool, maps.table, prev, matched, ok, matched, np.zeros((N, 7)),
                                        np.zeros((N, 7)), h, np.zeros((N, 3)), ranges, ca, sa, bidx, mp, o0, o1,
                                        alphas, lo, hi, False)
    K = 4000
    z = rng.standard_normal((N, K, 3))
    mean_mc, w_mc, _ = sc.gaussian_proposal(maps.pool, maps.table, prev, matched, ok, matched, z, np.zeros((N, 3)),
                                            np.array([0.03, 0.03, 0.015]), ranges, ca, sa, bidx, mp, o0, o1, alphas,
                                            lo, hi, False)
    np.testing.assert_allclose(w_lap, w_mc, atol=0.5)
    # the weights differ between particles as the samples say (the filter only uses their differences)
    np.testing.assert_allclose(w_lap - w_lap[0], w_mc - w_mc[0], atol=0.3)
    np.testing.assert_array_equal(centred, matched)
    assert (var > 0).all() and (var < 0.03 ** 2).all()
    step = drawn[:, :2] - matched[:, :2]
    assert (np.abs(step) > 0).all() and (np.sum(step ** 2, axis=1) < 16 * var * np.sum(z_new[:, :2] ** 2, axis=1)).all()
    if not at_mode:  # where the matcher has the prior, the samples' fit is about the match too
        np.testing.assert_allclose(mean_mc[:, :2], matched[:, :2], atol=0.005)


def test_a_failed_match_keeps_its_fallback_and_weighs_its_likelihood():
    from algorithms.kernels import scoring as sc

    N = 2
    maps, ranges, ca, sa, bidx, mp, pose = _room(N=N)
    matched = np.repeat(pose[None], N, 0)
    fallback = matched + [0.05, 0.0, 0.01]
    ok = np.array([False, True])
    o0, o1, alphas = np.zeros(3), np.array([0.3, 0.0, 0.0]), np.array([0.05, 0.05, 0.05, 0.05])
    lo, hi = np.array([0.0, 0.0, -math.pi]), np.array([5.0, 6.0, math.pi])
    new, w, _ = sc.laplace_proposal(maps.pool, maps.table, matched - [0.3, 0, 0], matched, ok, fallback,
                                    np.zeros((N, 7)), np.zeros((N, 7)), np.array([0.0125, 0.0125, 0.00625]),
                                    np.zeros((N, 3)), ranges, ca, sa, bidx, mp, o0, o1, alphas, lo, hi, True)
    np.testing.assert_array_equal(new[0], fallback[0])
    np.testing.assert_array_equal(new[1], matched[1])
    ll, _, _ = sc.score_poses(maps.pool, maps.table, np.zeros(1, dtype=np.int64), fallback[:1], ranges, ca, sa, bidx,
                              mp, True)
    assert w[0] == pytest.approx(ll[0])


@pytest.mark.parametrize("sensor, model, track", [("reference", "field", 1.0), ("reference", "beam", 0.0),
                                                  ("lidar-2d", "field", 0.0)])
def test_the_default_fit_follows_the_draw_and_the_model(sensor, model, track):
    """auto: Laplace where the new pose is drawn from the proposal in the likelihood field; the
    samples at the mode (a precise sensor) and in the beam model. Either can be asked for."""
    ds = dataset_for("scene_1", seed=0, sensor=sensor)
    est = ESTIMATORS.create("fastslam", particles=4, model=model)
    est.reset(ds.setup(), np.random.default_rng(0))
    assert est.track == track
    for fit, want in (("laplace", 1.0), ("samples", 0.0)):
        est = ESTIMATORS.create("fastslam", particles=4, model=model, proposal_fit=fit)
        est.reset(ds.setup(), np.random.default_rng(0))
        assert est.track == want
    with pytest.raises(ValueError, match="proposal_fit"):
        ESTIMATORS.create("fastslam", proposal_fit="newton")


def test_a_match_clamped_at_the_map_edge_leaves_a_finite_stencil_and_proposal():
    """A climb whose best move is clamped to the map's bounds keeps the clamped pose's own
    log-likelihood as its centre (a NaN there once sent a particle's pose to NaN)."""
    from algorithms.kernels import scoring as sc

    N = 4
    maps, ranges, ca, sa, bidx, mp, pose = _room(N=N)
    lo, hi = np.array([2.02, 3.02, -math.pi]), np.array([5.0, 6.0, math.pi])  # the best pose is outside: every climb hits the edge
    start = np.repeat(pose[None], N, 0) + [[0.03, 0.03, 0.0], [0.05, 0.03, 0.01], [0.03, 0.04, -0.01],
                                           [0.04, 0.03, 0.02]]
    prev = start - [0.3, 0.0, 0.0]
    stencil, known = np.zeros((N, 7)), np.zeros((N, 7))
    o0, o1, alphas = np.zeros(3), np.array([0.3, 0.0, 0.0]), np.array([0.05, 0.05, 0.05, 0.05])
    m, _, frac = sc.scan_match(maps.pool, maps.table, start, ranges, ca, sa, bidx, bidx[::3].copy(), np.tile(mp, (4, 1)),
                               0.1, 0.05, 4, 5, lo, hi, prev, o0, o1, alphas, 0.0, np.zeros(sc.N_PARAMS), 0, 0.5, 4.0,
                               1.0, stencil, known)
    assert np.isfinite(stencil[known == 1]).all()
    # one climb at the last level's steps from half a step inside the bounds: its best move is clamped
    x, y = 2.025, 3.025
    a_, sp, mm, vv = kc.call_score_one(maps.pool, maps.table, 0, x, y, 0.0, ranges, ca, sa, bidx, mp, 1.0, sc.NO_BOUND)
    st, kn = np.zeros(7), np.zeros(7)
    st[6] = a_
    out = kc.call_climb(maps.pool, maps.table, 0, x, y, 0.0, sp, mm, vv, ranges, ca, sa, bidx, mp, 0.0125, 0.00625, 5, lo,
                        hi, 0.0, prev[0], np.zeros(3), 0.0, 0.3, 0.0, 1.0, 1.0, 1.0, 1.0, st, kn, np.zeros(6))
    assert (out[0], out[1]) != (x, y) and min(out[0] - lo[0], out[1] - lo[1]) == 0.0  # it moved onto the edge
    assert np.isfinite(st).all()
    h = np.array([0.1, 0.1, 0.05]) / 8
    for at_mode in (True, False):
        new, w, var = sc.laplace_proposal(maps.pool, maps.table, prev, m, frac > 0.3, start, stencil, known, h,
                                          np.random.default_rng(0).standard_normal((N, 3)), ranges, ca, sa, bidx, mp,
                                          o0, o1, alphas, lo, hi, at_mode)
        assert np.isfinite(new).all() and np.isfinite(w).all() and np.isfinite(var).all()
        assert (new[:, 0] >= lo[0]).all() and (new[:, 1] >= lo[1]).all()
