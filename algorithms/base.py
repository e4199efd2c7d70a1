"""The Estimator interface.

``reset(setup, rng)`` once, then ``step(frame) -> pose`` per frame, then ``map()``. An estimator
declares what it ``needs`` from a dataset (``scan``, ``landmarks``, ``odometry``); the harness
skips, with a stated reason, a dataset that lacks it. After each step ``diagnostics`` holds that
step's numbers (for particle filters: effective sample size, distinct particles, ...).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .types import Frame, MapSpec, Setup


@dataclass
class MapEstimate:
    """What an estimator knows of the world: an occupancy grid and/or a landmark map."""

    prob: np.ndarray | None = None  # (rows, cols) occupancy probability, NaN = never observed
    spec: MapSpec | None = None
    landmarks: np.ndarray | None = None  # (L, 2), NaN rows for landmarks never seen
    landmark_cov: np.ndarray | None = None  # (L, 2, 2)


class Estimator:
    needs: frozenset = frozenset({"odometry"})

    @dataclass
    class Config:
        pass

    def __init__(self, config=None):
        self.config = config if config is not None else self.Config()
        self.diagnostics: dict = {}

    def reset(self, setup: Setup, rng: np.random.Generator) -> None:
        raise NotImplementedError

    def step(self, frame: Frame) -> np.ndarray:
        raise NotImplementedError

    def map(self) -> MapEstimate | None:
        return None

    def trajectory(self) -> np.ndarray | None:
        """The final trajectory estimate (T, 3) where it differs from the per-step estimates
        (particle filters: the best particle's ancestral path); None to use the step outputs."""
        return None

    def covariance(self) -> np.ndarray | None:
        """Pose covariance (3, 3) of the last step, where the estimator has one."""
        return None


def ancestral_path(hist_poses: list, hist_parent: list, last: int) -> np.ndarray:
    """A particle filter's trajectory (T, 3) for particle ``last`` of the final step, walking back
    through the parents recorded at each step (``hist_parent[k][i]``: the index at step k-1 of
    particle i at step k)."""
    T = len(hist_poses)
    out = np.empty((T, 3))
    j = int(last)
    for k in range(T - 1, -1, -1):
        out[k] = hist_poses[k][j]
        j = int(hist_parent[k][j])
    return out


@dataclass
class WeightUpdate:
    """One particle filter's normalisation and (maybe) resampling decision."""

    w: np.ndarray  # normalised weights before resampling
    ess: float  # effective sample size 1 / sum w^2
    best: int  # index of the highest weight, before resampling
    idx: np.ndarray | None  # resampling indices, None when not resampled
    parent: np.ndarray  # parent of each particle after this step
    distinct: int  # distinct parents after this step
    logw: np.ndarray  # log weights to carry on
    best_after: int  # index of (a copy of) the best particle after resampling


def weigh_and_resample(logw: np.ndarray, threshold: float, rng: np.random.Generator) -> WeightUpdate:
    """Normalise log weights; resample (low variance, one uniform draw from ``rng``) when
    N_eff < threshold * N."""
    from .kernels.resample import low_variance

    n = len(logw)
    w = np.exp(logw - logw.max())
    w /= w.sum()
    ess = 1.0 / float(np.sum(w * w))
    best = int(np.argmax(w))
    if ess < threshold * n:
        idx = low_variance(w, float(rng.random()))
        return WeightUpdate(w, ess, best, idx, idx, int(len(np.unique(idx))), np.zeros(n), int(np.argmax(idx == best)))
    return WeightUpdate(w, ess, best, None, np.arange(n), n, np.log(np.maximum(w, 1e-300)), best)
