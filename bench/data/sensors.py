"""Sensor profiles and noise models for simulation.

A sensor profile fixes the LiDAR geometry (beams, field of view, range limits, nominal range
noise) and the landmark sensor. Profiles whose lengths are given in pixels (``reference``) are
scaled by the scene's resolution. A noise model says how the ranges are corrupted:

============  ===================================================================  ==============
model         what it does                                                         level means
============  ===================================================================  ==============
none          exact ranges and sightings                                           (ignored)
gaussian      r + N(0, (level * sigma)^2)                                          sigma scale (1)
student-t     r + level * sigma * T(nu = 3): heavy tails, same scale               sigma scale (1)
outliers      gaussian, then a fraction ``level`` of beams uniform in [min, max]   fraction (0.05)
dropouts      gaussian, then a fraction ``level`` of beams read no-return          fraction (0.05)
============  ===================================================================  ==============

Spell a model as ``NAME`` or ``NAME:LEVEL`` (``student-t:2``, ``outliers:0.1``). Landmark range
and bearing noise follow the model's additive part (gaussian or Student-t at the same scale).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from algorithms.types import LandmarkSensorSpec, LidarSpec

from bench.errors import ConfigError

STUDENT_NU = 3.0


@dataclass(frozen=True)
class SensorProfile:
    name: str
    description: str
    beams: int
    fov_deg: float
    max_range: float
    range_sigma: float
    min_range: float = 0.0
    in_pixels: bool = False  # lengths are in map pixels, scaled by the scene resolution
    landmark_range: float | None = None  # None: same as max_range
    landmark_fov_deg: float | None = None
    landmark_range_sigma: float | None = None
    landmark_bearing_sigma_deg: float = 1.0
    # a scanner that changes geometry from scan to scan: (beams, first beam deg, step deg) per
    # geometry, used in turn (scan k has geometry k mod G); () for one fixed geometry
    geometries: tuple = ()

    def angle_sets(self) -> list:
        """The beam angles of each geometry (one array for a fixed scanner)."""
        if self.geometries:
            return [np.radians(first + step * np.arange(n)) for n, first, step in self.geometries]
        fov = math.radians(self.fov_deg)
        if self.fov_deg >= 360.0 - 1e-9:
            return [-math.pi + np.arange(self.beams) * (2 * math.pi / self.beams)]
        return [np.linspace(-fov / 2, fov / 2, self.beams)]

    def lidar(self, resolution: float = 1.0) -> LidarSpec:
        """The sensor's LidarSpec: for a scanner that changes geometry, its widest geometry."""
        k = resolution if self.in_pixels else 1.0
        sets = self.angle_sets()
        angles = sets[int(np.argmax([len(a) for a in sets]))]
        return LidarSpec(angles=angles, max_range=self.max_range * k, min_range=self.min_range * k,
                         range_sigma=self.range_sigma * k)

    def landmark_sensor(self, resolution: float = 1.0, overrides: dict | None = None) -> LandmarkSensorSpec:
        k = resolution if self.in_pixels else 1.0
        o = overrides or {}
        rng = o.get("landmark_range", (self.landmark_range or self.max_range) * k)
        fov = o.get("landmark_fov", self.landmark_fov_deg or self.fov_deg)
        rs = o.get("landmark_range_sigma", (self.landmark_range_sigma or self.range_sigma) * k)
        bs = o.get("landmark_bearing_sigma", self.landmark_bearing_sigma_deg)
        return LandmarkSensorSpec(max_range=float(rng), fov=math.radians(fov), range_sigma=float(rs),
                                  bearing_sigma=math.radians(bs))


