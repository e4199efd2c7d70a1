import math

import numpy as np
import pytest

from algorithms.kernels.motion import decompose
from algorithms.types import LidarSpec
from bench.data.scene import load_scene
from bench.data.sensors import NoiseModel, get_profile
from bench.data.simulate import noisy_odometry, simulate

ALPHAS = (0.005, 0.005, 0.01, 0.01)


def test_odometry_noise_has_the_motion_model_statistics():
    # one true increment (turn 0.3 rad, drive 0.2 m, turn -0.1 rad) repeated many times
    n = 20000
    rot1, trans, rot2 = 0.3, 0.2, -0.1
    rng = np.random.default_rng(1)
    errs = np.empty((n, 3))
    for k in range(n):
        gt = np.array([[0.0, 0.0, 0.0], [trans * math.cos(rot1), trans * math.sin(rot1), rot1 + rot2]])
        od = noisy_odometry(gt, ALPHAS, rng)
        r1, t, r2 = decompose(od[0], od[1])
        errs[k] = (r1 - rot1, t - trans, r2 - rot2)
    var = np.array([
        ALPHAS[0] * rot1**2 + ALPHAS[1] * trans**2,
        ALPHAS[2] * trans**2 + ALPHAS[3] * (rot1**2 + rot2**2),
        ALPHAS[0] * rot2**2 + ALPHAS[1] * trans**2,
    ])
    assert np.all(np.abs(errs.mean(axis=0)) < 4 * np.sqrt(var / n))
    assert np.allclose(errs.var(axis=0), var, rtol=0.05)


def test_odometry_noise_scale_zero_is_exact():
    gt = load_scene("scene_1").ground_truth()
    assert np.array_equal(noisy_odometry(gt, ALPHAS, np.random.default_rng(0), scale=0.0)[:, :2].round(12),
                          gt[:, :2].round(12))


LIDAR = LidarSpec(angles=np.zeros(1), max_range=100.0, min_range=0.0, range_sigma=0.05)


def _noise(spec, n=200000, r=10.0):
    rng = np.random.default_rng(3)
    return NoiseModel.parse(spec).corrupt_ranges(rng, np.full((n, 1), r), LIDAR)[:, 0] - r


def test_gaussian_range_noise_statistics():
    e = _noise("gaussian:2")
    assert abs(e.mean()) < 4 * 0.1 / math.sqrt(len(e))
    assert e.std() == pytest.approx(0.1, rel=0.01)


def test_student_t_range_noise_has_heavy_tails_at_the_same_scale():
    e = _noise("student-t:1")
    q1, q3 = np.percentile(e, [25, 75])
    assert (q3 - q1) == pytest.approx(2 * 0.7649 * 0.05, rel=0.03)  # IQR of t(3) with scale sigma
    g = _noise("gaussian:1")
    assert np.mean(np.abs(e) > 4 * 0.05) > 20 * np.mean(np.abs(g) > 4 * 0.05)


def test_outlier_and_dropout_fractions():
    e = _noise("outliers:0.1")
    assert np.mean(np.abs(e) > 0.5) == pytest.approx(0.1 * (1 - 1.0 / 100 * 2 * 0.5), abs=0.005)
    rng = np.random.default_rng(4)
    out = NoiseModel.parse("dropouts:0.2").corrupt_ranges(rng, np.full((100000, 1), 10.0), LIDAR)
    assert np.mean(out == LIDAR.max_range) == pytest.approx(0.2, abs=0.005)


def test_true_no_returns_stay_no_returns():
    rng = np.random.default_rng(0)
    out = NoiseModel.parse("gaussian:1").corrupt_ranges(rng, np.full((1000, 1), 100.0), LIDAR)
    assert np.all(out == 100.0)


def test_noise_spec_errors():
    from bench.errors import ConfigError

    for bad in ("gauss", "outliers:2", "student-t:x", "gaussian:-1"):
        with pytest.raises(ConfigError):
            NoiseModel.parse(bad)


def test_same_seed_same_dataset_different_seed_different_noise():
    a = simulate("scene_1", seed=7, sensor="lidar-2d")
    b = simulate("scene_1", seed=7, sensor="lidar-2d")
    c = simulate("scene_1", seed=8, sensor="lidar-2d")
    for name in ("odom", "ranges", "sightings", "sight_ptr", "gt"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert np.array_equal(a.gt, c.gt)
    assert not np.array_equal(a.odom, c.odom)
    assert not np.array_equal(a.ranges, c.ranges)


def test_simulated_scan_matches_the_map():
    ds = simulate("scene_1", seed=0, sensor="lidar-2d", noise="none")
    # noiseless end points of returns lie on obstacle cells (within one cell)
    k = 50
    r = ds.ranges[k]
    hit = r < ds.lidar.max_range
    a = ds.gt[k, 2] + ds.lidar.angles[hit]
    ex = ds.gt[k, 0] + (r[hit] + 0.5 * ds.map_spec.resolution) * np.cos(a)
    ey = ds.gt[k, 1] + (r[hit] + 0.5 * ds.map_spec.resolution) * np.sin(a)
    i, j = ds.map_spec.world_to_cell(np.column_stack([ex, ey]))
    assert hit.sum() > 300
    assert ds.occ[i, j].mean() > 0.97


def test_landmark_sightings_are_consistent_with_ground_truth():
    ds = simulate("scene_3", seed=0, sensor="lidar-2d", noise="none")
    assert len(ds.sightings) > 0
    for k in (0, 100, 200):
        s = ds.frame(k).sightings
        for lid, rng_, brg in s:
            lx, ly = ds.landmarks[int(lid)]
            x, y, th = ds.gt[k]
            assert math.hypot(lx - x, ly - y) == pytest.approx(rng_, abs=1e-9)
            assert math.atan2(ly - y, lx - x) - th == pytest.approx(brg, abs=1e-9) or abs(
                (math.atan2(ly - y, lx - x) - th - brg + math.pi) % (2 * math.pi) - math.pi) < 1e-9


def test_reference_profile_scales_with_resolution():
    lid = get_profile("reference").lidar(0.1)
    assert lid.beams == 20 and lid.max_range == pytest.approx(21.0) and lid.range_sigma == pytest.approx(0.3)
    assert lid.fov == pytest.approx(2 * math.pi)


def test_waypoint_scene_reaches_its_waypoints():
    s = load_scene("scene_3")
    gt = s.ground_truth()
    assert np.hypot(*(gt[-1, :2] - np.array([6.0, 3.5]))) < 0.3
    assert s.steps > 300
