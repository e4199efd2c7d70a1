"""The correlative loop search: its kernels against their definitions, and the estimator's use of it
(a particle drifted beyond the hill-climbing matcher's reach snaps back to the old map; a tracking
particle and an ambiguous corridor do not)."""
import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from algorithms import ESTIMATORS
from algorithms.kernels import loopsearch as ls
from algorithms.kernels.tilemap import LOGODDS, STAMP
from algorithms.tilemaps import TiledMaps
from algorithms.types import LidarSpec, MapSpec, Setup

RES = 0.05


def _random_maps(rng, shape=(70, 83)):
    """One particle's map with random occupied cells and stamps, written through ``integrate``'s
    storage (a dense write per channel, every tile owned by the particle)."""
    spec = MapSpec(RES, (0.0, 0.0), shape)
    maps = TiledMaps(spec, 1, -0.4, 2.2)
    # write every cell once so that each tile is the particle's own, then set the channels
    ys, xs = np.mgrid[0:shape[0], 0:shape[1]]
    for i in range(shape[0]):
        pose = np.array([[0.5 * RES, (i + 0.5) * RES, 0.0]])
        maps.integrate(pose, np.array([(shape[1] - 1) * RES]), np.ones(1), np.zeros(1), 100.0, 100.0)
    occ = rng.random(shape) < 0.08
    stamp = rng.uniform(0.0, 10.0, shape).astype(np.float32)
    for ti in range(maps.ty):
        for tj in range(maps.tx):
            slot = maps.table[0, ti, tj]
            sl = (slice(ti * 16, (ti + 1) * 16), slice(tj * 16, (tj + 1) * 16))
            h, w = occ[sl].shape
            maps.pool[slot, LOGODDS, :h, :w] = np.where(occ[sl], 2.0, -1.0)
            maps.pool[slot, STAMP, :h, :w] = stamp[sl]
    return maps, occ, stamp


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(1.0, 9.0), st.floats(0.5, 3.0))
def test_old_mask_and_old_fraction_follow_their_definitions(seed, oldest, hit):
    rng = np.random.default_rng(seed)
    maps, occ, stamp = _random_maps(rng)
    rows, cols = occ.shape
    old = occ & (stamp < oldest)
    i0, j0, h, w = -5, 7, 60, 90  # a crop that leaves the map on two sides
    crop = ls.old_mask(maps.pool, maps.table, 0, i0, j0, h, w, rows, cols, oldest)
    ii, jj = np.mgrid[i0:i0 + h, j0:j0 + w]
    inside = (ii >= 0) & (ii < rows) & (jj >= 0) & (jj < cols)
    expect = np.zeros((h, w), dtype=bool)
    expect[inside] = old[ii[inside], jj[inside]]
    np.testing.assert_array_equal(crop.astype(bool), expect)

    angles = np.linspace(-math.pi, math.pi, 40, endpoint=False)
    ranges = rng.uniform(0.2, 2.5, 40)
    ranges[::7] = 30.0  # no return: not valid
    x, y, th = 2.0, 1.7, rng.uniform(-math.pi, math.pi)
    n, v = ls.old_fraction(maps.pool, maps.table, 0, x, y, th, ranges, np.cos(angles), np.sin(angles),
                           np.arange(40, dtype=np.int64), 0.0, 0.0, RES, rows, cols, 20.0, 0.0, hit, oldest)
    oi, oj = np.argwhere(old).T
    count = 0
    for r, a in zip(ranges, angles):
        if r >= 20.0:
            continue
        cj = math.floor((x + r * math.cos(th + a)) / RES)
        ci = math.floor((y + r * math.sin(th + a)) / RES)
        count += bool(np.any((oi - ci) ** 2 + (oj - cj) ** 2 <= hit * hit))
    assert v == int(np.sum(ranges < 20.0)) and n == count
    # ... which is the search's count for the unshifted, unturned scan on the dilated old cells
    # (a crop of the whole map and a margin)
    crop = ls.old_mask(maps.pool, maps.table, 0, -60, -60, rows + 120, cols + 120, rows, cols, oldest)
    k = math.ceil(hit)
    di, dj = np.mgrid[-k:k + 1, -k:k + 1]
    near = ndimage.binary_dilation(crop, structure=di * di + dj * dj <= hit * hit).astype(np.uint8)
    counts = ls.correlate(near, -60, -60, 0.0, 0.0, RES, x, y, th, ranges, np.cos(angles), np.sin(angles),
                          np.arange(40, dtype=np.int64), 20.0, 0.0, 3, 1, 0.01, 2)
    assert counts[2, 3, 3] == n


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(1.0, 9.0))
def test_old_mask_skips_the_unknown_tile_and_reads_every_owned_one(seed, oldest):
    """``old_mask`` walks a row tile by tile and skips the shared unknown tile: with some tiles
    unknown (never written) and crops that start and end inside tiles, on and off the map, it
    still gives the old cells of the dense definition."""
    rng = np.random.default_rng(seed)
    maps, occ, stamp = _random_maps(rng)
    rows, cols = occ.shape
    unknown = rng.random(maps.table[0].shape) < 0.4
    maps.table[0][unknown] = 0
    old = occ & (stamp < oldest)
    for ti, tj in np.argwhere(unknown):
        old[ti * 16:(ti + 1) * 16, tj * 16:(tj + 1) * 16] = False
    for i0, j0, h, w in [(-5, 7, 60, 90), (3, -21, 50, 40), (0, 0, rows, cols), (17, 33, 9, 1), (-3, cols - 2, 8, 5),
                         (2, cols + 4, 5, 5), (rows, 0, 3, 3)]:
        crop = ls.old_mask(maps.pool, maps.table, 0, i0, j0, h, w, rows, cols, oldest)
        ii, jj = np.mgrid[i0:i0 + h, j0:j0 + w]
        inside = (ii >= 0) & (ii < rows) & (jj >= 0) & (jj < cols)
        expect = np.zeros((h, w), dtype=bool)
        expect[inside] = old[ii[inside], jj[inside]]
        np.testing.assert_array_equal(crop.astype(bool), expect, err_msg=str((i0, j0, h, w)))


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 40), st.integers(1, 40), st.sampled_from([0.0, 0.02, 0.2, 0.9]),
       st.integers(0, 15), st.floats(0.3, 4.5))
