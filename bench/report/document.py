"""The document: Markdown and self-contained HTML, and the order of its sections."""
from __future__ import annotations

import base64
import datetime as _dt
import html
import json
from pathlib import Path

import matplotlib.pyplot as plt
import pandas as pd
from tabulate import tabulate

from bench.errors import BenchError, ConfigError
from bench.schema import short_header
from bench.report.figures import fig_degeneration, fig_maps_and_paths, fig_noise, fig_noise_curves, fig_real_ess, fig_real_maps, fig_sweep_deviation, fig_sweep_maps, fig_time_vs_n, fig_xy
from bench.report.inputs import _attach_maps, collect, save_compact
from bench.report.selection import _pick, _real_logs, _scene_of, _sweep, real_map_runs
from bench.report.plots import crop_map
from bench.report.stats import CI_RULE, VERDICT_RULE, fmt_ci
from bench.report.style import FASTSLAM_VARIANTS, run_label
from bench.report.tables import NOISE_COLUMNS, accuracy_table, claims, comparisons, failures_table, real_table, table1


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


def _recorded_note(df, column: str, word: str) -> str:
    """', <word> X' from what the runs recorded in ``column`` (several values are each named with
    their run count; runs recorded before the field are counted as 'not recorded'); '' when no run
    recorded one."""
    if column not in df:
        return ""
    values = df[column].where(df[column].notna() & (df[column].astype(str) != ""), None)
    counts = values.fillna("not recorded").value_counts()
    if list(counts.index) == ["not recorded"]:
        return ""
    if len(counts) == 1:
        return f", {word} {counts.index[0]}"
    return f", {word} " + f"; and {word.split()[-1]} ".join(f"{e} ({c} run{'s' if c != 1 else ''})" for e, c in counts.items())


def environment_note(df) -> str:
    """', run with python 3.11.7; numpy ...' from the runs' recorded library versions."""
    return _recorded_note(df, "environment", "run with")


def machine_note(df) -> str:
    """', on AMD EPYC, 2 cores' from the runs' recorded machines."""
    return _recorded_note(df, "machine", "on")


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


def real_section(doc, df, series):
    logs = _real_logs(df)
    if not logs:
        return
    doc.h(2, "Real logs: relation errors (Kuemmerle et al. 2009)")
    doc.p("Each log is scored on its ground-truth relations: for every relation the error of the estimated relative pose, "
          "averaged over all relations of a run; the table gives the mean over seeds of these per-run means with a 95 % "
          "interval that stays above zero (Cox's, on the log scale), each seed's value, and the CPU time of the estimator's updates per processed scan (process CPU "
          "time, numba's threads included; a filter that gates its updates on travel processes only some scans). "
          "The OpenSLAM GMapping row is the C++ original (openslam_gmapping) run on the same raw logs with 30 particles, "
          "measured on the 2-core development machine in 2026-12 and kept in bench/report/reference.toml; the published "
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
    under bench/suites/ (so a re-rendered report keeps the heading ``fastslam-bench run`` gave it)."""
    names = set(df["suite"].dropna().astype(str)) if "suite" in df else set()
    if len(names) != 1:
        return None, ""
    from bench.run.specs import load_suite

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
            sr["map"], sr["map_spec"] = crop_map(sr["map"], sr["map_spec"])
        sr.pop("own_map", None)
        sr.pop("own_map_spec", None)

    doc = Doc(out)
    if title is None and not suite_description:
        title, suite_description = _suite_heading(df)
    title = title or f"fastslam-bench report: {results.name}"
    doc.h(1, title)
    n = df["status"].value_counts().to_dict()
    code = ", ".join(sorted(set(map(str, df["code_version"].dropna())))) if "code_version" in df else ""
    commits = ", ".join(sorted(set(map(str, df["git_commit"].dropna())))) if "git_commit" in df else ""
    code = (f"code version {code} (a content hash of the code that decides the results, not a git commit)"
            + (f", git commit {commits}" if commits else "")) if code else ""
    code += environment_note(df) + machine_note(df)
    doc.p((suite_description + "\n\n" if suite_description else "") +
          f"{len(df)} runs: {n.get('ok', 0)} ok, {n.get('failed', 0)} failed, {n.get('timeout', 0)} timed out, "
          f"{n.get('skipped', 0)} skipped. Rendered {_dt.datetime.now(_dt.timezone.utc).strftime('%Y-%m-%d %H:%M UTC')} "
          f"from `{results}`" + (f", {code}" if code else "") + ". " + CI_RULE + " ATE is the RMSE of the position error without "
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
        from bench.report.plots import plot_scenes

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
                if "run" in row:
                    row["run"] = run_label(row["run"], g["estimator"].iloc[0])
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
                   mapping_s=("mapping_s", "mean"))
        if "run_peak_mb" in ok and pd.to_numeric(ok["run_peak_mb"], errors="coerce").notna().any():
            agg["run_peak_mb"] = ("run_peak_mb", "max")  # older stores hold the worker's lifetime peak only: not shown
        if "cpu_s" in ok and pd.to_numeric(ok["cpu_s"], errors="coerce").notna().any():
            agg["cpu_s"] = ("cpu_s", "mean")
        g = ok.groupby(["dataset", "run"]).agg(**agg).reset_index()
        for c in agg:
            g[c] = g[c].map(lambda v: f"{v:.3g}")
        doc.table(g.rename(columns={"step_median_ms": "step median (ms)", "step_max_ms": "step max (ms)",
                                    "mapping_s": "mapping time (s)", "cpu_s": "CPU time (s)",
                                    "run_peak_mb": "run peak memory (MB above its start)"}))

    md = out / "README.md"
    md.write_text(doc.markdown())
    page = out / "report.html"
    page.write_text(doc.html(title))
    save_compact(out, df, series)
    (out / "summary.json").write_text(json.dumps({"runs": int(len(df)), "status": {k: int(v) for k, v in n.items()},
                                                  "figures": [str(f.relative_to(out)) for f in doc.figures]}, indent=1))
    return {"markdown": md, "html": page, "figures": len(doc.figures), "out": out}