PROFILES: dict[str, SensorProfile] = {
    p.name: p
    for p in [
        SensorProfile("reference", "the reference code's sensor: 20 beams over 360 deg, range 210 px, noise 3 px (scaled by the scene resolution)",
                      beams=20, fov_deg=360.0, max_range=210.0, range_sigma=3.0, in_pixels=True),
        SensorProfile("lidar-2d", "a generic 2D LiDAR: 360 beams over 360 deg, 12 m, sigma 0.02 m",
                      beams=360, fov_deg=360.0, max_range=12.0, range_sigma=0.02, landmark_range_sigma=0.05),
        SensorProfile("sick-lms200", "SICK LMS200 as in the Intel and ACES logs: 180 beams over 180 deg, 30 m, sigma 0.01 m",
                      beams=180, fov_deg=180.0, max_range=30.0, range_sigma=0.01, landmark_range_sigma=0.05),
        SensorProfile("hokuyo-utm30", "Hokuyo UTM-30LX: 1081 beams over 270 deg, 30 m, sigma 0.03 m",
                      beams=1081, fov_deg=270.0, max_range=30.0, range_sigma=0.03, min_range=0.1, landmark_range_sigma=0.05),
        SensorProfile("sparse", "a cheap sparse ranger: 36 beams over 360 deg, 8 m, sigma 0.05 m",
                      beams=36, fov_deg=360.0, max_range=8.0, range_sigma=0.05),
        SensorProfile("sick-181", "a SICK LMS with 181 beams over 180 deg at 1 deg steps, first beam at -90 deg, 30 m, sigma 0.01 m",
                      beams=181, fov_deg=180.0, max_range=30.0, range_sigma=0.01, landmark_range_sigma=0.05),
        SensorProfile("sick-changing", "the Freiburg clinic log's SICK, whose scans change geometry: 180 beams from -89.75, "
                      "181 from -90, 180 from -89.5 and 180 from -89.25 deg, at 1 deg steps, in turn; 30 m, sigma 0.01 m",
                      beams=181, fov_deg=180.0, max_range=30.0, range_sigma=0.01, landmark_range_sigma=0.05,
                      geometries=((180, -89.75, 1.0), (181, -90.0, 1.0), (180, -89.5, 1.0), (180, -89.25, 1.0))),
    ]
}


def get_profile(name: str) -> SensorProfile:
    if not isinstance(name, str):
        raise ConfigError(f"sensor profile: expected a name, got {str(name)[:40]!r} (known: {', '.join(PROFILES)})")
    try:
        return PROFILES[name]
    except KeyError:
        raise ConfigError(f"unknown sensor profile {name!r} (known: {', '.join(PROFILES)})") from None


NOISE_KINDS = {"none": None, "gaussian": 1.0, "student-t": 1.0, "outliers": 0.05, "dropouts": 0.05}


@dataclass(frozen=True)
class NoiseModel:
    kind: str = "gaussian"
    level: float = 1.0

    @classmethod
    def parse(cls, spec: str | None) -> "NoiseModel":
        if spec is None or spec == "":
            return cls()
        name, _, lvl = str(spec).partition(":")
        name = name.strip().lower()
        if name not in NOISE_KINDS:
            raise ConfigError(f"unknown noise model {name!r} in {spec!r} (known: {', '.join(NOISE_KINDS)}; write NAME or NAME:LEVEL)")
        if name == "none":
            return cls("none", 0.0)
        if lvl:
            try:
                level = float(lvl)
            except ValueError:
                raise ConfigError(f"noise level in {spec!r} is not a number") from None
        else:
            level = NOISE_KINDS[name]
        if not math.isfinite(level) or level < 0:
            raise ConfigError(f"noise level in {spec!r} must be a finite number >= 0")
        if name in ("outliers", "dropouts") and level > 1:
            raise ConfigError(f"noise level in {spec!r} is a fraction and must be <= 1")
        return cls(name, level)

    @property
    def label(self) -> str:
        return "none" if self.kind == "none" else f"{self.kind}:{self.level:g}"

    def additive(self, rng: np.random.Generator, shape, sigma: float) -> np.ndarray:
        """Additive noise of the given nominal std for this model."""
        if self.kind == "none" or sigma == 0:
            return np.zeros(shape)
        if self.kind == "student-t":
            return self.level * sigma * rng.standard_t(STUDENT_NU, size=shape)
        scale = self.level if self.kind == "gaussian" else 1.0
        return scale * sigma * rng.standard_normal(shape)

    def corrupt_ranges(self, rng: np.random.Generator, ranges: np.ndarray, lidar: LidarSpec) -> np.ndarray:
        """Noisy copy of true ranges (T, B); true no-returns stay no-returns."""
        r = np.asarray(ranges, float)
        no_return = r >= lidar.max_range
        out = np.where(no_return, lidar.max_range, r + self.additive(rng, r.shape, lidar.range_sigma))
        if self.kind == "outliers":
            m = rng.random(r.shape) < self.level
            out = np.where(m, rng.uniform(lidar.min_range, lidar.max_range, r.shape), out)
        elif self.kind == "dropouts":
            m = rng.random(r.shape) < self.level
            out = np.where(m, lidar.max_range, out)
        return np.clip(out, lidar.min_range, lidar.max_range)