def test_the_dilations_are_scipys(seed, h, w, density, r, hit):
    """``dilate_square`` and ``dilate_disk`` give the cells scipy's maximum filter and binary
    dilation give (the loop search used those before), borders and an empty mask included."""
    rng = np.random.default_rng(seed)
    mask = (rng.random((h, w)) < density).astype(np.uint8)
    sq = ls.dilate_square(mask, r)
    assert sq.dtype == np.uint8
    np.testing.assert_array_equal(sq, ndimage.maximum_filter(mask, size=2 * r + 1, mode="constant"))
    k = math.ceil(hit)
    di, dj = np.mgrid[-k:k + 1, -k:k + 1]
    expect = ndimage.binary_dilation(mask, structure=di * di + dj * dj <= hit * hit).astype(np.uint8)
    disk = ls.dilate_disk(mask, hit)
    assert disk.dtype == np.uint8
    np.testing.assert_array_equal(disk, expect)


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 3))
def test_correlate_counts_the_end_points_of_every_shifted_and_turned_scan(seed, stride):
    rng = np.random.default_rng(seed)
    near = (rng.random((50, 61)) < 0.3).astype(np.uint8)
    ox, oy = 1.0, -0.5
    angles = np.linspace(-2.0, 2.0, 25)
    ranges = rng.uniform(0.1, 1.6, 25)
    ranges[3] = 9.0
    x, y, th = ox + 1.5, oy + 1.2, rng.uniform(-math.pi, math.pi)
    reach, turns, step = 6, 3, 0.02
    counts = ls.correlate(near, 3, -2, ox, oy, RES, x, y, th, ranges, np.cos(angles), np.sin(angles),
                          np.arange(25, dtype=np.int64), 5.0, 0.0, reach, stride, step, turns)
    assert counts.shape == (7, 13, 13)
    for a in range(7):
        t = th + (a - turns) * step
        ok = ranges < 5.0
        cj = np.floor((x + ranges[ok] * np.cos(t + angles[ok]) - ox) / RES).astype(int) + 2  # crop column 0: map column -2
        ci = np.floor((y + ranges[ok] * np.sin(t + angles[ok]) - oy) / RES).astype(int) - 3  # crop row 0: map row 3
        for di in range(13):
            for dj in range(13):
                i, j = ci + (di - reach) * stride, cj + (dj - reach) * stride
                inside = (i >= 0) & (i < 50) & (j >= 0) & (j < 61)
                assert counts[a, di, dj] == near[i[inside], j[inside]].sum(), (a, di, dj)


