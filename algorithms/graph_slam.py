"""Pose-graph SLAM (Cartographer / Karto style) on the harness's own kernels, gtsam for the back end.

Front end. A node is added on travel, as the filter gates its updates (0.5 m or 0.25 rad of
odometry on recorded data, every frame in simulation). The node's scan is matched, from the
odometry's prediction, by the filter's hill-climbing matcher (``kernels.scoring.scan_match``,
likelihood field, the same levels and model parameters) to a local submap: the older of the two
active submaps, each built from ``submap_nodes`` consecutive nodes and overlapping by half
(Cartographer's scheme), so the map a scan is matched to always holds the last few keyframes.
Submaps are slots of one copy-on-write tile store (``TiledMaps``): a submap costs tiles only where
its scans fell. The match gives a ``BetweenFactorPose2`` from the previous node whose information
is the curvature (numerical Hessian) of the match's negative log-likelihood at the matched pose,
tempered (``match_info``) since neighbouring beams' errors are not independent; an odometry factor
(noise from the motion model) sits beside it, so a direction the scan leaves free (a corridor) is
held by the odometry.

Loop closure. Each node's scan is searched against the finished submaps whose centre lies within
their radius plus a search reach that grows with the odometry travel since the submap was built
(``loop_reach`` + ``loop_growth`` x travel, at most ``loop_reach_max``): the correlative search of
``kernels.loopsearch`` (hit counts over every shift and turn, one branch-and-bound level), then
the matcher in that submap. A match is accepted when it explains ``loop_accept`` of the beams by
the submap's cells and no pose elsewhere comes within ``loop_unique`` of it; it enters the graph
as a factor from the submap's first node under a robust noise model (Huber or Cauchy), so one
false loop cannot break the map.

Back end. gtsam's iSAM2, updated at every node (extra ``loop_updates`` relinearising updates after
an accepted loop), or Levenberg-Marquardt over the whole graph at each accepted loop. Its time is
reported apart (``t_backend``) as are the iterations (``backend_iterations``).

Final pass (``finish``, on for a precise sensor). At the end of the data every node's scan is
matched again, from its optimised pose, in the ``final_submaps`` nearest submaps that do not hold
it; each match that stays within the gates and explains ``loop_accept`` of the beams becomes a
constraint from that submap's first node under the loop factors' robust kernel, and
Levenberg-Marquardt optimises the whole graph once more (Cartographer's final optimisation over
the node-to-submap constraints it searches in the background). Its time is counted in the run's.

Submap frames. A submap's grid is drawn in the frame its first node had when it was started; once
the graph moves that node, the submap moves with it: a pose p is looked up in submap s at
``build(s) (+) est(anchor)^-1 (+) p``.

Output: the optimised nodes, the frames between them following the odometry bent to meet both
ends (``base.bend_between_updates``), the map rebuilt from the optimised nodes, the pose graph as
a g2o file.
"""
from __future__ import annotations

import math
import os
import tempfile
import time
from dataclasses import dataclass

import numpy as np

from .base import Estimator, MapEstimate, bend_between_updates
from .grid_fastslam import (NOISY_MATCH_PRIOR, REAL_ANGULAR_UPDATE, REAL_FREE_PROB, REAL_LINEAR_UPDATE,
                            REAL_MATCH_WINDOW, REAL_SIGMA, REAL_USABLE_RANGE, SIM_FREE_PROB, _logodds)
from .registry import ESTIMATORS
from .types import BeamGeometry, Frame, Setup, se2_between, se2_compose, wrap_angle


class _Lazy:
    """A module imported on first use: importing this file, to list the estimator or check its
    parameters, loads no numba kernels (they compile or load from the cache at reset)."""

    def __init__(self, name):
        self._name, self._mod = name, None

    def __getattr__(self, attr):
        if self._mod is None:
            import importlib

            self._mod = importlib.import_module(self._name)
        return getattr(self._mod, attr)


sc = _Lazy("algorithms.kernels.scoring")
_motion = _Lazy("algorithms.kernels.motion")
_tilemaps = _Lazy("algorithms.tilemaps")

REAL_ODOM_WEIGHT = 0.1  # without submap factors: Intel 0.048 m, ACES 0.047 m (docs/graph-slam.md)
# a precise sensor (range sigma under a cell: every recorded log, the 360-beam lidar-2d): a node's match
# is a factor from the first node of its submap (Cartographer's node-to-submap constraint) and the
# odometry its own factor, at the motion model's information as it is (weight 1). Recorded: over
# weights 0.7 to 1.4 Intel read 0.0318-0.0419 m and ACES 0.0389-0.0440 m, every one better on both
# logs than one factor per node (0.0428 / 0.0462 on the same machine); 0.5 broke ACES (0.267 m), 2
# read 0.0451 / 0.0496. Simulated lidar-2d (the noise suite's 70 runs, with the final pass): lower ATE
# than one factor per node in 52 of 70, scene_2 mean 0.85 -> 0.28 m. The paper's noisy 20-beam sensor
# keeps one factor per node (seed 0: scene_1 0.40 -> 0.72 m, scene_2 3.99 -> 6.10 m with them).
# docs/graph-slam.md#node-to-submap-factors
PRECISE_SUBMAP_FACTORS = True
ODOM_WEIGHT_SUBMAP = 1.0
SIM_ODOM_WEIGHT = 10.0  # scene_2 lidar-2d ATE 0.29 m against 2.28 m with 0.1; scene_1 reference 0.40 against 0.47
# the loop factors' Cauchy parameter (whitened units). Recorded data: 3, as in simulation. A real
# scan's beam errors are correlated, so a loop's Hessian overstates its certainty and a true loop
# reads many sigmas off a drifted chain. With k = 1 Cauchy then gives the true loops of a long
# corridor next to no weight, their corrections never shrink, and whether the chain comes back
# turns on the last digits: ACES read 0.040 or 0.101 m by the processor, and over 0.08 m in 5 of 10
# runs with harmless settings changed (iSAM2 updates, the confirmation's tolerance, the hit radius,
# the reach), Intel 0.080 m in one of 10; with 3, ACES 0.040-0.044 m in all 10 and Intel
# 0.026-0.028 m in 8 (scripts/perturbation_spread.py, docs/graph-slam.md#a-knife-edge-on-aces). Before the loop confirmation and the final pass, k = 3
# was Intel's knife edge instead (0.285 m on gtsam 4.3.0: a few dozen false loops held the graph).
# Simulation: 3 (1 rejected true loops on scene_1 with the paper's sensor: end error 1.21 m against 0.41 m)
REAL_ROBUST_K = 3.0
# recorded data: a loop enters the graph once a loop to the same submap from one of the next 3 nodes
# (about 1.5 m of travel) implies the same correction (0.1 m, 2 deg): it removed three quarters of
# Intel's gross false loops (whitened residual over 30: 32 -> 8), Intel 0.0373 / ACES 0.0448 m on
# gtsam 4.3.0 (docs/graph-slam.md). Simulation: off (every accepted match enters, as before)
REAL_LOOP_CONFIRM = 3
SIM_ROBUST_K = 3.0
# a precise sensor: at the end of the data (``finish``) every node is matched again in the nearest
# submaps it is not part of, from its optimised pose, and the graph optimised once more with those
# constraints (Cartographer's final optimisation over node-to-submap constraints): Intel 0.0321 ->
# 0.0269 m, ACES 0.0435 -> 0.0399 m; the noise suite's lidar-2d runs better in 62 of 70. The paper's
# 20-beam sensor: no better (32 of 70, p = 0.11), so off (docs/graph-slam.md#the-final-pass)
PRECISE_FINAL_PASS = True
_FAR_STAMP = 1e30  # "every cell of the submap counts" for the loop-search kernels' age test


