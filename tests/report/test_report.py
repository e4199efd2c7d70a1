import json
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bench.report import fmt_ci, mean_ci, render_report
from bench.run import load_results, run_specs
from bench.run.specs import load_suite
from conftest import ROOT

SUITE = """name = "mini"
seeds = [0, 1, 2]
[defaults]
sensor = "sparse"
max_frames = 20
[[experiment]]
name = "main"
scenes = ["scene_1"]
estimators = ["fastslam", "fastslam-pso", "fastslam-de", "odometry", "test-failing"]
params = { particles = 5 }
[[experiment]]
name = "sweep"
scenes = ["scene_1"]
estimators = ["fastslam", "fastslam-pso"]
params = { particles = [5, 8] }
"""


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    from bench.run import load_plugin

    plugin = str(ROOT / "tests" / "plugins" / "failing_estimator.py")
    load_plugin(plugin)
    d = tmp_path_factory.mktemp("rep")
    (d / "mini.toml").write_text(SUITE)
    run_specs(load_suite(d / "mini.toml").runs, d / "res", jobs=1, progress=False, plugins=(plugin,))
    rep = render_report(d / "res", d / "report", title="mini")
    return d, rep


class Refs(HTMLParser):
    def __init__(self):
        super().__init__()
        self.imgs, self.tags = [], []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        if tag == "img":
            self.imgs.append(dict(attrs).get("src", ""))


@pytest.mark.slow
def test_report_renders_markdown_and_html_with_every_figure(rendered):
    d, rep = rendered
    md = rep["markdown"].read_text()
    refs = [line.split("](")[1].split(")")[0] for line in md.splitlines() if line.startswith("![")]
    assert len(refs) >= 6
    for r in refs:
        assert (rep["out"] / r).exists(), r
    for needed in ("fig1_scenes", "fig2_scene_1_maps", "fig3_scene_1_xy", "fig8_scene_1_sweep", "fig10_scene_1_maps_by_N", "fig_degeneration"):
        assert any(needed in r for r in refs), needed
    parser = Refs()
    parser.feed(rep["html"].read_text())
    assert "table" in parser.tags and len(parser.imgs) == len(refs)
    for src in parser.imgs:
        assert src.startswith("data:image/png;base64,") and len(src) > 1000  # self-contained, no broken reference
    assert "Table 1" in md and "Claims of the paper" in md
    assert "(a content hash of the code that decides the results, not a git commit)" in md
    df = load_results(d / "res")
    if "git_commit" in df:  # a checkout: the commit the runs were made at, beside the hash
        assert f"git commit {df['git_commit'].iloc[0]}" in md
    assert "Cox's t-interval on the log scale" in md
    # captions name the particle counts this suite swept, not the paper's
    assert "for N = 5, 8" in md and "N = 10 to 100" not in md


@pytest.mark.slow
def test_numbers_in_the_tables_equal_the_results(rendered):
    d, rep = rendered
    df = load_results(d / "res")
    md = rep["markdown"].read_text()
    ok = df[(df["status"] == "ok") & (df["experiment"] == "main")]
    for run, g in ok.groupby("run"):
        cell = fmt_ci(g["ate_rmse"])
        m, lo, hi, n = mean_ci(g["ate_rmse"])
        assert n == 3
        assert m == pytest.approx(g["ate_rmse"].mean())
        assert f"{g['ate_rmse'].mean():.3f}" in cell
        assert cell in md, (run, cell)
    # Table 1: CPU time, and the PSO / FastSLAM ratio taken per seed with its interval over seeds
    table1 = md.split("## Table 1", 1)[1].split("\n## ", 1)[0]
    row = next(line for line in table1.splitlines() if line.startswith("| scene_1") and "| FastSLAM-PSO " in line)
    cells = [c.strip() for c in row.strip("|").split("|")]
    pso = ok[ok["estimator"] == "fastslam-pso"].set_index("seed")["cpu_s"]
    base = ok[ok["estimator"] == "fastslam"].set_index("seed")["cpu_s"]
    assert cells[3] == fmt_ci(pso, 2)
    assert cells[4] == fmt_ci((pso / base.loc[pso.index]).to_numpy(), 2)


