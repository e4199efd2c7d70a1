"""Which runs a figure or table shows (a scene, an estimator, the sweep, the real logs)."""
from __future__ import annotations

import pandas as pd

from bench.report.style import FASTSLAM_VARIANTS, REAL_ESTIMATORS


# ----------------------------------------------------------------------------- figures
def _scene_of(name):
    from bench.data.scene import is_scene_ref, load_scene

    try:
        return load_scene(name) if is_scene_ref(name) else None
    except Exception:
        return None


def _pick(df, scene, est, experiment="main", seed=None):
    d = df[(df["dataset"] == scene) & (df["estimator"] == est) & (df["status"] == "ok")]
    if "experiment" in d and experiment in set(d["experiment"]):
        d = d[d["experiment"] == experiment]
    if "noise" in d and d["noise"].notna().any():
        pref = d[d["noise"].isin(["gaussian:1", None]) | d["noise"].isna()]
        d = pref if len(pref) else d
    if d.empty:
        return None
    seed = d["seed"].min() if seed is None else seed
    d = d[d["seed"] == seed]
    if not len(d):
        return None
    # several runs left (a suite of several sensors, as the noise suite): the first by name, not by
    # run id (a hash of the code version, so the pick changed whenever the code did)
    keys = [k for k in ("experiment", "sensor", "noise", "run", "run_id") if k in d]
    return d.sort_values(keys, kind="stable", key=lambda c: c.astype(str)).iloc[0]


def conditions(df, scene, est, row) -> str:
    """The sensor and noise of ``row`` when the results hold ``est`` on ``scene`` under several (a
    figure's title then says which it shows), else ''."""
    d = df[(df["dataset"] == scene) & (df["estimator"] == est) & (df["status"] == "ok")]
    cols = [k for k in ("sensor", "noise") if k in d]
    if not cols or len(d[cols].astype(str).drop_duplicates()) < 2:
        return ""
    return ", ".join(f"{row[k]} {k}" for k in cols if str(row.get(k, "")) not in ("", "nan", "None"))


def _n(r):
    v = r.get("p_particles", None)
    try:
        return int(v)
    except (TypeError, ValueError):
        return "?"


def _sweep(df, scene):
    d = df[(df["dataset"] == scene) & df["estimator"].isin(FASTSLAM_VARIANTS) & (df["status"] == "ok")].copy()
    if "p_particles" not in d or d.empty:
        return None
    if "noise" in d and d["noise"].notna().any():
        d = d[d["noise"].isna() | (d["noise"] == "gaussian:1")]
    d["N"] = pd.to_numeric(d["p_particles"], errors="coerce")
    d = d[d["N"].notna()]
    if d["N"].nunique() < 2:
        return None
    return d


def _time_col(df) -> str:
    """CPU time where every run recorded it (it does not grow when other work shares the machine), else wall time."""
    if "cpu_s" in df and len(df) and pd.to_numeric(df["cpu_s"], errors="coerce").notna().all():
        return "cpu_s"
    return "mapping_s"


def _real_logs(df) -> list[str]:
    """Datasets scored on relations (recorded logs), in a stable order."""
    if "rel_trans_mean" not in df:
        return []
    ok = df[(df["status"] == "ok") & pd.to_numeric(df["rel_trans_mean"], errors="coerce").notna()]
    return sorted(ok["dataset"].unique())


def real_map_runs(df) -> set[str]:
    """The runs whose maps the real-log figure draws: the first seed of each estimator per log."""
    wanted = set()
    for ds in _real_logs(df):
        for e in REAL_ESTIMATORS:
            r = _pick(df, ds, e)
            if r is not None:
                wanted.add(str(r["run_id"]))
    return wanted
