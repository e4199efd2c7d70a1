"""The figures: the paper's Figures 1-10, degeneration, noise curves, CPU time, the real logs' maps."""
from __future__ import annotations

import math

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from bench.report.selection import _n, _pick, _scene_of, _sweep, _time_col, conditions
from bench.report.stats import _level, mean_ci
from bench.report.style import ESTIMATORS_ORDER, FASTSLAM_VARIANTS, REAL_ESTIMATORS, colour, label


def fig_maps_and_paths(doc, df, series, scene, num):
    sc = _scene_of(scene)
    rows = [(e, _pick(df, scene, e)) for e in FASTSLAM_VARIANTS]
    rows = [(e, r) for e, r in rows if r is not None and str(r["run_id"]) in series]
    if not rows or sc is None:
        return
    from bench.report.plots import draw_occupancy

    fig, axes = plt.subplots(1, len(rows) + 1, figsize=(4.2 * (len(rows) + 1) * max(1, sc.map_spec.width / sc.map_spec.height / 1.6), 4.0),
                             squeeze=False)
    ax = axes[0][0]
    draw_occupancy(ax, sc.occ, sc.map_spec)
    gt = sc.ground_truth()
    ax.plot(gt[:, 0], gt[:, 1], "-", color="black", lw=1.2, label="ground truth")
    ax.set_title("ground truth", fontsize=9)
    for ax, (e, r) in zip(axes[0][1:], rows):
        s = series[str(r["run_id"])]
        m = s.get("own_map", s.get("map"))
        if m is not None:
            draw_occupancy(ax, m.astype(float), sc.map_spec, prob=True)
        else:
            draw_occupancy(ax, sc.occ, sc.map_spec)
        g = s.get("gt", gt)
        ax.plot(g[:, 0], g[:, 1], "--", color="black", lw=0.9, label="ground truth")
        ax.plot(s["traj"][:, 0], s["traj"][:, 1], "-", color="tab:green", lw=1.3, label="estimate")
        cond = conditions(df, scene, e, r)
        ax.set_title(f"{label(e)} (N={_n(r)}, seed {int(r['seed'])})\n{cond + ': ' if cond else ''}ATE "
                     f"{r['ate_rmse']:.3f} m", fontsize=9)
    axes[0][1].legend(loc="best", fontsize=7)
    doc.fig(fig, f"fig{num}_{scene}_maps", f"Figure {num}: {scene}: maps and trajectories (estimate green, ground truth dashed) "
                                          "of FastSLAM, FastSLAM-PSO and FastSLAM-DE")


def fig_xy(doc, df, series, scene, num):
    rows = [(e, _pick(df, scene, e)) for e in FASTSLAM_VARIANTS]
    rows = [(e, r) for e, r in rows if r is not None and "gt" in series.get(str(r["run_id"]), {})]
    if not rows:
        return
    fig, axes = plt.subplots(2, 2, figsize=(11, 6), sharex=True)
    g = series[str(rows[0][1]["run_id"])]
    t = g["t"] - g["t"][0]
    axes[0][0].plot(t, g["gt"][:, 0], color="black", lw=1.5, label="ground truth")
    axes[0][1].plot(t, g["gt"][:, 1], color="black", lw=1.5, label="ground truth")
    for e, r in rows:
        s = series[str(r["run_id"])]
        tt = s["t"] - s["t"][0]
        axes[0][0].plot(tt, s["traj"][:, 0], color=colour(e), lw=1, label=label(e))
        axes[0][1].plot(tt, s["traj"][:, 1], color=colour(e), lw=1, label=label(e))
        axes[1][0].plot(tt, s["traj"][:, 0] - s["gt"][:, 0], color=colour(e), lw=1, label=label(e))
        axes[1][1].plot(tt, s["traj"][:, 1] - s["gt"][:, 1], color=colour(e), lw=1, label=label(e))
    for ax, yl in zip(axes.flat, ["X (m)", "Y (m)", "X error (m)", "Y error (m)"]):
        ax.set_ylabel(yl)
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("time (s)")
    axes[0][0].legend(fontsize=7)
    cond = conditions(df, scene, rows[0][0], rows[0][1])
    doc.fig(fig, f"fig{num}_{scene}_xy", f"Figure {num}: {scene}: X and Y over time against the ground truth, and their deviation"
            + (f" ({cond}, seed {int(rows[0][1]['seed'])})" if cond else ""))


