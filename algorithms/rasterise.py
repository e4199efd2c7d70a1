"""One shared rasteriser: an occupancy grid from any trajectory and the scans taken along it.

Every estimator's map is compared through this grid (map IoU compares like with like), whatever
map the estimator keeps itself. It uses the same inverse sensor model and kernels as grid
FastSLAM: free cells along each beam, the hit cell occupied, in log-odds.
"""
from __future__ import annotations

import math

import numpy as np

from .tilemaps import TiledMaps
from .types import BeamGeometry, LidarSpec, MapSpec


def rasterise(poses: np.ndarray, ranges: np.ndarray, lidar: LidarSpec, spec: MapSpec, usable_range: float = 0.0,
              occupy_prob: float = 0.9, free_prob: float = 0.35, every: int = 1, scans=None) -> np.ndarray:
    """Occupancy probability (rows, cols) from scans ``ranges`` (T, B) taken at ``poses`` (T, 3);
    NaN where no beam passed. ``every``: integrate one scan in ``every``. ``scans``: for a scanner
    that changes geometry, a function k -> (ranges, angles) of scan k (``ranges`` is then unused)."""
    poses = np.asarray(poses, float)
    ranges = np.asarray(ranges, float)
    if scans is not None:
        geometry = BeamGeometry(lambda a: (np.cos(a), np.sin(a)))
    if poses.shape[0] != ranges.shape[0]:
        raise ValueError(f"{len(poses)} poses for {len(ranges)} scans")
    maps = TiledMaps(spec, 1, math.log(free_prob / (1 - free_prob)), math.log(occupy_prob / (1 - occupy_prob)))
    ang = np.asarray(lidar.angles, float)
    ca, sa = np.cos(ang), np.sin(ang)
    ur = usable_range if usable_range > 0 else lidar.max_range
    for k in range(0, len(poses), max(1, int(every))):
        if not np.isfinite(poses[k]).all():
            continue
        if scans is None:
            maps.integrate(poses[k:k + 1], np.ascontiguousarray(ranges[k]), ca, sa, lidar.max_range, ur, lidar.min_range)
        else:
            r, a = scans(k)
            c, s = geometry.get(a)
            maps.integrate(poses[k:k + 1], np.ascontiguousarray(r, dtype=float), c, s, lidar.max_range, ur, lidar.min_range)
    return maps.probability(0)
