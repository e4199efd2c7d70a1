"""Whether two results folders hold the same results, run by run: for a change meant to be of speed
only (a kernel compiled differently, a faster step), rerun a suite into a new folder and compare.

    python scripts/compare_results.py results/paper-before results/paper
    python scripts/compare_results.py OLD NEW --fields ate_rmse rel_trans_mean

Runs are matched on what defines them (experiment, estimator, parameters, dataset, sensor, noise,
odometry noise, seed), not on their run ids, which include the code version. Each metric must be
equal to the last digit (NaN equals NaN). Exits 1 when a matched run differs or a run is in one
folder only, and prints the runs' CPU time of each folder (which moves with the machine).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

KEY = ("experiment", "estimator", "params", "dataset", "sensor", "noise", "odom_noise", "seed")
FIELDS = ("status", "ate_rmse", "ate_max", "rel_trans_mean", "rel_rot_mean", "iou", "ess_frac_mean",
          "distinct_frac_mean", "landmark_rmse")


def load(folder: Path) -> dict:
    runs = {}
    for f in sorted(folder.glob("runs/*/record.json")):
        rec = json.loads(f.read_text())
        runs[tuple(str(rec.get(k)) for k in KEY)] = rec
    if not runs:
        raise SystemExit(f"compare_results: {folder}: no runs/*/record.json")
    return runs


def same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("old", type=Path)
    ap.add_argument("new", type=Path)
    ap.add_argument("--fields", nargs="+", default=list(FIELDS), help="record fields to compare")
    args = ap.parse_args(argv)
    a, b = load(args.old), load(args.new)
    common = sorted(set(a) & set(b))
    bad = 0
    for key in common:
        for f in args.fields:
            if not same(a[key].get(f), b[key].get(f)):
                bad += 1
                print(f"differs: {dict(zip(KEY, key))} {f}: {a[key].get(f)!r} -> {b[key].get(f)!r}")
    only = len(set(a) ^ set(b))
    cpu = [sum(r.get("cpu_s") or 0.0 for r in runs.values()) for runs in (a, b)]
    print(f"{len(common)} runs in both ({len(a)} / {len(b)}), {bad} differences in {', '.join(args.fields)}; "
          f"{only} in one folder only; runs' CPU {cpu[0]:.0f} s / {cpu[1]:.0f} s")
    return 1 if bad or only else 0


if __name__ == "__main__":
    sys.exit(main())
