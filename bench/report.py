"""Reports: Markdown + self-contained HTML from a results table, matching the paper's Figures 1-10
and Table 1, plus the statistics the paper lacks (confidence intervals, paired tests, degeneration
diagnostics, a claims table).

Input is either a results store (``results/<suite>/`` with ``runs/``) or a report folder that
holds ``results.csv`` and ``series.npz`` (what a report writes beside itself, so a committed report
can be regenerated from committed files: ``fastslam-bench report reports/paper -o reports/paper``).
"""
from __future__ import annotations

import base64
import datetime as _dt
import html
import json
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from scipy import stats  # noqa: E402
from tabulate import tabulate  # noqa: E402

from .errors import BenchError, ConfigError  # noqa: E402
from .schema import short_header  # noqa: E402

FASTSLAM_VARIANTS = ["fastslam", "fastslam-pso", "fastslam-de"]
CORRECTED = "fastslam-pso-cw"  # the paper's move with the weights corrected for it
LABELS = {"fastslam": "FastSLAM", "fastslam-pso": "FastSLAM-PSO", "fastslam-de": "FastSLAM-DE", "ekf-slam": "EKF-SLAM",
          "fastslam-pso-cw": "FastSLAM-PSO, weights corrected",
          "kiss-icp": "KISS-ICP", "odometry": "odometry", "fastslam-landmarks": "FastSLAM 1.0 (landmarks)",
          "fastslam-landmarks-pso": "FastSLAM 1.0-PSO", "fastslam-landmarks-de": "FastSLAM 1.0-DE"}
_PALETTE = ["#2ca02c", "#1f77b4", "#d62728", "#9467bd", "#ff7f0e", "#7f7f7f", "#8c564b", "#e377c2", "#17becf", "#bcbd22"]
PAPER_TABLE1 = {  # mapping time (s) of the paper's Table 1
    "scene_1": {"fastslam": 4101.97, "fastslam-de": 7867.45, "fastslam-pso": 7140.36},
    "scene_2": {"fastslam": 7334.88, "fastslam-de": 16145.49, "fastslam-pso": 15157.20},
    "scene_3": {"fastslam": 6159.54, "fastslam-de": 12651.77, "fastslam-pso": 11456.88},
}
PUBLISHED_REAL = {  # ../shared/data/README.md (Kuemmerle et al. 2009)
    "intel": {"odometry alone": "7.37 +- 14.35 m, 39.2 deg", "RBPF / GMapping, 50 particles": "0.070 +- 0.083 m",
              "graph mapping": "0.031 +- 0.026 m"},
    "aces": {"odometry alone": "0.55 +- 2.68 m, 2.3 deg", "RBPF / GMapping, 50 particles": "0.060 +- 0.049 m",
             "graph mapping": "0.044 +- 0.044 m"},
}
# OpenSLAM GMapping (C++) on the same raw logs with 30 particles, measured on this machine kind and
# stated in issue 10: mean +- std of the translational relation error, rotational error, CPU time
GMAPPING_30 = {
    "intel": {"translation (m)": "0.047 +- 0.042", "rotation (deg)": "1.9", "CPU per processed scan (ms)": "66-86"},
    "aces": {"translation (m)": "0.055 +- 0.070", "rotation (deg)": "1.1", "CPU per processed scan (ms)": "66-86"},
}
REAL_ESTIMATORS = ["fastslam", "fastslam-pso", "fastslam-de", "kiss-icp", "odometry"]
ALPHA = 0.05


_COLOURS = {"fastslam": "#2ca02c", "fastslam-pso": "#1f77b4", "fastslam-de": "#d62728", "fastslam-pso-cw": "#9467bd",
            "fastslam-landmarks": "#8c564b", "fastslam-landmarks-pso": "#17becf", "fastslam-landmarks-de": "#e377c2",
            "odometry": "#7f7f7f", "kiss-icp": "#bcbd22", "ekf-slam": "#ff7f0e"}


def colour(estimator: str) -> str:
    """One colour per estimator, the same in every figure and every process (green for plain
    FastSLAM, as the paper); an estimator without one gets a colour from a stable hash of its name."""
    if estimator in _COLOURS:
        return _COLOURS[estimator]
    import hashlib

    return _PALETTE[int(hashlib.sha1(estimator.encode()).hexdigest(), 16) % len(_PALETTE)]


