"""The tables: accuracy, Table 1, pairwise comparisons, the claims, failures, the real logs."""
from __future__ import annotations

import math
from functools import partial

import numpy as np
import pandas as pd
from scipy import stats

from bench.schema import short_header
from bench.report.reference import GMAPPING_30, PAPER_TABLE1, PUBLISHED_REAL
from bench.report.selection import _n, _real_logs, _sweep, _time_col
from bench.report.stats import ALPHA, _level, fmt_ci, interaction_verdict, paired, rank_biserial, relative_effect, verdict, wilcoxon
from bench.report.style import CORRECTED, FASTSLAM_VARIANTS, REAL_ESTIMATORS, label, run_label


# ----------------------------------------------------------------------------- tables
# the columns of the main accuracy table and of the noise table (headers from bench.schema)
ACCURACY_COLUMNS = ("ate_rmse", "rpe_trans_rmse", "rpe_rot_rmse", "iou", "iou_tol1", "landmark_rmse", "rel_trans_mean",
                    "rel_rot_mean")


NOISE_COLUMNS = ("ate_rmse", "rpe_trans_rmse", "iou", "ess_frac_mean", "nees_mean")


def accuracy_table(df) -> pd.DataFrame:
    ok = df[df["status"] == "ok"]
    if "experiment" in ok and "main" in set(ok["experiment"]):
        ok = ok[ok["experiment"] == "main"]
    rows = []
    for (ds, run), g in ok.groupby(["dataset", "run"], sort=True):
        row = {"dataset": ds, "run": run_label(run, g["estimator"].iloc[0]), "seeds": int(g["seed"].nunique())}
        for col in ACCURACY_COLUMNS:
            if col in g and pd.to_numeric(g[col], errors="coerce").notna().any():
                row[short_header(col)] = fmt_ci(g[col])
        rows.append(row)
    t = pd.DataFrame(rows).fillna("-")
    return t


def table1(df) -> pd.DataFrame | None:
    """The paper's Table 1: mapping time per scene and variant, and its ratio to plain FastSLAM. The
    time is the process CPU time of the updates where the runs recorded it (else wall time); the
    ratio is taken per seed (runs paired by seed) and given with its spread over seeds."""
    ok = df[(df["status"] == "ok") & df["estimator"].isin(FASTSLAM_VARIANTS) & ~df["dataset"].isin(_real_logs(df))]
    if "experiment" in ok and "main" in set(ok["experiment"]):
        ok = ok[ok["experiment"] == "main"]
    if ok.empty:
        return None
    col = _time_col(ok)
    what = "CPU time (s)" if col == "cpu_s" else "mapping time, wall (s)"
    rows = []
    for sc in sorted(ok["dataset"].unique()):
        base = ok[(ok["dataset"] == sc) & (ok["estimator"] == "fastslam")].set_index("seed")[col]
        for e in FASTSLAM_VARIANTS:
            g = ok[(ok["dataset"] == sc) & (ok["estimator"] == e)]
            if g.empty:
                continue
            paper = PAPER_TABLE1.get(sc, {}).get(e)
            pbase = PAPER_TABLE1.get(sc, {}).get("fastslam")
            t = g.set_index("seed")[col]
            j = t.index.intersection(base.index)
            ratios = (pd.to_numeric(t.loc[j]) / pd.to_numeric(base.loc[j])).to_numpy(float) if len(j) else np.array([])
            row = {"scene": sc, "estimator": label(e), "N": _n(g.iloc[0]), what: fmt_ci(g[col], 2),
                   "ratio to FastSLAM, per seed": fmt_ci(ratios, 2) if len(ratios) else "-"}
            if col == "cpu_s":
                row["wall time (s)"] = fmt_ci(g["mapping_s"], 2)
            row.update({"paper (s)": f"{paper:.2f}" if paper else "-",
                        "paper ratio": f"{paper / pbase:.2f}" if paper and pbase else "-",
                        "step median (ms)": f"{g['step_median_ms'].mean():.2f}"})
            rows.append(row)
    return pd.DataFrame(rows)


