"""How stable an estimator's result on a log is: the run repeated under small changes of settings
that should not matter, and the spread of its relation error.

A pose graph has no seed: run twice, it gives the same number, and that number can still rest on
a knife edge (a loop closed or not, an optimum or the one beside it) that a different processor's
last digits, or any harmless setting, would tip. This runs ``fastslam-bench slam LOG -e ESTIMATOR``
with the given parameters, then again with each perturbation added (one at a time), and prints
each run's error (the mean relation error on a log with relations, else the ATE RMSE) and CPU
time, then the spread.

    python scripts/perturbation_spread.py aces -e graph-slam
    python scripts/perturbation_spread.py aces -e graph-slam -p robust_k=1 --json

The default perturbations are graph-slam's: extra iSAM2 updates after a loop (2-8 instead of 3),
the loop confirmation's tolerance (0.08 / 0.12 m instead of 0.1), the loop search's hit radius
(0.09 m instead of 0.1) and reach (2.5 m instead of 2). Give others with ``--vary KEY=VALUE``
(repeatable); each is one run.
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile

GRAPH_PERTURBATIONS = ("loop_updates=2", "loop_updates=4", "loop_updates=5", "loop_updates=6", "loop_updates=8",
                       "loop_confirm_xy=0.08", "loop_confirm_xy=0.12", "loop_hit=0.09", "loop_reach_max=2.5")


def run(log: str, estimator: str, params: list[str], out: str, max_frames: int = 0) -> dict:
    """One ``fastslam-bench slam`` run: (metric name, its value, CPU s)."""
    cmd = [sys.executable, "-m", "bench.cli", "slam", log, "-e", estimator, "--json", "-o", out]
    for p in params:
        cmd += ["-p", p]
    if max_frames:
        cmd += ["--max-frames", str(max_frames)]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{p.stderr[-2000:]}")
    rec = json.loads(p.stdout)
    for metric in ("rel_trans_mean", "ate_rmse"):
        v = rec.get(metric)
        if isinstance(v, (int, float)) and v == v:
            return {"metric": metric, "error": float(v), "cpu_s": rec.get("cpu_s")}
    raise SystemExit(f"{' '.join(cmd)}: the run has neither a relation error nor an ATE")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("log", help="a registry log name or a log file with relations beside it")
    ap.add_argument("-e", "--estimator", default="graph-slam")
    ap.add_argument("-p", "--param", action="append", default=[], help="KEY=VALUE kept in every run")
    ap.add_argument("--vary", action="append", default=None, help="KEY=VALUE: one perturbed run each "
                    "(default: graph-slam's loop settings)")
    ap.add_argument("--max-frames", type=int, default=0, help="only the first N frames of each run")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    vary = a.vary or list(GRAPH_PERTURBATIONS)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for k, extra in enumerate([None] + vary):
            r = run(a.log, a.estimator, a.param + ([extra] if extra else []), f"{tmp}/{k}", a.max_frames)
            rows.append({"perturbation": extra or "(none)", **r})
            if not a.json:
                print(f"{rows[-1]['perturbation']:>24}: {r['metric']} {r['error']:.4f} m, {r['cpu_s']:.1f} CPU s",
                      flush=True)
    errs = [r["error"] for r in rows]
    summary = {"log": a.log, "estimator": a.estimator, "params": a.param, "metric": rows[0]["metric"],
               "runs": len(rows), "min": min(errs), "median": statistics.median(errs), "max": max(errs), "rows": rows}
    if a.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"{a.estimator} on {a.log} {' '.join(a.param)}: {len(rows)} runs, {summary['metric']} min "
              f"{summary['min']:.4f}, median {summary['median']:.4f}, max {summary['max']:.4f} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
