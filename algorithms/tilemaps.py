"""A set of N occupancy grids (one per particle) stored as copy-on-write tiles.

After resampling, particles that descend from the same parent share every tile until one of them
writes to it, so memory grows with what the particles' maps really differ in, not with N full
copies. See ``algorithms.kernels.tilemap`` for the layout.
"""
from __future__ import annotations

import numpy as np

from .kernels import tilemap as k
from .types import MapSpec


class TiledMaps:
    def __init__(self, spec: MapSpec, n: int, l_free: float, l_occ: float, l_min: float = -8.0, l_max: float = 8.0):
        if n < 1:
            raise ValueError(f"need at least one particle, got {n}")
        self.spec = spec
        self.rows, self.cols = spec.shape
        self.ty = (self.rows + k.TILE - 1) // k.TILE
        self.tx = (self.cols + k.TILE - 1) // k.TILE
        self.table = np.zeros((n, self.ty, self.tx), dtype=np.int32)
        cap = max(64, 2 * self.ty * self.tx)
        self.pool = np.zeros((cap, k.CHANNELS, k.TILE, k.TILE), dtype=np.float32)
        self.refcnt = np.zeros(cap, dtype=np.int32)
        self.refcnt[0] = 1 << 30  # the shared unknown tile is never owned
        self.free_stack = np.arange(cap - 1, 0, -1, dtype=np.int32)
        self.free_stack = np.concatenate([self.free_stack, np.zeros(1, dtype=np.int32)])
        self.nfree = cap - 1
        self._need = np.zeros_like(self.table, dtype=np.bool_)
        self.l_free, self.l_occ, self.l_min, self.l_max = float(l_free), float(l_occ), float(l_min), float(l_max)

    @property
    def n(self) -> int:
        return self.table.shape[0]

    @property
    def tiles_in_use(self) -> int:
        return int(len(self.pool) - 1 - self.nfree)

    @property
    def bytes_in_use(self) -> int:
        return self.tiles_in_use * k.CHANNELS * k.TILE * k.TILE * 4 + self.table.nbytes

    def dense_bytes(self) -> int:
        """What N full grids (float32, the same channels) would take."""
        return self.n * self.rows * self.cols * k.CHANNELS * 4

    def _grow(self, extra: int):
        old = len(self.pool)
        new = max(2 * old, old + extra + 16)
        pool = np.zeros((new, k.CHANNELS, k.TILE, k.TILE), dtype=np.float32)
        pool[:old] = self.pool
        ref = np.zeros(new, dtype=np.int32)
        ref[:old] = self.refcnt
        stack = np.zeros(new, dtype=np.int32)
        stack[: self.nfree] = self.free_stack[: self.nfree]
        stack[self.nfree: self.nfree + (new - old)] = np.arange(new - 1, old - 1, -1, dtype=np.int32)
        self.pool, self.refcnt, self.free_stack = pool, ref, stack
        self.nfree += new - old

    def integrate(self, poses: np.ndarray, ranges: np.ndarray, ca, sa, max_range, usable_range, min_range=0.0,
                  particles: np.ndarray | None = None, stamp: float = 0.0):
        """Add one scan at each particle's pose (poses (N, 3)); cells it hits first get ``stamp``."""
        ox, oy = self.spec.origin
        res = self.spec.resolution
        table = self.table if particles is None else self.table[particles]
        need = self._need if particles is None else np.zeros_like(table, dtype=np.bool_)
        counts = k.mark_cow(table, self.refcnt, poses, ranges, ca, sa, ox, oy, res, self.rows, self.cols,
                            max_range, usable_range, min_range, need)
        total = int(counts.sum())
        if total > self.nfree:
            self._grow(total - self.nfree)
        self.nfree = k.assign_cow(self.pool, table, self.refcnt, need, self.free_stack, self.nfree, total)
        k.integrate_scans(self.pool, table, self.refcnt, poses, ranges, ca, sa, ox, oy, res, self.rows, self.cols,
                          max_range, usable_range, min_range, self.l_free, self.l_occ, self.l_min, self.l_max,
                          float(stamp))
        if particles is not None:
            self.table[particles] = table

    def resample(self, idx: np.ndarray):
        """Particle m becomes a copy of particle idx[m] (tiles shared, not copied)."""
        idx = np.asarray(idx, dtype=np.int64)
        self.table, self.nfree = k.resample_tables(self.table, self.refcnt, idx, self.free_stack, self.nfree)
        if self._need.shape != self.table.shape:
            self._need = np.zeros_like(self.table, dtype=np.bool_)

    def add_slots(self, k: int = 1) -> int:
        """Append ``k`` empty grids (all cells unknown, sharing the unknown tile); returns the index
        of the first. A pose graph keeps its submaps this way: one slot per submap, tiles only
        where its scans fall."""
        first = self.n
        self.table = np.concatenate([self.table, np.zeros((int(k), self.ty, self.tx), dtype=np.int32)])
        self._need = np.zeros_like(self.table, dtype=np.bool_)
        return first

    def logodds(self, p: int) -> np.ndarray:
        return k.dense_of(self.pool, self.table, int(p), self.rows, self.cols, k.LOGODDS)

    def dense(self, p: int, channel: int) -> np.ndarray:
        """One channel of particle p's grid (``kernels.tilemap.LOGODDS``, ``SUM_X``, ``SUM_Y``, ``HITS``,
        ``STAMP``)."""
        return k.dense_of(self.pool, self.table, int(p), self.rows, self.cols, int(channel))

    def probability(self, p: int) -> np.ndarray:
        """Occupancy probability of particle p's grid; NaN where never observed."""
        l = self.logodds(p).astype(float)
        prob = 1.0 / (1.0 + np.exp(-l))
        prob[l == 0.0] = np.nan
        return prob
