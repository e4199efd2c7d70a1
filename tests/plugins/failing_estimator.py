"""Test plugin: an estimator that fails on purpose at frame 5 (registered on import)."""
from dataclasses import dataclass

from algorithms import ESTIMATORS, Estimator

if "test-failing" not in ESTIMATORS:

    @ESTIMATORS.register("test-failing", "fails on purpose at a given frame (test plugin)")
    class Failing(Estimator):
        needs = frozenset({"odometry"})

        @dataclass
        class Config:
            fail_at: int = 5

        def reset(self, setup, rng):
            self.k = 0
            self.pose = setup.initial_pose

        def step(self, frame):
            self.k += 1
            if self.k == self.config.fail_at:
                raise RuntimeError("deliberate failure for the test")
            return self.pose
