import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bench.errors import ConfigError
from bench.run import ResultStore, code_version, load_results, run_specs
from bench.run.specs import load_suite
from conftest import ROOT, run_cli

PLUGIN = str(ROOT / "tests" / "plugins" / "failing_estimator.py")

TINY = """name = "tiny"
seeds = [0, 1]
[defaults]
sensor = "sparse"
max_frames = 25
[[experiment]]
name = "main"
scenes = ["scene_1"]
estimators = ["fastslam", "fastslam-pso", "odometry", "ekf-slam"]
params = { particles = [4, 6] }
"""


@pytest.fixture
def tiny_suite(tmp_path):
    p = tmp_path / "tiny.toml"
    p.write_text(TINY)
    return p


def test_suite_expansion_and_names(tiny_suite):
    s = load_suite(tiny_suite)
    names = sorted({r.name for r in s.runs})
    assert names == ["ekf-slam", "fastslam-pso[particles=4]", "fastslam-pso[particles=6]", "fastslam[particles=4]",
                     "fastslam[particles=6]", "odometry"]
    assert len(s.runs) == (4 + 2) * 2  # grid applies only where the parameter exists
    ids = {r.run_id(code_version()) for r in s.runs}
    assert len(ids) == len(s.runs)


@pytest.mark.parametrize("edit, key", [
    (lambda t: t.replace('name = "main"', 'name = "main"\nestimatorz = []'), "experiment[0].estimatorz"),
    (lambda t: t.replace("seeds = [0, 1]", "seeds = [0, 1]\ncolour = 1"), "colour"),
    (lambda t: t.replace('"odometry"', '"odometri"'), "experiment[0].estimators"),
    (lambda t: t.replace("particles = [4, 6]", "particlez = [4, 6]"), "experiment[0].params.particlez"),
    (lambda t: t.replace('sensor = "sparse"', 'sensor = "sonar"'), "sensor"),
    (lambda t: t.replace('scenes = ["scene_1"]', 'scenes = ["scene_9"]'), "experiment[0].scenes"),
    (lambda t: t.replace("[defaults]", "[defaults]\nspeed = 3"), "defaults.speed"),
])
def test_malformed_suite_is_a_one_line_error(tmp_path, capsys, edit, key):
    p = tmp_path / "bad.toml"
    p.write_text(edit(TINY))
    with pytest.raises(ConfigError, match=key.replace("[", r"\[").replace("]", r"\]")):
        load_suite(p)
    rc, out, err = run_cli(capsys, "run", p, "-o", tmp_path / "res", "--no-report", "-q")
    assert rc == 2 and len(err.strip().splitlines()) == 1 and str(p) in err and "Traceback" not in err


def test_run_writes_records_and_artefacts_and_resumes(tiny_suite, tmp_path):
    s = load_suite(tiny_suite)
    out = tmp_path / "res"
    summary = run_specs(s.runs, out, jobs=1, progress=False)
    assert summary["ok"] == len(s.runs)
    df = load_results(out)
    assert len(df) == len(s.runs) and df["run_id"].is_unique
    r = df[df["estimator"] == "fastslam"].iloc[0]
    d = out / "runs" / r["run_id"]
    for f in ("record.json", "trajectory.tum", "online.tum", "map.pgm", "map.yaml", "own_map.pgm", "diagnostics.csv"):
        assert (d / f).exists(), f
    diag = pd.read_csv(d / "diagnostics.csv")
    assert {"ess", "distinct", "t_step"} <= set(diag.columns) and len(diag) == 25
    assert np.isfinite(df["ate_rmse"]).all() and (df["frames"] == 25).all()
    assert "p_particles" in df
    again = run_specs(s.runs, out, jobs=1, progress=False)
    assert again["skipped_done"] == len(s.runs) and again["ok"] == 0
    # every record names the Python and library versions it ran with (the code version does not)
    from importlib import metadata

    env = set(df["environment"])
    assert len(env) == 1 and f"numpy {metadata.version('numpy')}" in env.pop()
    # ... and the processor and cores (CPU times compare only within one machine)
    import os

    n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    machines = set(df["machine"])
    assert len(machines) == 1 and machines.pop().endswith(f", {n} core{'s' if n != 1 else ''}")


