import math
from dataclasses import dataclass

import numpy as np
import pytest
from scipy import stats

from algorithms import ESTIMATORS, OPTIMISERS, Estimator, Registry, RegistryError
from algorithms.kernels.resample import low_variance
from algorithms.optimisers import PSO, DifferentialEvolution
from algorithms.tilemaps import TiledMaps
from algorithms.types import MapSpec
from bench.data.simulate import dataset_for, simulate
from conftest import run_estimator


run = run_estimator


# ----------------------------------------------------------------------------- accuracy
@pytest.fixture(scope="module")
def low_noise_scene_1():
    return simulate("scene_1", seed=11, sensor="lidar-2d", noise="gaussian:0.5")


FINAL_BOUND = 0.5  # metres, after 52.6 m of travel; odometry ends about 2 to 5 m off


@pytest.mark.slow
@pytest.mark.parametrize("name", ["fastslam", "fastslam-pso", "fastslam-de"])
def test_grid_fastslam_variants_beat_odometry_on_scene_1(low_noise_scene_1, name):
    ds = low_noise_scene_1
    est, poses = run(name, ds, seed=3, particles=20)
    err = np.hypot(*(poses[-1, :2] - ds.gt[-1, :2]))
    odo = np.hypot(*(ds.odom[-1, :2] - ds.gt[-1, :2]))
    assert odo > 1.0
    assert err < odo and err < FINAL_BOUND, (err, odo)
    traj = est.trajectory()
    assert traj.shape == ds.gt.shape
    assert np.hypot(*(traj[-1, :2] - ds.gt[-1, :2])) < FINAL_BOUND


@pytest.mark.parametrize("name", ["fastslam-landmarks", "fastslam-landmarks-pso", "fastslam-landmarks-de"])
def test_landmark_fastslam_variants_beat_odometry(name):
    ds = simulate("scene_1", seed=5, sensor="reference", noise="gaussian:0.5")
    est, poses = run(name, ds, seed=1, particles=20)
    err = np.hypot(*(poses[-1, :2] - ds.gt[-1, :2]))
    odo = np.hypot(*(ds.odom[-1, :2] - ds.gt[-1, :2]))
    assert err < odo and err < FINAL_BOUND, (err, odo)
    lm = est.map().landmarks
    seen = np.isfinite(lm[:, 0])
    assert seen.sum() >= 10
    assert np.sqrt(np.mean(np.sum((lm[seen] - ds.landmarks[seen]) ** 2, axis=1))) < 0.5


def test_landmark_fastslam_ml_association():
    ds = simulate("pythonrobotics", seed=2, noise="gaussian:0.5")
    est, poses = run("fastslam-landmarks", ds, seed=0, particles=20, association="ml", gate=1e-6)
    err = np.hypot(*(poses[-1, :2] - ds.gt[-1, :2]))
    assert err < 0.5
    lm = est.map().landmarks
    found = lm[np.isfinite(lm[:, 0])]
    # every true landmark has an estimated one nearby, and no more than a few spurious ones
    d = np.linalg.norm(ds.landmarks[:, None, :] - found[None, :, :], axis=2)
    assert np.all(d.min(axis=1) < 0.5)
    assert len(found) <= len(ds.landmarks) + 2


# ----------------------------------------------------------------------------- optimisers
def sphere_fitness(opt):
    def f(poses, owners=None):
        d = poses - opt
        d[:, 2] = np.angle(np.exp(1j * d[:, 2]))
        return -np.sum(d * d * np.array([1.0, 1.0, 4.0]), axis=1)
    return f


