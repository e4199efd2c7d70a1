"""Test plugin: an estimator whose final trajectory comes from ``finish()`` (registered on import)."""
from dataclasses import dataclass

import numpy as np

from algorithms import ESTIMATORS, Estimator

if "test-finishing" not in ESTIMATORS:

    @ESTIMATORS.register("test-finishing", "dead reckoning whose finish() shifts the trajectory (test plugin)")
    class Finishing(Estimator):
        needs = frozenset({"odometry"})

        @dataclass
        class Config:
            shift: float = 1.0  # m added to every x by finish()
            work: int = 200_000  # loop iterations finish() spends

        def reset(self, setup, rng):
            self.poses, self.finished = [], 0

        def step(self, frame):
            self.poses.append(np.asarray(frame.odom, float).copy())
            return self.poses[-1]

        def finish(self):
            acc = 0
            for k in range(self.config.work):  # CPU the harness must count
                acc += k % 7
            self.finished += 1
            self.acc = acc

        def trajectory(self):
            out = np.array(self.poses)
            if self.finished:
                out[:, 0] += self.config.shift
            return out

        def summary(self):
            return {"finished": self.finished}