def test_the_report_says_which_library_versions_its_runs_ran_with():
    from bench.report.document import environment_note

    one = "python 3.11.7; numpy 2.4.6; gtsam 4.3.0"
    assert environment_note(pd.DataFrame({"environment": [one, one]})) == f", run with {one}"
    mixed = environment_note(pd.DataFrame({"environment": [one, one, "python 3.12.1; numpy 2.3.0", None]}))
    assert "(2 runs)" in mixed and "python 3.12.1; numpy 2.3.0 (1 run)" in mixed and "not recorded (1 run)" in mixed
    assert environment_note(pd.DataFrame({"environment": [None, None]})) == ""  # runs from before the field
    assert environment_note(pd.DataFrame({"ate_rmse": [0.1]})) == ""


def test_the_report_says_which_machine_its_runs_ran_on():
    from bench.report.document import machine_note

    assert machine_note(pd.DataFrame({"machine": ["AMD EPYC, 2 cores"] * 3})) == ", on AMD EPYC, 2 cores"
    two = machine_note(pd.DataFrame({"machine": ["AMD EPYC, 2 cores", "AMD EPYC, 2 cores", "Apple M2, 8 cores", None]}))
    assert "AMD EPYC, 2 cores (2 runs)" in two and "Apple M2, 8 cores (1 run)" in two and "not recorded (1 run)" in two
    assert machine_note(pd.DataFrame({"machine": [None]})) == "" and machine_note(pd.DataFrame({"ate_rmse": [0.1]})) == ""


def test_a_run_records_the_processor_numba_compiled_for(monkeypatch):
    """Two processors /proc/cpuinfo names alike ('AMD EPYC') can get other machine code from numba, and
    a chaotic run's result with it: the record names LLVM's target beside the model."""
    from llvmlite import binding

    from bench.run import plugins

    import numba

    target = binding.get_host_cpu_name()
    monkeypatch.setattr(numba.config, "CPU_NAME", None)
    assert plugins.compiler_cpu() == target
    monkeypatch.setattr(numba.config, "CPU_NAME", "generic")  # NUMBA_CPU_NAME: the target a user pinned
    assert plugins.compiler_cpu() == "generic"
    monkeypatch.setattr(numba.config, "CPU_NAME", None)
    plugins.machine.cache_clear()
    try:
        named = plugins.machine()
        assert re.fullmatch(r".+, \d+ cores?", named) and (f"({target})" in named or target.lower() in named.lower())
        monkeypatch.setattr(plugins, "compiler_cpu", lambda: "")  # an llvmlite that cannot tell
        plugins.machine.cache_clear()
        assert plugins.machine() == named.replace(f" ({target})", "")
    finally:
        plugins.machine.cache_clear()


@pytest.mark.slow
def test_failing_estimator_is_recorded_and_the_suite_completes(tmp_path):
    from bench.run import load_plugin

    load_plugin(PLUGIN)
    p = tmp_path / "f.toml"
    p.write_text(TINY.replace('"ekf-slam"', '"ekf-slam", "test-failing"'))
    s = load_suite(p)
    out = tmp_path / "res"
    summary = run_specs(s.runs, out, jobs=2, progress=False, plugins=(PLUGIN,))
    df = load_results(out)
    bad = df[df["estimator"] == "test-failing"]
    assert len(bad) == 2 and (bad["status"] == "failed").all()
    assert bad["error"].str.contains("deliberate failure").all()
    assert (out / "runs" / bad.iloc[0]["run_id"] / "traceback.txt").read_text().count("RuntimeError") >= 1
    assert summary["failed"] == 2 and summary["ok"] == len(s.runs) - 2
    assert (df[df["estimator"] != "test-failing"]["status"] == "ok").all()


def test_time_limit_is_enforced(tmp_path):
    from bench.run import execute
    from bench.run.specs import DataSpec, RunSpec

    spec = RunSpec("t", "t", "fastslam", (("particles", 30),), DataSpec("scene", "scene_2", "lidar-2d"), 0, time_limit=0.5)
    rec = execute(spec)["record"]
    assert rec["status"] == "timeout" and "time limit" in rec["error"]