@pytest.mark.slow
def test_failed_runs_are_marked_not_dropped(rendered):
    d, rep = rendered
    md = rep["markdown"].read_text()
    assert "Runs that did not finish" in md
    assert md.count("FAILED (failed)") == 3  # three seeds of the failing estimator
    assert "deliberate failure" in md
    assert "class='failed'" in rep["html"].read_text()


@pytest.mark.slow
def test_report_regenerates_from_its_own_compact_results(rendered, tmp_path):
    d, rep = rendered
    again = render_report(rep["out"], tmp_path / "again", title="mini")
    a = rep["markdown"].read_text().split("\n", 3)[3]
    b = again["markdown"].read_text().split("\n", 3)[3]
    strip = lambda s: "\n".join(l for l in s.splitlines() if "Rendered" not in l)  # noqa: E731
    assert strip(a) == strip(b)
    assert again["figures"] == rep["figures"]


def test_each_runs_ground_truth_is_its_own_file_read_once_per_content(rendered):
    """collect() reads a ground truth shared by several runs once: each run still gets the poses
    of its own file, as an array of its own."""
    from bench.data.formats import read_tum
    from bench.report.inputs import collect

    d, _ = rendered
    _, series = collect(d / "res")
    with_gt = [rid for rid, s in series.items() if "gt" in s]
    assert len(with_gt) >= 3
    for rid in with_gt:
        own = read_tum(d / "res" / "runs" / rid / "ground_truth.tum")[1].astype(np.float32)
        assert np.array_equal(series[rid]["gt"], own)
    a, b = (series[r]["gt"] for r in with_gt[:2])
    if a.shape == b.shape:
        a[0, 0] += 1.0
        assert not np.shares_memory(a, b) and b[0, 0] != a[0, 0]


def test_report_cli_on_a_bad_folder(tmp_path, capsys):
    from conftest import run_cli

    rc, out, err = run_cli(capsys, "report", tmp_path / "nothing")
    assert rc == 2 and "no results" in err and len(err.strip().splitlines()) == 1


def test_a_rerendered_report_keeps_its_suites_heading():
    import pandas as pd

    from bench.report import _suite_heading
    from bench.run.specs import load_suite

    smoke = load_suite("smoke")
    assert _suite_heading(pd.DataFrame({"suite": ["smoke", "smoke"]})) == ("fastslam-bench: smoke suite", smoke.description)
    assert _suite_heading(pd.DataFrame({"suite": ["smoke", "paper"]})) == (None, "")  # mixed: the default title
    assert _suite_heading(pd.DataFrame({"suite": ["not-a-suite"]})) == (None, "")


# ----------------------------------------------------------------------------- real logs
@pytest.fixture(scope="module")
def rendered_real(tmp_path_factory):
    from conftest import SHARED

    log = SHARED / "real" / "aces.raw.log.gz"
    if not log.exists():
        pytest.skip(f"{log} not present")
    d = tmp_path_factory.mktemp("real")
    (d / "r.toml").write_text(f'name = "r"\nseeds = [0, 1]\n[[experiment]]\nname = "real"\nlogs = ["{log}"]\n'
                              'estimators = ["fastslam", "odometry"]\nparams = { particles = 8 }\nmax_frames = 700\n')
    run_specs(load_suite(d / "r.toml").runs, d / "res", jobs=1, progress=False)
    return d, render_report(d / "res", d / "report", title="real mini")


