"""Split a run's Kuemmerle relation error on a real log into local relations and loop closures,
and measure the trajectory's along-track scale against the relations.

It shows where ACES loses GMapping's floor: the local relations (frames a few
scans apart) against the loop closures, and a systematic along-track shrink of the estimate
(its relative poses are about 1-2 % shorter than the ground truth's, per metre travelled)
that odometry does not have.

    python scripts/relation_breakdown.py ../shared/data/real/aces.raw.log.gz results/real/runs/<run>/trajectory.tum
    python scripts/relation_breakdown.py LOG TRAJ.tum [TRAJ2.tum ...] --local-frames 50

Each trajectory is read from a TUM file whose stamps are the log's scans (what a run writes);
odometry is printed beside them for reference.
"""
from __future__ import annotations

import argparse

import numpy as np

from algorithms.types import se2_between
from bench.data.formats import nearest_stamps, read_tum
from bench.data.sources import open_dataset


def breakdown(poses: np.ndarray, relations: np.ndarray, local_frames: int = 50) -> dict:
    """Mean translational relation error of the local relations (under ``local_frames`` frames
    apart) and of the others (loop closures), and the along-track error of the local relations
    that span a real move (over 0.1 m), as a fraction of their length (negative: too short)."""
    i = relations[:, 0].astype(int)
    j = relations[:, 1].astype(int)
    ref = relations[:, 2:4]
    length = np.hypot(ref[:, 0], ref[:, 1])
    d = se2_between(poses[i], poses[j])
    e = d[:, :2] - ref
    err = np.hypot(e[:, 0], e[:, 1])
    local = (j - i) < local_frames
    moving = local & (length > 0.1)
    along = np.sum(e[moving] * ref[moving], axis=1) / length[moving]  # error along the relation's direction
    return {
        "relations": int(len(err)), "mean": float(err.mean()),
        "local": int(local.sum()), "local_mean": float(err[local].mean()) if local.any() else float("nan"),
        "loops": int((~local).sum()), "loop_mean": float(err[~local].mean()) if (~local).any() else float("nan"),
        "loop_share": float(err[~local].sum() / err.sum()) if err.sum() > 0 else float("nan"),
        "along_track_per_m": float(along.sum() / length[moving].sum()) if moving.any() else float("nan"),
    }


def _line(name, b):
    return (f"{name}: mean {b['mean']:.4f} m over {b['relations']} relations; local ({b['local']}) "
            f"{b['local_mean']:.4f} m, loops ({b['loops']}) {b['loop_mean']:.3f} m ({b['loop_share']:.0%} of the "
            f"error); along-track {b['along_track_per_m']:+.2%} per metre")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("log", help="a CARMEN log (or bag) with its relations beside it")
    ap.add_argument("trajectories", nargs="+", help="TUM files of runs on that log")
    ap.add_argument("--local-frames", type=int, default=50, help="relations fewer frames apart are local (default 50)")
    a = ap.parse_args(argv)
    ds = open_dataset(a.log)
    if ds.relations is None:
        raise SystemExit(f"{a.log}: no relations file found beside the log")
    print(_line("odometry", breakdown(ds.odom, ds.relations, a.local_frames)))
    for path in a.trajectories:
        t, poses = read_tum(path)
        idx, gap = nearest_stamps(t, ds.t)  # each scan's pose
        if len(t) != len(ds.t) or gap.max() > 1e-3:
            raise SystemExit(f"{path}: expected one pose per scan of {a.log} ({len(ds.t)}), got {len(t)} "
                             f"(largest stamp gap {gap.max():.3g} s)")
        print(_line(path, breakdown(poses[idx], ds.relations, a.local_frames)))


if __name__ == "__main__":
    main()