def label(estimator: str) -> str:
    return LABELS.get(estimator, estimator)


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
    from .runner import load_results

    df = load_results(src)
    if df.empty:
        raise BenchError(f"{src}: the results table is empty")
    series = {}
    for _, r in df.iterrows():
        d = src / "runs" / str(r["run_id"])
        s = {}
        if (d / "trajectory.tum").exists():
            from .formats import read_tum

            t, p = read_tum(d / "trajectory.tum")
            s["t"] = t
            s["traj"] = p.astype(np.float32)
            if (d / "ground_truth.tum").exists():
                s["gt"] = read_tum(d / "ground_truth.tum")[1].astype(np.float32)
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
    from .formats import read_map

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


# ----------------------------------------------------------------------------- statistics
def mean_ci(x) -> tuple[float, float, float, int]:
    """Mean and 95 % t-interval over seeds."""
    x = np.asarray(pd.to_numeric(pd.Series(x), errors="coerce").dropna(), float)
    n = len(x)
    if n == 0:
        return (math.nan, math.nan, math.nan, 0)
    m = float(x.mean())
    if n < 2:
        return (m, math.nan, math.nan, n)
    h = float(stats.t.ppf(0.975, n - 1) * x.std(ddof=1) / math.sqrt(n))
    return (m, m - h, m + h, n)


def fmt_ci(x, digits=3) -> str:
    m, lo, hi, n = mean_ci(x)
    if n == 0:
        return "-"
    if n < 2 or not np.isfinite(lo):
        return f"{m:.{digits}f}"
    return f"{m:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def paired(df, metric, a, b, keys=("dataset", "sensor", "seed", "p_particles", "noise")):
    """Paired samples of ``metric`` for estimators a and b matched on ``keys``."""
    keys = [k for k in keys if k in df]
    A = df[df["estimator"] == a].set_index(keys)[metric]
    B = df[df["estimator"] == b].set_index(keys)[metric]
    A = A[~A.index.duplicated()]
    B = B[~B.index.duplicated()]
    j = A.index.intersection(B.index)
    x = pd.to_numeric(A.loc[j], errors="coerce").to_numpy(float)
    y = pd.to_numeric(B.loc[j], errors="coerce").to_numpy(float)
    ok = np.isfinite(x) & np.isfinite(y)
    return x[ok], y[ok]


def wilcoxon(x, y) -> float:
    if len(x) < 2 or np.allclose(x, y):
        return math.nan
    try:
        return float(stats.wilcoxon(x, y).pvalue)
    except ValueError:
        return math.nan


def verdict(x, y, lower_is_better=True) -> tuple[str, float]:
    """'supported' when x beats y significantly, 'contradicted' when y beats x, else 'not significant'.

    The direction is the signed-rank test's own (the sign of the rank-biserial correlation, the
    balance of positive and negative ranks), not the median of the differences: the two can
    disagree (many tiny gains against fewer large losses), and a significant test then speaks for
    the ranks."""
    p = wilcoxon(x, y)
    if not np.isfinite(p) or p >= ALPHA:
        return "not significant", p
    r = rank_biserial(x, y)
    better = r < 0 if lower_is_better else r > 0
    return ("supported" if better else "contradicted"), p


VERDICT_RULE = ("A claim is 'supported' when a two-sided Wilcoxon signed-rank test on the paired runs gives p < 0.05 "
                "and the signed ranks go the claim's way (the sign of r), 'contradicted' when p < 0.05 the other way, "
                "and 'not significant' otherwise. The effect size is the median paired difference and the matched-pairs "
                "rank-biserial correlation r (from -1 to 1; positive: the first estimator has the larger values).")


def rank_biserial(x, y) -> float:
    """Matched-pairs rank-biserial correlation of x - y: (sum of positive ranks - sum of negative) / total."""
    d = np.asarray(x, float) - np.asarray(y, float)
    d = d[d != 0]
    if len(d) == 0:
        return math.nan
    r = stats.rankdata(np.abs(d))
    return float((r[d > 0].sum() - r[d < 0].sum()) / r.sum())