@pytest.mark.slow
def test_real_log_report_shows_relation_errors_per_seed_beside_gmapping(rendered_real):
    d, rep = rendered_real
    df = load_results(d / "res")
    md = rep["markdown"].read_text()
    section = md.split("## Real logs", 1)[1].split("\n## ", 1)[0]
    fs = df[df["estimator"] == "fastslam"].sort_values("seed")
    row = next(line for line in section.splitlines() if line.startswith("| aces ") and "| fastslam" in line)
    assert " / ".join(f"{v:.3f}" for v in fs["rel_trans_mean"]) in row  # each seed's value
    assert fmt_ci(fs["rel_trans_mean"]) in row  # the mean with its 95 % interval
    assert f"{fs['cpu_ms_per_scan'].mean():.1f}" in row
    assert (fs["processed_scans"] < 700).all()  # gated updates: only some of the 700 scans are processed
    odo = df[df["estimator"] == "odometry"].iloc[0]
    assert odo["processed_scans"] == 700  # an estimator without gating processes every scan
    assert "OpenSLAM GMapping, 30 particles" in section and "0.055 +- 0.070" in section
    figs = {p.name for p in (rep["out"] / "figures").iterdir()}
    assert any(f.endswith("_aces_maps.png") for f in figs) and any(f.endswith("_real_ess.png") for f in figs)
    assert "Figure 1: the scenes" not in md  # no scene figures for a log


@pytest.mark.slow
def test_real_log_report_regenerates_from_its_compact_results(rendered_real, tmp_path):
    d, rep = rendered_real
    again = render_report(rep["out"], tmp_path / "again", title="real mini")
    strip = lambda s: "\n".join(l for l in s.splitlines() if "Rendered" not in l)  # noqa: E731
    assert strip(again["markdown"].read_text()) == strip(rep["markdown"].read_text())
    assert again["figures"] == rep["figures"]


# ----------------------------------------------------------------------------- robustness claims
def _noise_results(slope_pso, slope_fs, seeds=12, seed=0):
    rng = np.random.default_rng(seed)
    rows = []
    for s in range(seeds):
        for lvl in (0.5, 1.0, 2.0, 4.0):
            for est, slope in (("fastslam-pso", slope_pso), ("fastslam", slope_fs)):
                rows.append({"status": "ok", "dataset": "scene_1", "sensor": "reference", "seed": s, "p_particles": 30,
                             "estimator": est, "run": est, "noise": f"gaussian:{lvl:g}",
                             "ate_rmse": 1.0 + slope * lvl + rng.normal(0, 0.05)})
    return pd.DataFrame(rows)


def test_the_interaction_test_sees_an_estimator_that_degrades_faster():
    from bench.report import interaction_verdict

    it = interaction_verdict(_noise_results(0.1, 0.5), "fastslam-pso", "fastslam")
    assert it["verdict"] == "supported" and it["p"] < 0.01 and it["pairs"] == 12
    assert it["median_slope_a"] == pytest.approx(0.1, abs=0.05) and it["median_slope_b"] == pytest.approx(0.5, abs=0.05)
    assert it["r"] == pytest.approx(-1.0)
    worse = interaction_verdict(_noise_results(0.5, 0.1), "fastslam-pso", "fastslam")
    assert worse["verdict"] == "contradicted"


def test_the_interaction_test_finds_nothing_without_an_interaction():
    from bench.report import interaction_verdict

    # the same slope for both, PSO only offset: no interaction, whatever the levels
    df = _noise_results(0.3, 0.3, seed=3)
    df.loc[df["estimator"] == "fastslam-pso", "ate_rmse"] -= 0.2
    it = interaction_verdict(df, "fastslam-pso", "fastslam")
    assert it["verdict"] == "not significant", it


def test_noise_claims_rows_state_effect_size_and_the_rule():
    from bench.report import VERDICT_RULE, claims

    ct = claims(_noise_results(0.1, 0.5))
    row = ct[ct["claim"].str.contains("degrades less")].iloc[0]
    assert row["verdict"] == "supported" and "r = " in row["evidence"] and "median difference" in row["evidence"]
    high = ct[ct["claim"].str.contains("high noise")].iloc[0]
    assert high["verdict"] == "supported" and "gaussian x4" in high["claim"]
    assert "rank-biserial" in VERDICT_RULE and "p < 0.05" in VERDICT_RULE


def test_a_verdict_follows_the_signed_ranks_not_the_median_difference():
    from bench.report import rank_biserial, verdict

    # 21 tiny gains for x and 19 large losses: the median difference favours x, the ranks do not
    x = np.r_[np.full(21, 0.99), np.full(19, 3.0)] + np.linspace(0, 1e-3, 40)
    y = np.ones(40)
    assert np.median(x - y) < 0 and rank_biserial(x, y) > 0
    v, p = verdict(x, y, lower_is_better=True)
    assert p < 0.05 and v == "contradicted"