def comparisons(df) -> pd.DataFrame:
    ok = df[df["status"] == "ok"]
    rows = []
    pairs_ = [("fastslam-pso", "fastslam"), ("fastslam-de", "fastslam"), ("fastslam-pso", "fastslam-de")]
    scopes = [("all scenes, seeds and N", None)] + [(sc, sc) for sc in sorted(ok["dataset"].unique())]
    tcol = _time_col(ok[ok["estimator"].isin(FASTSLAM_VARIANTS)])
    for metric, mname in (("ate_rmse", "ATE RMSE"), ("rel_trans_mean", "mean relation error"),
                          (tcol, "CPU time" if tcol == "cpu_s" else "mapping time")):
        if metric not in ok:
            continue
        for a, b in pairs_:
            for sname, sc in scopes:
                d = ok if sc is None else ok[ok["dataset"] == sc]
                x, y = paired(d, metric, a, b)
                if len(x) == 0:
                    continue
                p = wilcoxon(x, y)
                rows.append({"metric": mname, "comparison": f"{label(a)} vs {label(b)}", "scope": sname, "pairs": len(x),
                             f"median {label(a)}": f"{np.median(x):.4g}", f"median {label(b)}": f"{np.median(y):.4g}",
                             "median difference": f"{np.median(x - y):+.4g}",
                             "Wilcoxon p": f"{p:.3g}" if np.isfinite(p) else "n/a",
                             "significant (5 %)": "yes" if np.isfinite(p) and p < ALPHA else "no"})
    t = pd.DataFrame(rows)
    if not t.empty:
        t = t.fillna("")
    return t


def claims(df) -> pd.DataFrame:
    ok = df[df["status"] == "ok"]
    rows = []
    # accuracy is the ATE where there is a ground-truth trajectory, else the relation error (real logs)
    acc, acc_name = "ate_rmse", "ATE RMSE (m)"
    if "ate_rmse" not in ok or not pd.to_numeric(ok["ate_rmse"], errors="coerce").notna().any():
        if "rel_trans_mean" in ok:
            acc, acc_name = "rel_trans_mean", "mean relation error (m)"
    # runs with several sensors are tested per sensor: a 20-beam and a 360-beam sensor are different regimes
    sensors = sorted(ok["sensor"].dropna().unique()) if "sensor" in ok and ok["sensor"].notna().any() else []
    if len(sensors) > 1:
        for sen in sensors:
            _general_claims(rows, ok[ok["sensor"] == sen], acc, acc_name, f" ({sen} sensor)")
    else:
        _general_claims(rows, ok, acc, acc_name, "")
    rows.extend(noise_claims(ok, acc, acc_name))
    # accuracy levels off near N = 80 to 90
    for sc in sorted(ok["dataset"].unique()):
        d = _sweep(ok, sc)
        if d is None:
            continue
        d = d[d["estimator"] == "fastslam-pso"]
        if d["N"].nunique() < 3:
            continue
        groups = [g["ate_rmse"].to_numpy(float) for _, g in d.groupby("N")]
        means = d.groupby("N")["ate_rmse"].mean()
        try:
            kw = float(stats.kruskal(*groups).pvalue)
        except ValueError:
            kw = math.nan
        best = means.min()
        level = next((n for n in means.index if (means.loc[means.index >= n] <= 1.1 * best).all()), means.index.max())
        if not np.isfinite(kw) or kw >= ALPHA:
            v = "not significant"
        else:
            v = "supported" if 80 <= level <= 90 else "contradicted"
        rows.append({"claim": f"accuracy levels off near N = 80 to 90 ({sc}, FastSLAM-PSO)", "verdict": v,
                     "evidence": f"mean ATE stays within 10 % of its best from N = {int(level)} on; "
                                 f"Kruskal-Wallis across N: p = {kw:.3g}; mean ATE at N = {int(means.index.min())}: "
                                 f"{means.iloc[0]:.3f} m, at N = {int(means.index.max())}: {means.iloc[-1]:.3f} m"})
    return pd.DataFrame(rows)


