"""A user-defined estimator in one file: dead reckoning with a calibration of the odometry.

Each odometry increment (in the robot's frame) is scaled by ``scale`` and its turn by
``turn_scale`` before it is chained from the initial pose; with both at 1 it is the built-in
``odometry`` baseline. Use it after importing this file through ``--plugin``::

    fastslam-bench slam scene_1 -e scaled-odometry -p scale=1.02 --plugin examples/scaled_odometry.py

or from Python: ``import examples.scaled_odometry`` registers it.
"""
from dataclasses import dataclass

import numpy as np

from algorithms import ESTIMATORS, Estimator
from algorithms.types import se2_between, se2_compose

if "scaled-odometry" not in ESTIMATORS:  # importing the file twice (as a path and a module) is harmless

    @ESTIMATORS.register("scaled-odometry", "dead reckoning with scaled odometry increments (user example)")
    class ScaledOdometry(Estimator):
        needs = frozenset({"odometry"})  # a dataset without odometry is skipped with the reason

        @dataclass
        class Config:
            scale: float = 1.0  # factor on each increment's translation
            turn_scale: float = 1.0  # factor on each increment's rotation

        def reset(self, setup, rng):
            self.pose = np.asarray(setup.initial_pose, float)
            self.last = None

        def step(self, frame):
            odom = np.asarray(frame.odom, float)
            if self.last is not None:
                d = se2_between(self.last, odom) * [self.config.scale, self.config.scale, self.config.turn_scale]
                self.pose = se2_compose(self.pose, d)
            self.last = odom
            self.diagnostics = {}
            return self.pose.copy()
