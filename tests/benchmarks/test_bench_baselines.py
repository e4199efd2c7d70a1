"""Per-step cost of the baselines (run: pytest tests/benchmarks --benchmark-only)."""
import itertools

import numpy as np
import pytest

from algorithms import ESTIMATORS
from bench.data.simulate import dataset_for

CASES = [
    ("odometry", "scene_2", "lidar-2d", {}),
    ("kiss-icp", "scene_2", "lidar-2d", {"odometry_guess": True}),
    ("kiss-icp", "scene_2", "reference", {"odometry_guess": True}),
    ("ekf-slam", "scene_2", "reference", {}),
    ("ekf-slam", "pythonrobotics", "lidar-2d", {"association": "nn"}),
]


@pytest.mark.parametrize("name,scene,sensor,params", CASES, ids=[f"{c[0]}-{c[1]}-{c[2]}" + ("-" + "-".join(c[3]) if c[3] else "") for c in CASES])
def test_baseline_step_cost(benchmark, name, scene, sensor, params):
    ds = dataset_for(scene, seed=0, sensor=sensor)
    est = ESTIMATORS.create(name, **params)
    est.reset(ds.setup(), np.random.default_rng(0))
    frames = list(ds.frames())
    for f in frames[:40]:
        est.step(f)
    it = iter(frames[40:])
    benchmark.group = "baselines"
    benchmark.pedantic(lambda: est.step(next(it)), rounds=min(200, len(frames) - 45), iterations=1)