def fig_sweep_deviation(doc, df, scene, num):
    d = _sweep(df, scene)
    if d is None:
        return
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    for e in FASTSLAM_VARIANTS:
        de = d[d["estimator"] == e]
        if de.empty:
            continue
        for ax, col in zip(axes, ("ate_rmse", "final_error")):
            g = de.groupby("N")[col]
            ns = sorted(g.groups)
            m = np.array([mean_ci(g.get_group(n))[:3] for n in ns])
            ax.plot(ns, m[:, 0], "o-", color=colour(e), label=label(e))
            ax.fill_between(ns, m[:, 1], m[:, 2], color=colour(e), alpha=0.15)
    axes[0].set_ylabel("trajectory deviation: ATE RMSE (m)")
    axes[1].set_ylabel("final position error (m)")
    for ax in axes:
        ax.set_xlabel("particles N")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    doc.fig(fig, f"fig{num}_{scene}_sweep", f"Figure {num}: {scene}: trajectory deviation for {_n_range(d['N'])} "
            "(mean and 95 % CI over seeds)")


def _n_range(ns) -> str:
    """The particle counts swept, as a caption says them: 'N = 10 to 100' or 'N = 10, 30, 50'."""
    ns = sorted({int(n) for n in ns})
    if len(ns) == 1:
        return f"N = {ns[0]}"
    steps = set(np.diff(ns).tolist())
    if len(ns) > 3 and len(steps) <= 2:  # an even sweep, perhaps with one gap
        return f"N = {ns[0]} to {ns[-1]}"
    return "N = " + ", ".join(str(n) for n in ns)


