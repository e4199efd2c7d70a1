"""Grid FastSLAM with scan matching and a Gaussian proposal (the paper's Algorithm 1, after the
reference code's FastSLAM 2.0 loop and GMapping), with an optional pose-optimiser move.

Per update, for every particle (all batched in numba kernels):

1. sample the odometry motion model from the particle's pose;
2. (optimiser) move the swarm of predicted poses toward a higher measurement likelihood of the
   current scan, each in its own map (PSO / DE / none); with ``correct_weights`` multiply each
   weight by p(moved | prev, u) / p(predicted | prev, u);
3. refine by hill-climbing scan matching against the particle's own map (to the likelihood's mode
   with a precise sensor, as GMapping; to the mode of likelihood x motion prior with a noisy one);
   when matching fails (too few beams find the map) fall back to the motion-model / moved pose;
4. draw K samples around the matched pose, weight them by motion x measurement likelihood, fit a
   Gaussian and draw the new pose from it; the importance weight is the Monte Carlo estimate of
   p(z | x_{t-1}, u) (FastSLAM 2.0; Grisetti et al. 2007);
5. normalise, take the best particle as the estimate, integrate the scan into each particle's grid,
   and resample (low variance) when N_eff < threshold * N.

Updates happen only after ``linear_update`` metres or ``angular_update`` radians of odometry
travel (0 = every frame, as in the paper's scenes); in between, particles follow the odometry.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .base import Estimator, MapEstimate, ancestral_path, bend_between_updates, optimiser_move, weigh_and_resample
from .registry import ESTIMATORS, OPTIMISERS
from .types import BeamGeometry, Frame, Setup

# The numba kernels (.kernels, .tilemaps) are imported where they are used, from reset() on:
# importing this module, to list the estimator or check its parameters, loads no kernels.


# defaults on recorded data (Setup.recorded), where scans come at the sensor's rate and the robot
# barely moves between them: GMapping's update gating, and a usable range beyond which the end
# points of a 1-degree scanner are more than a quarter metre apart
REAL_LINEAR_UPDATE = 0.5
REAL_ANGULAR_UPDATE = 0.25
REAL_USABLE_RANGE = 15.0
# the scan matcher on recorded data: real odometry errs by more than a cell between updates, so
# the first matching level searches a 4-cell window (its sigma widened with it)
REAL_MATCH_WINDOW = 4
# the measurement model on recorded data, as GMapping's matcher: a beam scores exp(-d^2 / 0.05),
# a Gaussian of std 0.158 m, on its 0.05 m cells. A real scan's end points miss the particle's map
# by that map's own registration errors (every pose that built it was off by a cell or so), not
# by the sensor's centimetre
REAL_SIGMA = 0.15
# a cell stays a wall while over 1 in 10 of the beams that reach it end there (GMapping's
# fullness threshold 0.1): log-odds l_occ n + l_free m > 0 with occupy_prob 0.9 and free_prob
# 0.44 is n / (n + m) > 0.099. With 0.35 it took 1 in 4.5, so a wall that beams graze or cross
# (a corridor seen end-on, a door, a person) turned free sooner
REAL_FREE_PROB = 0.44
SIM_FREE_PROB = 0.35
# the loop hypothesis (off unless loop_window > 0): a particle that comes back to a place it mapped
# long ago is off by the drift of the whole loop, beyond the reach of the narrow levels. Besides
# the plain match, the scan is fitted within loop_window cells to the cells first hit more than
# LOOP_AGE_RANGES usable ranges of travel ago (a place the scan cannot have seen from the path
# just driven). On ACES it closed the first loop in more seeds but lost others: seeds 0-23 gave
# 0.077 m against 0.076 m without it, so it is an option, not a default (docs/real-data.md)
LOOP_AGE_RANGES = 2.0
# the correlative loop search on recorded data: when the best particle's match explains under half
# its beams by old cells, shift the scan up to 2 m and turn it up to 10 degrees over those cells
# (Olson's correlative matching, on a hit mask) and snap every particle to a pose that explains
# nine tenths of them, if no pose elsewhere comes close (docs/real-data.md: measured on ACES and Intel).
# In simulation the same search runs for a sensor precise to under a cell; a noisy one keeps it
# off (the paper's 20-beam reference sensor runs as before).
REAL_LOOP_REACH = 2.0
# a scanner whose beams cover over 270 degrees sees behind it the corridor it has just driven, which
# no old cell can explain: its loop search counts its fractions over the beams less those only the
# map made since explains (at least half the scan). On corridor_ring (lidar-2d, 360 degrees) this
# closed the second lap in 8 of 10 seeds (docs/corridors.md). A CARMEN log's 180 degrees keep the
# plain count: with the discount, Intel seed 0 accepted a false loop (0.032 -> 0.53 m)
LOOP_BEHIND_FOV = 270.0
# a precise sensor (range sigma under a cell): the particle keeps its matched pose and each
# update's importance weight is tempered, since its beams' errors are far from independent
PRECISE_WEIGHT_GAIN = 0.3
# a noisy sensor (range sigma of a cell or more): the matcher seeks the mode of likelihood x motion
# prior, its log-likelihood halved: an end point's distance to the map is the difference of two
# measurements of that noise (the scan's and the ones that built the map), so its variance is 2 sigma^2
NOISY_MATCH_PRIOR = 0.5
# the proposal's samples about the matched pose. Drawn from (a noisy sensor), 20 fit the Gaussian's
# mean and covariance. Kept at the mode (a precise sensor), they only estimate the importance
# weight, and 10 do: Intel / ACES seeds 0-5, mean relation error 0.0314 / 0.0457 m with 20 samples,
# 0.0310 / 0.0465 m with 10 (0.0305 / 0.0475 m with 5; 3 lost ACES seed 0: 0.062 m; weighing the
# matched pose alone lost Intel seeds 1 and 2: 1.2 m), for a fifth less CPU (docs/reproducibility.md)
DRAW_PROPOSAL_SAMPLES = 20
MODE_PROPOSAL_SAMPLES = 10
# the blind directions of a match (kernels.degeneracy): where the scan's information along a
# direction is under BLIND_RATIO times the motion model's, the particle's matched pose moves toward
# its motion-model sample (all the way where the scan says nothing). 0.1: the scan knows that
# direction ten times worse than the motion model (its std over 3x the model's), so the sample is
# the better estimate by an order in variance; where the two are within that (small rooms seen from
# inside, whose weakest direction still has some beams) the match is kept as it is. Chosen on
# corridor_ring seed 0, long_loop seed 7 and scene_1 seed 0 (docs/corridors.md); 1 cost scene_1.
# The normals are lines fitted to each end point's neighbours, BLIND_HALF beams either side within
# BLIND_GATE m
BLIND_RATIO = 0.1
BLIND_HALF = 3
BLIND_GATE = 0.5


def _logodds(p):
    return math.log(p / (1.0 - p))


def _check_fitness_call(poses, owners, n):
    """A pose optimiser's call of the fitness: poses (M, 3), finite, each with an owner particle in
    0..n-1. Anything else is refused in one line (an owner out of range would read another array's
    memory as a map)."""
    if poses.ndim != 2 or poses.shape[1] != 3:
        raise ValueError(f"fitness(poses, owners): poses of shape {poses.shape}; give (M, 3) poses (x, y, theta)")
    if owners.shape != (len(poses),):
        raise ValueError(f"fitness(poses, owners): owners of shape {owners.shape} for {len(poses)} poses; "
                         "give one owner particle per pose")
    if len(owners) and (owners.min() < 0 or owners.max() >= n):
        bad = int(owners[(owners < 0) | (owners >= n)][0])
        raise IndexError(f"fitness(poses, owners): owner {bad} is not a particle (0..{n - 1})")
    if not np.isfinite(poses).all():
        k = int(np.flatnonzero(~np.isfinite(poses).all(axis=1))[0])
        raise FloatingPointError(f"fitness(poses, owners): a non-finite pose (row {k}: {poses[k].tolist()})")


class _MapFitness:
    """The fitness a pose optimiser climbs: ``f(poses (M, 3), owners (M,))``, pose m scored in the map of
    particle ``owners[m]`` (default: pose m in particle m's), the paper's sum of the beams'
    probabilities or (``fitness="loglik"``) the log-likelihood.

    It also offers the built-in optimisers their iterations fused with its scoring, one kernel call
    for PSO's iterations and one for each of DE's (``pso_iterations``, ``de_iteration``): the same
    kernels in the same order, the same poses to the last bit, without an iteration's Python (on
    the paper's 20-beam sensor, most of an optimiser's time). An optimiser of a user's calls it like
    any function."""

    FUSED = {"pso_iterations": "scoring.pso_scored", "de_iteration": "scoring.de_scored"}  # method: its kernel

    def __init__(self, maps, ranges, ca, sa, bidx, mp, use_sum):
        self.maps, self.ranges, self.ca, self.sa, self.bidx, self.mp = maps, ranges, ca, sa, bidx, mp
        self.use_sum = use_sum

    def __call__(self, poses, owners=None):
        from .kernels import scoring as sc

        poses = np.ascontiguousarray(poses, dtype=float)
        owners = np.arange(len(poses), dtype=np.int64) if owners is None else np.asarray(owners, dtype=np.int64)
        _check_fitness_call(poses, owners, self.maps.n)  # the kernels read a particle's map unchecked
        ll, sp, _ = sc.score_poses(self.maps.pool, self.maps.table, owners, poses, self.ranges, self.ca, self.sa,
                                   self.bidx, self.mp, not self.use_sum)
        return sp if self.use_sum else ll

    def _args(self, x):
        if x.shape != (self.maps.n, 3) or not x.flags.c_contiguous:
            raise ValueError(f"a fused swarm step takes the whole swarm, ({self.maps.n}, 3) C-ordered poses; "
                             f"got {x.shape}")
        return (self.maps.pool, self.maps.table, self.ranges, self.ca, self.sa, self.bidx, self.mp,
                0.0 if self.use_sum else 1.0)

    def pso_iterations(self, x, v, pbest, pbest_f, g, r, w, c1, c2, lo, hi) -> int:
        """PSO's iterations (``r`` (iterations, 2, N, 3): each one's r1 and r2) on the swarm ``x``
        of one pose per particle, in place; returns the swarm's best index."""
        from .kernels.scoring import pso_scored

        return int(pso_scored(*self._args(x), x, v, pbest, pbest_f, g, r, w, c1, c2, lo, hi))

    def de_iteration(self, x, f, r, u, jrand, F, CR, lo, hi, trial, ft) -> None:
        """One DE iteration on the swarm ``x`` of one pose per particle, in place."""
        from .kernels.scoring import de_scored

        de_scored(*self._args(x), x, f, r, u, jrand, F, CR, lo, hi, trial, ft)