def _level(noise) -> tuple[str, float]:
    kind, _, lvl = str(noise).partition(":")
    try:
        return kind, float(lvl) if lvl else math.nan
    except ValueError:
        return kind, math.nan


def degradation_slopes(df, estimator, metric="ate_rmse", family="gaussian",
                       keys=("dataset", "sensor", "seed", "p_particles")) -> pd.Series:
    """Least-squares slope of ``metric`` against the noise level of ``family`` for each run group
    (scene, sensor, seed, N) of ``estimator`` that has at least two levels."""
    d = df[(df["estimator"] == estimator) & (df["status"] == "ok")].copy()
    if d.empty or "noise" not in d:
        return pd.Series(dtype=float)
    lv = d["noise"].map(_level)
    d = d[lv.map(lambda v: v[0] == family and np.isfinite(v[1]))]
    if d.empty:
        return pd.Series(dtype=float)
    d["_lvl"] = d["noise"].map(lambda v: _level(v)[1])
    keys = [k for k in keys if k in d]
    out = {}
    for key, g in d.groupby(keys, dropna=False):
        g = g[np.isfinite(pd.to_numeric(g[metric], errors="coerce"))]
        if g["_lvl"].nunique() >= 2:
            out[key] = float(np.polyfit(g["_lvl"].to_numpy(float), g[metric].to_numpy(float), 1)[0])
    return pd.Series(out, dtype=float)


def interaction_verdict(df, a, b, metric="ate_rmse", family="gaussian") -> dict:
    """Whether ``a`` degrades less than ``b`` as the noise level grows: the interaction of estimator
    and level, tested on the paired per-group slopes (a's slope against b's), not as two separate
    tests at each level."""
    sa, sb = degradation_slopes(df, a, metric, family), degradation_slopes(df, b, metric, family)
    j = sa.index.intersection(sb.index)
    x, y = sa.loc[j].to_numpy(float), sb.loc[j].to_numpy(float)
    v, p = verdict(x, y, lower_is_better=True) if len(j) else ("not tested", math.nan)
    return {"verdict": v, "p": p, "pairs": int(len(j)), "median_slope_a": float(np.median(x)) if len(j) else math.nan,
            "median_slope_b": float(np.median(y)) if len(j) else math.nan,
            "median_difference": float(np.median(x - y)) if len(j) else math.nan,
            "r": rank_biserial(x, y) if len(j) else math.nan}


# ----------------------------------------------------------------------------- document
class Doc:
    """Blocks rendered to both Markdown and HTML."""

    def __init__(self, out: Path):
        self.out = out
        self.blocks = []
        self.figures = []

    def h(self, level, text):
        self.blocks.append(("h", level, text))

    def p(self, text):
        self.blocks.append(("p", text))

    def table(self, df: pd.DataFrame, caption=None):
        self.blocks.append(("table", df, caption))

    def fig(self, fig, name, caption):
        path = self.out / "figures" / f"{name}.png"
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110, bbox_inches="tight")
        plt.close(fig)
        self.figures.append(path)
        self.blocks.append(("fig", f"figures/{name}.png", caption))

    def markdown(self) -> str:
        out = []
        for b in self.blocks:
            if b[0] == "h":
                out.append("#" * b[1] + " " + b[2])
            elif b[0] == "p":
                out.append(b[1])
            elif b[0] == "table":
                if b[2]:
                    out.append(f"*{b[2]}*")
                out.append(tabulate(b[1], headers="keys", tablefmt="pipe", showindex=False, disable_numparse=True))
            elif b[0] == "fig":
                out.append(f"![{b[2]}]({b[1]})\n\n*{b[2]}*")
        return "\n\n".join(out) + "\n"

    def html(self, title) -> str:
        parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(title)}</title>",
                 "<style>body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}"
                 "table{border-collapse:collapse;margin:1em 0;font-size:0.9em}td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}"
                 "th{background:#f3f3f3}td:first-child,th:first-child{text-align:left}img{max-width:100%}"
                 ".failed{background:#fdd}figcaption{font-style:italic;color:#555}</style></head><body>"]
        for b in self.blocks:
            if b[0] == "h":
                parts.append(f"<h{b[1]}>{html.escape(b[2])}</h{b[1]}>")
            elif b[0] == "p":
                parts.append(f"<p>{_inline_html(b[1])}</p>")
            elif b[0] == "table":
                if b[2]:
                    parts.append(f"<p><em>{html.escape(b[2])}</em></p>")
                parts.append(_html_table(b[1]))
            elif b[0] == "fig":
                data = base64.b64encode((self.out / b[1]).read_bytes()).decode()
                parts.append(f"<figure><img src='data:image/png;base64,{data}' alt='{html.escape(b[2], quote=True)}'>"
                             f"<figcaption>{html.escape(b[2])}</figcaption></figure>")
        parts.append("</body></html>")
        return "\n".join(parts)