@pytest.mark.slow
def test_sigkill_then_resume_gives_exactly_the_full_set(tiny_suite, tmp_path):
    out = tmp_path / "res"
    cmd = [sys.executable, "-m", "bench.cli", "run", str(tiny_suite), "-o", str(out), "--no-report", "-q", "--jobs", "1"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline:
        # pathlib's "*" matches hidden names too: count finished run folders, not a writer's .tmp-* one
        n = len([p for p in (out / "runs").glob("*/record.json") if not p.parent.name.startswith(".")]) if (out / "runs").exists() else 0
        if n >= 3:
            break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    partial = ResultStore(out).done()
    s = load_suite(tiny_suite)
    assert 3 <= len(partial) < len(s.runs), len(partial)
    # every record present is whole
    for p in (out / "runs").glob("*/record.json"):
        json.loads(p.read_text())
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    df = load_results(out)
    expected = {r.run_id(code_version()) for r in s.runs}
    assert set(df["run_id"]) == expected and df["run_id"].is_unique
    assert (df["status"] == "ok").all()
    assert not list((out / "runs").glob(".tmp-*/record.json"))


@pytest.mark.slow
def test_dask_path_gives_the_same_results_as_the_local_path(tiny_suite, tmp_path):
    from distributed import Client, LocalCluster

    s = load_suite(tiny_suite)
    specs = [r for r in s.runs if r.seed == 0]
    run_specs(specs, tmp_path / "local", jobs=1, progress=False)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl, Client(cl) as client:
        run_specs(specs, tmp_path / "dask", scheduler=client, progress=False)
    a = load_results(tmp_path / "local").set_index("run_id").sort_index()
    b = load_results(tmp_path / "dask").set_index("run_id").sort_index()
    assert list(a.index) == list(b.index)
    for col in ("ate_rmse", "rpe_trans_rmse", "iou", "final_error", "ess_frac_mean", "landmark_rmse"):
        if col in a:
            assert np.allclose(a[col].astype(float), b[col].astype(float), equal_nan=True), col
    for rid in a.index:
        ta = (tmp_path / "local" / "runs" / rid / "trajectory.tum").read_text()
        tb = (tmp_path / "dask" / "runs" / rid / "trajectory.tum").read_text()
        assert ta == tb


@pytest.mark.slow
def test_an_interrupt_cancels_the_clusters_pending_runs(tiny_suite, tmp_path, monkeypatch):
    """Interrupted while it waits on a dask cluster, ``run`` keeps the stored runs and cancels the
    others on the cluster, so its workers do not go on computing runs nobody will store."""
    from distributed import Client, LocalCluster

    from bench.run import store as store_mod

    specs = load_suite(tiny_suite).runs
    real_write = store_mod.ResultStore.write
    calls = []

    def write_then_interrupt(self, *a, **kw):
        real_write(self, *a, **kw)
        calls.append(1)
        raise KeyboardInterrupt

    monkeypatch.setattr(store_mod.ResultStore, "write", write_then_interrupt)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cl, Client(cl) as client:
        with pytest.raises(KeyboardInterrupt):
            run_specs(specs, tmp_path / "dask", scheduler=client, progress=False)
        left = client.run_on_scheduler(
            lambda dask_scheduler: sorted(k for k, t in dask_scheduler.tasks.items()
                                          if str(k).startswith("fsb-") and t.state in ("waiting", "processing", "queued", "no-worker")))
        assert left == []
    assert calls == [1]
    assert len(load_results(tmp_path / "dask")) == 1  # the run stored before the interrupt is kept


def test_skipped_runs_state_the_reason(tmp_path, shared_data):
    from bench.run import execute
    from bench.run.specs import DataSpec, RunSpec

    spec = RunSpec("t", "t", "ekf-slam", (), DataSpec("log", str(shared_data / "real" / "aces.raw.log.gz")), 0)
    rec = execute(spec)["record"]
    assert rec["status"] == "skipped" and "landmarks" in rec["error"]


@pytest.mark.slow
def test_real_log_scored_on_relations(shared_data):
    from bench.run import execute
    from bench.run.specs import DataSpec, RunSpec

    spec = RunSpec("t", "t", "odometry", (), DataSpec("log", str(shared_data / "real" / "aces.raw.log.gz")), 0)
    rec = execute(spec)["record"]
    assert rec["status"] == "ok" and rec["relations"] == 1279
    assert rec["rel_trans_mean"] == pytest.approx(0.55, abs=0.1)  # the published odometry figure for ACES


def test_slam_and_evaluate_commands(tmp_path, capsys):
    rc, out, err = run_cli(capsys, "slam", "scene_1", "-e", "fastslam[particles=5]", "--sensor", "sparse", "--max-frames", "30",
                           "-o", tmp_path / "s", "--json")
    assert rc == 0, err
    rec = json.loads(out)
    assert rec["status"] == "ok" and rec["frames"] == 30
    run = next((tmp_path / "s" / "runs").iterdir())
    rc, out, err = run_cli(capsys, "evaluate", run / "ground_truth.tum", run / "trajectory.tum", "--align", "none", "--json")
    assert rc == 0, err
    ev = json.loads(out)
    assert ev["ate"]["rmse"] == pytest.approx(rec["ate_rmse"], abs=1e-6)
    assert ev["rpe_translation"]["rmse"] == pytest.approx(rec["rpe_trans_rmse"], abs=1e-6)
    from PIL import Image

    png = Image.open(run / "map.png")  # the run at a glance: map, estimate, ground truth
    assert png.size[0] > 500 and len(np.unique(np.asarray(png.convert("RGB")).reshape(-1, 3), axis=0)) > 10
    rc, out, err = run_cli(capsys, "slam", "scene_1", "-e", "odometry", "--max-frames", "30", "-o", tmp_path / "t")
    assert rc == 0 and f"map: {tmp_path / 't' / 'runs'}" in out and out.strip().endswith("map.png")
    rc, out, err = run_cli(capsys, "estimators", "--json")
    names = {r["name"] for r in json.loads(out)}
    assert {"fastslam", "fastslam-pso", "fastslam-de", "ekf-slam", "kiss-icp", "odometry", "pso", "de", "none"} <= names


def test_slam_profile_lists_the_kernels_and_keeps_the_profile(tmp_path, capsys):
    import pstats

    rc, out, err = run_cli(capsys, "slam", "scene_1", "-e", "fastslam[particles=5]", "--sensor", "sparse", "--max-frames", "30",
                           "-o", tmp_path / "s", "--profile", "4")
    assert rc == 0, err
    import re

    table = out[out.index("where the run's"):].splitlines()[3:]
    rows = [(ln.split()[0], float(m.group(1))) for ln in table for m in [re.search(r"([\d.]+) %", ln)] if m]
    assert len(rows) == 5 and table[4].startswith("the other")  # the top 4 and the rest in one row
    assert "algorithms.kernels.scoring.scan_match" in [n for n, _ in rows[:4]]  # the matcher: a top cost
    assert sum(sh for _, sh in rows) == pytest.approx(100, abs=0.5)
    run = next((tmp_path / "s" / "runs").iterdir())
    st = pstats.Stats(str(run / "profile.pstats")).stats
    assert any(func == "scan_match" for (_f, _l, func) in st)
    rc, out, err = run_cli(capsys, "slam", "scene_1", "-e", "odometry", "--profile", "0", "-o", tmp_path / "z")
    assert rc == 2 and "--profile 0" in err and len(err.strip().splitlines()) == 1  # one line, before any work
    assert not (tmp_path / "z").exists()


def test_cli_plugin_option_registers_a_user_optimiser(tmp_path, capsys):
    rc, out, err = run_cli(capsys, "slam", "scene_1", "-e", "fastslam", "-p", "particles=5", "-p", "optimiser=random-search",
                           "-p", "optimiser.samples=2", "--plugin", ROOT / "examples" / "random_search.py", "--sensor", "sparse",
                           "--max-frames", "20", "-o", tmp_path / "s", "--json")
    assert rc == 0, err
    assert json.loads(out)["status"] == "ok"


def test_a_half_written_run_is_neither_done_nor_loaded_and_is_cleaned(tiny_suite, tmp_path):
    """A writer killed after writing record.json into its temporary folder, before moving it into
    place, leaves .tmp-<run>-<pid>/: it must not count as done nor be loaded, and the next run
    removes it (its writer is gone) and runs that spec."""
    out = tmp_path / "res"
    s = load_suite(tiny_suite)
    run_specs(s.runs[:2], out, jobs=1, progress=False)
    store = ResultStore(out)
    first = sorted(store.done())
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    stale = out / "runs" / f".tmp-{first[0]}-{int(dead.stdout)}"
    shutil.copytree(out / "runs" / first[0], stale)
    live = out / "runs" / f".tmp-other-{os.getpid()}"  # a writer still at work: left alone
    live.mkdir()
    assert store.done() == set(first)
    assert len(load_results(out)) == 2
    run_specs(s.runs[:3], out, jobs=1, progress=False)
    assert not stale.exists() and live.exists()
    df = load_results(out)
    assert len(df) == 3 and df["run_id"].is_unique


# ----------------------------------------------------------------------------- retries and plugins
FLAKY = (ROOT / "tests" / "plugins" / "flaky_estimator.py").read_text()

FLAKY_SUITE = """name = "flaky"
seeds = [0]
[[experiment]]
name = "e"
scenes = ["scene_1"]
estimators = ["odometry", "test-flaky"]
max_frames = 5
"""


@pytest.fixture
def flaky(tmp_path):
    from bench.run import load_plugin

    plug = tmp_path / "flaky_plugin.py"
    plug.write_text(FLAKY)
    load_plugin(str(plug))
    p = tmp_path / "flaky.toml"
    p.write_text(FLAKY_SUITE)
    return load_suite(p), str(plug)


def test_retry_failed_reruns_exactly_the_failed_runs(flaky, tmp_path, monkeypatch):
    suite, plug = flaky
    out = tmp_path / "res"
    monkeypatch.setenv("FSB_FLAKY_FAIL", "1")
    first = run_specs(suite.runs, out, jobs=1, progress=False, plugins=(plug,))
    assert first["failed"] == 1 and first["ok"] == 1
    monkeypatch.delenv("FSB_FLAKY_FAIL")
    again = run_specs(suite.runs, out, jobs=1, progress=False, plugins=(plug,))
    assert again["skipped_done"] == 2 and again["failed_done"] == 1 and again["ok"] == 0  # the failure is said, not hidden
    retry = run_specs(suite.runs, out, jobs=1, progress=False, plugins=(plug,), retry_failed=True)
    assert retry["retried"] == 1 and retry["ok"] == 1 and retry["skipped_done"] == 1  # only the failed run
    df = load_results(out)
    assert len(df) == 2 and (df["status"] == "ok").all()


@pytest.mark.slow
def test_retry_failed_from_the_cli_says_how_many_done_runs_failed(flaky, tmp_path, capsys, monkeypatch):
    suite, plug = flaky
    out = tmp_path / "res"
    monkeypatch.setenv("FSB_FLAKY_FAIL", "1")
    run_cli(capsys, "run", suite.path, "-o", out, "--no-report", "-q", "--plugin", plug)
    monkeypatch.delenv("FSB_FLAKY_FAIL")
    rc, _, err = run_cli(capsys, "run", suite.path, "-o", out, "--no-report", "-q", "--plugin", plug)
    assert rc == 0 and "2 already done (1 of them failed or timed out: --retry-failed" in err
    rc, _, err = run_cli(capsys, "run", suite.path, "-o", out, "--no-report", "-q", "--plugin", plug, "--retry-failed")
    assert rc == 0 and "1 ok" in err and "1 retried" in err


def test_an_edited_plugin_makes_its_runs_new(flaky, tmp_path):
    from bench.run import code_version

    suite, plug = flaky
    out = tmp_path / "res"
    run_specs(suite.runs, out, jobs=1, progress=False, plugins=(plug,))
    before = code_version((plug,))
    Path(plug).write_text(FLAKY + "\n# edited: the estimator may compute something else now\n")
    assert code_version((plug,)) != before and code_version() == code_version()
    again = run_specs(suite.runs, out, jobs=1, progress=False, plugins=(plug,))
    assert again["skipped_done"] == 0 and again["ok"] == 2


@pytest.mark.slow
def test_duplicate_specs_are_merged_and_counted(tmp_path, capsys):
    from bench.run import unique_specs

    p = tmp_path / "dup.toml"
    p.write_text(FLAKY_SUITE.replace('"odometry", "test-flaky"', '"odometry"') +
                 '[[experiment]]\nname = "e"\nscenes = ["scene_1"]\nestimators = ["odometry"]\nmax_frames = 5\n')
    s = load_suite(p)
    unique, dup = unique_specs(s.runs)
    assert len(s.runs) == 2 and len(unique) == 1 and dup == 1
    rc, _, err = run_cli(capsys, "run", p, "-o", tmp_path / "res", "--no-report", "-q")
    assert rc == 0 and "1 runs (1 duplicate merged)" in err


def test_a_failing_warm_up_says_so_and_does_not_stop(monkeypatch, capsys):
    import bench.run.execution as R
    from algorithms import ESTIMATORS

    def broken(name, **kw):
        raise RuntimeError("kernel did not compile")

    monkeypatch.setattr(R, "_WARM", set())
    monkeypatch.setattr(ESTIMATORS, "create", broken)
    R.warm_up()
    err = capsys.readouterr().err
    assert "warning: warm-up of fastslam failed (RuntimeError: kernel did not compile)" in err
    assert err.count("warning: warm-up") == 7  # one line per estimator (graph-slam among them), and it went on to the next


def test_the_warm_up_prepares_only_the_estimators_of_the_runs_and_says_when_it_compiles(monkeypatch, capsys):
    import time

    import bench.run.execution as R
    from algorithms import ESTIMATORS
    from bench.run.specs import DataSpec, RunSpec

    made, real_create = [], ESTIMATORS.create

    def slow_create(name, **kw):  # stands for a first compile
        made.append((name, kw))
        time.sleep(0.3)
        return real_create(name, **kw)

    monkeypatch.setattr(R, "_WARM", set())
    monkeypatch.setattr(R, "ANNOUNCE_AFTER_S", 0.05)
    monkeypatch.setattr(ESTIMATORS, "create", slow_create)
    data = DataSpec("scene", "scene_1", "sparse", max_frames=5)
    specs = [RunSpec("t", "t", "odometry", (), data, 0), RunSpec("t", "t", "fastslam-pso", (("particles", 30),), data, 0),
             RunSpec("t", "t", "fastslam-pso", (("particles", 60),), data, 1)]
    R.warm_up(specs, announce=True)
    # one per configuration, N left out, and each of the estimator's warm_params besides its defaults
    assert made == [("odometry", {}), ("fastslam-pso", {"particles": 4}),
                    ("fastslam-pso", {"particles": 4, "proposal_fit": "laplace"})]
    err = capsys.readouterr().err
    assert "compiling the numba kernels of odometry, fastslam-pso" in err and "kernels ready in" in err
    R.warm_up(specs[1:], announce=True)  # already prepared in this process: nothing again
    assert len(made) == 3 and capsys.readouterr().err == ""


def test_every_record_key_has_a_row_in_the_result_schema(tmp_path):
    from bench.run import execute
    from bench.schema import check_record, column, header
    from bench.run.specs import DataSpec, RunSpec

    spec = RunSpec("t", "t", "fastslam", (("particles", 4),), DataSpec("scene", "scene_1", "sparse", max_frames=10), 0)
    rec = execute(spec)["record"]
    assert rec["status"] == "ok", rec["error"]
    check_record(rec)
    assert 0 <= rec["run_peak_mb"] < 200  # the run's own peak above its start, not the worker's ~200 MB lifetime
    assert header("ate_rmse") == "ATE RMSE (m)" and column("p_particles").label == "parameter particles"
    with pytest.raises(KeyError, match="without a row in bench.schema.COLUMNS: my_new_metric"):
        check_record({**rec, "my_new_metric": 1.0})


@pytest.mark.slow
def test_an_install_outside_the_checkout_has_its_scenes_and_suites(tmp_path):
    """pip install (not editable) into a folder, then run from elsewhere: the built-in scenes and
    suites ship in the package, the dataset cache leaves the checkout."""
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(target),
                    str(ROOT)], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    env = {**os.environ, "PYTHONPATH": str(target), "XDG_CACHE_HOME": str(tmp_path / "xdg")}
    env.pop("FASTSLAM_BENCH_CACHE", None)
    code = ("import bench, json; from bench.data.scene import list_scenes; from bench.run.specs import load_suite; "
            "from bench.data.simulate import dataset_for; ds = dataset_for('scene_1', sensor='sparse'); "
            "print(json.dumps([str(bench.PROJECT_ROOT), list_scenes(), len(load_suite('smoke').runs), str(bench.user_cache())]))")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, check=True, capture_output=True, text=True).stdout
    root, scenes, runs, cache = json.loads(out.strip().splitlines()[-1])
    assert root == "None" and {"scene_1", "scene_2", "scene_3"} <= set(scenes) and runs > 0
    assert cache == str(tmp_path / "xdg" / "fastslam-bench") and any((tmp_path / "xdg" / "fastslam-bench").iterdir())