@pytest.mark.parametrize("cls", [PSO, DifferentialEvolution])
def test_optimisers_raise_best_and_mean_fitness_within_bounds(cls):
    rng = np.random.default_rng(0)
    lo = np.array([0.0, 0.0, -math.pi])
    hi = np.array([5.0, 3.0, math.pi])
    opt = np.array([4.5, 2.9, 2.0])
    f = sphere_fitness(opt)
    poses = np.column_stack([rng.uniform(0, 5, 40), rng.uniform(0, 3, 40), rng.uniform(-3, 3, 40)])
    res = cls().optimise(poses, f, lo, hi, rng)
    assert res.fitness_after.max() > res.fitness_before.max()
    assert res.fitness_after.mean() > res.fitness_before.mean()
    assert np.all(res.fitness_after >= res.fitness_before - 1e-12)  # nobody gets worse
    assert np.allclose(f(res.poses), res.fitness_after)
    assert np.all(res.poses[:, :2] >= lo[:2]) and np.all(res.poses[:, :2] <= hi[:2])
    assert np.all(np.abs(res.poses[:, 2]) <= math.pi)
    # with more iterations the swarm's best approaches the optimum, even with it near the bound
    res = cls(cls.Config(iterations=60)).optimise(poses, f, lo, hi, rng)
    assert np.linalg.norm(res.poses[np.argmax(res.fitness_after)] - opt) < 0.1


def test_pso_defaults_are_the_papers():
    c = PSO.Config()
    assert (c.w, c.c1, c.c2, c.iterations) == (0.5, 1.5, 1.5, 10)
    d = DifferentialEvolution.Config()
    assert (d.F, d.CR, d.iterations) == (0.5, 0.9, 10)


def test_optimisers_draw_only_from_the_given_rng():
    poses = np.random.default_rng(1).uniform(0, 3, (20, 3))
    f = sphere_fitness(np.array([1.0, 1.0, 0.0]))
    lo, hi = np.array([0, 0, -math.pi]), np.array([3, 3, math.pi])
    for cls in (PSO, DifferentialEvolution):
        a = cls().optimise(poses, f, lo, hi, np.random.default_rng(5)).poses
        b = cls().optimise(poses, f, lo, hi, np.random.default_rng(5)).poses
        assert np.array_equal(a, b)


# ----------------------------------------------------------------------------- resampling
def test_low_variance_resampling_keeps_count_and_is_proportional():
    rng = np.random.default_rng(0)
    w = np.array([0.4, 0.3, 0.15, 0.1, 0.05])
    counts = np.zeros(5)
    draws = 4000
    for _ in range(draws):
        idx = low_variance(w, rng.random())
        assert len(idx) == 5
        counts += np.bincount(idx, minlength=5)
    expected = w * 5 * draws
    chi2 = ((counts - expected) ** 2 / expected).sum()
    assert chi2 < stats.chi2.ppf(0.999, df=4)
    # low variance: each particle gets floor or ceil of N w copies
    idx = low_variance(w, 0.37)
    c = np.bincount(idx, minlength=5)
    assert np.all((c >= np.floor(5 * w)) & (c <= np.ceil(5 * w)))


# ----------------------------------------------------------------------------- map sharing
def test_tiled_maps_share_tiles_but_never_leak_writes():
    spec = MapSpec(0.1, (0.0, 0.0), (100, 120))
    maps = TiledMaps(spec, 4, -0.5, 2.0)
    ang = np.linspace(-math.pi, math.pi, 90, endpoint=False)
    ca, sa = np.cos(ang), np.sin(ang)
    r = np.full(90, 3.0)
    maps.integrate(np.array([[6.0, 5.0, 0.0]] * 4), r, ca, sa, 10.0, 10.0)
    maps.resample(np.array([2, 2, 2, 2]))
    used = maps.tiles_in_use
    before = [maps.logodds(p) for p in range(4)]
    assert all(np.array_equal(before[0], b) for b in before)
    # particle 1 alone sees a new scan from elsewhere
    maps.integrate(np.array([[3.0, 3.0, 1.0]]), np.full(90, 2.0), ca, sa, 10.0, 10.0, particles=np.array([1]))
    after = [maps.logodds(p) for p in range(4)]
    assert not np.array_equal(after[1], before[1])
    for p in (0, 2, 3):
        assert np.array_equal(after[p], before[p])
    assert maps.tiles_in_use > used  # copies only of the touched tiles
    assert maps.bytes_in_use < maps.dense_bytes()
    # resampling every particle from particle 1 frees every tile it does not use
    maps.resample(np.array([1, 1, 1, 1]))
    t1 = maps.table[1]
    assert maps.tiles_in_use == len(np.unique(t1[t1 != 0]))
    assert np.array_equal(maps.logodds(3), after[1])