def _inline_html(text):
    t = html.escape(text)
    import re

    t = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", t)
    t = re.sub(r"`(.+?)`", r"<code>\1</code>", t)
    return t.replace("\n", "<br>")


def _html_table(df):
    rows = ["<table><thead><tr>" + "".join(f"<th>{html.escape(str(c))}</th>" for c in df.columns) + "</tr></thead><tbody>"]
    for _, r in df.iterrows():
        cls = " class='failed'" if any(str(v).startswith("FAILED") or str(v) in ("failed", "timeout") for v in r.values) else ""
        rows.append(f"<tr{cls}>" + "".join(f"<td>{html.escape(str(v))}</td>" for v in r.values) + "</tr>")
    rows.append("</tbody></table>")
    return "".join(rows)


# ----------------------------------------------------------------------------- figures
def _scene_of(name):
    from .scene import is_scene_ref, load_scene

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
    return d.iloc[0] if len(d) else None


def fig_maps_and_paths(doc, df, series, scene, num):
    sc = _scene_of(scene)
    rows = [(e, _pick(df, scene, e)) for e in FASTSLAM_VARIANTS]
    rows = [(e, r) for e, r in rows if r is not None and str(r["run_id"]) in series]
    if not rows or sc is None:
        return
    from .plots import draw_occupancy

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
        ax.set_title(f"{label(e)} (N={_n(r)}, seed {int(r['seed'])})\nATE {r['ate_rmse']:.3f} m", fontsize=9)
    axes[0][1].legend(loc="best", fontsize=7)
    doc.fig(fig, f"fig{num}_{scene}_maps", f"Figure {num}: {scene}: maps and trajectories (estimate green, ground truth dashed) "
                                          "of FastSLAM, FastSLAM-PSO and FastSLAM-DE")


def _n(r):
    v = r.get("p_particles", None)
    try:
        return int(v)
    except (TypeError, ValueError):
        return "?"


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
    doc.fig(fig, f"fig{num}_{scene}_xy", f"Figure {num}: {scene}: X and Y over time against the ground truth, and their deviation")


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
    from .plots import draw_occupancy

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


ESTIMATORS_ORDER = ["fastslam", "fastslam-pso", "fastslam-pso-cw", "fastslam-de", "ekf-slam", "kiss-icp", "odometry"]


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


