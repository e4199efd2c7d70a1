"""``Estimator.kernels``: the listed kernels an estimator, as reset, can call. A first run compiles
only those (bench/cli/precompile.py), so one it calls but does not name would be compiled inside
the run. Every listed kernel is wrapped here to record its calls, and each configuration's calls
must be among the names it gave."""
import numpy as np
import pytest

from algorithms import ESTIMATORS
from algorithms import kernels as K  # noqa: F401 - the package whose modules are patched
from bench.cli import precompile
from bench.data.simulate import dataset_for

LISTED = sorted(set(precompile.signatures(precompile.listed())))


@pytest.fixture
def calls(monkeypatch):
    """The names of the listed kernels called while the test runs."""
    import importlib

    seen = set()
    for key in LISTED:
        mod, fn = key.split(".", 1)
        m = importlib.import_module(f"algorithms.kernels.{mod}")
        real = getattr(m, fn)

        def rec(*a, _real=real, _key=key, **k):
            seen.add(_key)
            return _real(*a, **k)

        monkeypatch.setattr(m, fn, rec)
    return seen


CASES = [  # (estimator, parameters, sensor): the at-mode and drawn proposals, the blind fusion, the beam model, optimisers
    ("fastslam", {}, None),
    ("fastslam", {}, "sparse"),
    ("fastslam", {}, "reference"),
    ("fastslam", {"model": "beam"}, "sparse"),
    ("fastslam", {"proposal_fit": "laplace"}, "sparse"),
    ("fastslam", {"blind_ratio": 0.0}, "sparse"),
    ("fastslam-pso", {}, "reference"),
    ("fastslam-de", {}, "sparse"),
]


@pytest.mark.parametrize("name,params,sensor", CASES)
def test_an_estimator_calls_only_the_kernels_it_names(calls, name, params, sensor):
    ds = dataset_for("scene_1", seed=0, sensor=sensor).truncated(12)
    est = ESTIMATORS.create(name, particles=4, **params)
    est.reset(ds.setup(), np.random.default_rng(0))
    named = est.kernels()
    assert named is not None and set(named) <= set(LISTED)
    for f in ds.frames():
        est.step(f)
    est.finish()
    est.map()
    assert "scoring.scan_match" in calls  # the recorder sees the calls
    assert calls <= set(named), f"called but not named: {sorted(calls - set(named))}"


def test_the_names_follow_the_configuration():
    ds = dataset_for("scene_1", seed=0, sensor="sparse").truncated(4)

    def named(name, **kw):
        est = ESTIMATORS.create(name, particles=4, **kw)
        est.reset(ds.setup(), np.random.default_rng(0))
        return est.kernels()

    at_mode = named("fastslam")
    assert {"scoring.gaussian_proposal", "degeneracy.blind_fuse"} <= at_mode
    assert "scoring.laplace_proposal" not in at_mode and "scoring.score_poses" not in at_mode
    assert "degeneracy.blind_fuse" not in named("fastslam", blind_ratio=0.0)
    assert "scoring.laplace_proposal" in named("fastslam", proposal_fit="laplace")
    # the optimisers' iterations run in the fitness's own kernels; DE still draws its partners itself
    pso, de = named("fastslam-pso"), named("fastslam-de")
    assert {"scoring.score_poses", "scoring.pso_scored"} <= pso and "swarm.pso_step" not in pso
    assert {"scoring.score_poses", "scoring.de_scored", "swarm.clashing_rows"} <= de and "swarm.de_trial" not in de
    assert "scoring.scan_match" not in named("fastslam", match=False)
    assert ESTIMATORS.create("odometry").kernels() is None  # an estimator that does not say


def test_a_first_run_asks_the_estimator_on_its_own_dataset(monkeypatch):
    """``precompile.needed``: the names of the estimator reset on the run's dataset; None, without a
    reset, for one that does not name its kernels, and None when the reset fails (the run reports it)."""
    from bench.run.execution import open_run_dataset
    from bench.run.specs import DataSpec, RunSpec

    def spec(name, **params):
        return RunSpec(suite="", experiment="", estimator=name, params=tuple(params.items()),
                       data=DataSpec(kind="scene", ref="scene_1", sensor="reference"), seed=0)

    ds = open_run_dataset(spec("fastslam"))
    assert {"scoring.scan_match", "scoring.laplace_proposal"} <= precompile.needed(spec("fastslam"), ds)
    assert "scoring.gaussian_proposal" not in precompile.needed(spec("fastslam"), ds)
    from algorithms.baselines import Odometry

    resets = []
    monkeypatch.setattr(Odometry, "reset", lambda *a: resets.append(a))
    assert precompile.needed(spec("odometry"), ds) is None and not resets
    assert precompile.needed(spec("fastslam", particles=0), ds) is None