@pytest.fixture
def restore_scorers():
    """A plugin's scorer and column stay registered in this process: take them out afterwards."""
    from bench import schema
    from bench.score import scoring

    scorers, columns, by_key = list(scoring.SCORERS), list(schema.COLUMNS), dict(schema.BY_KEY)
    yield
    scoring.SCORERS[:] = scorers
    schema.COLUMNS[:] = columns
    schema.BY_KEY.clear()
    schema.BY_KEY.update(by_key)


def test_a_new_metric_is_one_plugin_file(tmp_path, capsys, restore_scorers):
    """A scorer and its schema row in a --plugin file: slam and run record it, with no edit in bench/."""
    plugin = ROOT / "tests" / "plugins" / "path_length_metric.py"
    rc, out, err = run_cli(capsys, "slam", "scene_1", "-e", "odometry", "--sensor", "sparse", "--max-frames", "30",
                           "--plugin", plugin, "-o", tmp_path / "s", "--json")
    assert rc == 0, err
    assert 0.5 < json.loads(out)["path_length_ratio"] < 1.5
    suite = tmp_path / "m.toml"
    suite.write_text('name = "m"\nseeds = [0, 1]\n[[experiment]]\nname = "e"\nscenes = ["scene_1"]\nsensor = "sparse"\n'
                     'max_frames = 30\nestimators = ["odometry"]\n')
    rc, out, err = run_cli(capsys, "run", suite, "-o", tmp_path / "res", "--no-report", "-q", "--jobs", "2", "--plugin", plugin)
    assert rc == 0, err
    df = load_results(tmp_path / "res")
    assert len(df) == 2 and df["path_length_ratio"].between(0.5, 1.5).all()