def _coarse_and_fine(seed, hit, density, wall=False):
    """A random old map (``density`` of its cells set, and with ``wall`` a 40-cell wall) dilated by
    ``hit``, a 60-beam scan over it, and that scan's fine counts (``correlate``, stride 1) and coarse
    bound (stride 3 on the old cells dilated by ``coarse_radius``): (fine, bound, near, args, reach,
    turns, step, K)."""
    rng = np.random.default_rng(seed)
    old = (rng.random((160, 170)) < density).astype(np.uint8)
    if wall:
        old[60:100, 70:75] = 1  # so that some poses count many end points
    k = math.ceil(hit)
    di, dj = np.mgrid[-k:k + 1, -k:k + 1]
    near = ndimage.binary_dilation(old, structure=di * di + dj * dj <= hit * hit).astype(np.uint8)
    max_range = 3.0
    angles = np.linspace(-math.pi, math.pi, 60, endpoint=False)
    ranges = rng.uniform(0.2, max_range, 60)
    step = hit * RES / max_range  # one fine turn moves the farthest end point by hit
    reach, turns, K = 9, 6, 3
    x, y, th = 4.1, 4.3, rng.uniform(-math.pi, math.pi)
    args = (x, y, th, ranges, np.cos(angles), np.sin(angles), np.arange(60, dtype=np.int64), max_range, 0.0)
    fine = ls.correlate(near, 0, 0, 0.0, 0.0, RES, *args, reach, 1, step, turns)
    grow = ls.coarse_radius(hit, max_range * step / RES)
    coarse = ndimage.maximum_filter(old, size=2 * grow + 1, mode="constant")
    bound = ls.correlate(coarse, 0, 0, 0.0, 0.0, RES, *args, -(-reach // K), K, K * step, -(-turns // K))
    return fine, bound, near, args, reach, turns, step, K


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(1.0, 3.0))
def test_the_coarse_search_bounds_every_fine_count_it_covers(seed, hit):
    """The branch-and-bound test of the loop search is exact: every third shift and turn, on the old
    cells dilated by ``coarse_radius``, counts at least as many end points as any fine pose within
    one cell per axis and one fine turn of it, so a search whose bound is below the acceptance
    threshold could not have accepted."""
    fine, bound, _, _, reach, turns, _, K = _coarse_and_fine(seed, hit, 0.01)
    rc, tc = -(-reach // K), -(-turns // K)
    for a in range(2 * turns + 1):
        ac = round((a - turns) / K) + tc
        for i in range(2 * reach + 1):
            ic = round((i - reach) / K) + rc
            for j in range(2 * reach + 1):
                jc = round((j - reach) / K) + rc
                assert bound[ac, ic, jc] >= fine[a, i, j], (a, i, j)


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(1.0, 3.0), st.floats(0.0, 1.0))
def test_the_bounded_fine_search_gives_every_count_that_can_reach_its_floor(seed, hit, level):
    """``correlate_bounded`` skips the fine poses whose coarse bound is under its floor: every pose
    it counts is counted as ``correlate`` counts it, every pose it skips counts under the floor in
    the full search, and so the best pose, its plateau and the best pose elsewhere (where it reaches
    the floor) are the full search's."""
    fine, bound, near, args, reach, turns, step, K = _coarse_and_fine(seed, hit, 0.02, wall=True)
    floor = level * fine.max()
    got = ls.correlate_bounded(near, 0, 0, 0.0, 0.0, RES, *args, reach, step, turns, bound, K, floor)
    counted = got == fine
    assert (fine[~counted] < floor).all()  # what it skipped could not reach the floor
    assert (got[~counted] == 0).all()
    assert np.array_equal(fine >= floor, (got >= floor) & counted) or floor == 0
    assert got.max() == fine.max()
    assert np.array_equal(np.argwhere(got == got.max()), np.argwhere(fine == fine.max()))


def _box_ranges(pose, angles, walls):
    """Ranges from ``pose`` to the nearest of axis-parallel wall segments ((x0, y0, x1, y1), ...)."""
    x, y, th = pose
    out = np.full(len(angles), np.inf)
    for k, a in enumerate(angles):
        c, s = math.cos(th + a), math.sin(th + a)
        for x0, y0, x1, y1 in walls:
            if y0 == y1 and abs(s) > 1e-12:  # horizontal
                t = (y0 - y) / s
                if t > 0 and min(x0, x1) <= x + t * c <= max(x0, x1):
                    out[k] = min(out[k], t)
            elif x0 == x1 and abs(c) > 1e-12:  # vertical
                t = (x0 - x) / c
                if t > 0 and min(y0, y1) <= y + t * s <= max(y0, y1):
                    out[k] = min(out[k], t)
    return np.where(np.isfinite(out), out, 50.0)


def _estimator(walls, true, angles=None, **params):
    """A recorded-data fastslam with 3 particles whose shared old map (stamp 0) is the scan of
    ``walls`` from ``true``, and whose travel is 100 m, so that those cells count as old. The
    scanner covers 180 degrees unless ``angles`` are given."""
    angles = np.radians(np.arange(-90.0, 90.5, 1.0)) if angles is None else angles
    setup = Setup(initial_pose=np.zeros(3), map_spec=MapSpec(RES, (-2.0, -2.0), (240, 480)),
                  lidar=LidarSpec(angles=angles, max_range=50.0, range_sigma=0.01), recorded=True)
    est = ESTIMATORS.create("fastslam", particles=3, **params)
    est.reset(setup, np.random.default_rng(0))
    ranges = _box_ranges(true, angles, walls)
    for turn in np.radians([0.0, 90.0, 180.0, 270.0]):  # the old map: the place seen all round
        pose = true + [0.0, 0.0, turn]
        est.maps.integrate(pose[None], _box_ranges(pose, angles, walls), est.ca, est.sa, est.max_range,
                           est.usable_range, particles=np.array([0]), stamp=0.0)
    est.maps.resample(np.zeros(3, dtype=np.int64))
    est.travel = 100.0
    return est, ranges


def _search(est, matched, ranges, oldest):
    out = est._loop_search(np.ascontiguousarray(matched), ranges, oldest, np.ascontiguousarray(matched),
                           np.zeros(3), np.zeros(3))
    return None if out is None else out[0]


ROOM = ((0.0, 0.0, 6.0, 0.0), (0.0, 4.0, 6.0, 4.0), (0.0, 0.0, 0.0, 4.0), (6.0, 0.0, 6.0, 2.5), (6.0, 3.2, 6.0, 4.0),
        (2.0, 3.0, 2.0, 4.0))  # a room with a door on the right and a stub wall at the top


def test_the_loop_search_snaps_particles_drifted_beyond_the_matcher_back_to_the_old_map():
    true = np.array([3.5, 1.8, 0.2])
    est, ranges = _estimator(ROOM, true, loop_reach=2.0)
    oldest = est.travel - est.loop_age
    drift = np.array([1.3, -0.6, math.radians(3.0)])
    spread = np.array([[0.0, 0.0, 0.0], [0.02, -0.01, 0.002], [-0.03, 0.02, -0.003]])
    matched = true + drift + spread
    est.best = 1
    out = _search(est, matched, ranges, oldest)
    assert out is not None
    # every particle moved by the best particle's correction and matched to the old map: back at
    # the true pose within the matcher's finest steps (1.25 cm, 0.36 deg)
    err = out - true
    assert np.abs(err[:, :2]).max() < 0.0125 and np.abs(err[:, 2]).max() < math.radians(0.36)
    # a particle that tracks the old map: the search does not run
    assert _search(est, true + spread, ranges, oldest) is None
    # on by default on recorded data (this setup) and in simulation for a sensor precise to under
    # a cell, off in simulation for a noisy one; not before the robot has travelled loop_age
    est0, _ = _estimator(ROOM, true)
    assert est0.loop_reach == 2.0 and not est0.loop_recent  # a 180-degree scanner sees nothing behind it
    sim = ESTIMATORS.create("fastslam")
    sim.reset(dataclasses.replace(est0.setup, recorded=False), np.random.default_rng(0))
    assert sim.loop_reach == 2.0
    noisy = dataclasses.replace(est0.setup, recorded=False, lidar=dataclasses.replace(est0.setup.lidar, range_sigma=0.1))
    sim.reset(noisy, np.random.default_rng(0))
    assert sim.loop_reach == 0.0
    est2, _ = _estimator(ROOM, true, loop_reach=2.0, loop_age=200.0)
    assert _search(est2, matched, ranges, est2.travel - est2.loop_age) is None
    # beyond its reach it finds nothing that explains the scan
    est3, _ = _estimator(ROOM, true, loop_reach=0.5)
    assert _search(est3, matched, ranges, oldest) is None


BEHIND_ROOM = ((0.0, 0.0, 6.0, 0.0), (0.0, 4.0, 6.0, 4.0), (0.0, 0.0, 0.0, 4.0), (6.0, 0.0, 6.0, 1.2),
               (6.0, 2.8, 6.0, 4.0), (2.0, 3.0, 2.0, 4.0))  # a door 1.6 m wide in the right wall
BEHIND_CORRIDOR = ((6.0, 1.2, 16.0, 1.2), (6.0, 2.8, 16.0, 2.8))


def _back_from_the_corridor(**params):
    """A 360-degree scanner back in an old room, 1.4 m and 3 degrees off, from the corridor behind
    its door, which the drifted particles mapped lately (the map they made since the old one):
    (estimator, matched poses, scan, true pose, beams that end on the corridor)."""
    angles = np.radians(np.arange(-180.0, 180.0, 1.0))
    true = np.array([4.8, 2.0, math.pi - 0.1])  # facing into the room, the door behind
    drift = np.array([-1.2, 0.7, math.radians(-3.0)])
    matched = np.ascontiguousarray(np.tile(true + drift, (3, 1)) + [[0.0, 0.0, 0.0], [0.02, 0.0, 0.0], [0.0, -0.02, 0.0]])
    full = _box_ranges(true, angles, BEHIND_ROOM + BEHIND_CORRIDOR)
    behind = full < _box_ranges(true, angles, BEHIND_ROOM) - 1e-9
    est, _ = _estimator(BEHIND_ROOM, true, angles=angles, loop_reach=2.0, **params)
    est.maps.integrate(matched[:1], np.where(behind, full, 50.0), est.ca, est.sa, est.max_range,
                       est.usable_range, particles=np.array([0]), stamp=99.0)
    est.maps.resample(np.zeros(3, dtype=np.int64))
    est.best = 0
    return est, matched, full, true, behind


def test_a_scanner_that_sees_behind_it_is_judged_on_the_beams_the_old_map_can_explain():
    """A 360-degree scanner comes back into an old room from a corridor it has just mapped, 1.4 m
    and 3 degrees off. Through the door behind it, a fifth of its beams end on the corridor's
    walls, which only the recent map holds: no pose explains nine tenths of the scan by old cells,
    and counted over every beam the search refuses the loop. Counted over the beams the old map can
    speak to (the default for a scanner that sees behind it) it snaps back to the room."""
    results = {}
    for recent in (0, -1):
        est, matched, full, true, behind = _back_from_the_corridor(loop_recent=recent)
        results[recent] = (est.loop_recent, _search(est, matched, full, est.travel - est.loop_age))
    assert 0.12 < behind.mean() < 0.3
    assert results[0] == (False, None)
    on, out = results[-1]
    assert on
    assert out is not None
    err = out - true
    err[:, 2] = (err[:, 2] + math.pi) % (2 * math.pi) - math.pi
    assert np.abs(err[:, :2]).max() < 0.03 and np.abs(err[:, 2]).max() < math.radians(0.5)


def test_the_discount_does_not_lower_the_uniqueness_margin():
    """The discount lowers the bar for explaining the scan, not for the peak standing out: the best
    pose must beat the best pose elsewhere by ``loop_unique`` of every beam. Judged on the
    discounted count a weak peak passed as unique and a false closure followed (the noise suite's
    ``scene_2``, ``fastslam-pso-cw``, ``dropouts:0.2``, seed 0: 0.38 -> 0.98 m)."""
    est, matched, full, true, _ = _back_from_the_corridor(loop_unique=0.0)
    oldest = est.travel - est.loop_age
    assert _search(est, matched, full, oldest) is not None
    est.config.loop_unique = 1.0  # no pose is unique by a whole scan: refused, with every pose counted
    assert _search(est, matched, full, oldest) is None
    n0, beams, judged, top, second = est.loop_counts
    assert judged < beams  # the discount is on
    margin = top - second
    assert margin > 0
    # a threshold the margin meets on the discounted count but not on every beam: refused
    est.config.loop_unique = 0.5 * (margin / beams + margin / judged)
    assert _search(est, matched, full, oldest) is None
    assert est.loop_counts[3:] == (top, second)  # the same search, refused on the margin alone
    est.config.loop_unique = 0.99 * margin / beams
    assert _search(est, matched, full, oldest) is not None


def test_the_loop_search_does_not_snap_along_a_corridor_it_cannot_place():
    """A straight corridor longer than the scan sees: shifted across, the scan fits the old walls
    again only at one lateral offset, but at every offset along the corridor. With no unique
    pose the search keeps the plain match; in a room it would have snapped (above)."""
    corridor = ((-1.0, 1.0, 22.0, 1.0), (-1.0, 4.0, 22.0, 4.0))
    true = np.array([10.0, 2.5, 0.0])
    est, ranges = _estimator(corridor, true, loop_reach=2.0, usable_range=4.0)
    oldest = est.travel - est.loop_age
    matched = np.ascontiguousarray(np.tile(true + [0.7, 0.8, 0.0], (3, 1)))
    est.best = 0
    assert _search(est, matched, ranges, oldest) is None
    est.config.loop_unique = 0.0  # without the uniqueness test it snaps somewhere along the corridor
    out = _search(est, matched, ranges, oldest)
    assert out is not None and abs(out[0, 1] - true[1]) < 0.06


def test_the_loop_search_settings_are_checked():
    for bad in ({"loop_reach": -0.5}, {"loop_hit": 0.0}, {"loop_accept": 1.5}, {"loop_gain": 0.95}):
        with pytest.raises(ValueError, match="loop_"):
            ESTIMATORS.create("fastslam", **bad)
