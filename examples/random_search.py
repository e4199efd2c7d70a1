"""A user-defined pose optimiser in one file: random local search.

Each swarm member tries ``samples`` random perturbations of its pose (Gaussian, std ``sigma_xy``
metres and ``sigma_theta`` radians) per iteration and keeps the best it has seen.

Use it from the command line after importing this file through ``--plugin``::

    fastslam-bench slam scene_1 --plugin examples/random_search.py \\
        --estimator fastslam --param optimiser=random-search --param optimiser.samples=8

or from Python: ``import examples.random_search`` registers it.
"""
from dataclasses import dataclass

import numpy as np

from algorithms import OPTIMISERS, OptimiseResult, PoseOptimiser
from algorithms.optimisers import clip_poses


@OPTIMISERS.register("random-search", "random local search: Gaussian perturbations, keep the best (user example)")
class RandomSearch(PoseOptimiser):
    @dataclass
    class Config:
        iterations: int = 5
        samples: int = 4
        sigma_xy: float = 0.05
        sigma_theta: float = 0.02

    def optimise(self, poses, fitness, lo, hi, rng):
        c = self.config
        best = clip_poses(poses, lo, hi)
        n = len(best)
        best_f = np.asarray(fitness(best), float)
        f0 = best_f.copy()
        owners = np.repeat(np.arange(n), c.samples)  # each candidate scored in its owner's context
        scale = np.array([c.sigma_xy, c.sigma_xy, c.sigma_theta])
        for _ in range(c.iterations):
            cand = clip_poses(best[owners] + scale * rng.standard_normal((n * c.samples, 3)), lo, hi)
            f = np.asarray(fitness(cand, owners), float).reshape(n, c.samples)
            k = np.argmax(f, axis=1)
            fk = f[np.arange(n), k]
            better = fk > best_f
            best[better] = cand.reshape(n, c.samples, 3)[np.arange(n), k][better]
            best_f[better] = fk[better]
        return OptimiseResult(best, f0, best_f, n * (1 + c.iterations * c.samples))
