"""Measure the grid FastSLAM matcher's along-track bias in simulation, where the ground truth is known.

ACES's missed loop closures were traced to trajectories that come back about 3 % short along
the corridors. This reproduces the effect on scene_2 (its long corridor) with the ``sick-lms200``
sensor and the defaults for recorded data: a single particle, the odometry exact (``--exact``) so
that every millimetre of error is the matcher's, and the range noise on or off. It prints the mean
along-track error per filter update, overall and per tenth of the route.

    python scripts/along_track_bias.py                 # range noise on, exact odometry
    python scripts/along_track_bias.py --noise none    # no range noise: no bias
    python scripts/along_track_bias.py -p subcell=false -p usable_range=30

Measured on main (2026-12-14): -5.0 mm per 0.5 m update overall, -24 mm per update over the first
traversal of the corridor (along-track unobservable within the 15 m usable range); +2.1 mm with no
range noise.
"""
from __future__ import annotations

import argparse
import json

import numpy as np

from algorithms import ESTIMATORS
from algorithms.types import se2_between
from bench.data.simulate import dataset_for

REAL = dict(linear_update=0.5, angular_update=0.25, usable_range=15.0, match_window=4)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default="scene_2")
    ap.add_argument("--sensor", default="sick-lms200")
    ap.add_argument("--noise", default="gaussian", help="range noise model (default gaussian:1; none: exact ranges)")
    ap.add_argument("--particles", type=int, default=1)
    ap.add_argument("--noisy-odometry", action="store_true", help="the simulation's odometry noise (default: exact odometry)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("-p", "--param", action="append", default=[], help="KEY=VALUE, a fastslam parameter (JSON value)")
    a = ap.parse_args(argv)
    params = {**REAL, "particles": a.particles}
    if not a.noisy_odometry:
        params["motion_alphas"] = [0.0, 0.0, 0.0, 0.0]
    for kv in a.param:
        k, v = kv.split("=", 1)
        try:
            params[k] = json.loads(v)
        except json.JSONDecodeError:
            params[k] = v
    ds = dataset_for(a.scene, seed=a.seed, sensor=a.sensor, noise=a.noise, odom_noise=1.0 if a.noisy_odometry else 0.0)
    est = ESTIMATORS.create("fastslam", **params)
    est.reset(ds.setup(), np.random.default_rng(a.seed))
    updates = []
    for k, f in enumerate(ds.frames()):
        est.step(f)
        if est.diagnostics.get("updated"):
            updates.append(k)
    u = np.array(updates)
    P, gt = est.trajectory(), ds.gt
    err = se2_between(P[u[:-1]], P[u[1:]]) - se2_between(gt[u[:-1]], gt[u[1:]])  # in the frame of the earlier pose
    print(f"{len(u)} updates; along-track error per update {1e3 * err[:, 0].mean():+.2f} mm, "
          f"cross-track {1e3 * err[:, 1].mean():+.2f} mm; final position error {np.hypot(*(P[-1, :2] - gt[-1, :2])):.3f} m")
    for q in np.array_split(np.arange(len(err)), 10):
        x, y, th = gt[u[q[0]]]
        print(f"  updates {q[0]:4d}-{q[-1]:4d}: {1e3 * err[q, 0].mean():+7.2f} mm/update   "
              f"(from ({x:5.1f}, {y:5.1f}) m, heading {np.degrees(th):4.0f} deg)")


if __name__ == "__main__":
    main()