def test_a_significant_but_tiny_effect_is_negligible_not_supported():
    from bench.report import VERDICT_RULE, verdict

    # the committed paper suite's degeneration claim: a median N_eff / N of 0.0528 against 0.0519
    rng = np.random.default_rng(0)
    y = rng.uniform(0.050, 0.054, 300)
    x = y * 1.017 + rng.normal(0, 1e-4, 300)
    v, p = verdict(x, y, lower_is_better=False)
    assert p < 1e-10 and v == "negligible"
    v, p = verdict(y * 1.3, y, lower_is_better=False)  # the same test, a 30 % effect
    assert v == "supported"
    v, p = verdict(y * 0.75, y, lower_is_better=False)
    assert v == "contradicted"
    assert "negligible" in VERDICT_RULE and "10%" in VERDICT_RULE and "Hodges-Lehmann" in VERDICT_RULE


@pytest.mark.parametrize("values", [[0.01, 0.02, 0.30], [0.069, 0.059, 0.121], [0.0, 0.0, 0.3], [5.0, 5.0, 5.1, 40.0]])
def test_intervals_of_non_negative_quantities_stay_at_or_above_zero(values):
    from scipy import stats

    m, lo, hi, n = mean_ci(values)
    assert n == len(values) and m == pytest.approx(np.mean(values))
    assert 0.0 <= lo <= m <= hi
    t_lo = np.mean(values) - stats.t.ppf(0.975, n - 1) * np.std(values, ddof=1) / np.sqrt(n)
    if t_lo < 0:  # where the t-interval crosses zero, this one does not
        assert lo >= 0


def test_intervals_of_signed_quantities_are_student_t():
    from scipy import stats

    x = np.array([-1.0, 1.0, 2.0, 0.5])
    m, lo, hi, n = mean_ci(x)
    want = stats.t.interval(0.95, len(x) - 1, loc=x.mean(), scale=stats.sem(x))
    assert (lo, hi) == pytest.approx(want)
    assert mean_ci(np.abs(x), signed=True)[1] == pytest.approx(
        stats.t.interval(0.95, 3, loc=np.abs(x).mean(), scale=stats.sem(np.abs(x)))[0])


def test_claims_put_the_papers_move_beside_the_corrected_one():
    from bench.report import claims

    rng = np.random.default_rng(1)
    rows = []
    for s in range(10):
        for est, ate, ess, nees in (("fastslam-pso", 1.0, 0.3, 30.0), ("fastslam-pso-cw", 0.8, 0.2, 3.5)):
            rows.append({"status": "ok", "dataset": "scene_1", "sensor": "reference", "seed": s, "p_particles": 30,
                         "estimator": est, "run": est, "noise": "gaussian:1", "ate_rmse": ate + rng.normal(0, 0.01),
                         "ess_frac_mean": ess + rng.normal(0, 0.01), "nees_mean": nees * np.exp(rng.normal(0, 0.1))})
    ct = claims(pd.DataFrame(rows)).set_index("claim")["verdict"]
    assert ct["The paper's PSO move is more accurate than the same move with corrected weights"] == "contradicted"
    assert ct["The paper's PSO move keeps a higher N_eff / N than the move with corrected weights"] == "supported"
    assert ct[next(c for c in ct.index if c.startswith("The move with corrected weights is more consistent"))] == "supported"


def test_a_noise_report_renders_the_curves_and_the_robustness_claims(tmp_path):
    df = _noise_results(0.1, 0.5)
    df["run_id"] = [f"r{k}" for k in range(len(df))]
    df["experiment"] = "noise"
    df["ess_frac_mean"] = 0.3
    for col in ("mapping_s", "cpu_s", "step_median_ms", "step_max_ms", "run_peak_mb", "distinct_frac_mean", "resample_rate"):
        df[col] = 1.0
    src = tmp_path / "src"
    src.mkdir()
    df.to_csv(src / "results.csv", index=False)
    rep = render_report(src, tmp_path / "out", title="noise mini")
    md = rep["markdown"].read_text()
    assert (rep["out"] / "figures" / "fig_noise_curves.png").exists()
    assert "degrades less than FastSLAM as gaussian noise grows" in md and "rank-biserial" in md


