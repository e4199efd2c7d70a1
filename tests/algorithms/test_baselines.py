import math

import numpy as np
import pytest
from scipy.stats import chi2

from algorithms import ESTIMATORS
from algorithms.baselines import _H, _hx, _residual
from algorithms.ekf import GrowingEKF
from algorithms.rasterise import rasterise
from bench.data.scene import load_scene
from bench.data.simulate import simulate
from conftest import ROOT, run_estimator


run = run_estimator


def test_dead_reckoning_is_exact_without_noise():
    ds = simulate("scene_2", seed=0, odom_noise=0.0)
    _, poses = run("odometry", ds)
    assert np.allclose(poses[:, :2], ds.gt[:, :2], atol=1e-9)
    assert np.allclose(np.angle(np.exp(1j * (poses[:, 2] - ds.gt[:, 2]))), 0, atol=1e-9)


def test_dead_reckoning_follows_a_shifted_odometry_frame():
    ds = simulate("scene_1", seed=0, odom_noise=0.0).truncated(50)
    # odometry in its own frame: rotate and shift every reading
    c, s = math.cos(1.0), math.sin(1.0)
    od = ds.odom.copy()
    ds.odom = np.column_stack([c * od[:, 0] - s * od[:, 1] + 5, s * od[:, 0] + c * od[:, 1] - 2, od[:, 2] + 1.0])
    _, poses = run("odometry", ds)
    assert np.allclose(poses[:, :2], ds.gt[:, :2], atol=1e-9)


# ----------------------------------------------------------------------------- EKF-SLAM
def test_growing_ekf_keeps_filterpy_state_consistent():
    e = GrowingEKF([0.0, 0.0, 0.0], np.eye(3) * 0.01)
    j = e.grow([2.0, 1.0], np.eye(2) * 0.1, np.zeros((2, 3)))
    assert j == 3 and e.dim_x == 5 and e.n_landmarks == 1
    for a in (e.x, e._I, e.F, e.Q, e.P, e.K):
        assert a.shape[0] == 5
    assert e.x.shape == (5, 1)
    z = _hx(e.x, j) + np.array([[0.05], [0.01]])
    e.update(z, _H, _hx, R=np.diag([0.01, 0.001]), args=(j,), hx_args=(j,), residual=_residual)
    assert e.x.shape == (5, 1)  # a column z keeps x a column (a flat z would broadcast to (5, 5))
    assert np.allclose(e.P, e.P.T)
    e.set_motion(np.zeros(3), np.array([0.5, 0.0, 0.1]), (0.01, 0.01, 0.01, 0.01))
    e.predict(u=(np.zeros(3), np.array([0.5, 0.0, 0.1]), None))
    assert e.x.shape == (5, 1) and e.P.shape == (5, 5)
    assert e.x[0, 0] > 0.4


@pytest.mark.parametrize("assoc", ["id", "nn"])
def test_ekf_slam_on_the_landmark_scene(assoc):
    ds = simulate("pythonrobotics", seed=1, noise="gaussian:0.5")
    est, poses = run("ekf-slam", ds, association=assoc)
    err = np.hypot(*(poses[-1, :2] - ds.gt[-1, :2]))
    odo = np.hypot(*(ds.odom[-1, :2] - ds.gt[-1, :2]))
    assert err < 0.2 and err < odo, (err, odo)
    P = est.ekf.P
    assert np.allclose(P, P.T, atol=1e-12)
    assert np.linalg.eigvalsh(P).min() > 0
    m = est.map()
    found = m.landmarks[np.isfinite(m.landmarks[:, 0])]
    assert len(found) == len(ds.landmarks)
    d = np.linalg.norm(ds.landmarks[:, None] - found[None], axis=2).min(axis=1)
    assert d.max() < 0.3
    for cv in m.landmark_cov:
        assert np.linalg.eigvalsh(cv).min() > 0


def test_ekf_slam_nees_is_consistent_over_seeds():
    """Mildly nonlinear: 12 s of the PythonRobotics circle. The seed-averaged pose NEES at each
    step should fall in the two-sided 95 % chi-square band for 3 M degrees of freedom."""
    scene = load_scene("pythonrobotics")
    scene.controls = scene.controls[:120]
    M = 20
    nees = np.zeros((M, len(scene.controls)))
    for s in range(M):
        ds = simulate(scene, seed=s)
        est = ESTIMATORS.create("ekf-slam")
        est.reset(ds.setup(), np.random.default_rng(s))
        for k, f in enumerate(ds.frames()):
            p = est.step(f)
            if k == 0:
                continue
            e = p - ds.gt[k]
            e[2] = math.remainder(e[2], 2 * math.pi)
            nees[s, k - 1] = e @ np.linalg.solve(est.covariance(), e)
    mean = nees.mean(axis=0)
    lo, hi = chi2.ppf(0.025, 3 * M) / M, chi2.ppf(0.975, 3 * M) / M
    inside = np.mean((mean >= lo) & (mean <= hi))
    assert inside >= 0.85, (inside, mean.min(), mean.max())
    assert lo < mean.mean() < hi


# ----------------------------------------------------------------------------- KISS-ICP
SMALL_STEPS = """title = "scene 3, small steps"
image = "scene_3.png"
resolution = 0.1
start = [6.0, 3.5, 0.0]
[route]
speed = 0.05
max_turn = 2.0
waypoints = [[21.5, 3.5], [21.5, 21.5]]
"""


@pytest.fixture(scope="module")
def small_step_scene(tmp_path_factory):
    d = tmp_path_factory.mktemp("small")
    (d / "scene_3.png").write_bytes((ROOT / "scenes" / "scene_3.png").read_bytes())
    (d / "small.toml").write_text(SMALL_STEPS)
    return d / "small.toml"


@pytest.mark.slow
@pytest.mark.parametrize("guess", [False, True])
def test_kiss_icp_tracks_small_steps(small_step_scene, guess):
    ds = simulate(small_step_scene, seed=0, sensor="lidar-2d")
    assert len(ds) > 600
    _, poses = run("kiss-icp", ds, odometry_guess=guess)
    err = np.hypot(*(poses[:, :2] - ds.gt[:, :2]).T)
    odo = np.hypot(*(ds.odom[-1, :2] - ds.gt[-1, :2]))
    assert err.max() < 0.3 and err[-1] < odo, (err.max(), err[-1], odo)


def test_kiss_icp_with_the_odometry_guess_survives_the_papers_turns():
    ds = simulate("scene_1", seed=0, sensor="lidar-2d")
    _, poses = run("kiss-icp", ds, odometry_guess=True)
    assert np.hypot(*(poses[-1, :2] - ds.gt[-1, :2])) < 0.2


# ----------------------------------------------------------------------------- shared map
def test_rasteriser_rebuilds_the_ground_truth_map():
    ds = simulate("scene_1", seed=0, sensor="lidar-2d", noise="none")
    prob = rasterise(ds.gt, ds.ranges, ds.lidar, ds.map_spec)
    occ = prob > 0.5
    assert (occ & ds.occ).sum() / occ.sum() > 0.95  # what it marks occupied is occupied
    seen_free = prob < 0.5
    assert (seen_free & ~ds.occ).sum() / seen_free.sum() > 0.99
    assert np.isnan(prob).any()  # cells inside walls are never observed
