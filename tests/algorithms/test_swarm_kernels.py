"""The built-in PSO and DE (algorithms/optimisers.py) move a swarm exactly as their numpy
formulation does: the same poses and fitness to the last bit, from the same Generator draws.
The numpy code below is the optimisers' own before their iteration steps became kernels
(algorithms/kernels/swarm.py); a kernel that reorders one operation, or lets LLVM fuse a multiply
into an add, fails here."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from algorithms.optimisers import PSO, DifferentialEvolution, clip_poses, pose_diff


def numpy_pso(c, poses, fitness, lo, hi, rng):
    x = clip_poses(poses, lo, hi)
    n = len(x)
    v = np.zeros_like(x)
    f = np.asarray(fitness(x), float)
    f0 = f.copy()
    pbest, pbest_f = x.copy(), f.copy()
    g = int(np.argmax(pbest_f))
    for _ in range(c.iterations):
        r1 = rng.random((n, 3))
        r2 = rng.random((n, 3))
        v = c.w * v + c.c1 * r1 * pose_diff(pbest, x) + c.c2 * r2 * pose_diff(pbest[g][None, :], x)
        x = clip_poses(x + v, lo, hi)
        f = np.asarray(fitness(x), float)
        better = f > pbest_f
        pbest[better] = x[better]
        pbest_f[better] = f[better]
        g = int(np.argmax(pbest_f))
    return pbest, f0, pbest_f


def numpy_three_partners(n, idx, rng):
    r = rng.integers(0, n - 1, size=(n, 3))
    while True:
        bad = (r[:, 0] == r[:, 1]) | (r[:, 0] == r[:, 2]) | (r[:, 1] == r[:, 2])
        if not bad.any():
            break
        r[bad] = rng.integers(0, n - 1, size=(int(bad.sum()), 3))
    return r + (r >= idx[:, None])


def numpy_de(c, poses, fitness, lo, hi, rng):
    x = clip_poses(poses, lo, hi)
    n = len(x)
    f = np.asarray(fitness(x), float)
    f0 = f.copy()
    idx = np.arange(n)
    for _ in range(c.iterations):
        r = numpy_three_partners(n, idx, rng)
        mutant = x[r[:, 0]] + c.F * pose_diff(x[r[:, 1]], x[r[:, 2]])
        cross = rng.random((n, 3)) < c.CR
        cross[idx, rng.integers(0, 3, size=n)] = True
        trial = clip_poses(np.where(cross, mutant, x), lo, hi)
        ft = np.asarray(fitness(trial), float)
        better = ft >= f
        x[better] = trial[better]
        f[better] = ft[better]
    return x, f0, f


def bumpy(poses):
    """A rugged fitness with ties (rounded), so that the strict and non-strict comparisons matter."""
    p = np.asarray(poses)
    return np.round(np.sin(3 * p[:, 0]) * np.cos(2 * p[:, 1]) + 0.3 * np.cos(p[:, 2]) - 0.05 * p[:, 0] ** 2, 1)


LO = np.array([-2.0, -1.5, -np.pi])
HI = np.array([2.5, 1.0, np.pi])


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(4, 40), iterations=st.integers(0, 12),
       spread=st.sampled_from([0.1, 1.0, 5.0]))
def test_pso_and_de_kernels_move_the_swarm_exactly_as_numpy(seed, n, iterations, spread):
    rng0 = np.random.default_rng(seed)
    poses = rng0.normal(0.0, spread, (n, 3))
    poses[:, 2] *= 4.0  # angles far outside (-pi, pi]: the wrap is exercised
    pso = PSO(PSO.Config(iterations=iterations))
    got = pso.optimise(poses.copy(), bumpy, LO, HI, np.random.default_rng(seed))
    ref = numpy_pso(pso.config, poses.copy(), bumpy, LO, HI, np.random.default_rng(seed))
    for a, b in zip((got.poses, got.fitness_before, got.fitness_after), ref):
        np.testing.assert_array_equal(a, b)
    de = DifferentialEvolution(DifferentialEvolution.Config(iterations=iterations))
    got = de.optimise(poses.copy(), bumpy, LO, HI, np.random.default_rng(seed))
    ref = numpy_de(de.config, poses.copy(), bumpy, LO, HI, np.random.default_rng(seed))
    for a, b in zip((got.poses, got.fitness_before, got.fitness_after), ref):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("cls", [PSO, DifferentialEvolution])
def test_the_optimisers_leave_the_callers_poses_and_draw_the_same_numbers(cls):
    poses = np.random.default_rng(3).normal(0, 1, (12, 3))
    before = poses.copy()
    a, b = np.random.default_rng(9), np.random.default_rng(9)
    cls().optimise(poses, bumpy, LO, HI, a)
    ref = numpy_pso if cls is PSO else numpy_de
    ref(cls().config, poses.copy(), bumpy, LO, HI, b)
    np.testing.assert_array_equal(poses, before)
    assert a.random() == b.random()  # the Generator is left where the numpy code left it


@pytest.mark.parametrize("fitness_kind", ["sum", "loglik"])
@pytest.mark.parametrize("cls", [PSO, DifferentialEvolution])
def test_the_grid_fitness_fused_iterations_move_the_swarm_as_its_plain_calls(cls, fitness_kind):
    """GridFastSLAM's fitness runs PSO's iterations (or each DE iteration) in one kernel with its own
    scoring: the swarm must end where the optimiser's plain loop over the same fitness, called as a
    function, leaves it, from the same draws, in the particles' own maps part-way through a run."""
    from algorithms import ESTIMATORS
    from bench.data.simulate import dataset_for

    ds = dataset_for("scene_1", seed=0, sensor="reference").truncated(60)
    est = ESTIMATORS.create("fastslam", particles=12, fitness=fitness_kind)
    est.reset(ds.setup(), np.random.default_rng(0))
    for frame in ds.frames():
        est.step(frame)
    fitness = est._fitness(np.ascontiguousarray(frame.ranges, dtype=float))
    fused_calls = []
    fused = getattr(fitness, cls.fused_step)
    setattr(fitness, cls.fused_step, lambda *a: fused_calls.append(1) or fused(*a))
    poses = est.poses + np.random.default_rng(4).normal(0.0, [0.3, 0.3, 0.2], est.poses.shape)
    opt = cls(cls.Config(iterations=7))
    a, b = np.random.default_rng(11), np.random.default_rng(11)
    got = opt.optimise(poses.copy(), fitness, est.lo, est.hi, a)
    ref = opt.optimise(poses.copy(), lambda p, owners=None: fitness(p, owners), est.lo, est.hi, b)
    assert fused_calls, "the fused iterations were not used"
    assert np.isfinite(got.fitness_after).all() and (got.fitness_after > got.fitness_before).any()  # it did move
    for x, y in zip((got.poses, got.fitness_before, got.fitness_after), (ref.poses, ref.fitness_before, ref.fitness_after)):
        np.testing.assert_array_equal(x, y)
    assert got.evaluations == ref.evaluations
    assert a.random() == b.random()  # the same numbers drawn


def test_a_fused_step_takes_the_whole_swarm():
    from algorithms import ESTIMATORS
    from bench.data.simulate import dataset_for

    ds = dataset_for("scene_1", seed=0, sensor="reference").truncated(3)
    est = ESTIMATORS.create("fastslam", particles=6)
    est.reset(ds.setup(), np.random.default_rng(0))
    for frame in ds.frames():
        est.step(frame)
    fitness = est._fitness(np.ascontiguousarray(frame.ranges, dtype=float))
    x = np.ascontiguousarray(est.poses[:4])
    with pytest.raises(ValueError, match=r"whole swarm, \(6, 3\)"):
        fitness.pso_iterations(x, np.zeros_like(x), x.copy(), np.zeros(4), 0, np.zeros((1, 2, 4, 3)), 0.5, 1.5, 1.5,
                               np.zeros(2), np.ones(2))