def test_grid_fastslam_particle_maps_are_independent_after_resampling(low_noise_scene_1):
    ds = low_noise_scene_1.truncated(30)
    est, _ = run("fastslam", ds, seed=0, particles=8, resample_threshold=1.0)  # resample every step
    assert est.diagnostics["resampled"]
    maps = [est.maps.logodds(p) for p in range(8)]
    shared = est.maps.table[0] == est.maps.table[1]
    est.maps.integrate(est.poses[:1] + [0.3, 0.2, 0.4], ds.ranges[5], est.ca, est.sa, est.max_range,
                       est.usable_range, particles=np.array([0]))
    assert not np.array_equal(est.maps.logodds(0), maps[0])
    for p in range(1, 8):
        assert np.array_equal(est.maps.logodds(p), maps[p])
    # resampled siblings share tiles until they write: allocated ones, not only the blank tile 0
    # that every unobserved tile points at
    assert (shared & (est.maps.table[0] != 0)).any()


def test_landmark_arrays_are_not_shared_after_resampling():
    ds = simulate("pythonrobotics", seed=0).truncated(40)
    est, _ = run("fastslam-landmarks", ds, seed=0, particles=6, resample_threshold=1.0)
    assert est.diagnostics["resampled"]
    assert not np.shares_memory(est.mu[0], est.mu[1])
    before = est.mu.copy()
    est.mu[0, 0] += 5.0
    assert np.array_equal(est.mu[1:], before[1:])
    # the batched in-place kernel updates each particle's rows from that particle alone: a
    # particle's result is the same whether its neighbours move or not
    from algorithms.kernels.landmarks import update_landmarks

    lid = int(np.argmax(est.seen[0]))
    z = np.array([[lid, 3.0, 0.2]])

    def update(poses):
        mu, sig, seen = est.mu.copy(), est.sig.copy(), est.seen.copy()
        update_landmarks(poses, mu, sig, seen, est.count.copy(), z, 0.01, 0.001, -3.0, False, -10.0)
        return mu, sig

    base_mu, base_sig = update(est.poses.copy())
    moved = est.poses.copy()
    moved[0] += [0.5, -0.3, 0.2]
    mu2, sig2 = update(moved)
    assert not np.array_equal(mu2[0], base_mu[0])
    assert np.array_equal(mu2[1:], base_mu[1:]) and np.array_equal(sig2[1:], base_sig[1:])


# ----------------------------------------------------------------------------- determinism
@pytest.mark.parametrize("name", ["fastslam-pso", "fastslam-landmarks-de"])
def test_same_seed_same_trajectory(name):
    ds = simulate("scene_1", seed=0).truncated(60)
    _, a = run(name, ds, seed=9, particles=10)
    _, b = run(name, ds, seed=9, particles=10)
    _, c = run(name, ds, seed=10, particles=10)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


# ----------------------------------------------------------------------------- registry
def test_every_registered_estimator_and_optimiser_runs():
    import examples.random_search  # noqa: F401  (the README's user example)

    ds = dataset_for("scene_3", seed=0, sensor="sparse").truncated(25)
    names = ESTIMATORS.names()
    assert {"fastslam", "fastslam-pso", "fastslam-de", "fastslam-landmarks", "fastslam-landmarks-pso",
            "fastslam-landmarks-de"} <= set(names)
    for name in names:
        entry = ESTIMATORS.get(name)
        if not entry.cls.needs <= ds.provides():
            continue
        if entry.cls.__module__.split(".")[0] not in ("algorithms", "examples"):
            continue  # a plugin another test loaded (tests/plugins: some fail on purpose)
        params = {"particles": 6} if "particles" in entry.defaults() else {}
        est, poses = run(name, ds, **params)
        assert poses.shape == (len(ds), 3) and np.isfinite(poses).all(), name
    grid_opts = [n for n in OPTIMISERS.names()]
    assert {"none", "pso", "de", "random-search"} <= set(grid_opts)
    for opt in grid_opts:
        est, poses = run("fastslam", ds, particles=6, optimiser=opt)
        assert np.isfinite(poses).all(), opt
        if opt != "none":
            d = est.diagnostics
            assert d["fit_after_mean"] >= d["fit_before_mean"] - 1e-9, opt


