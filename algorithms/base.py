"""The Estimator interface.

``reset(setup, rng)`` once, then ``step(frame) -> pose`` per frame, then ``map()``. An estimator
declares what it ``needs`` from a dataset (``scan``, ``landmarks``, ``odometry``); the harness
skips, with a stated reason, a dataset that lacks it. After each step ``diagnostics`` holds that
step's numbers, under the keys of ``DIAGNOSTICS`` (any other key is kept in the run's
``diagnostics.csv`` but not summarised). After the run ``summary()`` says what the harness needs to
know about the estimator itself (its particle count, how it associates landmarks, its map's
memory); the harness reads nothing else of an estimator's internals.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .types import Frame, MapSpec, Setup


# the per-step diagnostics keys the harness understands (every one optional)
DIAGNOSTICS = {
    "updated": "bool: this frame was processed (a filter that gates its updates says False in between); "
               "CPU time per processed scan counts the True ones (absent: every frame counts)",
    "ess": "effective sample size 1 / sum w^2 before resampling",
    "ess_frac": "ess / N",
    "distinct": "distinct particles (parents) after this step",
    "resampled": "bool: the particles were resampled",
    "spread": "weighted RMS distance (m) of the particles from their mean",
    "match_ok": "fraction of particles whose scan match succeeded",
    "loop_closed": "bool: a loop search moved the particles onto the map of a place seen long ago",
    "fit_before_mean": "a pose optimiser's mean fitness before its move",
    "fit_after_mean": "... and after it (their difference is the run's fit_gain_mean)",
    "fit_before_best": "the best fitness before the move",
    "fit_after_best": "the best fitness after it",
    "opt_evaluations": "fitness evaluations the optimiser spent",
    "map_tiles": "map tiles in use over all particles",
    "map_bytes": "bytes of map memory in use",
    "t_filter": "wall seconds of the filter update (an estimator's own timing)",
    "t_optimiser": "wall seconds of the optimiser's move",
}


@dataclass
class MapEstimate:
    """What an estimator knows of the world: an occupancy grid and/or a landmark map."""

    prob: np.ndarray | None = None  # (rows, cols) occupancy probability, NaN = never observed
    spec: MapSpec | None = None
    landmarks: np.ndarray | None = None  # (L, 2), NaN rows for landmarks never seen
    landmark_cov: np.ndarray | None = None  # (L, 2, 2)


class Estimator:
    needs: frozenset = frozenset({"odometry"})
    # parameter sets the benchmark's warm-up also runs (besides the defaults) so that kernels a
    # default reaches only on some sensors are compiled before any run is timed
    warm_params: tuple = ()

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

    @classmethod
    def relative_cost(cls, params: dict, beams: int) -> float:
        """A rough CPU cost of one frame of a run, in units of one particle of plain grid FastSLAM on
        a 20-beam scan (about 0.1 ms on the 2-core development machine): a suite runs its longest runs
        first by it, and its progress bar counts it for the time left. ``params``: the run's
        parameters over the registered defaults; ``beams``: the beams of a scan. Nothing the run
        computes depends on it. Default: the ``particles`` parameter, or 1."""
        try:
            return max(1.0, float(params.get("particles", 1)))
        except (TypeError, ValueError):
            return 1.0

    def kernels(self) -> frozenset | None:
        """The numba kernels this estimator, as ``reset``, can call: names ``"module.function"`` of
        ``algorithms.kernels`` (``"scoring.scan_match"``). A first run on an install compiles only
        these of its family's listed kernels (``bench/cli/kernel_signatures.json``), so a naming that
        misses one costs that kernel's compile inside the run, never a wrong result. None (the
        default): unknown, every listed one is compiled."""
        return None

    def finish(self) -> None:
        """The data have ended: work an estimator does once, after its last ``step`` and before
        ``trajectory``, ``map`` and ``pose_graph`` are read (a pose graph's final optimisation). The
        harness calls it and counts its time in the run's CPU and mapping time. Default: nothing."""

    def map(self) -> MapEstimate | None:
        return None

    def trajectory(self) -> np.ndarray | None:
        """The final trajectory estimate (T, 3) where it differs from the per-step estimates
        (particle filters: the best particle's ancestral path); None to use the step outputs."""
        return None

    def covariance(self) -> np.ndarray | None:
        """Pose covariance (3, 3) of the last step, where the estimator has one."""
        return None

    def pose_graph(self) -> dict | None:
        """A pose-graph estimator's graph after the run, for the run's artefacts: ``g2o`` (the graph
        in g2o text format), ``loops`` ((K, 4) loop closures as segments x0, y0, x1, y1 in the
        final frame), ``nodes`` ((N, 3) optimised node poses); None for estimators without one."""
        return None

    def summary(self) -> dict:
        """What the harness records about the estimator after a run, all keys optional:

        - ``particles`` (int): the particle count of a particle filter (distinct particles are
          reported as a fraction of it); absent for other estimators;
        - ``association`` (str): how landmarks are associated, ``"id"`` (known ids, so the landmark
          map is scored id by id) or another method (scored by nearest neighbour);
        - ``map_bytes`` (int): memory of the estimator's map at the end of the run.

        The default reads ``particles`` and ``association`` from the config where it has them."""
        out = {}
        for key in ("particles", "association"):
            v = getattr(self.config, key, None)
            if v is not None:
                out[key] = v
        return out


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


def bend_between_updates(path: np.ndarray, odom: np.ndarray, updated: np.ndarray, linear_scale: float = 1.0,
                         angular_scale: float = 1.0) -> np.ndarray:
    """A gated filter's trajectory between its updates: the odometry path from one update, bent so
    that it meets the next update's pose, instead of following the odometry and jumping there.

    ``path`` (T, 3) is the filter's path, whose frames between two updates follow the odometry from
    the first; ``updated`` (T,) marks the updates. For the frames between updates a and b, the
    correction that update b applied to the odometry's prediction of its pose (position and
    heading) is spread in proportion to the travel since a (metres / ``linear_scale`` plus radians
    / ``angular_scale``, the gating's own measure), so a frame halfway gets half of it. Update
    poses are unchanged, as are frames after the last update (nothing later corrects them)."""
    from .types import se2_between, se2_compose, wrap_angle

    out = np.array(path, float, copy=True)
    odom = np.asarray(odom, float)
    U = np.flatnonzero(np.asarray(updated, bool))
    for a, b in zip(U[:-1], U[1:]):
        if b - a < 2:
            continue
        pred = se2_compose(out[b - 1], se2_between(odom[b - 1], odom[b]))  # the odometry's prediction of pose b
        dxy = out[b, :2] - pred[:2]
        dth = float(wrap_angle(out[b, 2] - pred[2]))
        seg = odom[a:b + 1]
        step = (np.hypot(np.diff(seg[:, 0]), np.diff(seg[:, 1])) / linear_scale
                + np.abs(wrap_angle(np.diff(seg[:, 2]))) / angular_scale)
        travel = np.cumsum(step)
        frac = travel / travel[-1] if travel[-1] > 0 else np.linspace(1.0 / (b - a), 1.0, b - a)
        f = frac[:-1, None]  # frames a+1 .. b-1
        out[a + 1:b, :2] += f * dxy
        out[a + 1:b, 2] = wrap_angle(out[a + 1:b, 2] + f[:, 0] * dth)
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


def _check_moved(optimiser, pred, moved, lo, hi):
    """A pose optimiser's moved swarm must be the swarm's shape, finite, and inside the map where it
    moved a pose (the map's kernels read a pose's cells unchecked): anything else fails the run in
    one line naming the optimiser and the member, not a score read from outside the map."""
    def name():
        from .optimisers import OPTIMISERS

        return next((e.name for e in OPTIMISERS.entries() if e.cls is type(optimiser)), type(optimiser).__name__)

    if moved.shape != pred.shape:
        raise ValueError(f"optimiser {name()}: optimise() returned poses of shape {moved.shape} for a swarm of "
                         f"shape {pred.shape}; it must return one (x, y, theta) per member")
    bad = ~np.isfinite(moved).all(axis=1)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise FloatingPointError(f"optimiser {name()}: optimise() returned a non-finite pose for member {k}: "
                                 f"{moved[k].tolist()}")
    out = ((moved[:, 0] < lo[0]) | (moved[:, 0] > hi[0]) | (moved[:, 1] < lo[1]) | (moved[:, 1] > hi[1]))
    out &= (moved[:, :2] != pred[:, :2]).any(axis=1)  # a pose it left where it was may lie anywhere
    if out.any():
        k = int(np.flatnonzero(out)[0])
        raise ValueError(f"optimiser {name()}: optimise() moved member {k} outside the map, to "
                         f"({moved[k, 0]:.6g}, {moved[k, 1]:.6g}), the map spanning x {lo[0]:g}..{hi[0]:g}, "
                         f"y {lo[1]:g}..{hi[1]:g}; keep the swarm inside it (algorithms.optimisers.clip_poses)")


def optimiser_move(optimiser, pred, fitness, lo, hi, rng, correct_weights=False, prev=None, o0=None, o1=None,
                   alphas=None):
    """The pose-optimiser move both FastSLAM estimators make before their update: move the swarm of
    predicted poses ``pred`` (N, 3) toward a higher ``fitness`` inside [lo, hi]. Returns (moved poses,
    log-weight increment or None, diagnostics). With ``correct_weights`` the increment is
    log p(moved | prev, u) - log p(pred | prev, u) (odometry increment o0 -> o1, noise ``alphas``),
    which keeps the weights those of the motion-model proposal the move replaced."""
    from .kernels.motion import log_motion_density_batch

    t1 = time.perf_counter()
    res = optimiser.optimise(pred, fitness, lo, hi, rng)
    moved = np.ascontiguousarray(res.poses, dtype=float)
    _check_moved(optimiser, pred, moved, lo, hi)
    diag = dict(fit_before_best=float(np.max(res.fitness_before)), fit_before_mean=float(np.mean(res.fitness_before)),
                fit_after_best=float(np.max(res.fitness_after)), fit_after_mean=float(np.mean(res.fitness_after)),
                opt_evaluations=res.evaluations, t_optimiser=time.perf_counter() - t1)
    dlogw = None
    if correct_weights:
        dlogw = log_motion_density_batch(prev, moved, o0, o1, alphas) - log_motion_density_batch(prev, pred, o0, o1, alphas)
    return moved, dlogw, diag