def _general_claims(rows, ok, acc, acc_name, tag):
    """The paper's main claims on the runs ``ok`` (one sensor, or all when they share one)."""
    add = partial(_add_row, rows)
    x, y = paired(ok, acc, "fastslam-pso", "fastslam")
    add("FastSLAM-PSO is more accurate than FastSLAM" + tag, x, y, True, acc_name)
    x, y = paired(ok, acc, "fastslam-pso", "fastslam-de")
    add("FastSLAM-PSO is more accurate than FastSLAM-DE" + tag, x, y, True, acc_name)
    tcol = _time_col(ok[ok["estimator"].isin(FASTSLAM_VARIANTS)])
    if tcol in ok:
        x, y = paired(ok, tcol, "fastslam-pso", "fastslam-de")
        add("FastSLAM-PSO is faster than FastSLAM-DE" + tag, x, y, True, "CPU time (s)" if tcol == "cpu_s" else "mapping time (s)")
    if "ess_frac_mean" in ok:
        x, y = paired(ok, "ess_frac_mean", "fastslam-pso", "fastslam")
        add("PSO mitigates particle degeneration (higher N_eff / N than FastSLAM)" + tag, x, y, False, "mean N_eff / N")
    if "distinct_frac_mean" in ok:
        x, y = paired(ok, "distinct_frac_mean", "fastslam-pso", "fastslam")
        add("PSO keeps more distinct particles than FastSLAM" + tag, x, y, False, "mean distinct / N")
    if CORRECTED in set(ok["estimator"]):
        # the paper's move biases the posterior (its weights ignore that PSO moved the particles): put
        # it beside the same move with the weights corrected for it
        x, y = paired(ok, acc, "fastslam-pso", CORRECTED)
        add("The paper's PSO move is more accurate than the same move with corrected weights" + tag, x, y, True, acc_name)
        x, y = paired(ok, "ess_frac_mean", "fastslam-pso", CORRECTED) if "ess_frac_mean" in ok else ([], [])
        add("The paper's PSO move keeps a higher N_eff / N than the move with corrected weights" + tag, x, y, False, "mean N_eff / N")
        if "nees_mean" in ok:
            ok = ok.copy()
            ok["nees_dev"] = np.abs(np.log(pd.to_numeric(ok["nees_mean"], errors="coerce") / 3.0))
            x, y = paired(ok, "nees_dev", CORRECTED, "fastslam-pso")
            add("The move with corrected weights is more consistent than the paper's (particle spread against the "
                "actual error: NEES nearer 3, the pose's dimension)" + tag, x, y, True, "abs(log(mean NEES / 3))")


def noise_claims(ok, acc="ate_rmse", acc_name="ATE RMSE (m)") -> list[dict]:
    """The paper's robustness claims, where the runs vary the noise: PSO is more accurate than
    FastSLAM at the highest gaussian level and under each non-Gaussian family, degrades less as the
    level grows (the interaction), holds in the large scene_2, and keeps more N_eff at high noise;
    per sensor when the runs use several."""
    if "noise" not in ok or ok["noise"].nunique() < 2 or acc not in ok:
        return []
    rows = []
    sensors = sorted(ok["sensor"].dropna().unique()) if "sensor" in ok and ok["sensor"].notna().any() else [None]
    keys = ("dataset", "seed", "p_particles")
    for sen in sensors:
        d = ok if sen is None else ok[ok["sensor"] == sen]
        tag = f" ({sen} sensor)" if sen is not None and len(sensors) > 1 else ""
        levels = sorted({_level(n)[1] for n in d["noise"].dropna() if _level(n)[0] == "gaussian" and np.isfinite(_level(n)[1])})
        tests = []
        if levels:
            tests.append((f"gaussian:{levels[-1]:g}", f"PSO is more accurate than FastSLAM under high noise (gaussian x{levels[-1]:g})"))
        for fam in sorted({_level(n)[0] for n in d["noise"].dropna()} - {"gaussian", "none"}):
            for nz in sorted(n for n in d["noise"].dropna().unique() if _level(n)[0] == fam):
                tests.append((nz, f"PSO is more accurate than FastSLAM under {nz} noise"))
        for nz, claim in tests:
            dn = d[d["noise"] == nz]
            x, y = paired(dn, acc, "fastslam-pso", "fastslam", keys)
            _add_row(rows, claim + tag, x, y, True, acc_name)
        if len(levels) >= 2:
            it = interaction_verdict(d, "fastslam-pso", "fastslam", acc)
            rows.append({"claim": "PSO degrades less than FastSLAM as gaussian noise grows (estimator x level interaction)" + tag,
                         "verdict": it["verdict"],
                         "evidence": f"slope of {acc_name} per unit of noise level, per scene and seed: median "
                                     f"{it['median_slope_a']:.4g} (PSO) vs {it['median_slope_b']:.4g} (FastSLAM) over "
                                     f"{it['pairs']} pairs, median difference {it['median_difference']:+.3g} "
                                     f"(relative effect {_pct(it['relative'])}), r = {it['r']:+.2f}, "
                                     f"Wilcoxon p = {it['p']:.3g}"})
        if "scene_2" in set(d["dataset"]):
            x, y = paired(d[d["dataset"] == "scene_2"], acc, "fastslam-pso", "fastslam", ("seed", "p_particles", "noise"))
            _add_row(rows, "PSO's advantage holds in the large-scale scene_2" + tag, x, y, True, acc_name)
        if levels and "ess_frac_mean" in d:
            dn = d[d["noise"] == f"gaussian:{levels[-1]:g}"]
            for col, what in (("ess_frac_mean", "mean N_eff / N"), ("distinct_frac_mean", "mean distinct / N")):
                if col in dn:
                    x, y = paired(dn, col, "fastslam-pso", "fastslam", keys)
                    _add_row(rows, f"PSO mitigates degeneration under high noise ({what}, gaussian x{levels[-1]:g})" + tag,
                             x, y, False, what)
    return rows


