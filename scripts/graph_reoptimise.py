"""Re-optimise graph-slam's finished pose graph on a log: is its remaining error a few gross loops?

    python scripts/graph_reoptimise.py intel
    python scripts/graph_reoptimise.py aces -p robust_k=0.5

Runs ``graph-slam`` (the defaults, or ``-p KEY=VALUE``) over the whole log, then, on the finished
graph: the relation error as the run gives it; after one Levenberg-Marquardt pass over every factor
(robust kernels kept); and after dropping the loop factors whose Gaussian whitened error exceeds
each threshold and re-optimising, three rounds each. Prints one line per variant.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv=None) -> int:
    import gtsam

    from algorithms import ESTIMATORS
    from bench.data.sources import open_dataset
    from bench.score.metrics import relation_error

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("log", help="a registry log name (intel, aces) or a log path with relations")
    ap.add_argument("-p", "--param", action="append", default=[], help="KEY=VALUE for graph-slam")
    ap.add_argument("--thresholds", default="3,5,10,20", help="whitened-error thresholds (comma-separated)")
    a = ap.parse_args(argv)
    params = {}
    for kv in a.param:
        k, v = kv.split("=", 1)
        try:
            params[k] = int(v)
        except ValueError:
            try:
                params[k] = float(v)
            except ValueError:
                params[k] = v
    ds = open_dataset(a.log)
    if ds.relations is None or not len(ds.relations):
        raise SystemExit(f"{a.log}: no relations to score against")
    est = ESTIMATORS.create("graph-slam", **params)
    est.reset(ds.setup(), np.random.default_rng(0))
    t = time.process_time()
    for fr in ds.frames():
        est.step(fr)
    print(f"{a.log}: {len(est.node_frame)} nodes, {est.loops_accepted} loops accepted, "
          f"{time.process_time() - t:.1f} CPU s")
    n = len(est.node_frame)
    keys = [gtsam.symbol("x", k) for k in range(n)]

    def score(values) -> float:
        E = np.array([[values.atPose2(k).x(), values.atPose2(k).y(), values.atPose2(k).theta()] for k in keys])
        est._all_estimates = lambda: E
        return relation_error(est.trajectory(), ds.relations)["rel_trans_mean"]

    def lm(graph, init):
        p = gtsam.LevenbergMarquardtParams()
        p.setMaxIterations(50)
        return gtsam.LevenbergMarquardtOptimizer(graph, init, p).optimize()

    vals = est.isam.calculateEstimate() if est.isam is not None else est.values
    print(f"  as run: {score(vals):.4f} m")
    plain = [gtsam.BetweenFactorPose2(gtsam.symbol("x", i), gtsam.symbol("x", j), gtsam.Pose2(*rel),
                                      gtsam.noiseModel.Gaussian.Information(np.asarray(info)))
             for i, j, rel, info in est.loop_factors]
    loop_at = [k for k, e in enumerate(est.edges) if e[2] == "loop"]
    w = np.array([math.sqrt(2 * f.error(vals)) for f in plain])
    print(f"  loops' whitened error: median {np.median(w):.2f}, over 3: {(w > 3).sum()}, over 10: {(w > 10).sum()}, "
          f"over 30: {(w > 30).sum()} of {len(w)}")
    print(f"  one LM pass over every factor: {score(lm(est.graph, vals)):.4f} m")
    for T in (float(x) for x in a.thresholds.split(",")):
        cur, drop = vals, set()
        for _ in range(3):
            w = np.array([math.sqrt(2 * f.error(cur)) for f in plain])
            drop = {loop_at[k] for k in np.nonzero(w > T)[0]}
            g = gtsam.NonlinearFactorGraph()
            for k in range(est.graph.size()):
                if k not in drop:
                    g.add(est.graph.at(k))
            cur = lm(g, cur)
        print(f"  loops over {T:g} dropped ({len(drop)}), LM: {score(cur):.4f} m")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
