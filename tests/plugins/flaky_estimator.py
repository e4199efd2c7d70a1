"""Test plugin: fails while FSB_FLAKY_FAIL is set."""
import os
from dataclasses import dataclass

from algorithms import ESTIMATORS, Estimator

if "test-flaky" not in ESTIMATORS:

    @ESTIMATORS.register("test-flaky", "fails while FSB_FLAKY_FAIL is set (test plugin)")
    class Flaky(Estimator):
        needs = frozenset({"odometry"})

        @dataclass
        class Config:
            scale: float = 1.0

        def reset(self, setup, rng):
            self.pose = setup.initial_pose

        def step(self, frame):
            if os.environ.get("FSB_FLAKY_FAIL"):
                raise RuntimeError("flaky on purpose")
            return self.pose