def test_user_optimiser_works_through_the_registry():
    import examples.random_search  # noqa: F401

    ds = dataset_for("scene_1", seed=0, sensor="lidar-2d").truncated(40)
    est, poses = run("fastslam", ds, particles=8, optimiser="random-search", optimiser_params={"samples": 3})
    assert est.optimiser.config.samples == 3
    assert np.hypot(*(poses[-1, :2] - ds.gt[len(ds) - 1, :2])) < 0.5


def test_registry_rules():
    reg = Registry("thing", "fastslam_bench.test_things")

    @reg.register("a", "first")
    class A(Estimator):
        @dataclass
        class Config:
            k: int = 1

    with pytest.raises(RegistryError, match="already registered"):
        reg.add("a", A, "again")
    reg.add("a2", A, "variant", k=2)
    assert reg.get("a2").defaults() == {"k": 2}
    assert reg.create("a2").config.k == 2
    assert reg.create("a", k="5").config.k == 5  # strings from the CLI are coerced
    with pytest.raises(RegistryError, match="unknown parameter 'kk'"):
        reg.create("a", kk=3)
    with pytest.raises(RegistryError, match="expects int"):
        reg.create("a", k="x")
    with pytest.raises(RegistryError, match="unknown thing 'b'"):
        reg.get("b")
    with pytest.raises(RegistryError, match="unknown parameter"):
        reg.add("a3", A, "bad variant", q=1)


def test_zero_particles_is_a_clear_error():
    with pytest.raises(RegistryError, match="particles must be >= 1"):
        ESTIMATORS.create("fastslam", particles=0)
    ds = dataset_for("scene_1", seed=0).truncated(3)
    est = ESTIMATORS.create("fastslam-de", particles=3)
    with pytest.raises(ValueError, match="at least 4"):
        est.reset(ds.setup(), np.random.default_rng(0))


def test_entry_point_plugins_are_loaded(monkeypatch):
    import algorithms.registry as r

    calls = []

    class EP:
        def load(self):
            return lambda: calls.append(1)

    monkeypatch.setattr(r, "entry_points", lambda group: [EP()] if group == "fastslam_bench.test_ep" else [])
    reg = Registry("thing", "fastslam_bench.test_ep")
    reg.names()
    reg.names()
    assert calls == [1]


def test_diagnostics_report_degeneration_numbers(low_noise_scene_1):
    ds = low_noise_scene_1.truncated(20)
    est, _ = run("fastslam-pso", ds, particles=10)
    d = est.diagnostics
    for k in ("ess", "distinct", "resampled", "fit_before_best", "fit_before_mean", "fit_after_best", "fit_after_mean", "spread"):
        assert k in d, k
    assert 1.0 <= d["ess"] <= 10.0 + 1e-9 and 1 <= d["distinct"] <= 10
    assert d["fit_after_best"] >= d["fit_before_best"]


def test_correct_weights_changes_the_outcome():
    ds = dataset_for("scene_1", seed=0, sensor="lidar-2d").truncated(15)
    _, a = run("fastslam-pso", ds, seed=4, particles=10)
    _, b = run("fastslam-pso", ds, seed=4, particles=10, correct_weights=True)
    assert a.shape == b.shape and np.isfinite(b).all()
    assert not np.array_equal(a, b)


def test_beam_model_and_loglik_fitness_run():
    ds = dataset_for("scene_1", seed=0, sensor="reference").truncated(40)
    _, a = run("fastslam", ds, particles=8, model="beam")
    _, b = run("fastslam-pso", ds, particles=8, fitness="loglik")
    for p in (a, b):
        assert np.hypot(*(p[-1, :2] - ds.gt[len(ds) - 1, :2])) < 1.0


def test_update_gating_skips_small_motions():
    ds = dataset_for("scene_1", seed=0, sensor="lidar-2d").truncated(30)
    est, poses = run("fastslam", ds, particles=5, linear_update=0.5, angular_update=0.5)
    assert 1 <= est.updates <= 30 * 0.2 / 0.5 + 2
    assert np.isfinite(poses).all()


def test_de_partners_are_three_distinct_others():
    from algorithms.optimisers import _three_partners

    rng = np.random.default_rng(0)
    for n in (4, 5, 30):
        idx = np.arange(n)
        for _ in range(200):
            r = _three_partners(n, idx, rng)
            assert r.min() >= 0 and r.max() < n
            assert (r != idx[:, None]).all()
            assert ((r[:, 0] != r[:, 1]) & (r[:, 0] != r[:, 2]) & (r[:, 1] != r[:, 2])).all()


