"""What a user's own estimator gets told when it breaks the interface: one line naming the
estimator and the frame, not a broadcasting error or a missing attribute deep in the harness."""

import numpy as np
import pytest

from algorithms import ESTIMATORS, Estimator
from algorithms.registry import RegistryError
from bench.run import execute
from bench.run.specs import DataSpec, RunSpec


def _spec(name, frames=12):
    return RunSpec("t", "t", name, (), DataSpec("scene", "scene_1", "sparse", max_frames=frames), 0)


@pytest.fixture
def register():
    names = []

    def add(name, step, init=None):
        attrs = {"reset": lambda self, setup, rng: setattr(self, "k", 0), "step": step}
        if init is not None:
            attrs["__init__"] = init
        ESTIMATORS.add(name, type(name.replace("-", "_"), (Estimator,), attrs), "test estimator")
        names.append(name)
        return name

    yield add
    for n in names:
        ESTIMATORS.remove(n)


def _count(self):
    self.k += 1
    return self.k


def test_a_step_that_returns_the_wrong_shape_fails_naming_the_frame(register):
    def step(self, frame):
        return np.zeros(3) if _count(self) < 4 else np.zeros(2)

    rec = execute(_spec(register("t-short", step)))["record"]
    assert rec["status"] == "failed"
    assert "t-short: step() returned an array of shape (2,) at frame 4/12" in rec["error"]


def test_a_scalar_pose_is_refused_rather_than_broadcast(register):
    rec = execute(_spec(register("t-scalar", lambda self, frame: 0.0)))["record"]
    assert rec["status"] == "failed" and "shape ()" in rec["error"]


def test_a_non_finite_pose_fails_naming_the_frame_and_the_pose(register):
    def step(self, frame):
        return np.zeros(3) if _count(self) < 7 else np.array([np.nan, 0.0, 0.0])

    rec = execute(_spec(register("t-nan", step)))["record"]
    assert rec["status"] == "failed"
    assert "t-nan: step() returned a non-finite pose [nan, 0.0, 0.0] at frame 7/12" in rec["error"]


def test_an_init_that_skips_the_base_class_is_a_one_line_error_before_the_run(register):
    def init(self, bias=0.01):
        self.bias = bias

    name = register("t-noinit", lambda self, frame: np.zeros(3), init=init)
    with pytest.raises(RegistryError, match=r"t-noinit: .*does not call super\(\)\.__init__\(config\)"):
        ESTIMATORS.create(name)


def test_an_estimator_without_diagnostics_runs(register):
    def init(self, config=None):
        self.config = config  # sets what the harness reads, but not diagnostics

    name = register("t-nodiag", lambda self, frame: np.zeros(3), init=init)
    rec = execute(_spec(name))["record"]
    assert rec["status"] == "ok", rec["error"]
    assert rec["processed_scans"] == 12




def test_a_well_formed_estimator_still_runs(register):
    rec = execute(_spec(register("t-good", lambda self, frame: np.array([0.0, 0.0, 0.0]))))["record"]
    assert rec["status"] == "ok", rec["error"]


# a user's pose optimiser: its moved swarm is checked before the filter reads a map with it
def _bad_optimiser(mode):
    from algorithms import OptimiseResult, PoseOptimiser

    class Bad(PoseOptimiser):
        def optimise(self, poses, fitness, lo, hi, rng):
            f = np.asarray(fitness(poses), float)
            p = np.array(poses, float)
            if mode == "nan":
                p[3, 1] = np.nan
            elif mode == "shape":
                p = p[:, :2]
            elif mode == "outside":
                p[2, 0] = hi[0] + 5.0
            return OptimiseResult(p, f, f, len(p))

    return Bad


@pytest.mark.parametrize("mode, message", [
    ("nan", r"optimiser t-opt-nan: optimise\(\) returned a non-finite pose for member 3"),
    ("shape", r"optimiser t-opt-shape: optimise\(\) returned poses of shape \(6, 2\) for a swarm of shape \(6, 3\)"),
    ("outside", r"optimiser t-opt-outside: optimise\(\) moved member 2 outside the map, to \("),
])
def test_a_user_optimisers_bad_swarm_fails_the_run_in_one_line(mode, message):
    import re

    from algorithms import OPTIMISERS

    name = f"t-opt-{mode}"
    OPTIMISERS.add(name, _bad_optimiser(mode), "test optimiser")
    try:
        spec = RunSpec("t", "t", "fastslam", (("optimiser", name), ("particles", 6)),
                       DataSpec("scene", "scene_1", "sparse", max_frames=8), 0)
        rec = execute(spec)["record"]
    finally:
        OPTIMISERS.remove(name)
    assert rec["status"] == "failed"
    assert re.search(message, rec["error"]), rec["error"]
    assert "\n" not in rec["error"]


def test_the_built_in_no_move_may_leave_a_pose_outside_the_map():
    from algorithms.base import _check_moved
    from algorithms.optimisers import NoMove

    pred = np.array([[-1.0, 2.0, 0.0], [3.0, 4.0, 0.1]])  # the first outside [0, 10] x [0, 10]
    _check_moved(NoMove(), pred, pred.copy(), np.array([0.0, 0.0]), np.array([10.0, 10.0]))
    moved = pred.copy()
    moved[0, 0] = -2.0  # moved, and still outside: refused
    with pytest.raises(ValueError, match="NoMove|none"):
        _check_moved(NoMove(), pred, moved, np.array([0.0, 0.0]), np.array([10.0, 10.0]))


@pytest.mark.parametrize("call, message", [
    (lambda fit, p: fit(p, np.full(len(p), 99)), r"owner 99 is not a particle \(0\.\.5\)"),
    (lambda fit, p: fit(p, np.zeros(2, dtype=int)), r"owners of shape \(2,\) for 6 poses"),
    (lambda fit, p: fit(p[:, :2]), r"poses of shape \(6, 2\)"),
    (lambda fit, p: fit(np.where(np.arange(6)[:, None] == 4, np.nan, p)), r"a non-finite pose \(row 4"),
])
def test_a_bad_call_of_the_fitness_is_refused_in_one_line(call, message):
    import re

    from algorithms import OPTIMISERS, OptimiseResult, PoseOptimiser

    class Caller(PoseOptimiser):
        def optimise(self, poses, fitness, lo, hi, rng):
            f = call(fitness, np.array(poses, float))
            return OptimiseResult(np.array(poses, float), f, f, len(poses))

    OPTIMISERS.add("t-opt-call", Caller, "test optimiser")
    try:
        spec = RunSpec("t", "t", "fastslam", (("optimiser", "t-opt-call"), ("particles", 6)),
                       DataSpec("scene", "scene_1", "sparse", max_frames=8), 0)
        rec = execute(spec)["record"]
    finally:
        OPTIMISERS.remove("t-opt-call")
    assert rec["status"] == "failed"
    assert re.search(message, rec["error"]), rec["error"]
