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


def _bounds(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) as the float arrays the swarm kernels take (x and y bounds)."""
    return np.array([lo[0], lo[1]], dtype=float), np.array([hi[0], hi[1]], dtype=float)


def pose_diff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a - b with the angle difference wrapped."""
    d = a - b
    d[..., 2] = wrap_angle(d[..., 2])
    return d


class PoseOptimiser:
    kernels: tuple = ()  # the numba kernels optimise() calls ("module.function" of algorithms.kernels)
    # the method of the fitness that runs this optimiser's iterations fused with its scoring, where the
    # fitness offers one (GridFastSLAM's does: ``pso_iterations``, ``de_iteration``); None: plain calls;
    # and which of ``kernels`` it then no longer calls itself
    fused_step: str | None = None
    fused_replaces: tuple = ()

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
    kernels = ("swarm.pso_step", "swarm.pso_keep_best")
    fused_step = "pso_iterations"
    fused_replaces = kernels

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
        from .kernels.swarm import pso_keep_best, pso_step

        c = self.config
        x = clip_poses(poses, lo, hi)
        n = len(x)
        v = np.zeros_like(x)
        f = np.asarray(fitness(x), float)
        f0 = f.copy()
        pbest, pbest_f = x.copy(), f.copy()
        g = int(np.argmax(pbest_f))
        evals = n
        lo_, hi_ = _bounds(lo, hi)
        fused = getattr(fitness, self.fused_step, None) if self.fused_step else None
        if fused is not None:
            # the same draws in the same order: r1 then r2 of each iteration, as the loop below takes them
            r = rng.random((c.iterations, 2, n, 3))
            fused(x, v, pbest, pbest_f, g, r, float(c.w), float(c.c1), float(c.c2), lo_, hi_)
            return OptimiseResult(pbest, f0, pbest_f, evals + c.iterations * n)
        for _ in range(c.iterations):
            r1 = rng.random((n, 3))
            r2 = rng.random((n, 3))
            # v = w v + c1 r1 (pbest - x) + c2 r2 (pbest[g] - x); x = clip(x + v): numpy's arithmetic, fused
            pso_step(x, v, pbest, g, r1, r2, float(c.w), float(c.c1), float(c.c2), lo_, hi_)
            f = np.ascontiguousarray(fitness(x), dtype=float)
            evals += n
            g = int(pso_keep_best(x, f, pbest, pbest_f))
        return OptimiseResult(pbest, f0, pbest_f, evals)


def _three_partners(n, idx, rng):
    """For each i, three distinct indices in [0, n) other than i (redraws only the clashing rows)."""
    from .kernels.swarm import clashing_rows, skip_own_index

    r = rng.integers(0, n - 1, size=(n, 3))
    while True:
        bad = clashing_rows(r)  # rows with a repeated index
        k = int(np.count_nonzero(bad))
        if k == 0:
            break
        r[bad] = rng.integers(0, n - 1, size=(k, 3))
    skip_own_index(r, idx)  # r + (r >= i): never i itself
    return r


@OPTIMISERS.register("de", "differential evolution DE/rand/1/bin with scale F and crossover CR; greedy selection")
class DifferentialEvolution(PoseOptimiser):
    kernels = ("swarm.clashing_rows", "swarm.skip_own_index", "swarm.de_trial", "swarm.de_select")
    fused_step = "de_iteration"
    fused_replaces = ("swarm.de_trial", "swarm.de_select")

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
        from .kernels.swarm import de_select, de_trial

        c = self.config
        x = clip_poses(poses, lo, hi)
        n = len(x)
        self.check(n)
        f = np.array(fitness(x), dtype=float)
        f0 = f.copy()
        evals = n
        idx = np.arange(n)
        lo_, hi_ = _bounds(lo, hi)
        trial = np.empty_like(x)
        fused = getattr(fitness, self.fused_step, None) if self.fused_step else None
        ft = np.empty(n)
        for _ in range(c.iterations):
            # three distinct partners, all different from i
            r = _three_partners(n, idx, rng)
            u = rng.random((n, 3))
            jrand = rng.integers(0, 3, size=n)  # the coordinate every trial takes from its mutant
            evals += n
            if fused is not None:  # the three steps below in one kernel call
                fused(x, f, r, u, jrand, float(c.F), float(c.CR), lo_, hi_, trial, ft)
                continue
            # trial = clip(where(u < CR or jrand, x[r0] + F (x[r1] - x[r2]), x)): numpy's arithmetic, fused
            de_trial(x, r, u, jrand, float(c.F), float(c.CR), lo_, hi_, trial)
            ft = np.ascontiguousarray(fitness(trial), dtype=float)
            de_select(x, f, trial, ft)  # a trial at least as fit replaces its member
        return OptimiseResult(x, f0, f, evals)