def _time_col(df) -> str:
    """CPU time where every run recorded it (it does not grow when other work shares the machine), else wall time."""
    if "cpu_s" in df and len(df) and pd.to_numeric(df["cpu_s"], errors="coerce").notna().all():
        return "cpu_s"
    return "mapping_s"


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
        row = {"dataset": ds, "run": run, "seeds": int(g["seed"].nunique())}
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

    def add(claim, x, y, lower, what):
        if len(x) == 0:
            rows.append({"claim": claim, "verdict": "not tested", "evidence": f"no paired runs for {what}"})
            return
        v, p = verdict(x, y, lower)
        rows.append({"claim": claim, "verdict": v,
                     "evidence": f"{what}: median {np.median(x):.4g} vs {np.median(y):.4g} over {len(x)} paired runs, "
                                 f"median difference {np.median(x - y):+.3g}, r = {rank_biserial(x, y):+.2f}, "
                                 f"Wilcoxon p = {p:.3g}" if np.isfinite(p) else f"{what}: {len(x)} pairs, no test possible"})

    # accuracy is the ATE where there is a ground-truth trajectory, else the relation error (real logs)
    acc, acc_name = "ate_rmse", "ATE RMSE (m)"
    if "ate_rmse" not in ok or not pd.to_numeric(ok["ate_rmse"], errors="coerce").notna().any():
        if "rel_trans_mean" in ok:
            acc, acc_name = "rel_trans_mean", "mean relation error (m)"
    x, y = paired(ok, acc, "fastslam-pso", "fastslam")
    add("FastSLAM-PSO is more accurate than FastSLAM", x, y, True, acc_name)
    x, y = paired(ok, acc, "fastslam-pso", "fastslam-de")
    add("FastSLAM-PSO is more accurate than FastSLAM-DE", x, y, True, acc_name)
    tcol = _time_col(ok[ok["estimator"].isin(FASTSLAM_VARIANTS)])
    if tcol in ok:
        x, y = paired(ok, tcol, "fastslam-pso", "fastslam-de")
        add("FastSLAM-PSO is faster than FastSLAM-DE", x, y, True, "CPU time (s)" if tcol == "cpu_s" else "mapping time (s)")
    if "ess_frac_mean" in ok:
        x, y = paired(ok, "ess_frac_mean", "fastslam-pso", "fastslam")
        add("PSO mitigates particle degeneration (higher N_eff / N than FastSLAM)", x, y, False, "mean N_eff / N")
    if "distinct_frac_mean" in ok:
        x, y = paired(ok, "distinct_frac_mean", "fastslam-pso", "fastslam")
        add("PSO keeps more distinct particles than FastSLAM", x, y, False, "mean distinct / N")
    if CORRECTED in set(ok["estimator"]):
        # the paper's move biases the posterior (its weights ignore that PSO moved the particles): put
        # it beside the same move with the weights corrected for it
        x, y = paired(ok, acc, "fastslam-pso", CORRECTED)
        add("The paper's PSO move is more accurate than the same move with corrected weights", x, y, True, acc_name)
        x, y = paired(ok, "ess_frac_mean", "fastslam-pso", CORRECTED) if "ess_frac_mean" in ok else ([], [])
        add("The paper's PSO move keeps a higher N_eff / N than the move with corrected weights", x, y, False, "mean N_eff / N")
        if "nees_mean" in ok:
            ok = ok.copy()
            ok["nees_dev"] = np.abs(np.log(pd.to_numeric(ok["nees_mean"], errors="coerce") / 3.0))
            x, y = paired(ok, "nees_dev", CORRECTED, "fastslam-pso")
            add("The move with corrected weights is more consistent than the paper's (particle spread against the "
                "actual error: NEES nearer 3, the pose's dimension)", x, y, True, "|log(mean NEES / 3)|")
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
                                     f"{it['pairs']} pairs, median difference {it['median_difference']:+.3g}, r = {it['r']:+.2f}, "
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
                              f"difference {np.median(x - y):+.3g}, r = {rank_biserial(x, y):+.2f}, Wilcoxon p = {p:.3g}")
                 if np.isfinite(p) else f"{what}: {len(x)} pairs, no test possible"})


def failures_table(df) -> pd.DataFrame:
    bad = df[df["status"] != "ok"]
    if bad.empty:
        return pd.DataFrame()
    cols = ["status", "run", "dataset", "seed", "error"]
    t = bad[[c for c in cols if c in bad]].copy()
    t["status"] = t["status"].map(lambda s: f"FAILED ({s})" if s in ("failed", "timeout") else s)
    t["error"] = t["error"].fillna("").map(lambda s: str(s)[:160])
    return t