@pytest.mark.slow
def test_colours_are_fixed_and_the_same_in_every_process():
    import subprocess
    import sys

    from bench.report import colour

    assert colour("fastslam") == "#2ca02c"  # green for plain FastSLAM, as the paper
    code = "from bench.report import colour; print(colour('my-estimator'))"
    runs = {subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                           env={**__import__('os').environ, "PYTHONHASHSEED": str(k)}).stdout.strip() for k in (1, 2, 3)}
    assert len(runs) == 1 and runs.pop() == colour("my-estimator")


def test_the_unfinished_runs_table_is_in_run_order_whatever_order_the_store_lists_them():
    from bench.report.tables import failures_table

    rows = [("skipped", "ekf-slam", ds, seed, "no landmarks") for seed in (2, 0, 1) for ds in ("intel", "aces")]
    rows.append(("failed", "fastslam", "aces", 1, "boom"))
    df = pd.DataFrame(rows, columns=["status", "run", "dataset", "seed", "error"])
    orders = [failures_table(df.sample(frac=1.0, random_state=k)) for k in range(3)]
    for t in orders[1:]:
        pd.testing.assert_frame_equal(t, orders[0])
    t = orders[0]
    assert list(zip(t["run"], t["dataset"], t["seed"])) == [("fastslam", "aces", 1)] + [
        ("ekf-slam", ds, seed) for ds in ("aces", "intel") for seed in (0, 1, 2)]


def test_graph_slam_is_a_reference_row_in_the_tables_and_in_no_claim():
    """graph-slam runs beside the paper's estimators as a reference row (marked so), and no claim
    or comparison of the paper reads it."""
    from bench.report.style import REFERENCE_NOTE
    from bench.report.tables import accuracy_table, claims

    rng = np.random.default_rng(0)
    rows = []
    for est in ("fastslam", "fastslam-pso", "graph-slam"):
        for seed in range(5):
            rows.append({"status": "ok", "experiment": "main", "dataset": "scene_1", "estimator": est, "run": est,
                         "seed": seed, "sensor": "reference", "noise": "gaussian:1", "p_particles": 30,
                         "ate_rmse": (0.1 if est == "graph-slam" else 0.5) + rng.normal(0, 0.01)})
    df = pd.DataFrame(rows)
    t = accuracy_table(df)
    runs = list(t["run"])
    assert "graph-slam" + REFERENCE_NOTE in runs and "fastslam" in runs and "fastslam" + REFERENCE_NOTE not in runs
    c = claims(df)
    assert not c.astype(str).apply(lambda col: col.str.contains("graph", case=False)).any().any()


def test_a_figures_run_is_picked_by_name_not_by_run_id_and_its_conditions_said():
    from bench.report.selection import _pick, conditions

    base = {"dataset": "scene_1", "estimator": "fastslam-pso", "status": "ok", "experiment": "x", "seed": 0,
            "noise": "gaussian:1", "run": "fastslam-pso"}
    rows = [{**base, "sensor": "reference", "run_id": "0a"}, {**base, "sensor": "lidar-2d", "run_id": "ff"}]
    for order in (rows, rows[::-1]):  # the run ids sort the other way from the sensors' names
        r = _pick(pd.DataFrame(order), "scene_1", "fastslam-pso")
        assert r["sensor"] == "lidar-2d" and r["run_id"] == "ff"
    df = pd.DataFrame(rows)
    assert conditions(df, "scene_1", "fastslam-pso", _pick(df, "scene_1", "fastslam-pso")) == \
        "lidar-2d sensor, gaussian:1 noise"
    one = pd.DataFrame(rows[:1])  # one sensor and noise: the title needs no more
    assert conditions(one, "scene_1", "fastslam-pso", _pick(one, "scene_1", "fastslam-pso")) == ""