def test_runs_of_an_older_code_version_are_superseded_not_counted_twice(tiny_suite, tmp_path):
    """A results folder that kept a spec's run from before a code change loads that spec once: the
    current code version's run (reports/paper once held 252 such duplicates beside 267 runs)."""
    out = tmp_path / "res"
    s = load_suite(tiny_suite)
    specs = s.runs[:2]
    run_specs(specs, out, jobs=1, progress=False)
    fresh = load_results(out)
    assert len(fresh) == 2 and fresh.attrs["superseded"] == 0
    # the same specs as an older code version wrote them, with other numbers
    for d in list((out / "runs").iterdir()):
        old = out / "runs" / (d.name + "-old")
        shutil.copytree(d, old)
        rec = json.loads((old / "record.json").read_text())
        rec.update(code_version="0ldc0de", run_id=old.name, ate_rmse=123.0)
        (old / "record.json").write_text(json.dumps(rec))
    df = load_results(out)
    assert len(df) == 2 and df.attrs["superseded"] == 2
    assert (df["code_version"] == code_version()).all() and (df["ate_rmse"] != 123.0).all()
    assert sorted(df["run_id"]) == sorted(fresh["run_id"])


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="the run's peak memory is read from /proc")
def test_run_peak_memory_is_the_runs_own_and_catches_a_freed_peak():
    import numpy as np

    from bench.run.memory import RunPeakMemory

    big = np.ones(40_000_000 // 8)  # an earlier peak of 40 MB, freed: not this run's
    del big
    m = RunPeakMemory()
    m.start()
    a = np.ones(120_000_000 // 8)  # 120 MB touched and freed inside the "run", before any sample
    del a
    assert 100 <= m.mb() < 200
    m2 = RunPeakMemory()
    m2.start()
    assert m2.mb() < 20  # a new run starts from zero, not from the previous run's peak


def test_a_run_writes_its_report_beside_its_results_not_over_the_committed_one(tmp_path, capsys, monkeypatch):
    p = tmp_path / "one.toml"
    p.write_text('name = "one"\n[[experiment]]\nname = "e"\nscenes = ["scene_1"]\nestimators = ["odometry"]\nmax_frames = 5\n')
    monkeypatch.chdir(tmp_path)
    rc, _, err = run_cli(capsys, "run", p, "-o", "res", "-q")
    assert rc == 0, err
    assert (tmp_path / "res" / "report" / "README.md").exists() and (tmp_path / "res" / "report" / "report.html").exists()
    assert not (tmp_path / "reports").exists()
    rc, _, err = run_cli(capsys, "run", p, "-o", "res", "-q", "--report", "reports/one")  # on request only
    assert rc == 0 and (tmp_path / "reports" / "one" / "README.md").exists()


def test_finish_runs_once_after_the_last_step_and_its_time_is_mapping_time():
    """``Estimator.finish()`` (a pose graph's final optimisation) runs once, after the last step and
    before the trajectory is read; the record says how long it took and counts that in the run's
    mapping and CPU time."""
    from bench.run import execute, load_plugin
    from bench.run.specs import DataSpec, RunSpec

    load_plugin(str(ROOT / "tests" / "plugins" / "finishing_estimator.py"))

    def run(shift):
        spec = RunSpec(suite="t", experiment="t", estimator="test-finishing", params=(("shift", shift),),
                       data=DataSpec(kind="scene", ref="scene_1", sensor="sparse", max_frames=20), seed=0)
        payload = execute(spec)
        assert payload["record"]["status"] == "ok", payload["record"]["error"]
        return payload

    moved, still = run(1.0), run(0.0)
    np.testing.assert_allclose(moved["final"][:, 0] - still["final"][:, 0], 1.0)  # finish() came before trajectory()
    np.testing.assert_allclose(moved["online"], still["online"])  # and after every step
    rec = moved["record"]
    assert rec["finish_s"] > 0 and rec["mapping_s"] >= rec["finish_s"]


def test_the_warm_up_runs_no_warm_params_that_the_run_sets_itself(monkeypatch):
    import bench.run.execution as R
    from algorithms import ESTIMATORS
    from bench.run.specs import DataSpec, RunSpec

    made, real_create = [], ESTIMATORS.create

    def create(name, **kw):
        made.append((name, kw))
        return real_create(name, **kw)

    monkeypatch.setattr(R, "_WARM", set())
    monkeypatch.setattr(ESTIMATORS, "create", create)
    data = DataSpec("scene", "scene_1", "sparse", max_frames=5)
    R.warm_up([RunSpec("t", "t", "fastslam", (("proposal_fit", "samples"),), data, 0)])
    assert made == [("fastslam", {"proposal_fit": "samples", "particles": 4})]


def test_run_says_which_runs_failed_and_why(tmp_path, capsys):
    p = tmp_path / "f.toml"
    p.write_text(TINY.replace('["fastslam", "fastslam-pso", "odometry", "ekf-slam"]', '["odometry", "test-failing"]')
                 .replace("params = { particles = [4, 6] }\n", ""))
    rc, out, err = run_cli(capsys, "run", p, "-o", tmp_path / "res", "--no-report", "-j", "1", "--plugin", PLUGIN)
    assert rc == 0, err
    lines = [ln for ln in err.splitlines() if ln.startswith("failed: ")]
    assert len(lines) == 2, err  # both seeds
    assert all("test-failing on scene_1, seed" in ln and "RuntimeError: deliberate failure for the test" in ln
               and "traceback.txt" in ln for ln in lines)
    assert not [ln for ln in err.splitlines() if ln.startswith("failed: odometry")]