# ----------------------------------------------------------------------------- proposal draw
def _proposal_inputs(N=6, K=9, seed=0):
    """A particle map with one wall and a scan of it, for calling the proposal kernel directly."""
    from algorithms.kernels import scoring as sc

    spec = MapSpec(0.05, (0.0, 0.0), (120, 120))
    maps = TiledMaps(spec, N, math.log(0.35 / 0.65), math.log(0.9 / 0.1))
    ang = np.linspace(-1.2, 1.2, 41)
    ca, sa = np.cos(ang), np.sin(ang)
    pose = np.array([[2.0, 3.0, 0.0]])
    ranges = 2.5 / np.cos(ang)  # a wall at x = 4.5
    maps.integrate(np.repeat(pose, N, 0), ranges, ca, sa, 10.0, 10.0, 0.0)
    mp = np.zeros(sc.N_PARAMS)
    mp[sc.OX], mp[sc.OY], mp[sc.RES] = 0.0, 0.0, 0.05
    mp[sc.ROWS], mp[sc.COLS] = 120, 120
    mp[sc.MAXR], mp[sc.SIGMA], mp[sc.ZHIT], mp[sc.ZRAND], mp[sc.WIN], mp[sc.GAIN] = 10.0, 0.05, 0.95, 0.05, 1, 1.0
    rng = np.random.default_rng(seed)
    prev = np.repeat(pose, N, 0) - [0.3, 0.0, 0.0]
    matched = np.repeat(pose, N, 0) + rng.normal(0, [0.01, 0.01, 0.005], (N, 3))
    ok = np.arange(N) % 3 != 0  # every third particle's match failed: it keeps its fallback
    fallback = matched + 0.02
    args = (maps.pool, maps.table, prev, matched, ok, fallback, rng.standard_normal((N, K, 3)), rng.standard_normal((N, 3)),
            np.array([0.025, 0.025, 0.01]), ranges, ca, sa, np.arange(41), mp, np.zeros(3), np.array([0.3, 0.0, 0.0]),
            np.array([0.005, 0.005, 0.01, 0.01]), np.array([0.0, 0.0, -math.pi]), np.array([6.0, 6.0, math.pi]))
    return args, matched, ok, fallback


def test_proposal_at_mode_keeps_the_matched_pose_and_weighs_it_as_the_gaussian_draw_does():
    from algorithms.kernels import scoring as sc

    args, matched, ok, fallback = _proposal_inputs()
    drawn, w_draw, _ = sc.gaussian_proposal(*args, False)
    kept, w_mode, _ = sc.gaussian_proposal(*args, True)
    np.testing.assert_array_equal(kept[ok], matched[ok])
    np.testing.assert_array_equal(kept[~ok], fallback[~ok])
    assert not np.allclose(drawn[ok], matched[ok])  # the Gaussian draw moves the particle
    np.testing.assert_allclose(w_mode, w_draw)  # the importance weight does not depend on the draw


@pytest.mark.parametrize("sensor, mode, gain, samples", [("lidar-2d", True, 0.3, 10), ("reference", False, 1.0, 20)])
def test_proposal_draw_weight_gain_and_samples_follow_the_sensor_precision(sensor, mode, gain, samples):
    ds = dataset_for("scene_1", seed=0, sensor=sensor)
    est = ESTIMATORS.create("fastslam", particles=4)
    est.reset(ds.setup(), np.random.default_rng(0))
    assert (ds.setup().lidar.range_sigma < ds.setup().map_spec.resolution) == mode
    assert est.at_mode == mode and est.weight_gain == gain
    # kept at the mode, the samples only weigh the pose: fewer do; a draw fits a Gaussian to them
    assert est.proposal_samples == samples
    est = ESTIMATORS.create("fastslam", particles=4, proposal_draw="gaussian" if mode else "mode", weight_gain=0.5)
    est.reset(ds.setup(), np.random.default_rng(0))
    assert est.at_mode == (not mode) and est.weight_gain == 0.5
    assert est.proposal_samples == (20 if mode else 10)  # the samples follow the draw, not the sensor
    est = ESTIMATORS.create("fastslam", particles=4, proposal_samples=7)
    est.reset(ds.setup(), np.random.default_rng(0))
    assert est.proposal_samples == 7
    for f in list(ds.frames())[:2]:  # the first frame maps, the second is an update with 7 samples a particle
        est.step(f)
    assert est.diagnostics["updated"]
    with pytest.raises(ValueError, match="proposal_samples"):
        ESTIMATORS.create("fastslam", proposal_samples=0)
    with pytest.raises(ValueError, match="proposal_draw"):
        ESTIMATORS.create("fastslam", proposal_draw="median")