@ESTIMATORS.register("fastslam", "grid FastSLAM 2.0: scan matching, Gaussian proposal, adaptive resampling, best particle")
class GridFastSLAM(Estimator):
    needs = frozenset({"scan", "odometry"})
    warm_params = ({"proposal_fit": "laplace"},)  # the warm-up's precise sensor keeps the samples

    @classmethod
    def relative_cost(cls, params, beams):
        """Particles x (scored beams / 20, plus iterations / 10 with a pose optimiser): the swarm's
        moves add about one 20-beam update a particle whatever the beams (the noise suite's runs on
        the development machine, median wall per particle and frame: the paper's 20-beam sensor 74 us
        plain, +76 PSO, +106 DE; 360 beams scored as 90, 458 us plain, +55 PSO, +99 DE; recorded
        logs alike), so an optimiser doubles a 20-beam run and adds a fifth to a 90-beam one."""
        n = super().relative_cost(params, beams)
        scored = max(1.0, min(float(beams), float(params.get("max_beams", 90))) / 20.0)
        move = 0.0
        if params.get("optimiser", "none") != "none":
            move = 0.1 * float((params.get("optimiser_params") or {}).get("iterations", 10))
        return n * (scored + move)

    @dataclass
    class Config:
        particles: int = 30
        optimiser: str = "none"
        optimiser_params: dict = field(default_factory=dict)
        fitness: str = "sum"  # the paper's f = sum_k P(z_k | s, map); or "loglik"
        correct_weights: bool = False
        model: str = "field"  # likelihood field, or "beam"
        max_beams: int = 90  # beams used in likelihoods (evenly subsampled); the map uses all
        sigma: float = 0.0  # likelihood std (m); 0: max(range sigma, map resolution), and on recorded data at least 0.15 m
        window: int = 0  # likelihood-field search window (cells); 0: from sigma
        subcell: bool = True  # a cell sits at the mean of the end points that hit it, not at its centre
        front_check: int = -1  # match a beam only to cells seen from the free side (1 / 0; GMapping's free-cell test); -1: in simulation when the range sigma is under a cell (walls a cell thick), off on recorded data (walls blurred over cells: the test places a forward scan short; docs/real-data.md#the-free-side-test)
        z_hit: float = 0.95
        z_rand: float = 0.05
        z_short: float = 0.05
        lambda_short: float = 1.5
        gain: float = 1.0  # exponent on the measurement likelihood in the proposal and the weights
        weight_gain: float = -1.0  # exponent on each update's importance weight (tempering; GMapping's is 1/(3N)); -1: 0.3 for a sensor precise to under a cell, else 1
        resample_threshold: float = 0.5
        match: bool = True
        match_min_fraction: float = 0.3
        match_step_xy: float = 0.1
        match_step_theta: float = 0.05
        match_levels: int = 4
        match_iterations: int = 5  # hill-climbing moves per level
        match_prior: float = -1.0  # >0: the matcher maximises match_prior x log-likelihood + log motion prior (the proposal's mode); 0: GMapping's sum of beam likelihoods (the likelihood's mode); -1: 0.5 for a sensor noisier than a cell, else 0
        match_coarse_skip: int = 3  # coarse matching levels score every k-th likelihood beam
        match_window: int = -1  # likelihood window (cells) of the first matching level, halved per level; 0: the model's; -1: 4 on recorded data, 0 in simulation
        loop_window: int = 0  # window (cells) of the loop hypothesis, fitted to the cells first hit over loop_age m of travel ago; 0: off (16: 0.8 m at 0.05 m cells)
        loop_age: float = -1.0  # m of odometry travel after which a mapped cell counts as old; -1: 2 x the usable range
        loop_iterations: int = 10  # hill-climbing moves of the loop level (at the first level's steps)
        loop_min_fraction: float = 0.5  # keep the loop level's move when at least this fraction of beams ends near an old cell
        loop_ratio: float = 4.0  # ... and the loop hypothesis explains over this many times the beams by old cells that the plain match does
        loop_reach: float = -1.0  # m: the correlative loop search shifts the scan this far in x and y over the old cells; 0: off; -1: 2 on recorded data and for a sensor precise to under a cell, else 0
        loop_turn: float = 10.0  # deg: ... and turns it this far
        loop_hit: float = 0.1  # m: an end point within this of an old occupied cell is explained by the old map
        loop_accept: float = 0.9  # the search's pose must explain this fraction of the beams by old cells ...
        loop_gain: float = 0.4  # ... this much more than the plain match (the search runs only when the plain match explains under accept - gain) ...
        loop_unique: float = 0.15  # ... and beat the best pose elsewhere (over 4 hits away) by this fraction of every beam
        loop_recent: int = -1  # 1: the accept and gain fractions are of the beams less the ones only the map made since explains (at most half the scan; the unique margin stays of every beam); 0: of every beam; -1: 1 for a scanner that sees behind it (over 270 deg), else 0
        blind_ratio: float = -1.0  # keep the motion sample along the directions where the scan's information is under this many times the motion model's (kernels.degeneracy); 0: off; -1: 0.1 when the matcher seeks the likelihood's mode (match_prior 0: a sensor precise to under a cell), else 0 (its mode has the motion prior already)
        proposal_fit: str = "auto"  # "laplace": the Gaussian and weight of Laplace's method on the matcher's last stencil (kernels.scoring.laplace_proposal: no further evaluations); "samples": proposal_samples poses drawn about the match and weighed (Monte Carlo); "auto": laplace where the new pose is drawn (a sensor noisier than a cell) in the likelihood field, samples at the mode and in the beam model
        proposal_samples: int = -1  # with proposal_fit "samples": poses sampled about the matched one; -1: 20 where the new pose is drawn from the Gaussian they fit, 10 where they only weigh the matched pose (proposal_draw mode)
        proposal_draw: str = "auto"  # "gaussian": draw the new pose from the fitted Gaussian; "mode": keep the matched pose (GMapping); "auto": mode for a sensor precise to under a cell
        proposal_sigma: tuple = (0.0, 0.0, 0.01)  # x, y (m; 0: half a cell), theta (rad)
        linear_update: float = -1.0  # m of travel between updates; -1: 0.5 on recorded data, 0 (every frame) in simulation
        angular_update: float = -1.0  # rad of turn between updates; -1: 0.25 on recorded data, 0 in simulation
        bend: bool = True  # final trajectory between updates: the odometry bent to meet both updates (False: it jumps at the next)
        usable_range: float = -1.0  # beams beyond it are free space only; 0: the sensor's max range; -1: 15 m on recorded data, else 0
        no_return: str = "free"  # a no-return beam in the map: "free" space up to the usable range, or "skip" it (GMapping); never a wall
        occupy_prob: float = 0.9
        free_prob: float = -1.0  # inverse sensor model of a cell a beam crosses; -1: 0.44 on recorded data, 0.35 in simulation
        resolution: float = 0.0  # 0: the setup map's resolution
        motion_alphas: tuple = ()  # odometry noise (a1..a4, Probabilistic Robotics 5.4); empty: the dataset's

        def validate(self):
            if self.particles < 1:
                raise ValueError(f"particles must be >= 1, got {self.particles}")
            if self.fitness not in ("sum", "loglik"):
                raise ValueError(f"fitness must be 'sum' or 'loglik', got {self.fitness!r}")
            if self.model not in ("field", "beam"):
                raise ValueError(f"model must be 'field' or 'beam', got {self.model!r}")
            if not 0 <= self.resample_threshold <= 1:
                raise ValueError("resample_threshold must be in [0, 1]")
            if self.no_return not in ("free", "skip"):
                raise ValueError(f"no_return must be 'free' or 'skip', got {self.no_return!r}")
            if self.proposal_fit not in ("auto", "laplace", "samples"):
                raise ValueError(f"proposal_fit must be 'auto', 'laplace' or 'samples', got {self.proposal_fit!r}")
            if self.proposal_draw not in ("auto", "gaussian", "mode"):
                raise ValueError(f"proposal_draw must be 'auto', 'gaussian' or 'mode', got {self.proposal_draw!r}")
            if (self.proposal_samples < 1 and self.proposal_samples != -1) or self.max_beams < 1:
                raise ValueError("need proposal_samples >= 1 (or -1: from the proposal) and max_beams >= 1")
            if self.match_prior < 0 and self.match_prior != -1:
                raise ValueError(f"match_prior must be >= 0 or -1 (auto), got {self.match_prior}")
            if self.blind_ratio < 0 and self.blind_ratio != -1:
                raise ValueError(f"blind_ratio must be >= 0 or -1 (auto), got {self.blind_ratio}")
            if not 0 <= self.loop_min_fraction <= 1:
                raise ValueError(f"loop_min_fraction must be in [0, 1], got {self.loop_min_fraction}")
            if (self.loop_reach < 0 and self.loop_reach != -1) or self.loop_turn < 0 or self.loop_hit <= 0:
                raise ValueError("need loop_reach >= 0 (or -1: from the data kind), loop_turn >= 0 and loop_hit > 0")
            if not 0 < self.loop_accept <= 1 or not 0 <= self.loop_gain < self.loop_accept:
                raise ValueError("need 0 < loop_accept <= 1 and 0 <= loop_gain < loop_accept")
            if self.loop_window > 0:  # (so the default, off, loads no kernels)
                from .kernels.scoring import MAX_WINDOW

                if self.loop_window > MAX_WINDOW:
                    raise ValueError(f"loop_window must be at most {MAX_WINDOW} cells, got {self.loop_window}")
            if not 0.5 < self.occupy_prob < 1 or not (0 < self.free_prob < 0.5 or self.free_prob == -1):
                raise ValueError("need 0.5 < occupy_prob < 1 and 0 < free_prob < 0.5 (or -1: from the data kind)")

    # ------------------------------------------------------------------ setup
    def reset(self, setup: Setup, rng: np.random.Generator) -> None:
        from .kernels import scoring as sc
        from .tilemaps import TiledMaps

        c = self.config
        if setup.lidar is None:
            raise ValueError("grid FastSLAM needs LiDAR scans")
        self.rng = rng
        self.setup = setup
        self.optimiser = OPTIMISERS.create(c.optimiser, **c.optimiser_params)
        self.optimiser.check(c.particles)
        spec = setup.map_spec
        if c.resolution > 0 and c.resolution != spec.resolution:
            from .types import MapSpec

            shape = (int(math.ceil(spec.height / c.resolution)), int(math.ceil(spec.width / c.resolution)))
            spec = MapSpec(c.resolution, spec.origin, shape)
        self.spec = spec
        res = spec.resolution
        lid = setup.lidar
        self.max_range = float(lid.max_range)
        self.min_range = float(lid.min_range)
        rec = setup.recorded
        self.linear_update = float(c.linear_update) if c.linear_update >= 0 else (REAL_LINEAR_UPDATE if rec else 0.0)
        self.angular_update = float(c.angular_update) if c.angular_update >= 0 else (REAL_ANGULAR_UPDATE if rec else 0.0)
        usable = float(c.usable_range) if c.usable_range >= 0 else (REAL_USABLE_RANGE if rec else 0.0)
        self.usable_range = min(usable, self.max_range) if usable > 0 else self.max_range
        def beams(ang):  # what the kernels take of a geometry: cosines, sines, the scored beams
            B = len(ang)
            bidx = np.unique(np.linspace(0, B - 1, min(c.max_beams, B)).round().astype(np.int64))
            return np.cos(ang), np.sin(ang), bidx, bidx[:: max(1, c.match_coarse_skip)].copy()

        self.geometry = BeamGeometry(beams)
        self.setup_angles = lid.angles
        self.ca, self.sa, self.bidx, self.coarse_bidx = self.geometry.get(lid.angles)
        match_window = c.match_window if c.match_window >= 0 else (REAL_MATCH_WINDOW if rec else 0)
        sigma = c.sigma if c.sigma > 0 else max(lid.range_sigma, res, REAL_SIGMA if rec else 0.0)
        self.free_prob = float(c.free_prob) if c.free_prob > 0 else (REAL_FREE_PROB if rec else SIM_FREE_PROB)
        window = c.window if c.window > 0 else int(min(4, max(1, math.ceil(sigma / res - 1e-9))))
        mp = np.zeros(sc.N_PARAMS)
        mp[sc.OX], mp[sc.OY] = spec.origin
        mp[sc.RES] = res
        mp[sc.ROWS], mp[sc.COLS] = spec.shape
        mp[sc.MAXR] = min(self.max_range, self.usable_range + 1e-9) if usable > 0 else self.max_range
        mp[sc.MINR] = self.min_range
        mp[sc.SIGMA] = sigma
        mp[sc.ZHIT], mp[sc.ZRAND] = c.z_hit, c.z_rand
        mp[sc.WIN] = window
        mp[sc.MODEL] = sc.MODEL_BEAM if c.model == "beam" else sc.MODEL_FIELD
        mp[sc.ZSHORT], mp[sc.LSHORT] = c.z_short, c.lambda_short
        mp[sc.GAIN] = c.gain
        mp[sc.SUBCELL] = 1.0 if c.subcell else 0.0
        # the free-side test needs end points that land in the surface's own cell: a noisy sensor
        # (sigma of a cell or more) spreads them through thick walls, where it would reject most. A
        # recorded map's walls are blurred over two or three cells by the registration errors of the
        # scans that built it (why its sigma is 0.15 m): there the test admits only the first layer
        # and a forward-looking scan matches short. Off on recorded data: Intel seeds 0-11 mean
        # 0.0295 m against 0.0315 with it (11 of 12 better), ACES 0.0453 against 0.0457, for a fifth
        # less CPU (docs/real-data.md#the-free-side-test)
        precise = lid.range_sigma < res
        front = c.front_check if c.front_check >= 0 else int(precise and not rec)
        mp[sc.FRONT] = 1.0 if front else 0.0
        # with a precise sensor the likelihood is sharper than the proposal samples' spacing, so
        # the Gaussian fitted to them measures the spacing: keep the matched pose (GMapping), and
        # temper the weight of 90 beams whose errors are correlated (one wall, one map error)
        self.at_mode = c.proposal_draw == "mode" or (c.proposal_draw == "auto" and precise)
        # at the mode the samples only estimate the weight (the Monte Carlo p(z | x_{t-1}, u)); a
        # draw needs enough of them to fit a 3-d mean and covariance
        self.proposal_samples = (int(c.proposal_samples) if c.proposal_samples > 0
                                 else (MODE_PROPOSAL_SAMPLES if self.at_mode else DRAW_PROPOSAL_SAMPLES))
        self.weight_gain = float(c.weight_gain) if c.weight_gain >= 0 else (PRECISE_WEIGHT_GAIN if precise else 1.0)
        # a precise sensor's likelihood dominates the motion prior wherever the scan constrains the
        # pose, and the matcher must be free to jump to an old map at a loop (GMapping's likelihood
        # mode); a noisy sensor's likelihood has flat ridges (a corridor seen by 20 beams), along
        # which the likelihood's mode wanders: there the motion prior picks the point (MAP)
        self.match_prior = float(c.match_prior) if c.match_prior >= 0 else (0.0 if precise else NOISY_MATCH_PRIOR)
        self.mp = mp
        self.blind_ratio = (float(c.blind_ratio) if c.blind_ratio >= 0
                            else (BLIND_RATIO if self.match_prior == 0 else 0.0))
        self.blind_sigma = sigma
        # the matcher's levels: the coarse ones widen the window and sigma (up to match_window
        # cells at the first level, halving per level), the last one is the measurement model
        L = max(1, c.match_levels)
        self.level_mp = np.tile(mp, (L, 1))
        for lvl in range(L - 1):
            wl = max(window, min(sc.MAX_WINDOW, int(match_window) >> lvl))
            self.level_mp[lvl, sc.WIN] = wl
            self.level_mp[lvl, sc.SIGMA] = sigma * wl / window
        # the loop hypothesis: the first level's model, widened to loop_window cells, counting old cells only
        loop_window = max(0, c.loop_window)
        self.loop_age = float(c.loop_age) if c.loop_age > 0 else LOOP_AGE_RANGES * self.usable_range
        self.loop_mp = mp.copy()
        self.loop_mp[sc.WIN] = 0.0
        self.loop_window = int(loop_window)
        if self.loop_window > 0:
            self.loop_mp[sc.SIGMA] = sigma * max(self.loop_window, window) / window
        self.loop_reach = float(c.loop_reach) if c.loop_reach >= 0 else (REAL_LOOP_REACH if rec or precise else 0.0)
        span = float(np.ptp(lid.angles)) if len(lid.angles) > 1 else 0.0
        self.loop_recent = bool(c.loop_recent) if c.loop_recent >= 0 else span > math.radians(LOOP_BEHIND_FOV)
        self.loop_counts = None  # the last loop search's counts (set by _loop_search once it counts poses)
        self.loop_off = self.loop_mp.copy()
        self.loop_off[sc.WIN] = 0.0
        self.travel = 0.0  # odometry path length so far (m): the stamp of the cells a scan hits first
        ps = np.array(c.proposal_sigma, float)
        if len(ps) != 3:
            raise ValueError("proposal_sigma needs 3 numbers (x, y, theta)")
        ps[:2] = np.where(ps[:2] > 0, ps[:2], 0.5 * res)
        ps[2] = ps[2] if ps[2] > 0 else 0.01
        self.prop_sigma = ps
        # the Laplace proposal reads the matcher's last stencil: its steps are the last level's.
        # Where the new pose is drawn (a noisy sensor) it replaced 20 samples: the paper's sensor,
        # scene_1-3 x seeds 0-4, 30 particles, mean ATE 0.54 / 3.39 / 1.22 -> 0.32 / 0.93 / 0.39 m
        # for 29 % less CPU. At the mode (a precise sensor) the samples only weigh the matched pose,
        # and the Laplace weight was no better on Intel and ACES (docs/reproducibility.md).
        # The beam model's ray-cast ranges move in whole cells, so its stencil's differences
        # measure cell edges, not curvature: it keeps the samples
        auto = not self.at_mode and c.model == "field"
        self.track = 1.0 if (c.proposal_fit == "laplace" or (c.proposal_fit == "auto" and auto)) else 0.0
        last = 0.5 ** (max(1, c.match_levels) - 1)
        self.stencil_steps = np.array([c.match_step_xy * last, c.match_step_xy * last, c.match_step_theta * last])
        x0, y0, x1, y1 = spec.bounds
        eps = 1e-6
        self.lo = np.array([x0 + eps, y0 + eps, -math.pi])
        self.hi = np.array([x1 - eps, y1 - eps, math.pi])
        self.alphas = np.array(c.motion_alphas if len(c.motion_alphas) else setup.motion_alphas, float)
        if self.alphas.shape != (4,) or (self.alphas < 0).any():
            raise ValueError("motion_alphas needs 4 non-negative numbers (a1, a2, a3, a4)")
        N = c.particles
        self.maps = TiledMaps(spec, N, _logodds(self.free_prob), _logodds(c.occupy_prob))
        self.poses = np.tile(np.asarray(setup.initial_pose, float), (N, 1))
        self.logw = np.zeros(N)
        self.last_odom = None
        self.since_update = np.zeros(2)
        self.anchor_poses = self.poses.copy()  # the particles' poses at the last filter update
        self.anchor_odom = None  # the odometry reading at the last filter update
        self.hist_poses: list[np.ndarray] = []
        self.hist_parent: list[np.ndarray] = []
        self.hist_odom: list[np.ndarray] = []
        self.hist_updated: list[bool] = []
        self.best = 0
        self.steps = 0
        self.updates = 0
        self.diagnostics = {}

    def kernels(self) -> frozenset:
        """What ``step`` and ``map`` can reach with this configuration and sensor (``reset``): the
        proposal of ``proposal_fit``, the blind fusion only when it is on, the fitness and the
        optimiser's own kernels only with an optimiser. (The loop search's kernels are not in the
        listed signatures: its first use compiles them, as before.)"""
        c = self.config
        out = {"motion.sample_motion", "resample.low_variance", "tilemap.mark_cow", "tilemap._plan_cow",
               "tilemap._copy_tiles", "tilemap.integrate_scans", "tilemap.resample_tables", "tilemap.dense_of",
               "scoring.laplace_proposal" if self.track else "scoring.gaussian_proposal"}
        if c.match:
            out.add("scoring.scan_match")
            if self.blind_ratio > 0:
                out |= {"degeneracy.scan_information", "degeneracy.blind_fuse"}
        if c.optimiser != "none":
            out.add("scoring.score_poses")
            own = set(getattr(self.optimiser, "kernels", ()))
            fused = _MapFitness.FUSED.get(getattr(self.optimiser, "fused_step", None))
            if fused:  # the optimiser's iterations run in this fitness's kernel
                own = (own - set(getattr(self.optimiser, "fused_replaces", ()))) | {fused}
            out |= own
        return frozenset(out)

    # ------------------------------------------------------------------ helpers
    def _fitness(self, ranges):
        return _MapFitness(self.maps, ranges, self.ca, self.sa, self.bidx, self.mp, self.config.fitness == "sum")

    def _mapped(self, ranges):
        """The ranges the map integrates: a no-return beam (at or above the maximum range, or below
        the minimum) is never a wall; with ``no_return="free"`` it is free space up to the usable
        range (the sensor saw nothing that near), with ``"skip"`` it adds nothing (GMapping)."""
        if self.config.no_return == "free":
            return ranges
        return np.where(ranges >= self.max_range, -1.0, ranges)  # below min_range: skipped by the kernels

    def _record(self, parent, updated: bool = True):
        self.hist_poses.append(self.poses.copy())
        self.hist_parent.append(parent)
        self.hist_odom.append(self.last_odom.copy())
        self.hist_updated.append(updated)

    def _loop_search(self, matched, ranges, oldest, prev, o0, o1):
        """The correlative loop search (``kernels.loopsearch``) for the best particle: when its plain
        match explains few beams by old cells, search shifts up to ``loop_reach`` and turns up to
        ``loop_turn`` of the scan over the old cells. When one pose explains ``loop_accept`` of the
        beams, ``loop_gain`` more than the plain match, and no pose elsewhere comes within
        ``loop_unique`` of it, move every particle's match by the same rigid correction (the
        particles share the old map and sit close together) and match each again, to its old cells
        only (the map it made since is the drifted one): returns (matched poses, matched-beam
        fractions), or None."""
        from .kernels import loopsearch as ls
        from .kernels import scoring as sc

        c = self.config
        self.loop_counts = None  # (old hits at the plain match, beams, beams judged, best count, best elsewhere: exact where it can spoil the best's uniqueness)
        mp = self.mp
        res = mp[sc.RES]
        rows, cols = int(mp[sc.ROWS]), int(mp[sc.COLS])
        ox, oy = mp[sc.OX], mp[sc.OY]
        b = self.best
        x, y, th = matched[b]
        hit = c.loop_hit / res
        pool, table = self.maps.pool, self.maps.table
        n0, v = ls.old_fraction(pool, table, b, x, y, th, ranges, self.ca, self.sa, self.bidx, ox, oy, res, rows, cols,
                                mp[sc.MAXR], mp[sc.MINR], hit, oldest)
        full = v  # uniqueness is judged on every beam: the discount must not make a weak peak unique
        if self.loop_recent and v > 0:
            # a scanner that sees behind it always sees the path it has just driven, which no old
            # cell explains: judge the search on the beams the old map can speak to
            m = ls.recent_only(pool, table, b, x, y, th, ranges, self.ca, self.sa, self.bidx, ox, oy, res, rows, cols,
                               mp[sc.MAXR], mp[sc.MINR], hit, oldest)
            v = max(v - m, (v + 1) // 2)
        if v == 0 or n0 >= (c.loop_accept - c.loop_gain) * v:
            return None
        reach = int(math.ceil(self.loop_reach / res))
        step = c.loop_hit / self.usable_range  # a turn that moves the farthest end point by one hit radius
        turns = int(math.ceil(math.radians(c.loop_turn) / step))
        need = max(c.loop_accept * v, n0 + c.loop_gain * v)
        # branch and bound, one level: a search at every third shift and turn, on the old cells
        # dilated by a bound's margin, bounds every fine count; most updates away from a loop (a
        # new corridor) stop there
        K = 3
        far_turn = mp[sc.MAXR] * step / res
        grow = ls.coarse_radius(hit, far_turn)
        half = int(math.ceil(self.usable_range / res)) + reach + 2
        big = half + grow + K
        pi, pj = int(math.floor((y - oy) / res)), int(math.floor((x - ox) / res))
        old = ls.old_mask(pool, table, b, pi - big, pj - big, 2 * big + 1, 2 * big + 1, rows, cols, oldest)
        if not old.any():
            return None
        coarse = ls.dilate_square(old, grow)
        bound = ls.correlate(coarse, pi - big, pj - big, ox, oy, res, x, y, th, ranges, self.ca, self.sa, self.bidx,
                             mp[sc.MAXR], mp[sc.MINR], -(-reach // K), K, K * step, -(-turns // K))
        if bound.max() < need:
            return None
        m = big - half
        old = np.ascontiguousarray(old[m:-m, m:-m])
        i0, j0 = pi - half, pj - half
        near = ls.dilate_disk(old, hit)
        # the fine counts where the bound says a pose can still be accepted or can still spoil the
        # best one's uniqueness (correlate_bounded: the same decision as the full search)
        floor = need - c.loop_unique * full
        counts = ls.correlate_bounded(near, i0, j0, ox, oy, res, x, y, th, ranges, self.ca, self.sa, self.bidx,
                                      mp[sc.MAXR], mp[sc.MINR], reach, step, turns, bound, K, floor)
        top = counts.max()
        # the hit mask makes the peak a plateau a hit radius wide: take its pose nearest its centroid
        plateau = np.argwhere(counts == top)
        a, ti, tj = plateau[np.argmin(((plateau - plateau.mean(axis=0)) ** 2).sum(axis=1))]
        best2d = counts.max(axis=0)
        ii, jj = np.mgrid[0:2 * reach + 1, 0:2 * reach + 1]
        elsewhere = (ii - ti) ** 2 + (jj - tj) ** 2 > (4 * hit) ** 2
        second = int(best2d[elsewhere].max()) if elsewhere.any() else 0
        self.loop_counts = (int(n0), int(full), int(v), int(top), second)
        if top - second < c.loop_unique * full:
            return None
        if top < c.loop_accept * v or top - n0 < c.loop_gain * v:
            return None
        dth = (a - turns) * step
        dx, dy = (tj - reach) * res, (ti - reach) * res
        cs, sn = math.cos(dth), math.sin(dth)
        rel = matched[:, :2] - matched[b, :2]
        out = matched.copy()
        out[:, 0] = x + dx + cs * rel[:, 0] - sn * rel[:, 1]
        out[:, 1] = y + dy + sn * rel[:, 0] + cs * rel[:, 1]
        out[:, 2] = (matched[:, 2] + dth + math.pi) % (2 * math.pi) - math.pi
        out[:, 0] = np.clip(out[:, 0], self.lo[0], self.hi[0])
        out[:, 1] = np.clip(out[:, 1], self.lo[1], self.hi[1])
        level_old = self.level_mp.copy()
        level_old[:, sc.OLDEST] = oldest
        stencil, known = self._stencil_arrays(len(out))
        m, _, frac = sc.scan_match(pool, table, np.ascontiguousarray(out), ranges, self.ca, self.sa, self.bidx,
                                   self.coarse_bidx, level_old, c.match_step_xy, c.match_step_theta, c.match_levels,
                                   c.match_iterations, self.lo, self.hi, prev, o0, o1, self.alphas, self.match_prior,
                                   self.loop_off, 0, 1.0, 1.0, self.track, stencil, known)
        # the stencil was scored against the old cells only: the proposal scores its pose in the whole map
        known[:] = 0.0
        return m, frac, stencil, known

    def _stencil_arrays(self, n):
        """(stencil, known) for ``scan_match``: (n, 7) with the Laplace proposal, else one dummy row."""
        rows = n if self.track else 1
        return np.zeros((rows, 7)), np.zeros((rows, 7))

    # ------------------------------------------------------------------ step
    def step(self, frame: Frame) -> np.ndarray:
        from .kernels import scoring as sc
        from .kernels.motion import sample_motion

        c = self.config
        N = c.particles
        ranges = np.ascontiguousarray(frame.ranges, dtype=float)
        # a scanner that changes geometry: this scan's own angles (an identity look-up otherwise)
        self.ca, self.sa, self.bidx, self.coarse_bidx = self.geometry.get(
            self.setup_angles if frame.angles is None else frame.angles)
        if len(ranges) != len(self.ca):
            raise ValueError(f"frame {frame.index}: {len(ranges)} ranges for {len(self.ca)} beam angles")
        odom = np.asarray(frame.odom, float)
        self.steps += 1
        if self.last_odom is None:  # first frame: every particle gets the same first scan, shared
            self.last_odom = odom.copy()
            self.anchor_odom = odom.copy()
            self.maps.integrate(self.poses[:1], self._mapped(ranges), self.ca, self.sa, self.max_range, self.usable_range,
                                self.min_range, particles=np.array([0]))
            self.maps.resample(np.zeros(N, dtype=np.int64))
            self._record(np.arange(N))
            self.diagnostics = {"ess": float(N), "ess_frac": 1.0, "distinct": N, "resampled": False, "updated": True}
            return self.poses[0].copy()

        o0, o1 = self.last_odom, odom
        self.last_odom = odom.copy()
        d = o1 - o0
        self.travel += math.hypot(d[0], d[1])
        self.since_update += (math.hypot(d[0], d[1]), abs(math.remainder(d[2], 2 * math.pi)))
        if self.since_update[0] < self.linear_update and self.since_update[1] < self.angular_update:
            # between updates the particles follow the odometry (no noise): the noise of the whole
            # increment since the last update is drawn once, at the next update
            self.poses = sample_motion(self.anchor_poses, self.anchor_odom, o1, self.alphas, np.zeros((N, 3)))
            self._record(np.arange(N), updated=False)
            self.diagnostics = {"updated": False}
            return self.poses[self.best].copy()
        self.since_update[:] = 0
        self.updates += 1
        diag = {"updated": True}
        rng = self.rng
        # the motion model spans the whole odometry increment since the last update, so its noise
        # (and the proposal's motion prior) is that of the distance really travelled
        prev = self.anchor_poses
        o0 = self.anchor_odom
        t0 = time.perf_counter()
        pred = sample_motion(prev, o0, o1, self.alphas, rng.standard_normal((N, 3)))
        moved = pred
        if c.optimiser != "none":
            moved, dlogw, od = optimiser_move(self.optimiser, pred, self._fitness(ranges), self.lo, self.hi, rng,
                                              c.correct_weights, prev, o0, o1, self.alphas)
            diag.update(od)
            if dlogw is not None:
                self.logw += dlogw
        maps = self.maps
        if c.match:
            oldest = self.travel - self.loop_age
            self.loop_mp[sc.WIN] = self.loop_window if oldest > 0 else 0
            self.loop_mp[sc.OLDEST] = oldest
            stencil, known = self._stencil_arrays(N)
            matched, _, frac = sc.scan_match(maps.pool, maps.table, moved, ranges, self.ca, self.sa, self.bidx,
                                             self.coarse_bidx, self.level_mp,
                                             c.match_step_xy, c.match_step_theta, c.match_levels, c.match_iterations,
                                             self.lo, self.hi, prev, o0, o1, self.alphas, self.match_prior,
                                             self.loop_mp, c.loop_iterations, c.loop_min_fraction, c.loop_ratio,
                                             self.track, stencil, known)
            if self.loop_reach > 0 and oldest > 0:
                closed = self._loop_search(matched, ranges, oldest, prev, o0, o1)
                if closed is not None:
                    matched, frac, stencil, known = closed
                    diag["loop_closed"] = True
            ok = frac >= c.match_min_fraction
            if self.blind_ratio > 0 and not diag.get("loop_closed"):
                from .kernels import degeneracy as dg

                # along what the scan leaves blind, the motion model's sample (not the matcher's
                # stopping point, not the optimiser's move: the likelihood is flat there)
                H, _ = dg.scan_information(ranges, self.ca, self.sa, self.bidx, self.mp[sc.MAXR], self.min_range,
                                           BLIND_HALF, BLIND_GATE, self.blind_sigma)
                fused, mu = dg.blind_fuse(matched, pred, H, o0, o1, self.alphas, self.blind_ratio, self.lo, self.hi)
                fused = np.where(ok[:, None], fused, matched)
                if self.track:  # a pose the fusion moved has no stencil yet
                    known[(fused != matched).any(axis=1)] = 0.0
                matched = fused
                diag["blind"] = float(np.mean(mu < self.blind_ratio))
        else:
            matched, ok = moved, np.zeros(N, dtype=np.bool_)
            stencil, known = self._stencil_arrays(N)
        if self.track:
            z_new = rng.standard_normal((N, 3))
            new, dlogw, _ = sc.laplace_proposal(maps.pool, maps.table, prev, matched, ok, moved, stencil, known,
                                                self.stencil_steps, z_new, ranges, self.ca, self.sa, self.bidx,
                                                self.mp, o0, o1, self.alphas, self.lo, self.hi, self.at_mode)
        else:
            z_samp = rng.standard_normal((N, self.proposal_samples, 3))
            z_new = rng.standard_normal((N, 3))
            new, dlogw, _ = sc.gaussian_proposal(maps.pool, maps.table, prev, matched, ok, moved, z_samp, z_new,
                                                 self.prop_sigma, ranges, self.ca, self.sa, self.bidx, self.mp,
                                                 o0, o1, self.alphas, self.lo, self.hi, self.at_mode)
        self.logw += self.weight_gain * dlogw
        wu = weigh_and_resample(self.logw, c.resample_threshold, rng)
        w, ess = wu.w, wu.ess
        estimate = new[wu.best].copy()
        maps.integrate(new, self._mapped(ranges), self.ca, self.sa, self.max_range, self.usable_range, self.min_range,
                       stamp=self.travel)
        mean = w @ new[:, :2]
        spread = float(np.sqrt(np.sum(w * np.sum((new[:, :2] - mean) ** 2, axis=1))))
        resampled = wu.idx is not None
        if resampled:
            maps.resample(wu.idx)
            new = new[wu.idx]
        self.logw = wu.logw
        distinct = wu.distinct
        self.poses = np.ascontiguousarray(new)
        self.anchor_poses = self.poses.copy()
        self.anchor_odom = o1.copy()
        self.best = wu.best_after
        self._record(wu.parent)
        diag.update(ess=ess, ess_frac=ess / N, distinct=distinct, resampled=bool(resampled), spread=spread,
                    match_ok=float(np.mean(ok)), map_tiles=maps.tiles_in_use, map_bytes=maps.bytes_in_use,
                    t_filter=time.perf_counter() - t0)
        self.diagnostics = diag
        return estimate

    # ------------------------------------------------------------------ results
    def trajectory(self) -> np.ndarray:
        """The best particle's ancestral path (T, 3); with gated updates and ``bend``, the frames
        between two updates follow the odometry bent to meet both (``base.bend_between_updates``)."""
        path = ancestral_path(self.hist_poses, self.hist_parent, self.best)
        if self.config.bend and not all(self.hist_updated):
            path = bend_between_updates(path, np.array(self.hist_odom), np.array(self.hist_updated),
                                        max(self.linear_update, 1e-9), max(self.angular_update, 1e-9))
        return path

    def covariance(self) -> np.ndarray | None:
        """The weighted covariance (3, 3) of the particles' poses about the estimate (the best
        particle), headings wrapped: the spread a consistent filter's error should match (NEES)."""
        if not self.diagnostics.get("updated"):
            return None
        w = np.exp(self.logw - self.logw.max())
        w /= w.sum()
        d = self.poses - self.poses[self.best]
        d[:, 2] = (d[:, 2] + math.pi) % (2 * math.pi) - math.pi
        return (d * w[:, None]).T @ d + np.eye(3) * 1e-10

    def map(self) -> MapEstimate:
        return MapEstimate(prob=self.maps.probability(self.best), spec=self.spec)

    def summary(self) -> dict:
        return {**super().summary(), "map_bytes": int(self.maps.bytes_in_use)}


ESTIMATORS.add("fastslam-pso", GridFastSLAM, "grid FastSLAM with the paper's PSO move (w=0.5, c1=c2=1.5, 10 iterations) before the update", optimiser="pso")
ESTIMATORS.add("fastslam-de", GridFastSLAM, "grid FastSLAM with a DE/rand/1/bin move (F=0.5, CR=0.9, 10 iterations) before the update", optimiser="de")
ESTIMATORS.add("fastslam-pso-cw", GridFastSLAM, "grid FastSLAM with the paper's PSO move and the weights corrected for it "
               "(p(moved | prev, u) / p(predicted | prev, u)): a consistent version of the paper's move",
               optimiser="pso", correct_weights=True)