def fig_sweep_maps(doc, df, series, scene="scene_1", est="fastslam-pso", num=10):
    d = _sweep(df, scene)
    sc = _scene_of(scene)
    if d is None or sc is None:
        return
    d = d[d["estimator"] == est]
    if d.empty:
        return
    seed = d["seed"].min()
    d = d[d["seed"] == seed].sort_values("N")
    d = d[[("own_map" in series.get(str(r), {})) or ("map" in series.get(str(r), {})) for r in d["run_id"]]]
    if d.empty:
        return
    from bench.report.plots import draw_occupancy

    n = len(d)
    cols = min(5, n)
    rws = int(math.ceil(n / cols))
    fig, axes = plt.subplots(rws, cols, figsize=(3.6 * cols, 2.2 * rws), squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for ax, (_, r) in zip(axes.flat, d.iterrows()):
        s = series[str(r["run_id"])]
        ax.axis("on")
        draw_occupancy(ax, s.get("own_map", s.get("map")).astype(float), sc.map_spec, prob=True)
        ax.plot(s["traj"][:, 0], s["traj"][:, 1], color="tab:green", lw=0.8)
        ax.set_title(f"N = {int(r['N'])}: ATE {r['ate_rmse']:.2f} m", fontsize=8)
        ax.set_xlabel("")
        ax.set_ylabel("")
        ax.tick_params(labelsize=6)
    doc.fig(fig, f"fig{num}_{scene}_maps_by_N", f"Figure {num}: maps of {scene} built by {label(est)} for {_n_range(d['N'])} "
            f"(seed {int(seed)})")


def fig_degeneration(doc, df, series, scenes):
    have = [(sc, e) for sc in scenes for e in FASTSLAM_VARIANTS]
    fig, axes = plt.subplots(2, len(scenes), figsize=(5 * len(scenes), 6), squeeze=False)
    drawn = False
    for j, sc in enumerate(scenes):
        for e in FASTSLAM_VARIANTS:
            d = df[(df["dataset"] == sc) & (df["estimator"] == e) & (df["status"] == "ok")]
            if "experiment" in d and "main" in set(d["experiment"]):
                d = d[d["experiment"] == "main"]
            curves_e = [series[str(r)]["ess_frac"] for r in d["run_id"] if "ess_frac" in series.get(str(r), {})]
            curves_d = [series[str(r)]["distinct"] / max(_n(row), 1) if isinstance(_n(row), int) else series[str(r)]["distinct"]
                        for r, (_, row) in zip(d["run_id"], d.iterrows()) if "distinct" in series.get(str(r), {})]
            for ax, curves in ((axes[0][j], curves_e), (axes[1][j], curves_d)):
                if not curves:
                    continue
                L = min(len(c) for c in curves)
                m = np.nanmean(np.array([c[:L] for c in curves], float), axis=0)
                w = max(1, L // 50)
                ms = pd.Series(m).rolling(w, min_periods=1).mean()
                ax.plot(np.arange(L), ms, color=colour(e), label=label(e))
                drawn = True
        axes[0][j].set_title(sc, fontsize=9)
        axes[0][j].set_ylabel("N_eff / N (before resampling)")
        axes[1][j].set_ylabel("distinct particles / N")
        axes[1][j].set_xlabel("frame")
        for ax in axes[:, j]:
            ax.set_ylim(0, 1.05)
            ax.grid(alpha=0.3)
    if not drawn or not have:
        plt.close(fig)
        return
    axes[0][0].legend(fontsize=7)
    doc.fig(fig, "fig_degeneration", "Effective sample size and particle diversity over time (mean over seeds, smoothed): "
                                     "the degeneration the paper claims PSO mitigates")


def fig_noise(doc, df):
    d = df[(df["status"] == "ok") & df["noise"].notna()] if "noise" in df else pd.DataFrame()
    if d.empty or d["noise"].nunique() < 2:
        return None
    order = sorted(d["noise"].unique(), key=lambda s: (s.split(":")[0], float(s.split(":")[1]) if ":" in s else 0))
    fig, ax = plt.subplots(figsize=(max(6, 1.1 * len(order)), 3.8))
    ests = [e for e in d["estimator"].unique()]
    wdt = 0.8 / max(1, len(ests))
    for k, e in enumerate(ests):
        m = [mean_ci(d[(d["estimator"] == e) & (d["noise"] == nz)]["ate_rmse"]) for nz in order]
        x = np.arange(len(order)) + k * wdt
        mu = np.array([v[0] for v in m])
        err = np.array([[v[0] - v[1] if np.isfinite(v[1]) else 0 for v in m], [v[2] - v[0] if np.isfinite(v[2]) else 0 for v in m]])
        ax.bar(x, mu, wdt, yerr=err, color=colour(e), label=label(e), capsize=2)
    ax.set_xticks(np.arange(len(order)) + 0.4 - wdt / 2)
    ax.set_xticklabels(order, rotation=30, fontsize=8)
    ax.set_ylabel("ATE RMSE (m)")
    ax.set_yscale("log")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, axis="y")
    doc.fig(fig, "fig_noise", "Accuracy as the noise model and level change (mean and 95 % CI over seeds)")
    return order


def fig_noise_curves(doc, df):
    """ATE and N_eff / N against the noise setting, one column per (sensor, scene), one line per estimator."""
    d = df[(df["status"] == "ok") & df["noise"].notna()] if "noise" in df else pd.DataFrame()
    if d.empty or d["noise"].nunique() < 2:
        return
    order = sorted(d["noise"].unique(), key=lambda v: (_level(v)[0] != "gaussian", _level(v)[0], _level(v)[1]))
    sensors = sorted(d["sensor"].dropna().unique()) if "sensor" in d and d["sensor"].notna().any() else [None]
    cols = [(sen, sc) for sen in sensors for sc in sorted(d["dataset"].unique())]
    fig, axes = plt.subplots(2, len(cols), figsize=(4.6 * len(cols), 6.4), squeeze=False)
    x = np.arange(len(order))
    for j, (sen, sc) in enumerate(cols):
        dd = d[(d["dataset"] == sc) & ((d["sensor"] == sen) if sen is not None else True)]
        for e in [e for e in ESTIMATORS_ORDER if e in set(dd["estimator"])]:
            de = dd[dd["estimator"] == e]
            for i, (col, ax) in enumerate((("ate_rmse", axes[0][j]), ("ess_frac_mean", axes[1][j]))):
                if col not in de or not pd.to_numeric(de[col], errors="coerce").notna().any():
                    continue
                m = [mean_ci(de[de["noise"] == nz][col]) for nz in order]
                mu = np.array([v[0] for v in m])
                lo = np.array([v[1] if np.isfinite(v[1]) else v[0] for v in m])
                hi = np.array([v[2] if np.isfinite(v[2]) else v[0] for v in m])
                ax.plot(x, mu, "o-", color=colour(e), label=label(e), lw=1.2, ms=3)
                ax.fill_between(x, lo, hi, color=colour(e), alpha=0.15)
        axes[0][j].set_title(f"{sc}" + (f", {sen} sensor" if sen else ""), fontsize=9)
        axes[0][j].set_ylabel("ATE RMSE (m)")
        axes[0][j].set_yscale("log")
        axes[1][j].set_ylabel("mean N_eff / N")
        axes[1][j].set_ylim(0, 1.05)
        for ax in axes[:, j]:
            ax.set_xticks(x)
            ax.set_xticklabels(order, rotation=35, fontsize=7)
            ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    doc.fig(fig, "fig_noise_curves", "Accuracy (top) and effective sample size (bottom) against the noise model and level, "
                                     "per sensor and scene (mean and 95 % CI over seeds)")


def fig_time_vs_n(doc, df, scenes):
    fig, axes = plt.subplots(1, len(scenes), figsize=(5 * len(scenes), 3.6), squeeze=False)
    drawn = False
    for ax, sc in zip(axes[0], scenes):
        d = _sweep(df, sc)
        if d is None:
            continue
        for e in FASTSLAM_VARIANTS:
            de = d[d["estimator"] == e]
            if de.empty:
                continue
            col = _time_col(de)
            g = de.groupby("N")[col].mean()
            ax.plot(g.index, g.values, "o-", color=colour(e), label=label(e))
            drawn = True
        ax.set_title(sc, fontsize=9)
        ax.set_xlabel("particles N")
        ax.set_ylabel("CPU time of the updates (s)" if _time_col(d) == "cpu_s" else "mapping time, wall (s)")
        ax.grid(alpha=0.3)
    if not drawn:
        plt.close(fig)
        return
    axes[0][0].legend(fontsize=7)
    doc.fig(fig, "fig_time_vs_n", "Mapping time as N grows (mean over seeds, this machine; process CPU time of the "
                                  "updates where the runs recorded it, which a busy machine does not inflate as it does wall time)")


def fig_real_maps(doc, df, series, log, num):
    from bench.report.plots import draw_occupancy
    from algorithms.types import MapSpec

    rows = [(e, _pick(df, log, e)) for e in REAL_ESTIMATORS]
    rows = [(e, r) for e, r in rows if r is not None and "traj" in series.get(str(r["run_id"]), {})]
    if not rows:
        return
    fig, axes = plt.subplots(1, len(rows), figsize=(4.6 * len(rows), 4.8), squeeze=False)
    for ax, (e, r) in zip(axes[0], rows):
        s = series[str(r["run_id"])]
        if "map" in s and "map_spec" in s:
            prob, sp = s["map"].astype(np.float32), s["map_spec"]
            spec = MapSpec(float(sp[0]), (float(sp[1]), float(sp[2])), prob.shape)
            draw_occupancy(ax, prob, spec, prob=True)
        tr = s["traj"]
        ax.plot(tr[:, 0], tr[:, 1], "-", color="tab:red", lw=0.6)
        ax.set_aspect("equal")
        ax.set_title(f"{label(e)} (seed {int(r['seed'])})\nrelation error {float(r['rel_trans_mean']):.3f} m, "
                     f"{float(r['rel_rot_mean']):.2f} deg", fontsize=9)
        ax.tick_params(labelsize=7)
    doc.fig(fig, f"fig{num}_{log}_maps", f"Figure {num}: {log}: the map each estimator's trajectory builds (one shared "
                                         "rasteriser, the scans laid along the estimated poses) and the trajectory (red). "
                                         "A map that doubles walls is a trajectory that failed to close a loop.")


def fig_real_ess(doc, df, series, logs, num):
    fig, axes = plt.subplots(1, len(logs), figsize=(5.5 * len(logs), 3.4), squeeze=False)
    drawn = False
    for ax, ds in zip(axes[0], logs):
        for e in FASTSLAM_VARIANTS:
            d = df[(df["dataset"] == ds) & (df["estimator"] == e) & (df["status"] == "ok")]
            for k, rid in enumerate(d["run_id"]):
                es = series.get(str(rid), {}).get("ess_frac")
                if es is None:
                    continue
                es = np.asarray(es, float)
                f = np.flatnonzero(np.isfinite(es))  # the processed scans
                if len(f) < 2:
                    continue
                sm = pd.Series(es[f]).rolling(max(1, len(f) // 60), min_periods=1).mean()
                ax.plot(f, sm, color=colour(e), lw=0.9, alpha=0.8, label=label(e) if k == 0 else None)
                drawn = True
        ax.set_title(ds, fontsize=9)
        ax.set_xlabel("frame")
        ax.set_ylabel("N_eff / N before resampling")
        ax.set_ylim(0, 1.05)
        ax.grid(alpha=0.3)
    if not drawn:
        plt.close(fig)
        return
    axes[0][0].legend(fontsize=7)
    doc.fig(fig, f"fig{num}_real_ess", f"Figure {num}: effective sample size at each processed scan (one line per seed, "
                                       "smoothed) on the real logs")
