"""graph-slam on a whole log: the relation error of iSAM2's estimate, of Levenberg-Marquardt over the
whole graph from it (docs/graph-slam.md, "What was tried"), and of the final pass (``finish()``,
what a run scores; docs/graph-slam.md#the-final-pass).

    python scripts/graph_whole_log.py intel
    python scripts/graph_whole_log.py aces submap_nodes=40 loop_candidates=4

Arguments after the log are the estimator's parameters (KEY=VALUE, as ``slam -p``). The graph has
no randomness: one run per log and setting.
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", help="a registry log name or a log / bag path")
    ap.add_argument("params", nargs="*", help="KEY=VALUE estimator parameters")
    ap.add_argument("--lm-iterations", type=int, default=100)
    args = ap.parse_args(argv)

    from algorithms import ESTIMATORS
    from algorithms.graph_slam import _poses
    from bench.cli.runs import _parse_params
    from bench.data.sources import open_dataset
    from bench.score.metrics import relation_error

    params = _parse_params(args.params)
    ds = open_dataset(args.log)
    if ds.relations is None or not len(ds.relations):
        raise SystemExit(f"{args.log}: no relations to score against")
    est = ESTIMATORS.create("graph-slam", **params)
    est.reset(ds.setup(), np.random.default_rng(0))
    t0 = time.process_time()
    for f in ds.frames():
        est.step(f)
    cpu = time.process_time() - t0
    r0 = relation_error(est.trajectory(), ds.relations)
    print(f"{args.log} {params}: iSAM2 {r0['rel_trans_mean']:.4f} m {r0['rel_rot_mean']:.3f} deg, {cpu:.1f} CPU s, "
          f"{len(est.node_frame)} nodes, loops {est.loops_accepted} accepted of {est.loops_tried} tried", flush=True)
    t1 = time.process_time()
    values, iterations = est.batch_optimise(max_iterations=args.lm_iterations)  # the online factors only
    lm_cpu = time.process_time() - t1
    if est.final_pass:
        t2 = time.process_time()
        est.finish()
        r2 = relation_error(est.trajectory(), ds.relations)
        s = est.summary()
        print(f"{args.log} {params}: the final pass ({s['final_constraints']} constraints of {s['final_tried']} "
              f"matches, {s['final_iterations']} LM iterations, {time.process_time() - t2:.1f} CPU s): "
              f"{r2['rel_trans_mean']:.4f} m {r2['rel_rot_mean']:.3f} deg", flush=True)
    est.final_done = True  # the trajectory of LM's solution over the online factors
    est.est = _poses(values, len(est.node_frame))
    r1 = relation_error(est.trajectory(), ds.relations)
    print(f"{args.log} {params}: LM from iSAM2's estimate ({iterations} iterations, {lm_cpu:.1f} CPU s): "
          f"{r1['rel_trans_mean']:.4f} m {r1['rel_rot_mean']:.3f} deg")
    return 0


if __name__ == "__main__":
    sys.exit(main())