def _real_logs(df) -> list[str]:
    """Datasets scored on relations (recorded logs), in a stable order."""
    if "rel_trans_mean" not in df:
        return []
    ok = df[(df["status"] == "ok") & pd.to_numeric(df["rel_trans_mean"], errors="coerce").notna()]
    return sorted(ok["dataset"].unique())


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
                "log": ds, "run": run, "seeds": int(g["seed"].nunique()),
                "translation (m), mean [95 % CI]": fmt_ci(g["rel_trans_mean"]),
                "per seed (m)": " / ".join(f"{v:.3f}" for v in num("rel_trans_mean")),
                "std over relations (m)": f"{num('rel_trans_std').mean():.3f}",
                "rotation (deg)": fmt_ci(g["rel_rot_mean"], 2),
                "CPU per processed scan (ms)": f"{num('cpu_ms_per_scan').mean():.1f}" if num("cpu_ms_per_scan").notna().any() else "-",
                "N_eff / N": fmt_ci(g["ess_frac_mean"], 2) if num("ess_frac_mean").notna().any() else "-",
            })
        if ds in GMAPPING_30:
            gm = GMAPPING_30[ds]
            rows.append({"log": ds, "run": "OpenSLAM GMapping, 30 particles (measured, issue 10)", "seeds": "",
                         "translation (m), mean [95 % CI]": gm["translation (m)"], "rotation (deg)": gm["rotation (deg)"],
                         "CPU per processed scan (ms)": gm["CPU per processed scan (ms)"]})
        for k, v in PUBLISHED_REAL.get(ds, {}).items():
            rows.append({"log": ds, "run": f"published: {k}", "seeds": "", "translation (m), mean [95 % CI]": v})
    return pd.DataFrame(rows).fillna("")


def _crop_map(prob, spec_arr, margin=10):
    """The observed part of a map (plus a margin), so a real log's map stays small on disk."""
    known = np.isfinite(prob) & (np.abs(prob.astype(np.float32) - 0.5) > 1e-3)
    if not known.any():
        return prob, spec_arr
    rows = np.flatnonzero(known.any(axis=1))
    cols = np.flatnonzero(known.any(axis=0))
    r0, r1 = max(rows[0] - margin, 0), min(rows[-1] + margin + 1, prob.shape[0])
    c0, c1 = max(cols[0] - margin, 0), min(cols[-1] + margin + 1, prob.shape[1])
    res, ox, oy = (float(v) for v in spec_arr)
    return prob[r0:r1, c0:c1], np.array([res, ox + c0 * res, oy + r0 * res])


def real_map_runs(df) -> set[str]:
    """The runs whose maps the real-log figure draws: the first seed of each estimator per log."""
    wanted = set()
    for ds in _real_logs(df):
        for e in REAL_ESTIMATORS:
            r = _pick(df, ds, e)
            if r is not None:
                wanted.add(str(r["run_id"]))
    return wanted


def fig_real_maps(doc, df, series, log, num):
    from .plots import draw_occupancy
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


def real_section(doc, df, series):
    logs = _real_logs(df)
    if not logs:
        return
    doc.h(2, "Real logs: relation errors (Kuemmerle et al. 2009)")
    doc.p("Each log is scored on its ground-truth relations: for every relation the error of the estimated relative pose, "
          "averaged over all relations of a run; the table gives the mean over seeds of these per-run means with a 95 % "
          "t-interval, each seed's value, and the CPU time of the estimator's updates per processed scan (process CPU "
          "time, numba's threads included; a filter that gates its updates on travel processes only some scans). "
          "The OpenSLAM GMapping row is the C++ original run on the same raw logs with 30 particles; the published "
          "rows are from Kuemmerle et al. (2009) with 50 particles.")
    doc.table(real_table(df))
    num = 20
    for ds in logs:
        fig_real_maps(doc, df, series, ds, num)
        num += 1
    fig_real_ess(doc, df, series, logs, num)


# ----------------------------------------------------------------------------- main
def _suite_heading(df) -> tuple[str | None, str]:
    """Title and description of the suite the runs came from, when it is one suite with a file
    under suites/ (so a re-rendered report keeps the heading ``fastslam-bench run`` gave it)."""
    names = set(df["suite"].dropna().astype(str)) if "suite" in df else set()
    if len(names) != 1:
        return None, ""
    from .suites import load_suite

    name = names.pop()
    try:
        suite = load_suite(name)
    except ConfigError:  # a suite given by a path elsewhere, or since removed: keep the default title
        return None, ""
    return f"fastslam-bench: {suite.name} suite", suite.description