def test_a_plugin_loaded_by_path_and_then_imported_registers_once():
    from bench.run import load_plugin

    from conftest import ROOT

    load_plugin(str(ROOT / "examples" / "random_search.py"))
    import examples.random_search  # noqa: F401  # the same file again, as a module: no clash

    assert "random-search" in OPTIMISERS.names()


def test_the_trajectory_between_gated_updates_bends_to_meet_the_next_update():
    from algorithms.base import bend_between_updates

    # odometry straight along x, 0.1 m per frame; updates at frames 0, 5 and 10
    T = 13
    odom = np.c_[np.arange(T) * 0.1, np.zeros(T), np.zeros(T)]
    updated = np.zeros(T, bool)
    updated[[0, 5, 10]] = True
    path = odom.copy()
    path[5:] += [0.05, 0.02, 0.01]  # update 5 corrected the odometry's prediction by (5 cm, 2 cm, 0.01 rad) ...
    path[10:] += [0.05, 0.02, 0.01]  # ... frames 6..9 followed the odometry from there (a rigid shift here)
    out = bend_between_updates(path, odom, updated)
    assert np.allclose(out[updated], path[updated])  # the updates' poses are the filter's own
    for k in range(1, 5):  # frame k of 5 gets k/5 of the correction that update 5 applied
        assert out[k] == pytest.approx(path[k] + k / 5 * np.array([0.05, 0.02, 0.01]))
    assert np.allclose(out[11:], path[11:])  # after the last update nothing corrects them
    assert np.array_equal(bend_between_updates(path, odom, np.ones(T, bool)), path)  # every frame an update: as is


def test_gated_grid_fastslam_reports_the_bent_trajectory_and_the_same_update_poses(low_noise_scene_1):
    ds = low_noise_scene_1
    runs = {}
    for bend in (True, False):
        est = ESTIMATORS.create("fastslam", particles=5, linear_update=0.3, angular_update=0.2, bend=bend)
        est.reset(ds.setup(), np.random.default_rng(0))
        for f in ds.frames():
            est.step(f)
        runs[bend] = (est.trajectory(), np.array(est.hist_updated))
    (a, upd), (b, _) = runs[True], runs[False]
    assert 0 < upd.sum() < len(upd)
    assert np.allclose(a[upd], b[upd]) and not np.allclose(a, b)


def test_the_likelihood_and_the_wall_test_follow_the_data_kind():
    """On recorded data the likelihood's sigma is at least GMapping's 0.15 m and a cell stays a wall
    while over 1 in 10 of the beams reaching it end there (free_prob 0.44); a simulation keeps the
    sensor's sigma (or a cell) and free_prob 0.35; either is overridable."""
    import dataclasses
    import math

    from algorithms.kernels import scoring as sc

    setup = dataset_for("scene_1", seed=0, sensor="lidar-2d").setup()
    real = dataclasses.replace(setup, recorded=True)
    res = setup.map_spec.resolution
    for s, sigma, free in ((setup, max(setup.lidar.range_sigma, res), 0.35), (real, max(0.15, res), 0.44)):
        est = ESTIMATORS.create("fastslam", particles=2)
        est.reset(s, np.random.default_rng(0))
        assert est.mp[sc.SIGMA] == pytest.approx(sigma) and est.free_prob == free
        assert est.maps.l_free == pytest.approx(math.log(free / (1 - free)))
    # the wall test, in the recorded-data estimator's own map: a cell hit once by a beam along x
    # stays a wall through 9 longer beams that cross it (1 in 10 ended there) and is free at the 10th
    x0, y0 = real.map_spec.origin
    pose = np.array([[x0 + 10 * res, y0 + 10.5 * res, 0.0]])
    ca, sa, first = np.ones(1), np.zeros(1), np.array([0])
    est.maps.integrate(pose, np.array([20.5 * res]), ca, sa, 100.0, 100.0, particles=first)
    for crossings in range(1, 11):
        est.maps.integrate(pose, np.array([25.5 * res]), ca, sa, 100.0, 100.0, particles=first)
        assert (est.maps.logodds(0)[10, 30] > 0) == (crossings <= 9), crossings
    est = ESTIMATORS.create("fastslam", particles=2, sigma=0.08, free_prob=0.3)
    est.reset(real, np.random.default_rng(0))
    assert est.mp[sc.SIGMA] == 0.08 and est.free_prob == 0.3
    with pytest.raises(ValueError, match="free_prob"):
        ESTIMATORS.create("fastslam", free_prob=0.6)


