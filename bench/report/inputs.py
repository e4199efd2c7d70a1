"""Loading a report's input: a results store or a committed report's compact files."""
from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pandas as pd

from bench.errors import BenchError


# ----------------------------------------------------------------------------- inputs
def collect(source) -> tuple[pd.DataFrame, dict]:
    """(results DataFrame, series) from a results store or a report folder."""
    src = Path(source)
    if (src / "results.csv").exists() and not (src / "runs").exists():
        df = pd.read_csv(src / "results.csv")
        series = {}
        if (src / "series.npz").exists():
            with np.load(src / "series.npz", allow_pickle=False) as z:
                for k in z.files:
                    rid, _, name = k.partition("/")
                    series.setdefault(rid, {})[name] = z[k]
        return df, series
    from bench.run.store import load_results  # the store only: a report never runs anything

    df = load_results(src)
    if df.empty:
        raise BenchError(f"{src}: the results table is empty")
    series = {}
    truths = {}  # ground truths by content: every estimator's run of a dataset keeps the same file
    for _, r in df.iterrows():
        d = src / "runs" / str(r["run_id"])
        s = {}
        if (d / "trajectory.tum").exists():
            from bench.data.formats import read_tum

            t, p = read_tum(d / "trajectory.tum")
            s["t"] = t
            s["traj"] = p.astype(np.float32)
            if (d / "ground_truth.tum").exists():
                key = hashlib.sha256((d / "ground_truth.tum").read_bytes()).digest()
                if key not in truths:
                    truths[key] = read_tum(d / "ground_truth.tum")[1].astype(np.float32)
                s["gt"] = truths[key].copy()
        if (d / "diagnostics.csv").exists():
            diag = pd.read_csv(d / "diagnostics.csv")
            for c in ("ess_frac", "distinct"):
                if c in diag:
                    s[c] = diag[c].to_numpy(np.float32)
        if s:
            series[str(r["run_id"])] = s
    return df, series


def _attach_maps(source, df, series, wanted):
    src = Path(source)
    if not (src / "runs").exists():
        return
    from bench.data.formats import read_map

    for rid in wanted:
        for key, name in (("map", "map.yaml"), ("own_map", "own_map.yaml")):
            f = src / "runs" / rid / name
            if f.exists():
                prob, spec = read_map(f)
                series.setdefault(rid, {})[key] = prob.astype(np.float16)
                series[rid][key + "_spec"] = np.array([spec.resolution, spec.origin[0], spec.origin[1]])


def save_compact(out: Path, df: pd.DataFrame, series: dict):
    df.to_csv(out / "results.csv", index=False)
    flat = {f"{rid}/{k}": v for rid, s in series.items() for k, v in s.items()}
    np.savez_compressed(out / "series.npz", **flat)