def render_report(results, out=None, title=None, suite_description: str = "") -> dict:
    results = Path(results)
    out = Path(out) if out else Path("reports") / results.name
    out.mkdir(parents=True, exist_ok=True)
    df, series = collect(results)
    if df.empty:
        raise BenchError(f"{results}: no runs to report")
    for c in ("status", "dataset", "estimator", "run", "seed"):
        if c not in df:
            raise BenchError(f"{results}: results table lacks the column {c!r}")
    if "experiment" not in df:
        df["experiment"] = "main"
    scenes = [s for s in ("scene_1", "scene_2", "scene_3") if s in set(df["dataset"])]
    others = [s for s in sorted(df["dataset"].unique()) if s not in scenes and _scene_of(s) is not None]
    figure_scenes = scenes + others
    # runs whose maps the figures need
    wanted = set()
    for sc in figure_scenes:
        for e in FASTSLAM_VARIANTS:
            r = _pick(df, sc, e)
            if r is not None:
                wanted.add(str(r["run_id"]))
    sw = _sweep(df[df["status"] == "ok"], "scene_1") if "scene_1" in scenes else None
    if sw is not None:
        d = sw[sw["estimator"] == "fastslam-pso"]
        d = d[d["seed"] == d["seed"].min()]
        wanted |= set(map(str, d["run_id"]))
    real_wanted = real_map_runs(df)
    _attach_maps(results, df, series, wanted | real_wanted)
    for rid in real_wanted:
        sr = series.get(rid, {})
        if "map" in sr and "map_spec" in sr:
            sr["map"], sr["map_spec"] = _crop_map(sr["map"], sr["map_spec"])
        sr.pop("own_map", None)
        sr.pop("own_map_spec", None)

    doc = Doc(out)
    if title is None and not suite_description:
        title, suite_description = _suite_heading(df)
    title = title or f"fastslam-bench report: {results.name}"
    doc.h(1, title)
    n = df["status"].value_counts().to_dict()
    code = ", ".join(sorted(set(map(str, df.get("code_version", pd.Series(dtype=str)).dropna())))) if "code_version" in df else ""
    doc.p((suite_description + "\n\n" if suite_description else "") +
          f"{len(df)} runs: {n.get('ok', 0)} ok, {n.get('failed', 0)} failed, {n.get('timeout', 0)} timed out, "
          f"{n.get('skipped', 0)} skipped. Rendered {_dt.datetime.now(_dt.timezone.utc).strftime('%Y-%m-%d %H:%M UTC')} "
          f"from `{results}`" + (f", code {code}" if code else "") + ". "
          "Intervals are 95 % t-intervals of the mean over seeds. ATE is the RMSE of the position error without "
          "alignment (every estimator starts at the known initial pose in the map frame); the SE(2)-aligned ATE is in "
          "results.csv (`ate_se2_rmse`). Map IoU compares each run's map, rebuilt from its trajectory and the scans by "
          "one shared rasteriser, with the ground truth's obstacle surface cells.")
    ft = failures_table(df)
    if not ft.empty:
        doc.h(2, "Runs that did not finish")
        doc.p("These runs are marked here, not dropped: the tables below use the runs that finished.")
        doc.table(ft)

    doc.h(2, "Claims of the paper, measured")
    ct = claims(df)
    if not ct.empty:
        doc.table(ct, VERDICT_RULE)

    real_section(doc, df, series)

    if figure_scenes:
        doc.h(2, "Figure 1: the scenes")
        from .plots import plot_scenes

        p = plot_scenes(figure_scenes[:3], out=out / "figures" / "fig1_scenes.png")
        doc.figures.append(p)
        doc.blocks.append(("fig", "figures/fig1_scenes.png", "Figure 1: the scenes, obstacles gray, free space white, with route and landmarks"))

    if figure_scenes:
        doc.h(2, "Figures 2-7: maps, trajectories, X and Y over time")
    paper_num = {"scene_1": 2, "scene_2": 4, "scene_3": 6}
    extra = 11
    for sc in figure_scenes:
        num = paper_num.get(sc)
        if num is None:
            num, extra = extra, extra + 2
        fig_maps_and_paths(doc, df, series, sc, num)
        fig_xy(doc, df, series, sc, num + 1)

    t1 = table1(df)
    if t1 is not None and not t1.empty:
        doc.h(2, "Table 1: mapping time")
        doc.p("Mapping time is the process CPU time of the estimator's updates over a run on this machine (numba's "
              "threads included; wall time beside it), so other work on the machine does not inflate it; the ratio to plain "
              "FastSLAM is taken per seed and given with its 95 % interval over seeds. The paper's absolute times come from "
              "another machine and implementation; the ratios are what compare.")
        doc.table(t1)

    doc.h(2, "Accuracy (mean and 95 % CI over seeds)")
    doc.table(accuracy_table(df))

    ctab = comparisons(df)
    if not ctab.empty:
        doc.h(2, "Paired comparisons across seeds")
        doc.p("Wilcoxon signed-rank tests on runs paired by scene, seed, particle count and noise model.")
        doc.table(ctab)

    doc.h(2, "Particle degeneration")
    if figure_scenes:
        fig_degeneration(doc, df, series, figure_scenes[:3])
    if "ess_frac_mean" in df:
        ok = df[(df["status"] == "ok") & df["ess_frac_mean"].notna()]
        if not ok.empty:
            rows = []
            for (ds, run), g in ok.groupby(["dataset", "run"]):
                rows.append({"dataset": ds, "run": run, "mean N_eff / N": fmt_ci(g["ess_frac_mean"]),
                             "mean distinct / N": fmt_ci(g["distinct_frac_mean"]), "resampling rate": fmt_ci(g["resample_rate"])})
            doc.table(pd.DataFrame(rows))

    sweep_scenes = [s for s in ("scene_1", "scene_2") if _sweep(df[df["status"] == "ok"], s) is not None]
    if sweep_scenes:
        doc.h(2, "Figures 8-10: the particle sweep")
        for k, sc in enumerate(sweep_scenes):
            fig_sweep_deviation(doc, df, sc, 8 + k)
        fig_sweep_maps(doc, df, series)
        fig_time_vs_n(doc, df, sweep_scenes)

    nz = None
    if "noise" in df and df["noise"].nunique() > 1:
        doc.h(2, "Accuracy as noise grows")
        nz = fig_noise(doc, df)
        fig_noise_curves(doc, df)
        if nz:
            ok = df[(df["status"] == "ok") & df["noise"].notna()]
            keys = [k for k in ("sensor", "dataset", "run", "noise") if k in ok]
            rows = []
            for key, g in ok.groupby(keys, dropna=False):
                row = dict(zip(keys, key if isinstance(key, tuple) else (key,)))
                row["seeds"] = g["seed"].nunique()
                for col in NOISE_COLUMNS:
                    if col in g and pd.to_numeric(g[col], errors="coerce").notna().any():
                        row[short_header(col)] = fmt_ci(g[col])
                rows.append(row)
            doc.table(pd.DataFrame(rows).fillna("-"))


    doc.h(2, "Per-step cost")
    ok = df[df["status"] == "ok"]
    if "step_median_ms" in ok and not ok.empty:
        agg = dict(step_median_ms=("step_median_ms", "mean"), step_max_ms=("step_max_ms", "max"),
                   mapping_s=("mapping_s", "mean"), peak_rss_mb=("peak_rss_mb", "max"))
        if "cpu_s" in ok and pd.to_numeric(ok["cpu_s"], errors="coerce").notna().any():
            agg["cpu_s"] = ("cpu_s", "mean")
        g = ok.groupby(["dataset", "run"]).agg(**agg).reset_index()
        for c in agg:
            g[c] = g[c].map(lambda v: f"{v:.3g}")
        doc.table(g.rename(columns={"step_median_ms": "step median (ms)", "step_max_ms": "step max (ms)",
                                    "mapping_s": "mapping time (s)", "cpu_s": "CPU time (s)",
                                    "peak_rss_mb": "peak memory (MB, process)"}))

    md = out / "README.md"
    md.write_text(doc.markdown())
    page = out / "report.html"
    page.write_text(doc.html(title))
    save_compact(out, df, series)
    (out / "summary.json").write_text(json.dumps({"runs": int(len(df)), "status": {k: int(v) for k, v in n.items()},
                                                  "figures": [str(f.relative_to(out)) for f in doc.figures]}, indent=1))
    return {"markdown": md, "html": page, "figures": len(doc.figures), "out": out}