class GraphSLAMError(ValueError):
    """A setup the pose graph cannot run on."""


def _gtsam():
    try:
        import gtsam
    except ImportError as e:  # an install dependency; say what to do if it is missing
        raise GraphSLAMError("graph-slam needs gtsam (pip install gtsam)") from e
    return gtsam


@dataclass
class _Submap:
    slot: int  # the slot in the tile store
    anchor: int  # its first node
    build: np.ndarray  # the anchor's pose when the submap was started: the grid's frame
    nodes: int = 0
    travel_end: float = 0.0  # odometry travel at its last node
    centre_local: np.ndarray = None  # mean of its nodes' positions, in the build frame
    radius: float = 0.0  # farthest node from the centre (m)
    finished: bool = False
    masks: tuple | None = None  # the loop search's masks, made when first searched (finished submaps do not change)


@ESTIMATORS.register("graph-slam", "pose-graph SLAM: scan-to-submap matching, correlative loop closure, robust factors, gtsam iSAM2")
class GraphSLAM(Estimator):
    needs = frozenset({"scan", "odometry"})

    @classmethod
    def relative_cost(cls, params, beams):
        """8 + the scored beams (the paper's and the noise suite: 2.9 ms a frame on 20 beams, 8.6 ms on
        360 scored as 90, against 0.1 ms for one FastSLAM particle on 20)."""
        return 8.0 + min(float(beams), float(params.get("max_beams", 90)))

    @dataclass
    class Config:
        linear_update: float = -1.0  # m of travel between nodes; -1: 0.5 on recorded data, 0 (every frame) in simulation
        angular_update: float = -1.0  # rad of turn between nodes; -1: 0.25 on recorded data, 0 in simulation
        submap_nodes: int = -1  # nodes per submap (a new one starts every half of it); -1: 20 on recorded data (docs/graph-slam.md: Intel 0.048 m, ACES 0.047 m; with 10: ACES 0.42 m), 40 in simulation
        max_beams: int = 90  # beams scored by the matcher and the loop search (the maps use all)
        front_check: int = -1  # as the filter's: match a beam only to cells seen from the free side; -1: when the range sigma is under a cell (Intel 0.0344 m with 0, docs/real-data.md#the-free-side-test)
        sigma: float = 0.0  # likelihood std (m); 0: max(range sigma, cell), and on recorded data at least 0.15 m
        usable_range: float = -1.0  # -1: 15 m on recorded data, else the sensor's
        free_prob: float = -1.0  # inverse sensor model; -1: as the filter (0.44 recorded, 0.35 simulated)
        occupy_prob: float = 0.9
        match_window: int = -1  # first matching level's window (cells); -1: 4 on recorded data, 0 in simulation
        match_levels: int = 4
        match_iterations: int = 5
        match_step_xy: float = 0.1
        match_step_theta: float = 0.05
        match_prior: float = -1.0  # as the filter's: -1: 0 (likelihood's mode) for a precise sensor, 0.5 x log-likelihood + motion prior for a noisy one
        match_min_fraction: float = 0.3  # a match explaining fewer beams is not a factor (odometry only)
        match_info: float = 1.0  # factor on the match's Hessian (beams' errors are correlated: < 1 tempers it)
        odom_weight: float = -1.0  # the odometry's information (its own factor with submap_factors, else added to the match factor), as a multiple of the motion model's; -1: 1 with submap factors; without them 0.1 on recorded data, 10 in simulation (scene_2 lidar-2d ATE 2.28 -> 0.29 m)
        submap_factors: int = -1  # 1: the match is a factor from the first node of the submap it was matched in (Cartographer's node-to-submap constraint) and the odometry its own factor from the previous node; 0: one factor from the previous node (the match's information plus odom_weight of the odometry's); -1: on for a precise sensor (range sigma under a cell: every recorded log, lidar-2d), off for a noisy one (PRECISE_SUBMAP_FACTORS)
        min_std_xy: float = 0.005  # m: floor of a match factor's standard deviation
        min_std_theta: float = 0.002  # rad
        loop: bool = True
        loop_age: float = -1.0  # m of travel since a submap was finished before it is a loop candidate; -1: 2 x submap's travel
        loop_reach: float = 0.3  # m: the correlative search's shift at zero travel since the submap ...
        loop_growth: float = 0.05  # ... growing by this much per metre of travel since ...
        loop_reach_max: float = 2.0  # ... up to this
        loop_turn: float = 10.0  # deg: the search's turns
        loop_hit: float = 0.1  # m: an end point this near a submap cell is explained by it
        loop_accept: float = 0.7  # fraction of the beams the loop pose must explain by the submap
        loop_unique: float = 0.1  # ... beating the best pose elsewhere (over 4 hits away) by this fraction of them
        loop_candidates: int = 2  # submaps searched per node at most (the nearest first)
        loop_blocks: int = 64  # the branch and bound's fine blocks searched per submap at most
        loop_every: int = 1  # search for loops at every k-th node
        loop_confirm: int = -1  # a loop enters the graph only when another to the same submap, found within this many nodes, implies the same correction; -1: 3 on recorded data, 0 (every accepted match enters) in simulation
        loop_confirm_xy: float = 0.1  # m: how far the two corrections may move the node apart ...
        loop_confirm_theta: float = 2.0  # deg: ... and turn it
        robust: str = "cauchy"  # loop factors' kernel: cauchy, huber or none (Huber let a false loop move scene_1's nodes 0.64 m)
        robust_k: float = -1.0  # the kernel's parameter (whitened units); -1: 3 (REAL_ROBUST_K, SIM_ROBUST_K: chosen apart, on different evidence)
        backend: str = "isam2"  # isam2 (incremental) or lm (Levenberg-Marquardt at each accepted loop)
        loop_updates: int = 3  # extra iSAM2 updates after an accepted loop
        final_pass: int = -1  # at the end of the data, match every node again in its nearest other submaps from its optimised pose and optimise once more with those constraints; -1: on for a precise sensor, off for a noisy one (PRECISE_FINAL_PASS)
        final_submaps: int = 8  # the final pass: submaps a node is matched in at most, the nearest first ...
        final_reach: float = 1.0  # ... whose nodes come within this many metres of it (beyond the submap's radius from its centre)
        final_gate_xy: float = 0.3  # m: a final match that moves the node further from its optimised pose is no constraint (the loop search's reach at no travel) ...
        final_gate_theta: float = 10.0  # deg: ... nor one that turns it further (the loop search's turns)
        final_iterations: int = 50  # Levenberg-Marquardt iterations of the final optimisation at most
        bend: bool = True
        motion_alphas: tuple = ()
        odom_min_std_xy: float = 0.01
        odom_min_std_theta: float = 0.005

        def validate(self):
            if self.robust not in ("huber", "cauchy", "none"):
                raise ValueError(f"robust must be 'huber', 'cauchy' or 'none', got {self.robust!r}")
            if self.backend not in ("isam2", "lm"):
                raise ValueError(f"backend must be 'isam2' or 'lm', got {self.backend!r}")
            if self.submap_nodes != -1 and self.submap_nodes < 2:
                raise ValueError(f"submap_nodes must be >= 2 (or -1: from the data kind), got {self.submap_nodes}")
            if not 0 < self.loop_accept <= 1 or not 0 <= self.loop_unique < 1:
                raise ValueError("need 0 < loop_accept <= 1 and 0 <= loop_unique < 1")
            if self.match_info <= 0 or self.loop_candidates < 0 or self.loop_every < 1:
                raise ValueError("need match_info > 0, loop_candidates >= 0 and loop_every >= 1")
            if self.final_submaps < 0 or self.final_reach < 0 or self.final_gate_xy <= 0 or self.final_gate_theta <= 0:
                raise ValueError("need final_submaps >= 0, final_reach >= 0, final_gate_xy > 0 and final_gate_theta > 0")
            if self.final_iterations < 1:
                raise ValueError(f"final_iterations must be >= 1, got {self.final_iterations}")

    # ------------------------------------------------------------------ setup
    def reset(self, setup: Setup, rng: np.random.Generator) -> None:
        gtsam = _gtsam()
        c = self.config
        if setup.lidar is None:
            raise GraphSLAMError("graph-slam needs LiDAR scans")
        self.rng = rng  # the method draws nothing: the same data give the same graph
        self.setup = setup
        spec = setup.map_spec
        self.spec = spec
        res = spec.resolution
        lid = setup.lidar
        rec = setup.recorded
        self.max_range, self.min_range = float(lid.max_range), float(lid.min_range)
        self.linear_update = float(c.linear_update) if c.linear_update >= 0 else (REAL_LINEAR_UPDATE if rec else 0.0)
        self.angular_update = float(c.angular_update) if c.angular_update >= 0 else (REAL_ANGULAR_UPDATE if rec else 0.0)
        usable = float(c.usable_range) if c.usable_range >= 0 else (REAL_USABLE_RANGE if rec else 0.0)
        self.usable_range = min(usable, self.max_range) if usable > 0 else self.max_range
        self.submap_nodes = c.submap_nodes if c.submap_nodes > 0 else (20 if rec else 40)
        # node-to-submap factors for a precise sensor (PRECISE_SUBMAP_FACTORS), the odometry then its
        # own factor at the motion model's information (ODOM_WEIGHT_SUBMAP). Without them, a
        # simulation's motion model is its true odometry noise, and a matched pose slides along a
        # corridor that the Hessian sees as only weakly constrained: there the odometry weighs more
        precise = lid.range_sigma < res
        self.submap_factors = bool(c.submap_factors) if c.submap_factors >= 0 else (PRECISE_SUBMAP_FACTORS and precise)
        if self.submap_factors:
            default_w = ODOM_WEIGHT_SUBMAP
        else:
            default_w = REAL_ODOM_WEIGHT if rec else SIM_ODOM_WEIGHT
        self.odom_weight = float(c.odom_weight) if c.odom_weight >= 0 else default_w
        self.robust_k = float(c.robust_k) if c.robust_k > 0 else (REAL_ROBUST_K if rec else SIM_ROBUST_K)
        self.loop_confirm = int(c.loop_confirm) if c.loop_confirm >= 0 else (REAL_LOOP_CONFIRM if rec else 0)
        self.final_pass = bool(c.final_pass) if c.final_pass >= 0 else (PRECISE_FINAL_PASS and precise)
        def beams(ang):  # what the kernels take of a geometry (a scanner may change it from scan to scan)
            B = len(ang)
            bidx = np.unique(np.linspace(0, B - 1, min(c.max_beams, B)).round().astype(np.int64))
            return np.cos(ang), np.sin(ang), bidx, bidx[::3].copy()

        self.geometry = BeamGeometry(beams)
        self.setup_angles = lid.angles
        self.ca, self.sa, self.bidx, self.coarse_bidx = self.geometry.get(lid.angles)
        sigma = c.sigma if c.sigma > 0 else max(lid.range_sigma, res, REAL_SIGMA if rec else 0.0)
        window = int(min(4, max(1, math.ceil(sigma / res - 1e-9))))
        mp = np.zeros(sc.N_PARAMS)
        mp[sc.OX], mp[sc.OY] = spec.origin
        mp[sc.RES] = res
        mp[sc.ROWS], mp[sc.COLS] = spec.shape
        mp[sc.MAXR] = min(self.max_range, self.usable_range + 1e-9) if usable > 0 else self.max_range
        mp[sc.MINR] = self.min_range
        mp[sc.SIGMA] = sigma
        mp[sc.ZHIT], mp[sc.ZRAND] = 0.95, 0.05
        mp[sc.WIN] = window
        mp[sc.MODEL] = sc.MODEL_FIELD
        mp[sc.GAIN] = 1.0
        mp[sc.SUBCELL] = 1.0
        front = c.front_check if c.front_check >= 0 else int(precise)
        mp[sc.FRONT] = 1.0 if front else 0.0
        self.mp = mp
        match_window = c.match_window if c.match_window >= 0 else (REAL_MATCH_WINDOW if rec else 0)
        L = max(1, c.match_levels)
        self.level_mp = np.tile(mp, (L, 1))
        for lvl in range(L - 1):
            wl = max(window, min(sc.MAX_WINDOW, int(match_window) >> lvl))
            self.level_mp[lvl, sc.WIN] = wl
            self.level_mp[lvl, sc.SIGMA] = sigma * wl / window
        self.loop_off = mp.copy()
        self.loop_off[sc.WIN] = 0.0
        self.match_prior = float(c.match_prior) if c.match_prior >= 0 else (0.0 if precise else NOISY_MATCH_PRIOR)
        self.free_prob = float(c.free_prob) if c.free_prob > 0 else (REAL_FREE_PROB if rec else SIM_FREE_PROB)
        x0, y0, x1, y1 = spec.bounds
        self.lo = np.array([x0 + 1e-6, y0 + 1e-6, -math.pi])
        self.hi = np.array([x1 - 1e-6, y1 - 1e-6, math.pi])
        self.alphas = np.array(c.motion_alphas if len(c.motion_alphas) else setup.motion_alphas, float)
        if self.alphas.shape != (4,) or (self.alphas < 0).any():
            raise GraphSLAMError("motion_alphas needs 4 non-negative numbers (a1, a2, a3, a4)")
        self.maps = _tilemaps.TiledMaps(spec, 1, _logodds(self.free_prob), _logodds(c.occupy_prob))
        self.submaps: list[_Submap] = []
        self.active: list[int] = []  # indices into submaps, oldest first
        # the graph
        self.gtsam = gtsam
        p = gtsam.ISAM2Params()
        p.setRelinearizeThreshold(0.01)
        p.relinearizeSkip = 1
        self.isam = gtsam.ISAM2(p) if c.backend == "isam2" else None
        self.graph = gtsam.NonlinearFactorGraph()  # every factor (the g2o file; the LM back end)
        self.pending = gtsam.NonlinearFactorGraph()  # factors not yet handed to iSAM2
        self.export = gtsam.NonlinearFactorGraph()  # the between factors, Gaussian: the g2o file
        self.pending_values = gtsam.Values()
        self.values = gtsam.Values()  # the current estimate of every node
        self.est = np.zeros((0, 3))  # the same, as an array (N, 3)
        self.node_frame: list[int] = []
        self.node_scan: list[np.ndarray] = []
        self.node_beams: list = []
        self.node_odom: list[np.ndarray] = []
        self.node_travel: list[float] = []
        self.node_front: list[np.ndarray] = []  # each node's pose as the front end gave it (before later loops)
        self.edges: list[tuple] = []  # (i, j, kind) kind: prior, odom, match, loop
        self.loop_factors: list[tuple] = []  # accepted loops: (anchor node, node, relative pose (3,), information (3, 3))
        self.hist_odom: list[np.ndarray] = []
        self.hist_node: list[int] = []  # the node each frame follows
        self.hist_updated: list[bool] = []
        self.last_odom = None
        self.since = np.zeros(2)
        self.travel = 0.0
        self.steps = 0
        self.loops_tried = 0
        self.loops_accepted = 0
        self.loops_unconfirmed = 0  # matches that passed the search but no second loop confirmed
        self.recent_loops: list[list] = []  # [node, anchor, rel, info, correction (dx, dy, dtheta), added]
        self.backend_iterations = 0
        self.t_backend = 0.0
        self.t_frontend = 0.0
        self.final_done = False  # the final pass's solution is the estimate (``finish``)
        self.final_tried = 0
        self.final_constraints = 0
        self.final_iterations = 0
        self.final_added: list = []
        self.t_final = 0.0
        self.diagnostics = {}
        self._map_cache = None

    # ------------------------------------------------------------------ submap frames
    def _to_sub(self, s: _Submap, pose):
        """A global pose (current estimate frame) in submap s's grid frame."""
        return se2_compose(s.build, se2_between(self.est[s.anchor], pose))

    def _from_sub(self, s: _Submap, pose):
        return se2_compose(self.est[s.anchor], se2_between(s.build, pose))

    def _table(self, s: _Submap):
        return self.maps.table[s.slot:s.slot + 1]

    # ------------------------------------------------------------------ matching
    def _match(self, s: _Submap, start_sub, prev_sub, o0, o1):
        """The filter's matcher in submap s from ``start_sub``: (pose, matched-beam fraction)."""
        c = self.config
        ranges = self._ranges
        m, _, frac = sc.scan_match(self.maps.pool, self._table(s), np.ascontiguousarray(start_sub[None, :]), ranges,
                                   self.ca, self.sa, self.bidx, self.coarse_bidx, self.level_mp, c.match_step_xy,
                                   c.match_step_theta, c.match_levels, c.match_iterations, self.lo, self.hi,
                                   np.ascontiguousarray(prev_sub[None, :]), o0, o1, self.alphas, self.match_prior,
                                   self.loop_off, 0, 1.0, 1.0, 0.0, np.zeros((1, 7)), np.zeros((1, 7)))
        return m[0], float(frac[0])

    def _information(self, s: _Submap, pose):
        """The match's information (3, 3) in the node's own frame: ``match_info`` x the Hessian of the
        negative log-likelihood at ``pose`` (central differences, one batched kernel call), its
        eigenvalues held between the floors' and the odometry-free limit."""
        c = self.config
        hx, ht = 0.5 * self.spec.resolution, 0.01
        h = np.array([hx, hx, ht])
        offs = [np.zeros(3)]
        for a in range(3):
            e = np.zeros(3)
            e[a] = h[a]
            offs += [e, -e]
        pairs = [(0, 1), (0, 2), (1, 2)]
        for a, b in pairs:
            for sa_, sb_ in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
                e = np.zeros(3)
                e[a], e[b] = sa_ * h[a], sb_ * h[b]
                offs.append(e)
        # offsets in the node's frame: a pose p (+) d
        P = se2_compose(np.tile(pose, (len(offs), 1)), np.array(offs))
        ll, _, _ = sc.score_poses(self.maps.pool, self._table(s), np.zeros(len(P), np.int64), np.ascontiguousarray(P),
                                  self._ranges, self.ca, self.sa, self.bidx, self.mp, True)
        f = -ll
        H = np.zeros((3, 3))
        for a in range(3):
            H[a, a] = (f[1 + 2 * a] + f[2 + 2 * a] - 2 * f[0]) / h[a] ** 2
        for k, (a, b) in enumerate(pairs):
            pp, pm, mp_, mm = f[7 + 4 * k:11 + 4 * k]
            H[a, b] = H[b, a] = (pp - pm - mp_ + mm) / (4 * h[a] * h[b])
        H *= c.match_info
        w, V = np.linalg.eigh(0.5 * (H + H.T))
        # the floors bound the information above; a flat direction gets almost none (the odometry holds it)
        top = np.array([1 / c.min_std_xy ** 2, 1 / c.min_std_xy ** 2, 1 / c.min_std_theta ** 2])
        w = np.clip(w, 1e-6, float(top.max()))
        info = V @ np.diag(w) @ V.T
        d = np.sqrt(np.diag(info))
        scale = np.minimum(1.0, np.sqrt(top) / d)  # no axis more certain than its floor
        return info * np.outer(scale, scale)

    def _odom_information(self, o0, o1):
        """The odometry increment's information (3, 3), diagonal, in the frame of its start: from the
        motion model's noise (alphas) with floors."""
        c = self.config
        rot1, trans, rot2 = _motion.decompose(o0, o1)
        s_r1, s_t, s_r2 = _motion.motion_stds(rot1, trans, rot2, self.alphas)
        sx = max(s_t, c.odom_min_std_xy)
        sy = max(trans * s_r1, s_t, c.odom_min_std_xy)
        st = max(math.hypot(s_r1, s_r2), c.odom_min_std_theta)
        return np.diag(1.0 / np.array([sx, sy, st]) ** 2)

    def loop_noise(self, info, robust: str | None = None):
        """A loop factor's noise model: Gaussian with information ``info`` (3, 3), under the robust
        kernel ``robust`` (huber, cauchy, none; default the config's) with parameter ``robust_k``."""
        c = self.config
        nm = self.gtsam.noiseModel
        robust = c.robust if robust is None else robust
        base = nm.Gaussian.Information(np.asarray(info, float))
        if robust == "none":
            return base
        k = nm.mEstimator.Huber.Create(self.robust_k) if robust == "huber" else nm.mEstimator.Cauchy.Create(self.robust_k)
        return nm.Robust.Create(k, base)

    def batch_optimise(self, graph=None, initial=None, max_iterations: int = 20):
        """Levenberg-Marquardt over the whole graph (default: every factor so far, from the current
        estimate): (gtsam.Values, iterations). The ``lm`` back end runs it at each accepted loop."""
        gtsam = self.gtsam
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(int(max_iterations))
        opt = gtsam.LevenbergMarquardtOptimizer(self.graph if graph is None else graph,
                                                self.values if initial is None else initial, params)
        out = opt.optimize()
        return out, int(opt.iterations())

    def _add(self, factor, i, j, kind, plain=None):
        """Add a factor; ``plain``: the same factor under a Gaussian noise model, for the g2o file
        (its format has no robust kernels: a loop edge there carries its information only)."""
        self.graph.add(factor)
        self.pending.add(factor)
        self.edges.append((i, j, kind))
        if kind != "prior":
            self.export.add(factor if plain is None else plain)

    # ------------------------------------------------------------------ loop search
    def _loop_search(self, s: _Submap, pose_sub, reach_m):
        """The correlative search of the scan from ``pose_sub`` over submap s's cells, shifts up to
        ``reach_m`` and turns up to ``loop_turn``; then the matcher there. Returns (pose in the
        submap frame, explained fraction) when accepted, else None."""

        from .kernels import loopsearch as ls

        c = self.config
        mp = self.mp
        res = mp[sc.RES]
        rows, cols = int(mp[sc.ROWS]), int(mp[sc.COLS])
        ox, oy = mp[sc.OX], mp[sc.OY]
        x, y, th = pose_sub
        ranges = self._ranges
        hit = c.loop_hit / res
        pool, table = self.maps.pool, self._table(s)
        n0, v = ls.old_fraction(pool, table, 0, x, y, th, ranges, self.ca, self.sa, self.bidx, ox, oy, res, rows, cols,
                                mp[sc.MAXR], mp[sc.MINR], hit, _FAR_STAMP)
        if v < 10:
            return None
        reach = max(1, int(math.ceil(reach_m / res)))
        step = c.loop_hit / self.usable_range
        turns = int(math.ceil(math.radians(c.loop_turn) / step))
        need = c.loop_accept * v
        K = 3
        masks = self._search_masks(s)
        if masks is None:
            return None
        i0, j0, near, coarse = masks
        # branch and bound (Hess et al. 2016, one level): counts at every third shift and turn on the
        # cells dilated by a bound's margin bound every fine count within a cell and a fine turn of
        # them; the fine search runs only in the 3 x 3 x 3 blocks whose bound can still win, best first
        rc, tc = -(-reach // K), -(-turns // K)
        bound = ls.correlate(coarse, i0, j0, ox, oy, res, x, y, th, ranges, self.ca, self.sa, self.bidx,
                             mp[sc.MAXR], mp[sc.MINR], rc, K, K * step, tc)
        order = np.argsort(bound, axis=None)[::-1]
        flat = bound.ravel()
        if flat[order[0]] < need:
            return None
        best, best_at, blocks = -1, None, []  # blocks: (fine count, shift i, shift j) of each block searched

        def block(idx):
            ta, ti, tj = np.unravel_index(idx, bound.shape)
            ci, cj, ct = (ti - rc) * K, (tj - rc) * K, (ta - tc) * K
            f = ls.correlate(near, i0, j0, ox, oy, res, x + cj * res, y + ci * res, th + ct * step, ranges, self.ca,
                             self.sa, self.bidx, mp[sc.MAXR], mp[sc.MINR], 1, 1, step, 1)
            fa, fi, fj = np.unravel_index(int(np.argmax(f)), f.shape)
            return int(f[fa, fi, fj]), ci + fi - 1, cj + fj - 1, ct + fa - 1

        k = 0
        for idx in order[:c.loop_blocks]:
            if flat[idx] < max(need, best + 1):
                break
            k += 1
            n, di, dj, dt = block(idx)
            blocks.append((n, di, dj))
            if n > best:
                best, best_at = n, (di, dj, dt)
        if best < need:
            return None
        # unique: no pose over 4 hit radii away within loop_unique of it (bounds first, then blocks)
        di, dj, dt = best_at
        margin = best - c.loop_unique * v
        for n, bi, bj in blocks:
            if (bi - di) ** 2 + (bj - dj) ** 2 > (4 * hit) ** 2 and n > margin:
                return None
        for idx in order[k:k + c.loop_blocks]:
            if flat[idx] <= margin:
                break
            ta, ti, tj = np.unravel_index(idx, bound.shape)
            if ((ti - rc) * K - di) ** 2 + ((tj - rc) * K - dj) ** 2 <= (4 * hit + K) ** 2:
                continue
            n, bi, bj, _ = block(idx)
            if n > margin and (bi - di) ** 2 + (bj - dj) ** 2 > (4 * hit) ** 2:
                return None
        top = best
        start = np.array([x + dj * res, y + di * res, float(wrap_angle(th + dt * step))])
        start[:2] = np.clip(start[:2], self.lo[:2], self.hi[:2])
        o = np.zeros(3)
        pose, frac = self._match(s, start, start, o, o) if self.match_prior == 0 else self._match_plain(s, start)
        return pose, top / v

    def _match_plain(self, s, start):
        """The matcher without a motion prior (a loop's pose has no odometry to the submap)."""
        saved = self.match_prior
        self.match_prior = 0.0
        try:
            return self._match(s, start, start, np.zeros(3), np.zeros(3))
        finally:
            self.match_prior = saved

    def _search_masks(self, s: _Submap):
        """The loop search's masks of a finished submap, made once: its occupied cells dilated by the
        hit radius (``near``) and by the branch-and-bound margin (``coarse``), over the bounding box
        of its tiles plus that margin: (row, column of the crop's first cell, near, coarse)."""
        if s.masks is not None:
            return s.masks or None
        from .kernels import loopsearch as ls
        from .kernels.tilemap import TILE

        c = self.config
        res = self.mp[sc.RES]
        rows, cols = int(self.mp[sc.ROWS]), int(self.mp[sc.COLS])
        hit = c.loop_hit / res
        far_turn = self.mp[sc.MAXR] * (c.loop_hit / self.usable_range) / res
        grow = ls.coarse_radius(hit, far_turn)
        ti, tj = np.nonzero(self.maps.table[s.slot])
        if not len(ti):
            s.masks = ()
            return None
        pad = grow + 2
        i0, j0 = int(ti.min()) * TILE - pad, int(tj.min()) * TILE - pad
        h, w = (int(ti.max()) + 1) * TILE + pad - i0, (int(tj.max()) + 1) * TILE + pad - j0
        occ = ls.old_mask(self.maps.pool, self._table(s), 0, i0, j0, h, w, rows, cols, _FAR_STAMP)
        if not occ.any():
            s.masks = ()
            return None
        near = ls.dilate_disk(occ, hit)
        coarse = ls.dilate_square(occ, grow)
        s.masks = (i0, j0, near, coarse)
        return s.masks

    def _loops(self, i):
        """Loop closures of node i against the finished submaps in reach: the accepted factors."""
        c = self.config
        pose = self.est[i]
        cand = []
        age = c.loop_age if c.loop_age >= 0 else 2.0 * self.submap_nodes * max(self.linear_update, 0.05)
        for s in self.submaps:
            if not s.finished or self.travel - s.travel_end < age:
                continue
            reach = min(c.loop_reach_max, c.loop_reach + c.loop_growth * (self.travel - s.travel_end))
            centre = self._from_sub(s, np.array([*s.centre_local, 0.0]))
            d = math.hypot(pose[0] - centre[0], pose[1] - centre[1])
            if d <= s.radius + reach + 0.5 * self.usable_range:
                cand.append((d, reach, s))
        # the nearest submaps (local constraints), and as many again of the oldest in reach (the loops
        # that correct the most drift): without the second half, recent submaps took every slot
        cand.sort(key=lambda t: t[0])
        near = cand[:(c.loop_candidates + 1) // 2]
        rest = sorted(cand[len(near):], key=lambda t: t[2].travel_end)[:c.loop_candidates - len(near)]
        found = []
        for d, reach, s in near + rest:
            self.loops_tried += 1
            r = self._loop_search(s, self._to_sub(s, pose), reach)
            if r is None:
                continue
            m, score = r
            info = self._information(s, m)
            rel = se2_between(s.build, m)  # node i seen from the submap's anchor
            found.append((s, rel, info))
        return found

    def _confirmed(self, found, i):
        """The loops of node i that enter the graph now, and the earlier ones they confirm.

        With ``loop_confirm`` k > 0 a loop (anchor a, node i, measured relative pose) enters only
        when a loop to the same submap from a node at most k before implies the same correction:
        the measured pose of its node (the anchor's estimate composed with the measurement) less
        its estimated pose, within ``loop_confirm_xy`` and ``loop_confirm_theta``. A true loop
        says where the chain has drifted relative to the old map, and so does the next node's; a
        match to a look-alike place elsewhere in the search window seldom says the same twice.
        The earlier loop of a confirming pair enters then, late (iSAM2 takes a factor between
        old nodes as any other)."""
        c = self.config
        k = self.loop_confirm
        if k <= 0:
            return found
        tol_t = math.radians(c.loop_confirm_theta)
        self.loops_unconfirmed += sum(1 for r in self.recent_loops if r[0] < i - k and not r[5])
        self.recent_loops = [r for r in self.recent_loops if r[0] >= i - k]
        out = []
        for a, j, rel, info in found:
            meas = se2_compose(self.est[a], rel)
            corr = np.array([meas[0] - self.est[j][0], meas[1] - self.est[j][1],
                             math.remainder(meas[2] - self.est[j][2], 2 * math.pi)])
            entry = [j, a, rel, info, corr, False]
            for r in self.recent_loops:
                if r[1] != a or r[0] == j:
                    continue
                if math.hypot(*(r[4][:2] - corr[:2])) <= c.loop_confirm_xy and abs(math.remainder(r[4][2] - corr[2], 2 * math.pi)) <= tol_t:
                    if not r[5]:
                        r[5] = True
                        out.append((r[1], r[0], r[2], r[3]))
                    entry[5] = True
            if entry[5]:
                out.append((a, j, rel, info))
            self.recent_loops.append(entry)
        return out

    # ------------------------------------------------------------------ step
    def step(self, frame: Frame) -> np.ndarray:
        gtsam = self.gtsam
        c = self.config
        odom = np.asarray(frame.odom, float)
        self.steps += 1
        if self.final_done:  # data after finish(): the graph goes on from its online estimate, without the final constraints
            self.final_done = False
            self.values, self.est = self._before_final
            self._map_cache = None
        self.hist_odom.append(odom.copy())
        if self.last_odom is not None:
            d = odom - self.last_odom
            self.since += (math.hypot(d[0], d[1]), abs(math.remainder(d[2], 2 * math.pi)))
            self.travel += math.hypot(d[0], d[1])
        self.last_odom = odom.copy()
        first = not self.node_frame
        if not first and self.since[0] < self.linear_update and self.since[1] < self.angular_update:
            n = len(self.node_frame) - 1
            self.hist_node.append(n)
            self.hist_updated.append(False)
            self.diagnostics = {"updated": False}
            return se2_compose(self.est[n], se2_between(self.node_odom[n], odom))
        self.since[:] = 0
        self._map_cache = None
        t0 = time.perf_counter()
        self._ranges = ranges = np.ascontiguousarray(frame.ranges, dtype=float)
        geo = self.geometry.get(self.setup_angles if frame.angles is None else frame.angles)
        self.ca, self.sa, self.bidx, self.coarse_bidx = geo
        if len(ranges) != len(self.ca):
            raise ValueError(f"frame {frame.index}: {len(ranges)} ranges for {len(self.ca)} beam angles")
        i = len(self.node_frame)
        diag = {"updated": True}
        X = gtsam.symbol("x", i)
        if first:
            pose = np.asarray(self.setup.initial_pose, float).copy()
            prior = gtsam.noiseModel.Diagonal.Sigmas(np.array([1e-3, 1e-3, 1e-4]))
            self._add(gtsam.PriorFactorPose2(X, gtsam.Pose2(*pose), prior), i, i, "prior")
            frac = 1.0
        else:
            j = i - 1
            o0, o1 = self.node_odom[j], odom
            delta = se2_between(o0, o1)
            pred = se2_compose(self.est[j], delta)
            s = self.submaps[self.active[0]]
            m, frac = self._match(s, self._to_sub(s, pred), self._to_sub(s, self.est[j]), o0, o1)
            odom_info = self._odom_information(o0, o1)
            J = gtsam.symbol("x", j)
            if frac >= c.match_min_fraction:
                # one factor: the match, its information from the curvature of the match score, plus
                # odom_weight of the odometry's for the directions the scan leaves free (a corridor)
                pose = self._from_sub(s, m)
                if self.submap_factors:
                    A = gtsam.symbol("x", s.anchor)
                    rel = se2_between(s.build, m)
                    self._add(gtsam.BetweenFactorPose2(A, X, gtsam.Pose2(*rel),
                                                       gtsam.noiseModel.Gaussian.Information(self._information(s, m))),
                              s.anchor, i, "match")
                    self._add(gtsam.BetweenFactorPose2(J, X, gtsam.Pose2(*delta),
                                                       gtsam.noiseModel.Gaussian.Information(self.odom_weight * odom_info)),
                              j, i, "odom")
                else:
                    info = self._information(s, m) + self.odom_weight * odom_info
                    rel = se2_between(self.est[j], pose)
                    self._add(gtsam.BetweenFactorPose2(J, X, gtsam.Pose2(*rel), gtsam.noiseModel.Gaussian.Information(info)),
                              j, i, "match")
            else:  # too few beams found the submap: the odometry alone
                pose = pred
                self._add(gtsam.BetweenFactorPose2(J, X, gtsam.Pose2(*delta), gtsam.noiseModel.Gaussian.Information(odom_info)),
                          j, i, "odom")
        diag["match_ok"] = float(frac >= c.match_min_fraction)
        self.pending_values.insert(X, gtsam.Pose2(*pose))
        self.values.insert(X, gtsam.Pose2(*pose))
        self.est = np.vstack([self.est, pose[None, :]])
        self.node_frame.append(frame.index if frame.index is not None else self.steps - 1)
        self.node_scan.append(ranges)
        self.node_beams.append(geo)  # the scan's own geometry (cosines, sines, scored beams), for the rebuilt map and the final pass
        self.node_odom.append(odom.copy())
        self.node_travel.append(self.travel)
        self.node_front.append(pose.copy())
        self.hist_node.append(i)
        self.hist_updated.append(True)
        # loop closures against finished submaps
        loops = []
        if c.loop and i % c.loop_every == 0 and not first:
            loops = self._confirmed([(s.anchor, i, rel, info) for s, rel, info in self._loops(i)], i)
            for a, j, rel, info in loops:
                self.loop_factors.append((a, j, rel, info))
                A, J = gtsam.symbol("x", a), gtsam.symbol("x", j)
                self._add(gtsam.BetweenFactorPose2(A, J, gtsam.Pose2(*rel), self.loop_noise(info)), a, j, "loop",
                          gtsam.BetweenFactorPose2(A, J, gtsam.Pose2(*rel), self.loop_noise(info, "none")))
            self.loops_accepted += len(loops)
        t_front = time.perf_counter() - t0
        tb = time.perf_counter()
        self._optimise(bool(loops))
        t_back = time.perf_counter() - tb
        self.t_backend += t_back
        t1 = time.perf_counter()
        self._insert(i, ranges)
        self.t_frontend += t_front + time.perf_counter() - t1
        diag.update(loop_closed=bool(loops), nodes=i + 1, loops_tried=self.loops_tried,
                    loops_accepted=self.loops_accepted, backend_iterations=self.backend_iterations,
                    t_backend=t_back, t_filter=time.perf_counter() - t0, map_tiles=self.maps.tiles_in_use,
                    map_bytes=self.maps.bytes_in_use)
        self.diagnostics = diag
        return self.est[i].copy()

    def _optimise(self, loop: bool):
        """Hand the new factors to the back end; update the node estimates."""
        gtsam = self.gtsam
        c = self.config
        n = len(self.node_frame)
        if self.isam is not None:
            self.isam.update(self.pending, self.pending_values)
            self.backend_iterations += 1
            if loop:
                for _ in range(c.loop_updates):
                    self.isam.update()
                    self.backend_iterations += 1
                self.values = self.isam.calculateEstimate()
                self.est = _poses(self.values, n)
            else:  # a chain grows at its end: only the newest nodes (and the active anchors) move noticeably
                keys = {n - 1, n - 2} | {self.submaps[a].anchor for a in self.active}
                for k in keys:
                    if 0 <= k < n:
                        p = self.isam.calculateEstimatePose2(gtsam.symbol("x", k))
                        self.est[k] = (p.x(), p.y(), p.theta())
        else:
            if loop:
                self.values, it = self.batch_optimise()
                self.backend_iterations += it
                self.est = _poses(self.values, n)
        self.pending = gtsam.NonlinearFactorGraph()
        self.pending_values = gtsam.Values()

    def _insert(self, i, ranges):
        """Node i's scan into the active submaps (starting a new one every half submap)."""
        half = max(1, self.submap_nodes // 2)
        if i % half == 0:
            slot = 0 if not self.submaps else self.maps.add_slots(1)
            self.submaps.append(_Submap(slot, i, self.est[i].copy(), centre_local=np.zeros(2)))
            self.active.append(len(self.submaps) - 1)
        for a in self.active:
            s = self.submaps[a]
            p = self._to_sub(s, self.est[i])
            self.maps.integrate(p[None, :], ranges, self.ca, self.sa, self.max_range, self.usable_range, self.min_range,
                                particles=np.array([s.slot]), stamp=self.travel)
            s.centre_local = (s.centre_local * s.nodes + p[:2]) / (s.nodes + 1)
            s.nodes += 1
            s.travel_end = self.travel
            s.radius = max(s.radius, float(np.hypot(*(p[:2] - s.centre_local))))
        if self.submaps[self.active[0]].nodes >= self.submap_nodes:
            self.submaps[self.active.pop(0)].finished = True

    # ------------------------------------------------------------------ the end of the data
    def finish(self) -> None:
        """The final pass (``final_pass``): each node's scan is matched again, with the filter's matcher
        from the node's optimised pose, in the ``final_submaps`` nearest submaps that do not hold it
        and come within ``final_reach`` of it, finished or not. A match that stays within the gates
        (``final_gate_xy``, ``final_gate_theta``) of that pose and explains ``loop_accept`` of the
        beams by the submap's cells becomes a constraint from the submap's first node, its
        information from the match's curvature, under the loop factors' robust kernel. Then
        Levenberg-Marquardt over every factor, from iSAM2's estimate. Once the loops have pulled the
        graph together, a node's other submaps are within a few centimetres of where it sees them, so
        a local match, not a search, finds them; the online loop search links a node to two submaps
        at most, the final pass to all its neighbours. Its time is ``t_final``."""
        if not self.final_pass or self.final_done or len(self.node_frame) < 2:
            return
        gtsam = self.gtsam
        c = self.config
        from .kernels import loopsearch as ls

        t0 = time.perf_counter()
        est = self._all_estimates().copy()
        self._before_final = self.values, est.copy()
        mp = self.mp
        res = mp[sc.RES]
        rows, cols = int(mp[sc.ROWS]), int(mp[sc.COLS])
        hit = c.loop_hit / res
        gate_t = math.radians(c.final_gate_theta)
        graph = gtsam.NonlinearFactorGraph(self.graph)
        added = []
        subs = self.submaps
        anchor = np.array([s.anchor for s in subs])
        centre = se2_compose(est[anchor], se2_between(np.array([s.build for s in subs]),
                                                      np.array([[*s.centre_local, 0.0] for s in subs])))[:, :2]
        reach = np.array([s.radius for s in subs]) + c.final_reach
        usable = np.array([s.nodes >= 2 for s in subs])
        saved = self.ca, self.sa, self.bidx, self.coarse_bidx
        try:
            for i in range(len(self.node_frame)):
                self._ranges = self.node_scan[i]
                self.ca, self.sa, self.bidx, self.coarse_bidx = self.node_beams[i]
                d = np.hypot(centre[:, 0] - est[i, 0], centre[:, 1] - est[i, 1])
                own = (anchor <= i) & (i < anchor + self.submap_nodes)  # the submaps holding node i's scan
                cand = np.flatnonzero(usable & ~own & (d <= reach))
                for k in cand[np.argsort(d[cand], kind="stable")][:c.final_submaps]:
                    s = subs[k]
                    self.final_tried += 1
                    start = self._to_sub(s, est[i])
                    m, _ = self._match_plain(s, start)
                    if (math.hypot(m[0] - start[0], m[1] - start[1]) > c.final_gate_xy
                            or abs(math.remainder(m[2] - start[2], 2 * math.pi)) > gate_t):
                        continue
                    n, v = ls.old_fraction(self.maps.pool, self._table(s), 0, m[0], m[1], m[2], self._ranges, self.ca,
                                           self.sa, self.bidx, mp[sc.OX], mp[sc.OY], res, rows, cols, mp[sc.MAXR],
                                           mp[sc.MINR], hit, _FAR_STAMP)
                    if v < 10 or n < c.loop_accept * v:
                        continue
                    info = self._information(s, m)
                    rel = se2_between(s.build, m)
                    A, X = gtsam.symbol("x", s.anchor), gtsam.symbol("x", i)
                    graph.add(gtsam.BetweenFactorPose2(A, X, gtsam.Pose2(*rel), self.loop_noise(info)))
                    added.append((s.anchor, i, gtsam.BetweenFactorPose2(A, X, gtsam.Pose2(*rel), self.loop_noise(info, "none"))))
        finally:
            self.ca, self.sa, self.bidx, self.coarse_bidx = saved
        values, it = self.batch_optimise(graph, self.values, c.final_iterations)
        self.final_added = added  # (anchor, node, the constraint under a Gaussian noise model: the g2o file)
        self.final_constraints += len(added)
        self.final_iterations += it
        self.values = values
        self.est = _poses(values, len(self.node_frame))
        self.final_done = True
        self._map_cache = None
        self.t_final += time.perf_counter() - t0

    # ------------------------------------------------------------------ results
    def _all_estimates(self):
        if self.final_done:
            return self.est  # the final pass's solution
        if self.isam is not None and len(self.node_frame):
            self.values = self.isam.calculateEstimate()
            self.est = _poses(self.values, len(self.node_frame))
        return self.est  # LM: its last solution, and the front end's chain after it

    def trajectory(self) -> np.ndarray:
        """Every frame: the optimised node it belongs to, then the odometry since; with ``bend``,
        bent to meet the next node (``base.bend_between_updates``)."""
        est = self._all_estimates()
        odom = np.array(self.hist_odom)
        node = np.array(self.hist_node)
        path = se2_compose(est[node], se2_between(np.array(self.node_odom)[node], odom))
        upd = np.array(self.hist_updated)
        if self.config.bend and not upd.all():
            path = bend_between_updates(path, odom, upd, max(self.linear_update, 1e-9), max(self.angular_update, 1e-9))
        return path

    def map(self) -> MapEstimate:
        if self._map_cache is None:
            est = self._all_estimates()
            m = _tilemaps.TiledMaps(self.spec, 1, _logodds(self.free_prob), _logodds(self.config.occupy_prob))
            for k in range(len(self.node_frame)):
                m.integrate(est[k:k + 1], self.node_scan[k], *self.node_beams[k][:2], self.max_range, self.usable_range,
                            self.min_range)
            self._map_cache = m.probability(0)
        return MapEstimate(prob=self._map_cache, spec=self.spec)

    def pose_graph(self) -> dict:
        """The graph for the harness's artefacts: ``g2o`` (gtsam.writeG2o's text of the factors, the final
        pass's constraints among them, and the optimised nodes), ``loops`` (K, 4) the accepted loop closures as segments x0, y0, x1, y1 from
        the submap's first node to the node, and ``nodes`` (N, 3)."""
        est = self._all_estimates()
        fd, path = tempfile.mkstemp(suffix=".g2o")
        os.close(fd)
        try:
            export = self.export
            if self.final_done and self.final_added:
                export = self.gtsam.NonlinearFactorGraph(self.export)
                for _, _, f in self.final_added:
                    export.add(f)
            self.gtsam.writeG2o(export, self.values, path)
            with open(path) as fh:
                text = fh.read()
        finally:
            os.unlink(path)
        loops = np.array([[*est[i, :2], *est[j, :2]] for i, j, k in self.edges if k == "loop"]).reshape(-1, 4)
        return {"g2o": text, "loops": loops, "nodes": est.copy()}

    def summary(self) -> dict:
        return {"map_bytes": int(self.maps.bytes_in_use), "nodes": len(self.node_frame), "submaps": len(self.submaps),
                "loops_tried": self.loops_tried, "loops_accepted": self.loops_accepted,
                "loops_unconfirmed": self.loops_unconfirmed,
                "backend_iterations": self.backend_iterations, "backend_s": self.t_backend,
                "frontend_s": self.t_frontend, "final_tried": self.final_tried,
                "final_constraints": self.final_constraints, "final_iterations": self.final_iterations,
                "final_s": self.t_final}


def _poses(values, n) -> np.ndarray:
    import gtsam

    out = np.empty((n, 3))
    for k in range(n):
        p = values.atPose2(gtsam.symbol("x", k))
        out[k] = (p.x(), p.y(), p.theta())
    return out
