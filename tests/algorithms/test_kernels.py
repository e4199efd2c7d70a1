"""The grid kernels against plain-numpy definitions: the likelihood-field score of a pose, and the
cells a scan's beams update (log-odds and the end points' mean position in each cell)."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from algorithms.kernels import scoring as sc
from algorithms.kernels.tilemap import HITS, LOGODDS, STAMP, SUM_X, SUM_Y, TILE
from algorithms.tilemaps import TiledMaps
from algorithms.types import MapSpec
import kernel_calls as kc

RES = 0.1
SHAPE = (45, 52)  # not a multiple of the tile size: windows cross tile and map edges


def maps_from_dense(logodds: np.ndarray, mean_xy: np.ndarray | None = None) -> TiledMaps:
    """One particle whose tiles hold ``logodds`` (rows, cols), every tile owned by it; each cell's
    mean end point at ``mean_xy`` (rows, cols, 2) in cell units from its corner (default: the
    centre), as if one end point had hit it there."""
    spec = MapSpec(RES, (0.0, 0.0), logodds.shape)
    maps = TiledMaps(spec, 1, -0.4, 2.2)
    if mean_xy is None:
        mean_xy = np.full(logodds.shape + (2,), 0.5)
    for ti in range(maps.ty):
        for tj in range(maps.tx):
            sl = (slice(ti * TILE, (ti + 1) * TILE), slice(tj * TILE, (tj + 1) * TILE))
            block = logodds[sl]
            slot = 1 + ti * maps.tx + tj
            h, w = block.shape
            maps.pool[slot] = 0.0
            maps.pool[slot, LOGODDS, :h, :w] = block
            maps.pool[slot, SUM_X, :h, :w] = mean_xy[sl][..., 0]
            maps.pool[slot, SUM_Y, :h, :w] = mean_xy[sl][..., 1]
            maps.pool[slot, HITS, :h, :w] = 1.0
            maps.refcnt[slot] = 1
            maps.table[0, ti, tj] = slot
    maps.nfree = 0
    return maps


def model_params(window, sigma=0.12, z_hit=0.9, z_rand=0.1, max_range=6.0, subcell=True, front=True):
    mp = np.zeros(sc.N_PARAMS)
    mp[sc.SUBCELL] = float(subcell)
    mp[sc.FRONT] = float(front)
    mp[sc.RES] = RES
    mp[sc.ROWS], mp[sc.COLS] = SHAPE
    mp[sc.MAXR] = max_range
    mp[sc.SIGMA] = sigma
    mp[sc.ZHIT], mp[sc.ZRAND] = z_hit, z_rand
    mp[sc.WIN] = window
    mp[sc.MODEL] = sc.MODEL_FIELD
    return mp


def field_reference(logodds, pose, ranges, angles, mp, mean_xy=None):
    """Per-beam likelihoods by the definition: the nearest occupied cell in the window, a cell
    placed at its mean end point (or its centre), counted only when the cell sqrt(2) cells before
    it along the beam is not occupied (when that check is on)."""
    w = int(mp[sc.WIN])
    x, y, th = pose
    if mean_xy is None or not mp[sc.SUBCELL]:
        mean_xy = np.full(logodds.shape + (2,), 0.5)

    def front_free(i, j, ux, uy):
        fi, fj = math.floor(i + 0.5 - math.sqrt(2) * uy), math.floor(j + 0.5 - math.sqrt(2) * ux)
        return not (0 <= fi < SHAPE[0] and 0 <= fj < SHAPE[1]) or logodds[fi, fj] <= 0

    probs, matched = [], 0
    for r, a in zip(ranges, angles):
        if r >= mp[sc.MAXR]:
            continue
        ux, uy = math.cos(th + a), math.sin(th + a)
        fx = (x + r * ux) / RES
        fy = (y + r * uy) / RES
        ci, cj = math.floor(fy), math.floor(fx)
        d2 = [(cj + dj + mean_xy[ci + di, cj + dj, 0] - fx) ** 2 + (ci + di + mean_xy[ci + di, cj + dj, 1] - fy) ** 2
              for di in range(-w, w + 1) for dj in range(-w, w + 1)
              if 0 <= ci + di < SHAPE[0] and 0 <= cj + dj < SHAPE[1] and logodds[ci + di, cj + dj] > 0
              and (not mp[sc.FRONT] or front_free(ci + di, cj + dj, ux, uy))]
        if d2:
            matched += 1
            probs.append(mp[sc.ZHIT] * math.exp(-min(d2) * RES * RES / (2 * mp[sc.SIGMA] ** 2)) + mp[sc.ZRAND])
        else:
            probs.append(mp[sc.ZRAND])
    return np.array(probs), matched


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), window=st.integers(1, sc.MAX_WINDOW), density=st.floats(0.0, 0.4),
       subcell=st.booleans(), front=st.booleans())
def test_likelihood_field_score_matches_its_definition(seed, window, density, subcell, front):
    rng = np.random.default_rng(seed)
    logodds = np.where(rng.random(SHAPE) < density, rng.uniform(0.1, 3.0, SHAPE),
                       -rng.uniform(0.0, 3.0, SHAPE)).astype(np.float32)
    mean_xy = rng.uniform(0.0, 1.0, SHAPE + (2,)).astype(np.float32).astype(float)
    maps = maps_from_dense(logodds, mean_xy)
    mp = model_params(window, subcell=subcell, front=front)
    angles = np.linspace(-math.pi, math.pi, 40, endpoint=False)
    ranges = rng.uniform(0.05, 7.0, 40)  # some beyond max_range: skipped
    poses = np.column_stack([rng.uniform(0.5, 4.7, 5), rng.uniform(0.5, 4.0, 5), rng.uniform(-math.pi, math.pi, 5)])
    ll, sp, frac = sc.score_poses(maps.pool, maps.table, np.zeros(5, dtype=np.int64), poses, ranges,
                                  np.cos(angles), np.sin(angles), np.arange(40, dtype=np.int64), mp, True)
    for m in range(5):
        probs, matched = field_reference(logodds, poses[m], ranges, angles, mp, mean_xy)
        assert np.isclose(sp[m], probs.sum(), rtol=1e-9, atol=1e-12)
        assert np.isclose(ll[m], np.log(probs).sum(), rtol=1e-9, atol=1e-9)
        assert frac[m] == (matched / len(probs) if len(probs) else 0.0)


def test_a_scan_into_unknown_space_matches_no_beam():
    """Beams whose window holds no occupied cell count as unmatched and score z_rand, so scan
    matching can fail and fall back to the motion model."""
    logodds = np.full(SHAPE, -1.0, dtype=np.float32)
    logodds[:, 30] = 2.0  # one wall at x = 3.0 .. 3.1 m
    maps = maps_from_dense(logodds)
    mp = model_params(1)
    angles = np.array([0.0, math.pi])
    ranges = np.array([2.05, 2.0])  # the first beam ends on the wall, the second in free space
    ll, sp, frac = sc.score_poses(maps.pool, maps.table, np.zeros(1, dtype=np.int64), np.array([[1.0, 2.0, 0.0]]),
                                  ranges, np.cos(angles), np.sin(angles), np.arange(2, dtype=np.int64), mp, True)
    far = mp[sc.ZRAND]
    near = mp[sc.ZHIT] * math.exp(-(0.0 ** 2 + 0.05 ** 2) / (2 * mp[sc.SIGMA] ** 2)) + mp[sc.ZRAND]
    assert frac[0] == 0.5
    assert np.isclose(sp[0], far + near)
    assert np.isclose(ll[0], math.log(far) + math.log(near))


def crossed_cells(x0, y0, x1, y1):
    """Cells (i, j) whose square meets the segment, by clipping the segment to every cell of its
    bounding box (Liang-Barsky), in cell units."""
    cells = set()
    for i in range(math.floor(min(y0, y1)), math.floor(max(y0, y1)) + 1):
        for j in range(math.floor(min(x0, x1)), math.floor(max(x0, x1)) + 1):
            t0, t1 = 0.0, 1.0
            ok = True
            for p, q in ((-(x1 - x0), x0 - j), (x1 - x0, j + 1 - x0), (-(y1 - y0), y0 - i), (y1 - y0, i + 1 - y0)):
                if p == 0:
                    ok &= q >= 0
                elif p < 0:
                    t0 = max(t0, q / p)
                else:
                    t1 = min(t1, q / p)
            if ok and t0 <= t1:
                cells.add((i, j))
    return cells


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_scan_integration_updates_the_crossed_cells(seed):
    """Each beam adds l_free to every cell it crosses but its end cell, which gets l_occ on a hit;
    cells outside the map are dropped; no-return beams are traced to the usable range."""
    rng = np.random.default_rng(seed)
    spec = MapSpec(RES, (0.0, 0.0), SHAPE)
    l_free, l_occ, max_range = -0.4, 2.2, 3.0
    maps = TiledMaps(spec, 1, l_free, l_occ, l_min=-100.0, l_max=100.0)
    B = 12
    angles = rng.uniform(-math.pi, math.pi, B)
    ranges = rng.uniform(0.05, 3.6, B)
    ranges[rng.random(B) < 0.2] = max_range  # no return
    pose = np.array([rng.uniform(0.2, 5.0), rng.uniform(0.2, 4.3), rng.uniform(-math.pi, math.pi)])
    maps.integrate(pose[None], ranges, np.cos(angles), np.sin(angles), max_range, max_range)
    expect = np.zeros(SHAPE)
    x0, y0 = pose[0] / RES, pose[1] / RES
    for r, a in zip(ranges, angles):
        hit = r < max_range
        length = min(r, max_range) / RES
        x1, y1 = x0 + length * math.cos(pose[2] + a), y0 + length * math.sin(pose[2] + a)
        end = (math.floor(y1), math.floor(x1))
        for i, j in crossed_cells(x0, y0, x1, y1):
            if 0 <= i < SHAPE[0] and 0 <= j < SHAPE[1]:
                expect[i, j] += l_occ if (hit and (i, j) == end) else l_free
    np.testing.assert_allclose(maps.logodds(0), expect, atol=1e-4)
    # every hit cell holds its end points' count and the sums of their positions inside it
    hits = np.zeros(SHAPE)
    sums = np.zeros(SHAPE + (2,))
    for r, a in zip(ranges, angles):
        if r >= max_range:
            continue
        x1, y1 = x0 + r / RES * math.cos(pose[2] + a), y0 + r / RES * math.sin(pose[2] + a)
        i, j = math.floor(y1), math.floor(x1)
        if 0 <= i < SHAPE[0] and 0 <= j < SHAPE[1]:
            hits[i, j] += 1
            sums[i, j] += (x1 - j, y1 - i)
    dense = np.stack([maps.dense(0, ch) for ch in (HITS, SUM_X, SUM_Y)])
    np.testing.assert_allclose(dense[0], hits)
    np.testing.assert_allclose(dense[1], sums[..., 0], atol=1e-5)
    np.testing.assert_allclose(dense[2], sums[..., 1], atol=1e-5)


def test_a_beam_is_not_matched_to_a_wall_seen_from_behind():
    """With the front check a beam ending just past a thin wall does not match it (the cell before
    the wall along the beam is occupied only when the beam came through it); without, it does."""
    logodds = np.full(SHAPE, -1.0, dtype=np.float32)
    logodds[:, 30:32] = 2.0  # a wall two cells thick at x = 3.0 .. 3.2 m
    maps = maps_from_dense(logodds)
    angles = np.array([0.0])
    pose = np.array([[1.0, 2.0, 0.0]])
    # 2.05 m ends on the wall's front cell; 2.25 m ends behind the wall, whose only cell in the
    # window (x = 3.1 .. 3.2) has an occupied cell in front of it
    for r, front, expect in ((2.05, True, 1.0), (2.25, True, 0.0), (2.25, False, 1.0)):
        mp = model_params(1, front=front)
        _, _, frac = sc.score_poses(maps.pool, maps.table, np.zeros(1, dtype=np.int64), pose, np.array([r]),
                                    np.cos(angles), np.sin(angles), np.arange(1, dtype=np.int64), mp, True)
        assert frac[0] == expect, (r, front)


def test_on_a_wall_thicker_than_a_cell_the_front_check_places_a_forward_scan_short():
    """A map whose wall is three cells deep (its end points spread in depth, as a real map's walls
    are by the registration errors of the scans that built them), seen by a forward-looking fan of
    beams whose end points fall on the wall's middle layer. Without the front check the best poses
    put the end points on any of the three layers, centred on the true pose; with it only the
    wall's first layer counts (the others have an occupied cell before them), so the best pose is a
    cell short of the truth: the bias that makes the matched motion short on recorded data
    (docs/real-data.md#the-free-side-test)."""
    logodds = np.full(SHAPE, -1.0, dtype=np.float32)
    logodds[:, 30:33] = 2.0  # x = 3.0 .. 3.3 m, cell means at their centres 3.05, 3.15, 3.25
    maps = maps_from_dense(logodds)
    angles = np.radians(np.linspace(-20.0, 20.0, 9))
    x_true, y = 1.0, 2.25
    ranges = (3.15 - x_true) / np.cos(angles)  # every end point on the middle layer
    xs = np.round(np.arange(0.7, 1.31, 0.01), 10)
    poses = np.column_stack([xs, np.full_like(xs, y), np.zeros_like(xs)])
    best = {}
    for front in (True, False):
        mp = model_params(3, sigma=0.3, front=front)  # recorded data's sigma: three cells
        _, sp, _ = sc.score_poses(maps.pool, maps.table, np.zeros(len(xs), dtype=np.int64), poses, ranges,
                                  np.cos(angles), np.sin(angles), np.arange(len(angles), dtype=np.int64), mp, True)
        best[front] = xs[sp >= sp.max() - 1e-9].mean()  # the centre of the best poses (a thick wall: a plateau)
    assert best[False] == pytest.approx(x_true, abs=0.015)
    assert best[True] == pytest.approx(x_true - RES, abs=0.015)


def test_the_matcher_seeks_the_likelihood_mode_or_with_a_prior_the_proposal_mode():
    """In a corridor seen only across (beams at +-90 deg to two walls along x), the scan fixes y but
    hardly x: the likelihood's only structure along x is the spacing of the wall's cells, so its
    mode (GMapping's matcher, ll_gain 0) stays at the cell centre where the climb starts, 0.3 m
    short of where the odometry says the robot went. With the motion prior (ll_gain > 0) the climb
    reaches the mode of likelihood x prior: x from the odometry, y from the walls."""
    logodds = np.full(SHAPE, -1.0, dtype=np.float32)
    logodds[10, :] = 2.0  # walls along x at y = 1.05 and y = 3.55 (cell centres)
    logodds[35, :] = 2.0
    maps = maps_from_dense(logodds)
    level_mp = np.tile(model_params(1), (4, 1))
    angles = np.radians([-90.0, 90.0])
    y_true = 2.3
    ranges = np.array([y_true - 1.05, 3.55 - y_true])
    bidx = np.arange(len(angles), dtype=np.int64)
    prev = np.array([[2.05, y_true, 0.0]])
    o0, o1 = np.zeros(3), np.array([0.3, 0.0, 0.0])  # the odometry says: 0.3 m along x, to x = 2.35
    alphas = np.full(4, 0.01)
    start = np.array([[2.05, y_true + 0.03, 0.0]])  # the motion sample: 0.3 m short in x, off in y
    out = {}
    for gain in (0.0, 0.5):
        m, _, frac = sc.scan_match(maps.pool, maps.table, start, ranges, np.cos(angles), np.sin(angles), bidx, bidx,
                                   level_mp, 0.1, 0.05, 4, 5, np.array([0.0, 0.0, -math.pi]),
                                   np.array([5.1, 4.4, math.pi]), prev, o0, o1, alphas, gain,
                                   np.zeros(sc.N_PARAMS), 0, 0.5, 4.0, 0.0, np.zeros((1, 7)), np.zeros((1, 7)))
        assert frac[0] == 1.0
        assert abs(m[0, 1] - y_true) < 0.01  # the walls fix y
        out[gain] = m[0]
    assert abs(out[0.0][0] - 2.05) < 1e-9  # x: the likelihood's mode where the climb began
    assert abs(out[0.5][0] - 2.35) < 0.02  # x: the motion prior's


def _room_ranges(pose, angles, box=(0.3, 0.5, 3.8, 4.0)):
    """Ranges from ``pose`` inside an empty rectangular room ``box`` (x0, y0, x1, y1)."""
    x, y, th = pose
    c, s = np.cos(th + angles), np.sin(th + angles)
    with np.errstate(divide="ignore"):
        tx = np.where(c > 0, (box[2] - x) / c, (box[0] - x) / c)
        ty = np.where(s > 0, (box[3] - y) / s, (box[1] - y) / s)
    return np.minimum(np.abs(tx), np.abs(ty))


def test_a_cell_keeps_the_stamp_of_the_scan_that_hit_it_first():
    spec = MapSpec(RES, (0.0, 0.0), SHAPE)
    maps = TiledMaps(spec, 1, -0.4, 2.2)
    angles = np.linspace(-math.pi, math.pi, 90, endpoint=False)
    ca, sa = np.cos(angles), np.sin(angles)
    first, second = np.array([2.5, 2.2, 0.0]), np.array([2.5, 2.2, 0.3])
    maps.integrate(first[None], _room_ranges(first, angles), ca, sa, 10.0, 10.0, stamp=3.0)
    hit1 = maps.dense(0, HITS) > 0
    maps.integrate(second[None], _room_ranges(second, angles), ca, sa, 10.0, 10.0, stamp=7.5)
    hit2 = maps.dense(0, HITS) > 0
    stamp = maps.dense(0, STAMP)
    assert hit1.sum() > 50 and (hit2 & ~hit1).sum() > 10
    assert (stamp[hit1] == 3.0).all()
    assert (stamp[hit2 & ~hit1] == 7.5).all()


def test_the_loop_hypothesis_snaps_a_drifted_particle_back_to_its_old_map():
    """A room mapped long ago (stamp 0) and, since, its right wall mapped again 0.75 m further right
    (stamp 100: the particle came back drifted and saw that wall first). From the drifted start the
    plain match fits the new right wall and stays off by the drift (the old left wall is beyond its
    window). The loop hypothesis (old cells only, in a 12-cell window) fits the whole old room; the
    plain match still explains the old top and bottom walls' beams by old cells, so it is taken
    when it explains more than loop_ratio times as many: at 1.5, not at 4. A particle that tracks
    the old map already keeps its plain match."""
    spec = MapSpec(RES, (0.0, 0.0), SHAPE)
    maps = TiledMaps(spec, 1, -0.4, 2.2)
    angles = np.linspace(-math.pi, math.pi, 180, endpoint=False)
    ca, sa = np.cos(angles), np.sin(angles)
    true = np.array([2.0, 2.2, 0.0])
    drift = np.array([0.75, 0.0, 0.0])
    ranges = _room_ranges(true, angles)
    maps.integrate(true[None], ranges, ca, sa, 10.0, 10.0, stamp=0.0)
    right = np.abs(angles) < 0.6  # the beams that see the right wall
    maps.integrate((true + drift)[None], ranges[right], ca[right], sa[right], 10.0, 10.0, stamp=100.0)
    level_mp = np.tile(model_params(1, sigma=0.1, max_range=9.0), (4, 1))
    level_mp[:3, sc.WIN] = (4, 2, 1)
    level_mp[:3, sc.SIGMA] = (0.4, 0.2, 0.1)
    loop_mp = model_params(12, sigma=0.8, max_range=9.0)
    loop_mp[sc.OLDEST] = 50.0
    bidx = np.arange(180, dtype=np.int64)
    lo, hi = np.array([0.0, 0.0, -math.pi]), np.array([5.1, 4.4, math.pi])

    def match(start, loop, ratio):
        mp = loop_mp.copy()
        mp[sc.WIN] = 12 if loop else 0
        m, _, _ = sc.scan_match(maps.pool, maps.table, start[None], ranges, ca, sa, bidx, bidx[::3], level_mp,
                                0.1, 0.05, 4, 5, lo, hi, np.zeros((1, 3)), np.zeros(3), np.zeros(3), np.zeros(4),
                                0.0, mp, 10, 0.5, ratio, 0.0, np.zeros((1, 7)), np.zeros((1, 7)))
        return m[0]

    drifted = true + drift + [0.0, 0.03, 0.01]
    assert abs(match(drifted, False, 1.5)[0] - true[0]) > 0.3
    snapped = match(drifted, True, 1.5)
    assert np.hypot(*(snapped[:2] - true[:2])) < 0.05 and abs(snapped[2]) < 0.02
    assert abs(match(drifted, True, 4.0)[0] - true[0]) > 0.3
    tracking = true + [0.03, -0.02, 0.01]
    np.testing.assert_array_equal(match(tracking, True, 1.5), match(tracking, False, 1.5))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=64)), min_size=1, max_size=25))
def test_the_proposals_loop_maximum_is_numpys(values):
    """``_max1`` replaces ``ndarray.max`` in the proposal (a loop compiles faster): the same value,
    NaN when any element is NaN."""
    a = np.array(values, dtype=np.float64)
    got, want = kc.call_max1(a), a.max()
    assert (math.isnan(got) and math.isnan(want)) or got == want


def test_copy_on_write_copies_every_channel_of_a_shared_tile():
    """A tile shared by two particles is copied whole (all five channels) before one of them writes."""
    from algorithms.kernels.tilemap import _copy_tiles

    rng = np.random.default_rng(3)
    pool = rng.normal(size=(4, 5, TILE, TILE)).astype(np.float32)
    before = pool.copy()
    _copy_tiles(pool, np.array([1, 2], dtype=np.int32), np.array([3, 0], dtype=np.int32), 1)
    assert np.array_equal(pool[3], before[1])  # copied
    assert np.array_equal(pool[:3], before[:3])  # nothing else written (the second pair is past n)