def _add_row(rows, claim, x, y, lower, what):
    if len(x) == 0:
        rows.append({"claim": claim, "verdict": "not tested", "evidence": f"no paired runs for {what}"})
        return
    v, p = verdict(x, y, lower)
    rows.append({"claim": claim, "verdict": v,
                 "evidence": (f"{what}: median {np.median(x):.4g} vs {np.median(y):.4g} over {len(x)} paired runs, median "
                              f"difference {np.median(x - y):+.3g} (relative effect {_pct(relative_effect(x, y))}), "
                              f"r = {rank_biserial(x, y):+.2f}, Wilcoxon p = {p:.3g}")
                 if np.isfinite(p) else f"{what}: {len(x)} pairs, no test possible"})


def _pct(rel) -> str:
    return f"{rel:+.1%}" if np.isfinite(rel) else "n/a"


def failures_table(df) -> pd.DataFrame:
    bad = df[df["status"] != "ok"]
    if bad.empty:
        return pd.DataFrame()
    cols = ["status", "run", "dataset", "seed", "error"]
    gone = bad["error"].fillna("").astype(str).str.startswith("log not available")
    rows = []
    for ds, g in bad[gone].groupby("dataset", sort=True):  # one row per public log that could not be had
        rows.append({"status": "skipped", "run": f"all {len(g)} runs", "dataset": ds, "seed": "",
                     "error": f"log not available here: fetch it with `fastslam-bench data fetch {ds}`, or set "
                              "FASTSLAM_BENCH_DATA to a mirror, and run the suite again"})
    bad = bad[~gone]
    t = bad[[c for c in cols if c in bad]].copy()
    t["status"] = t["status"].map(lambda s: f"FAILED ({s})" if s in ("failed", "timeout") else s)
    t["error"] = t["error"].fillna("").map(lambda s: str(s)[:160])
    # in the order of the runs, not of the store's folder listing: a rerun renders the same table
    t = t.sort_values([c for c in ("status", "run", "dataset", "seed") if c in t], kind="stable")
    if rows:
        t = pd.concat([pd.DataFrame(rows), t], ignore_index=True)
    return t.reset_index(drop=True)


def real_table(df):
    """Per log and run: the mean over seeds of each seed's mean relation error, with its 95 % CI,
    beside the OpenSLAM GMapping measurement and the published figures."""
    logs = _real_logs(df)
    if not logs:
        return None
    ok = df[(df["status"] == "ok") & df["dataset"].isin(logs)]
    rows = []
    for ds in logs:
        d = ok[ok["dataset"] == ds]
        order = sorted(d["run"].unique(), key=lambda r: (REAL_ESTIMATORS.index(d[d["run"] == r]["estimator"].iloc[0])
                                                           if d[d["run"] == r]["estimator"].iloc[0] in REAL_ESTIMATORS else 99, r))
        for run in order:
            g = d[d["run"] == run].sort_values("seed")
            num = lambda c: pd.to_numeric(g[c], errors="coerce") if c in g else pd.Series(dtype=float)  # noqa: E731
            rows.append({
                "log": ds, "run": run_label(run, g["estimator"].iloc[0]), "seeds": int(g["seed"].nunique()),
                "translation (m), mean [95 % CI]": fmt_ci(g["rel_trans_mean"]),
                "per seed (m)": " / ".join(f"{v:.3f}" for v in num("rel_trans_mean")),
                "std over relations (m)": f"{num('rel_trans_std').mean():.3f}",
                "rotation (deg)": fmt_ci(g["rel_rot_mean"], 2),
                "CPU per processed scan (ms)": f"{num('cpu_ms_per_scan').mean():.1f}" if num("cpu_ms_per_scan").notna().any() else "-",
                "N_eff / N": fmt_ci(g["ess_frac_mean"], 2) if num("ess_frac_mean").notna().any() else "-",
            })
        if ds in GMAPPING_30:
            gm = GMAPPING_30[ds]
            rows.append({"log": ds, "run": "OpenSLAM GMapping, 30 particles (measured, C++ build, 2026-12)", "seeds": "",
                         "translation (m), mean [95 % CI]": gm["translation (m)"], "rotation (deg)": gm["rotation (deg)"],
                         "CPU per processed scan (ms)": gm["CPU per processed scan (ms)"]})
        for k, v in PUBLISHED_REAL.get(ds, {}).items():
            rows.append({"log": ds, "run": f"published: {k}", "seeds": "", "translation (m), mean [95 % CI]": v})
    return pd.DataFrame(rows).fillna("")