@pytest.mark.parametrize("name", ["fastslam", "graph-slam"])
def test_the_front_check_follows_the_sensor_and_can_be_turned_off(name):
    """The free-side test is on by default for a sensor precise to under a cell (a simulated lidar-2d;
    a recorded SICK for graph-slam, whose ACES breaks without it, but not for the filter, whose
    matches it places short on a recorded map's blurred walls), off for a noisy one (the paper's
    sensor: 0.3 m); front_check overrides it."""
    import dataclasses

    from algorithms.kernels import scoring as sc

    lidar = dataset_for("scene_1", seed=0, sensor="lidar-2d").setup()
    reference = dataset_for("scene_1", seed=0, sensor="reference").setup()
    real = dataclasses.replace(lidar, recorded=True)
    extra = {"particles": 2} if name == "fastslam" else {}
    recorded = 1.0 if name == "graph-slam" else 0.0
    for setup, params, on in ((lidar, {}, 1.0), (reference, {}, 0.0), (real, {}, recorded), (real, {"front_check": 0}, 0.0),
                              (real, {"front_check": 1}, 1.0), (reference, {"front_check": 1}, 1.0)):
        est = ESTIMATORS.create(name, **extra, **params)
        est.reset(setup, np.random.default_rng(0))
        assert est.mp[sc.FRONT] == on, (setup.recorded, setup.lidar.range_sigma, params)


def test_the_loop_hypothesis_is_tried_once_the_robot_has_travelled_its_age():
    """Off by default; with loop_window > 0 the matcher tries the loop hypothesis (old cells: first
    hit over loop_age m of travel ago, by default 2 usable ranges) once the robot has travelled
    that far. Every cell a scan hits first carries the travel at that scan."""
    import dataclasses

    from algorithms.kernels import scoring as sc
    from algorithms.kernels.tilemap import HITS, STAMP

    ds = dataset_for("scene_1", seed=0, sensor="lidar-2d")
    real = dataclasses.replace(ds.setup(), recorded=True)
    for s in (ds.setup(), real):
        est = ESTIMATORS.create("fastslam", particles=2)
        est.reset(s, np.random.default_rng(0))
        assert est.loop_window == 0
    est = ESTIMATORS.create("fastslam", particles=2, loop_window=16)
    est.reset(real, np.random.default_rng(0))
    assert est.loop_window == 16 and est.loop_age == pytest.approx(2 * est.usable_range)
    est = ESTIMATORS.create("fastslam", particles=4, loop_window=16, loop_age=1.0, linear_update=0.1)
    est.reset(real, np.random.default_rng(0))
    seen_on = seen_off = False
    for k, frame in enumerate(ds.frames()):
        est.step(frame)
        if k and est.diagnostics["updated"]:
            on = est.loop_mp[sc.WIN] == 16
            assert on == (est.travel > 1.0)
            seen_on |= on
            seen_off |= not on
        if est.travel > 2.0:
            break
    assert seen_on and seen_off
    stamps = est.maps.dense(est.best, STAMP)[est.maps.dense(est.best, HITS) > 0]
    assert stamps.min() == 0.0 and 0.5 < stamps.max() <= est.travel
    with pytest.raises(ValueError, match="loop_window"):
        ESTIMATORS.create("fastslam", loop_window=sc.MAX_WINDOW + 1)
