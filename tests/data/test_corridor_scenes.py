"""The corridor scenes of issue 30 (docs/corridors.md) are blind where they say they are."""
import math

import numpy as np

from algorithms.kernels import degeneracy as dg
from bench.data.simulate import simulate
from bench.run.specs import load_suite


def _blind_runs(ds, lam_max):
    """Lengths (m of travel) of the stretches over which a scan's weakest position direction
    (kernels.degeneracy, sigma 0.1 m) carries under ``lam_max`` of information (1 / m^2)."""
    lid = ds.setup().lidar
    ang = np.asarray(lid.angles, float)
    ca, sa = np.cos(ang), np.sin(ang)
    bidx = np.arange(len(ang))
    runs, cur = [], 0.0
    prev = None
    for f in ds.frames():
        H, _ = dg.scan_information(np.ascontiguousarray(f.ranges, dtype=float), ca, sa, bidx, lid.max_range,
                                   lid.min_range, 3, 0.5, 0.1)
        Hs = H[:2, :2] - np.outer(H[:2, 2], H[:2, 2]) / H[2, 2]
        step = 0.0 if prev is None else math.hypot(*(f.gt[:2] - prev))
        prev = f.gt[:2].copy()
        if np.linalg.eigvalsh(Hs)[0] < lam_max:
            cur += step
        elif cur > 0:
            runs.append(cur)
            cur = 0.0
    return runs + [cur]


def test_the_corridor_rings_south_corridor_is_blind_for_longer_than_the_range():
    ds = simulate("corridor_ring", seed=0, sensor="lidar-2d", noise="none")
    assert ds.setup().lidar.max_range == 12.0
    # a blind update: the scan's information along the weakest direction is under that of one
    # beam (1 / sigma^2 = 100), against tens of thousands across
    runs = sorted(_blind_runs(ds, 100.0))
    assert len([r for r in runs if r > 20.0]) == 2, runs  # once per lap, over 20 m each
    assert runs[-1] < 35.0


def test_the_long_loop_always_has_a_feature_in_view():
    ds = simulate("long_loop", seed=0, sensor="lidar-2d", noise="none")
    assert max(_blind_runs(ds, 100.0)) < 5.0


def test_the_corridors_suite_runs_the_three_filters_and_the_baselines_on_both_scenes():
    runs = load_suite("corridors").runs
    assert {r.data.ref for r in runs} == {"corridor_ring", "long_loop"}
    assert {r.data.sensor for r in runs} == {"lidar-2d"}
    assert {r.seed for r in runs} == set(range(10))
    assert {r.estimator for r in runs} == {"fastslam", "fastslam-pso", "fastslam-de", "kiss-icp", "odometry"}
