"""Measure grid FastSLAM over seeds, one process, one run at a time (docs/corridors.md).

Prints one line per run (dataset, estimator, parameters, seed, ATE RMSE or the mean relation
error, N_eff / N, CPU per processed scan) and a mean / min / max line per group.

    NUMBA_NUM_THREADS=1 python scripts/corridors.py corridor_ring long_loop --sensor lidar-2d --seeds 0-9
    NUMBA_NUM_THREADS=1 python scripts/corridors.py ../shared/data/real/aces.clf.gz --seeds 0-5
    python scripts/corridors.py scene_2 --sensor reference --noise gaussian:1 --seeds 0-4 -p blind_ratio=0
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from algorithms import ESTIMATORS  # noqa: E402
from bench.data.sources import dataset_kind  # noqa: E402
from bench.run import execute  # noqa: E402
from bench.run.specs import DataSpec, RunSpec, normalise_params, parse_estimator  # noqa: E402


def seeds(text):
    out = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b or a) + 1))
    return out


def value(v):
    try:
        return json.loads(v)
    except json.JSONDecodeError:
        return v


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("datasets", nargs="+")
    ap.add_argument("-e", "--estimators", default="fastslam", help="comma-separated registered names")
    ap.add_argument("--seeds", type=seeds, default=[0])
    ap.add_argument("--sensor")
    ap.add_argument("--noise")
    ap.add_argument("-p", "--param", action="append", default=[], help="KEY=VALUE (repeat)")
    a = ap.parse_args()
    extra = {k: value(v) for k, v in (p.split("=", 1) for p in a.param)}
    for ref in a.datasets:
        p = Path(ref)
        kind = dataset_kind(p)
        ds = DataSpec(kind=kind, ref=str(p.resolve()) if kind != "scene" else ref, sensor=a.sensor, noise=a.noise)
        for est in a.estimators.split(","):
            name, inline = parse_estimator(est)
            params = normalise_params(ESTIMATORS.get(name), {**inline, **extra})
            vals = []
            for s in a.seeds:
                spec = RunSpec(suite="corridors", experiment="measure", estimator=name,
                               params=tuple(sorted(params.items())), data=ds, seed=s)
                rec = execute(spec)["record"]
                key = "rel_trans_mean" if kind != "scene" else "ate_rmse"
                v = rec.get(key, float("nan"))
                vals.append(v)
                print(f"{ds.label}\t{est}\t{json.dumps(extra)}\tseed {s}\t{key} {v:.4f}\tN_eff/N {rec.get('ess_frac_mean', float('nan')):.3f}"
                      f"\tcpu/scan {rec.get('cpu_ms_per_scan', float('nan')):.1f} ms\t{rec['status']} {rec.get('error', '')}", flush=True)
            ok = [v for v in vals if v == v]
            if ok:
                print(f"{ds.label}\t{est}\t{json.dumps(extra)}\tseeds {a.seeds[0]}-{a.seeds[-1]}\tmean {sum(ok) / len(ok):.4f}"
                      f"\tmin {min(ok):.4f}\tmax {max(ok):.4f}", flush=True)


if __name__ == "__main__":
    main()
