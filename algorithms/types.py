"""Core value types shared by every estimator.

These types are plain data: an estimator sees a :class:`Setup` once and then one :class:`Frame`
per time step. They know nothing of the benchmark harness, so any robot program can build them.

Conventions: poses are ``(x, y, theta)`` in metres and radians, theta counter-clockwise from +x
and wrapped to (-pi, pi]. A LiDAR range equal to (or above) the sensor's ``max_range``, or below
its ``min_range``, means "no return" (REP 117): neither a wall nor evidence of free space. A scan
normally has the setup's beam angles; a scanner that changes geometry from scan to scan gives each
frame its own ``angles``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


def wrap_angle(a):
    """Wrap angles to (-pi, pi]."""
    if isinstance(a, float):  # one number: the same arithmetic without numpy's 0-d array overhead (~30x faster)
        w = (float(a) + math.pi) % (2.0 * math.pi) - math.pi  # float % is numpy's mod: fmod, then the sign fix
        return math.pi if w == -math.pi else w
    a = np.asarray(a, dtype=float)
    w = np.mod(a + np.pi, 2.0 * np.pi) - np.pi
    w = np.where(w == -np.pi, np.pi, w)
    return w if w.ndim else float(w)


def se2_compose(a, b):
    """a (+) b for planar poses: each side one pose (3,) or rows of poses (N, 3)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    return np.stack([a[..., 0] + c * b[..., 0] - s * b[..., 1], a[..., 1] + s * b[..., 0] + c * b[..., 1],
                     wrap_angle(a[..., 2] + b[..., 2])], axis=-1)


def se2_between(a, b):
    """a^-1 (+) b: pose b seen from pose a (poses (3,) or rows (N, 3))."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    dx, dy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy, wrap_angle(b[..., 2] - a[..., 2])], axis=-1)


@dataclass(frozen=True)
class MapSpec:
    """A regular grid over the plane: cell (row i, col j) covers
    ``[ox + j*res, ox + (j+1)*res) x [oy + i*res, oy + (i+1)*res)``; row 0 is the bottom."""

    resolution: float
    origin: tuple[float, float]
    shape: tuple[int, int]  # (rows, cols)

    @property
    def width(self) -> float:
        return self.shape[1] * self.resolution

    @property
    def height(self) -> float:
        return self.shape[0] * self.resolution

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(x_min, y_min, x_max, y_max) in metres."""
        ox, oy = self.origin
        return ox, oy, ox + self.width, oy + self.height

    def world_to_cell(self, xy):
        xy = np.asarray(xy, dtype=float)
        j = np.floor((xy[..., 0] - self.origin[0]) / self.resolution).astype(np.int64)
        i = np.floor((xy[..., 1] - self.origin[1]) / self.resolution).astype(np.int64)
        return i, j

    def cell_centres(self):
        """Return (X, Y) arrays of cell-centre coordinates, each of ``shape``."""
        ox, oy = self.origin
        r = self.resolution
        xs = ox + (np.arange(self.shape[1]) + 0.5) * r
        ys = oy + (np.arange(self.shape[0]) + 0.5) * r
        return np.meshgrid(xs, ys)


@dataclass(frozen=True)
class LidarSpec:
    """Planar range finder: beam angles in the robot frame (rad), range limits and nominal noise."""

    angles: np.ndarray
    max_range: float
    min_range: float = 0.0
    range_sigma: float = 0.0

    @property
    def beams(self) -> int:
        return int(len(self.angles))

    @property
    def fov(self) -> float:
        """Angular span from the first to the last beam (rad); 2 pi for a full-circle scanner."""
        a = np.asarray(self.angles)
        if len(a) < 2:
            return 0.0
        span = float(abs(a[-1] - a[0]))
        inc = span / (len(a) - 1)
        return 2 * np.pi if span + inc >= 2 * np.pi - 1e-6 else span


@dataclass(frozen=True)
class LandmarkSensorSpec:
    """Range-bearing sensor of point landmarks with known ids."""

    max_range: float
    fov: float
    range_sigma: float
    bearing_sigma: float


@dataclass(frozen=True)
class Setup:
    """What an estimator is told once before the first frame."""

    initial_pose: np.ndarray
    map_spec: MapSpec
    lidar: LidarSpec | None = None
    landmark_sensor: LandmarkSensorSpec | None = None
    motion_alphas: tuple[float, float, float, float] = (0.005, 0.005, 0.01, 0.01)
    n_landmarks: int = 0  # upper bound on landmark ids + 1 where known (0: unknown)
    recorded: bool = False  # a real recording (laser log, bag), not a simulation: estimators pick their defaults for real data


@dataclass
class Frame:
    """One time step of sensor data."""

    index: int
    t: float
    odom: np.ndarray  # (3,) raw odometry pose reading
    ranges: np.ndarray | None = None  # (B,) LiDAR ranges, >= max_range = no return
    angles: np.ndarray | None = None  # (B,) this scan's own beam angles where the scanner changes geometry from scan to scan; None: the setup's ``lidar.angles``. A dataset hands the same array object for every scan of one geometry
    sightings: np.ndarray | None = None  # (K, 3): landmark id, range (m), bearing (rad)
    gt: np.ndarray | None = None  # (3,) ground-truth pose where known


class BeamGeometry:
    """Per-geometry values an estimator precomputes from beam angles (cosines, sines, the beams it
    scores), recomputed only when a frame brings other angles: ``get(angles)`` is a dictionary look-up
    by the array's identity (a dataset hands one array object per geometry) and by its values
    after that, so a fixed-geometry log costs one identity test per scan."""

    def __init__(self, make):
        self.make = make  # angles (B,) -> whatever the estimator needs
        self._by_id: dict = {}
        self._by_value: dict = {}

    def get(self, angles):
        hit = self._by_id.get(id(angles))
        if hit is not None and hit[0] is angles:
            return hit[1]
        a = np.ascontiguousarray(angles, dtype=float)
        key = (len(a), a.tobytes())
        val = self._by_value.get(key)
        if val is None:
            val = self.make(a)
            self._by_value[key] = val
        self._by_id[id(angles)] = (angles, val)
        return val
