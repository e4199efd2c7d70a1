"""Landmark FastSLAM 1.0 (Montemerlo et al. 2002), the model of the paper's Section 2.2: per
particle a pose and one small EKF per landmark, with the same pose-optimiser move as grid FastSLAM
(fitness sum_k P(z_k | s, Theta_k), each particle in its own landmark map).

Association is by known id (default) or maximum likelihood (``association = "ml"``). Resampling
copies the landmark arrays by fancy indexing, so no two particles ever share a landmark array that
is later updated in place.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .base import Estimator, MapEstimate, ancestral_path, optimiser_move, weigh_and_resample
from .registry import ESTIMATORS, OPTIMISERS
from .types import Frame, Setup


@ESTIMATORS.register("fastslam-landmarks", "landmark FastSLAM 1.0: per-particle landmark EKFs, motion-model proposal, adaptive resampling")
class LandmarkFastSLAM(Estimator):
    needs = frozenset({"landmarks", "odometry"})

    @dataclass
    class Config:
        particles: int = 30
        optimiser: str = "none"
        optimiser_params: dict = field(default_factory=dict)
        fitness: str = "sum"
        correct_weights: bool = False
        association: str = "id"  # or "ml"
        gate: float = 1e-4  # ML association: likelihood below which a sighting starts a new landmark
        max_landmarks: int = 0  # 0: the setup's landmark count (id) or 256 (ml)
        p_new: float = 0.05  # weight factor of a newly seen landmark
        range_sigma: float = 0.0  # 0: the sensor's
        bearing_sigma: float = 0.0
        resample_threshold: float = 0.5

        def validate(self):
            if self.particles < 1:
                raise ValueError(f"particles must be >= 1, got {self.particles}")
            if self.association not in ("id", "ml"):
                raise ValueError("association must be 'id' or 'ml'")
            if self.fitness not in ("sum", "loglik"):
                raise ValueError("fitness must be 'sum' or 'loglik'")

    def reset(self, setup: Setup, rng: np.random.Generator) -> None:
        from . import kernels  # noqa: F401  (loaded here, not in the first timed step; importing this module loads none)

        c = self.config
        if setup.landmark_sensor is None:
            raise ValueError("landmark FastSLAM needs landmark sightings")
        self.rng = rng
        self.setup = setup
        self.optimiser = OPTIMISERS.create(c.optimiser, **c.optimiser_params)
        self.optimiser.check(c.particles)
        ls = setup.landmark_sensor
        self.qr = (c.range_sigma or ls.range_sigma) ** 2
        self.qb = (c.bearing_sigma or ls.bearing_sigma) ** 2
        self.qr = max(self.qr, 1e-8)
        self.qb = max(self.qb, 1e-10)
        N = c.particles
        L = c.max_landmarks or (setup.n_landmarks if c.association == "id" and setup.n_landmarks else 256)
        self.L = L
        self.mu = np.zeros((N, L, 2))
        self.sig = np.zeros((N, L, 2, 2))
        self.seen = np.zeros((N, L), dtype=np.bool_)
        self.count = np.zeros(N, dtype=np.int64)
        self.poses = np.tile(np.asarray(setup.initial_pose, float), (N, 1))
        self.logw = np.zeros(N)
        self.alphas = np.array(setup.motion_alphas, float)
        x0, y0, x1, y1 = setup.map_spec.bounds
        self.lo = np.array([x0, y0, -math.pi])
        self.hi = np.array([x1, y1, math.pi])
        self.last_odom = None
        self.best = 0
        self.hist_poses, self.hist_parent = [], []
        self.ml = c.association == "ml"

    def _sight(self, frame):
        s = frame.sightings
        return np.zeros((0, 3)) if s is None else np.ascontiguousarray(s, dtype=float)

    def _fitness(self, sight):
        from .kernels.landmarks import score_landmark_poses

        use_sum = self.config.fitness == "sum"

        def f(poses, owners=None):
            poses = np.ascontiguousarray(poses, dtype=float)
            owners = np.arange(len(poses), dtype=np.int64) if owners is None else np.asarray(owners, dtype=np.int64)
            sp, ll = score_landmark_poses(poses, owners, self.mu, self.sig, self.seen, self.count, sight, self.qr, self.qb, self.ml)
            return sp if use_sum else ll

        return f

    def step(self, frame: Frame) -> np.ndarray:
        from .kernels.landmarks import update_landmarks
        from .kernels.motion import sample_motion

        c = self.config
        N = c.particles
        odom = np.asarray(frame.odom, float)
        sight = self._sight(frame)
        diag = {}
        t0 = time.perf_counter()
        if self.last_odom is None:
            self.last_odom = odom.copy()
            prev = self.poses
            new = self.poses.copy()
        else:
            o0, o1 = self.last_odom, odom
            self.last_odom = odom.copy()
            prev = self.poses
            new = sample_motion(prev, o0, o1, self.alphas, self.rng.standard_normal((N, 3)))
            if c.optimiser != "none" and len(sight):
                moved, dlogw, od = optimiser_move(self.optimiser, new, self._fitness(sight), self.lo, self.hi, self.rng,
                                                  c.correct_weights, prev, o0, o1, self.alphas)
                diag.update(od)
                if dlogw is not None:
                    self.logw += dlogw
                new = moved
        if len(sight):
            self.logw += update_landmarks(new, self.mu, self.sig, self.seen, self.count, sight, self.qr, self.qb,
                                          math.log(c.p_new), self.ml, math.log(c.gate))
        wu = weigh_and_resample(self.logw, c.resample_threshold, self.rng)
        w, ess = wu.w, wu.ess
        estimate = new[wu.best].copy()
        resampled = wu.idx is not None
        distinct = wu.distinct
        parent = wu.parent
        if resampled:
            idx = wu.idx
            new = new[idx]
            self.mu = self.mu[idx]  # fancy indexing copies: no shared landmark arrays
            self.sig = self.sig[idx]
            self.seen = self.seen[idx]
            self.count = self.count[idx]
        self.logw = wu.logw
        self.poses = np.ascontiguousarray(new)
        self.best = wu.best_after
        self.hist_poses.append(self.poses.copy())
        self.hist_parent.append(parent)
        mean = w @ new[:, :2] if not resampled else new[:, :2].mean(axis=0)
        diag.update(ess=ess, ess_frac=ess / N, distinct=distinct, resampled=bool(resampled),
                    spread=float(np.sqrt(np.mean(np.sum((new[:, :2] - mean) ** 2, axis=1)))),
                    t_filter=time.perf_counter() - t0)
        self.diagnostics = diag
        return estimate

    def trajectory(self) -> np.ndarray:
        return ancestral_path(self.hist_poses, self.hist_parent, self.best)

    def map(self) -> MapEstimate:
        b = self.best
        lm = np.where(self.seen[b][:, None], self.mu[b], np.nan)
        return MapEstimate(landmarks=lm, landmark_cov=self.sig[b].copy())


ESTIMATORS.add("fastslam-landmarks-pso", LandmarkFastSLAM, "landmark FastSLAM 1.0 with the paper's PSO move before the update", optimiser="pso")
ESTIMATORS.add("fastslam-landmarks-de", LandmarkFastSLAM, "landmark FastSLAM 1.0 with a DE/rand/1/bin move before the update", optimiser="de")
