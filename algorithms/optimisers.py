"""Pose optimisers: move a batch of poses (N, 3) toward higher fitness.

The fitness is a batched function ``fitness(poses (M, 3), owners (M,)) -> (M,)``: row m is scored
in the context of swarm member ``owners[m]`` (in FastSLAM: that particle's own map), and
``owners`` defaults to ``arange(M)``. Poses are kept in bounds: x, y clamped to ``[lo, hi]``,
theta wrapped to (-pi, pi]. Every random draw comes from the ``rng`` passed in.

To add one, subclass :class:`PoseOptimiser`, give it a ``Config`` dataclass and register it::

    @OPTIMISERS.register("my-opt", "one-line description")
    class MyOpt(PoseOptimiser):
        @dataclass
        class Config:
            iterations: int = 10
        def optimise(self, poses, fitness, lo, hi, rng): ...

It then works everywhere an optimiser name is accepted (``--param optimiser=my-opt``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .registry import OPTIMISERS
from .types import wrap_angle


@dataclass
class OptimiseResult:
    poses: np.ndarray  # (N, 3) moved poses
    fitness_before: np.ndarray  # (N,)
    fitness_after: np.ndarray  # (N,)
    evaluations: int


def clip_poses(p: np.ndarray, lo, hi) -> np.ndarray:
    out = np.array(p, dtype=float, copy=True)
    out[:, 0] = np.clip(out[:, 0], lo[0], hi[0])
    out[:, 1] = np.clip(out[:, 1], lo[1], hi[1])
    out[:, 2] = wrap_angle(out[:, 2])
    return out


def pose_diff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a - b with the angle difference wrapped."""
    d = a - b
    d[..., 2] = wrap_angle(d[..., 2])
    return d


class PoseOptimiser:
    @dataclass
    class Config:
        pass

    def __init__(self, config=None):
        self.config = config if config is not None else self.Config()

    def check(self, n: int):
        """Raise ValueError when the optimiser cannot run on a swarm of n poses."""

    def optimise(self, poses, fitness, lo, hi, rng: np.random.Generator) -> OptimiseResult:
        raise NotImplementedError


@OPTIMISERS.register("none", "no move: plain FastSLAM")
class NoMove(PoseOptimiser):
    def optimise(self, poses, fitness, lo, hi, rng):
        return OptimiseResult(np.array(poses, float), np.full(len(poses), np.nan), np.full(len(poses), np.nan), 0)


@OPTIMISERS.register("pso", "particle swarm optimisation: inertia w, accelerations c1, c2, zero initial velocity; returns each member's best")
class PSO(PoseOptimiser):
    @dataclass
    class Config:
        iterations: int = 10
        w: float = 0.5
        c1: float = 1.5
        c2: float = 1.5

        def validate(self):
            if self.iterations < 0:
                raise ValueError("iterations must be >= 0")

    def optimise(self, poses, fitness, lo, hi, rng):
        c = self.config
        x = clip_poses(poses, lo, hi)
        n = len(x)
        v = np.zeros_like(x)
        f = np.asarray(fitness(x), float)
        f0 = f.copy()
        pbest, pbest_f = x.copy(), f.copy()
        g = int(np.argmax(pbest_f))
        evals = n
        for _ in range(c.iterations):
            r1 = rng.random((n, 3))
            r2 = rng.random((n, 3))
            v = c.w * v + c.c1 * r1 * pose_diff(pbest, x) + c.c2 * r2 * pose_diff(pbest[g][None, :], x)
            x = clip_poses(x + v, lo, hi)
            f = np.asarray(fitness(x), float)
            evals += n
            better = f > pbest_f
            pbest[better] = x[better]
            pbest_f[better] = f[better]
            g = int(np.argmax(pbest_f))
        return OptimiseResult(pbest, f0, pbest_f, evals)


def _three_partners(n, idx, rng):
    """For each i, three distinct indices in [0, n) other than i (redraws only the clashing rows)."""
    r = rng.integers(0, n - 1, size=(n, 3))
    bad = np.ones(n, dtype=bool)
    while True:
        bad = (r[:, 0] == r[:, 1]) | (r[:, 0] == r[:, 2]) | (r[:, 1] == r[:, 2])
        if not bad.any():
            break
        r[bad] = rng.integers(0, n - 1, size=(int(bad.sum()), 3))
    return r + (r >= idx[:, None])


@OPTIMISERS.register("de", "differential evolution DE/rand/1/bin with scale F and crossover CR; greedy selection")
class DifferentialEvolution(PoseOptimiser):
    @dataclass
    class Config:
        iterations: int = 10
        F: float = 0.5
        CR: float = 0.9

        def validate(self):
            if not 0 <= self.CR <= 1:
                raise ValueError("CR must be in [0, 1]")
            if self.iterations < 0:
                raise ValueError("iterations must be >= 0")

    def check(self, n: int):
        if n < 4:
            raise ValueError(f"DE/rand/1 needs at least 4 poses in the swarm, got {n}")

    def optimise(self, poses, fitness, lo, hi, rng):
        c = self.config
        x = clip_poses(poses, lo, hi)
        n = len(x)
        self.check(n)
        f = np.asarray(fitness(x), float)
        f0 = f.copy()
        evals = n
        idx = np.arange(n)
        for _ in range(c.iterations):
            # three distinct partners, all different from i
            r = _three_partners(n, idx, rng)
            mutant = x[r[:, 0]] + c.F * pose_diff(x[r[:, 1]], x[r[:, 2]])
            cross = rng.random((n, 3)) < c.CR
            cross[idx, rng.integers(0, 3, size=n)] = True
            trial = clip_poses(np.where(cross, mutant, x), lo, hi)
            ft = np.asarray(fitness(trial), float)
            evals += n
            better = ft >= f
            x[better] = trial[better]
            f[better] = ft[better]
        return OptimiseResult(x, f0, f, evals)
