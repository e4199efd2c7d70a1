"""Simulate a dataset from a scene: ground truth from the route, noisy odometry, ray-cast LiDAR
scans and range-bearing landmark sightings.

``simulate(scene, seed, sensor, noise)`` is a pure function of its arguments; ``dataset_for``
caches its result under ``datasets/cache/`` keyed by the scene file's content and the arguments.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from algorithms.kernels.motion import decompose
from algorithms.kernels.raycast import raycast, visible_landmarks
from algorithms.types import wrap_angle

from bench import user_cache
from bench.data.dataset import VERSION, Dataset, pad_geometries
from bench.errors import ConfigError
from bench.data.scene import Scene, load_scene
from bench.data.sensors import NoiseModel, get_profile

SIM_VERSION = 2  # bump when the simulator's output changes for the same arguments (2: its ray casts are IEEE-exact whatever compiled first)


def cache_dir() -> Path:
    return user_cache()


def noisy_odometry(gt: np.ndarray, alphas, rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
    """Odometry readings (T, 3) for ground truth (T, 3): each true increment, decomposed into
    (rot1, trans, rot2), gets Gaussian noise with the motion model's variances times ``scale``^2,
    and the noisy increments are chained from ``gt[0]``."""
    a = np.asarray(alphas, float)
    T = len(gt)
    odom = np.empty_like(gt)
    odom[0] = gt[0]
    z = rng.standard_normal((T, 3))
    for k in range(1, T):
        rot1, trans, rot2 = decompose(gt[k - 1], gt[k])
        s1 = np.sqrt(a[0] * rot1**2 + a[1] * trans**2)
        st = np.sqrt(a[2] * trans**2 + a[3] * (rot1**2 + rot2**2))
        s2 = np.sqrt(a[0] * rot2**2 + a[1] * trans**2)
        r1 = rot1 + scale * s1 * z[k, 0]
        tr = trans + scale * st * z[k, 1]
        r2 = rot2 + scale * s2 * z[k, 2]
        th = odom[k - 1, 2]
        odom[k, 0] = odom[k - 1, 0] + tr * np.cos(th + r1)
        odom[k, 1] = odom[k - 1, 1] + tr * np.sin(th + r1)
        odom[k, 2] = wrap_angle(th + r1 + r2)
    return odom


def simulate(scene: Scene | str, seed: int = 0, sensor: str | None = None, noise: str | NoiseModel | None = None,
             odom_noise: float = 1.0) -> Dataset:
    if not isinstance(scene, Scene):
        scene = load_scene(scene)
    profile = get_profile(sensor or scene.default_sensor)
    nm = noise if isinstance(noise, NoiseModel) else NoiseModel.parse(noise)
    if not np.isfinite(odom_noise) or odom_noise < 0:
        raise ConfigError(f"odometry noise scale must be >= 0, got {odom_noise}")
    res = scene.map_spec.resolution
    lidar = profile.lidar(res)
    lms = profile.landmark_sensor(res, scene.landmark_sensor)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5CA1AB1E]))
    r_odom, r_scan, r_lm = (np.random.default_rng(s) for s in rng.bit_generator.seed_seq.spawn(3))

    gt = scene.ground_truth()
    T = len(gt)
    t = np.arange(T) * scene.dt
    odom = noisy_odometry(gt, scene.alphas, r_odom, odom_noise)

    ox, oy = scene.map_spec.origin
    sets = profile.angle_sets()
    geometry = angle_sets = None
    if len(sets) == 1:
        true_ranges = raycast(scene.occ, ox, oy, res, gt, np.asarray(lidar.angles, float), lidar.max_range)
        ranges = nm.corrupt_ranges(r_scan, true_ranges, lidar)
    else:  # a scanner that changes geometry: scan k has geometry k mod G, padded to the widest
        geometry = np.arange(T, dtype=np.int64) % len(sets)
        angle_sets = pad_geometries(sets)
        true_ranges = np.full((T, angle_sets.shape[1]), lidar.max_range)
        for g, a in enumerate(sets):
            rows = np.flatnonzero(geometry == g)
            true_ranges[rows, :len(a)] = raycast(scene.occ, ox, oy, res, gt[rows], np.asarray(a, float), lidar.max_range)
        ranges = nm.corrupt_ranges(r_scan, true_ranges, lidar)
        ranges[~np.isfinite(angle_sets[geometry])] = lidar.max_range

    ptr = np.zeros(T + 1, dtype=np.int64)
    rows = []
    L = len(scene.landmarks)
    for k in range(T):
        if L:
            vis = np.where(visible_landmarks(scene.occ, ox, oy, res, gt[k], scene.landmarks, lms.max_range, lms.fov, 2 * res))[0]
        else:
            vis = np.zeros(0, dtype=np.int64)
        if len(vis):
            d = scene.landmarks[vis] - gt[k, :2]
            rr = np.hypot(d[:, 0], d[:, 1]) + nm.additive(r_lm, len(vis), lms.range_sigma)
            bb = wrap_angle(np.arctan2(d[:, 1], d[:, 0]) - gt[k, 2] + nm.additive(r_lm, len(vis), lms.bearing_sigma))
            rows.append(np.column_stack([vis.astype(float), np.maximum(rr, 0.0), np.atleast_1d(bb)]))
        ptr[k + 1] = ptr[k] + len(vis)
    sightings = np.concatenate(rows) if rows else np.zeros((0, 3))

    meta = {
        "source": "simulated", "scene": scene.name, "scene_file": str(scene.path), "sensor": profile.name,
        "noise": nm.label, "odom_noise": float(odom_noise), "seed": int(seed), "dt": scene.dt,
        "sim_version": SIM_VERSION, "title": scene.title,
    }
    return Dataset(
        name=f"{scene.name}", t=t, odom=odom, gt=gt, map_spec=scene.map_spec, ranges=ranges, lidar=lidar,
        sight_ptr=ptr, sightings=sightings, landmarks=scene.landmarks.copy(), landmark_sensor=lms,
        occ=scene.occ.copy(), alphas=scene.alphas, meta=meta, source=f"simulated:{scene.name}",
        scan_geometry=geometry, angle_sets=angle_sets,
    )


def cache_key(scene: Scene, seed, sensor, noise, odom_noise) -> str:
    h = hashlib.sha256()
    h.update(Path(scene.path).read_bytes())
    h.update(scene.occ.tobytes())
    h.update(json.dumps([int(seed), sensor, NoiseModel.parse(noise).label if not isinstance(noise, NoiseModel) else noise.label,
                         float(odom_noise), SIM_VERSION, VERSION]).encode())
    return h.hexdigest()[:16]


def dataset_for(scene_ref, seed=0, sensor=None, noise=None, odom_noise=1.0, cache=True) -> Dataset:
    """The simulated dataset for these arguments, from the cache when present."""
    scene = scene_ref if isinstance(scene_ref, Scene) else load_scene(scene_ref)
    sensor = sensor or scene.default_sensor
    if not cache:
        return simulate(scene, seed, sensor, noise, odom_noise)
    nm = noise if isinstance(noise, NoiseModel) else NoiseModel.parse(noise)
    key = cache_key(scene, seed, sensor, nm, odom_noise)
    path = cache_dir() / f"{scene.name}-{sensor}-{nm.label.replace(':', '_')}-s{seed}-{key}.npz"
    if path.exists():
        try:
            return Dataset.load(path)
        except Exception:
            path.unlink(missing_ok=True)  # a damaged cache entry is regenerated
    ds = simulate(scene, seed, sensor, nm, odom_noise)
    try:
        ds.save(path)
    except OSError:
        pass  # a read-only checkout still simulates
    return ds
