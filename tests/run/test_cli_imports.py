"""The commands that only describe (``--help``, ``scenes``, ``estimators``) answer at once: they load
none of the heavy libraries, which the commands that run something import when they need them.
Checked by what a fresh interpreter holds in ``sys.modules`` after the command, not by its time."""
import json
import subprocess
import sys

import pytest

from conftest import ROOT

HEAVY = ("numba", "scipy", "filterpy", "pandas", "matplotlib", "kiss_icp", "dask", "distributed", "rosbags", "evo",
         "algorithms.kernels")

PROBE = """
import contextlib, io, json, sys
from bench.cli import main
out = io.StringIO()
with contextlib.redirect_stdout(out):
    try:
        rc = main(sys.argv[1:])
    except SystemExit as e:  # --help exits
        rc = e.code
heavy = json.loads(HEAVY)
print(json.dumps({"rc": rc, "out": out.getvalue(), "loaded": sorted(m for m in heavy if m in sys.modules)}))
"""


def _run(*argv, extra=()):
    code = f"HEAVY = {json.dumps(json.dumps(HEAVY + tuple(extra)))}\n" + PROBE
    p = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout)


@pytest.mark.parametrize("argv", [("--help",), ("run", "--help"), ("scenes",), ("scenes", "--json"), ("estimators",),
                                  ("estimators", "-v"), ("estimators", "--json")])
def test_describing_commands_load_no_heavy_library(argv):
    r = _run(*argv)
    assert r["rc"] == 0
    assert r["loaded"] == [], f"fastslam-bench {' '.join(argv)} imported {r['loaded']}"
    assert r["out"].strip()  # and still said something


def test_help_loads_not_even_numpy_or_the_estimators():
    r = _run("--help", extra=("numpy", "algorithms", "tabulate"))
    assert r["loaded"] == [] and "fastslam-bench" in r["out"]


def test_the_listing_still_has_every_estimator_and_its_parameters():
    from algorithms import ESTIMATORS, OPTIMISERS

    rows = json.loads(_run("estimators", "--json")["out"])
    listed = {(r["kind"], r["name"]): r for r in rows}
    # every registered name, as a fresh interpreter's registries hold them (this session's tests add plugins)
    code = "import json, algorithms as a; print(json.dumps([a.ESTIMATORS.names(), a.OPTIMISERS.names()]))"
    est, opt = json.loads(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                                         check=True).stdout)
    assert sorted(listed) == sorted([("estimator", n) for n in est] + [("optimiser", n) for n in opt])
    assert {"fastslam", "fastslam-pso", "fastslam-de", "ekf-slam", "kiss-icp", "odometry"} <= set(est)
    for (kind, name), r in listed.items():
        e = (ESTIMATORS if kind == "estimator" else OPTIMISERS).get(name)
        assert set(r["params"]) == set(e.defaults()) and r["description"] == e.description
    assert set(listed[("estimator", "fastslam-pso")]["needs"]) == {"scan", "odometry"}
    assert listed[("estimator", "fastslam-pso")]["params"]["optimiser"] == "pso"


def test_a_run_command_still_loads_the_kernels():
    # the probe can see a kernel load: a one-frame run imports them (so the check above is not vacuous)
    code = ("import sys, io, contextlib, tempfile\nfrom bench.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    rc = main(['slam', 'scene_1', '-e', 'fastslam', '-p', 'particles=2', '--max-frames', '2', '-o', tempfile.mkdtemp()])\n"
            "print(rc, 'numba' in sys.modules, 'algorithms.kernels' in sys.modules)")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split()[-3:] == ["0", "True", "True"]


def test_asked_again_the_listings_load_not_even_numpy_or_the_estimators(tmp_path, monkeypatch):
    monkeypatch.setenv("FASTSLAM_BENCH_CACHE", str(tmp_path / "cache"))
    for argv in (("scenes", "--json"), ("estimators", "--json")):
        first = _run(*argv, extra=("numpy", "algorithms"))
        again = _run(*argv, extra=("numpy", "algorithms"))
        assert "numpy" in first["loaded"]  # computed the first time (so the probe sees the import)
        assert again["loaded"] == [], f"fastslam-bench {' '.join(argv)} imported {again['loaded']} from a warm cache"
        assert json.loads(again["out"]) == json.loads(first["out"])


def test_a_changed_scene_folder_is_listed_afresh(tmp_path, monkeypatch):
    import shutil

    from bench import SCENES

    folder = tmp_path / "scenes"
    folder.mkdir()
    for f in ("scene_1.toml", "scene_1.png"):
        shutil.copy(SCENES / f, folder / f)
    monkeypatch.setenv("FASTSLAM_BENCH_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("FASTSLAM_BENCH_SCENES", str(folder))
    names = lambda: [r["name"] for r in json.loads(_run("scenes", "--json")["out"])]  # noqa: E731
    assert names() == ["scene_1"]
    shutil.copy(folder / "scene_1.toml", folder / "copy.toml")
    assert names() == ["copy", "scene_1"]
    text = (folder / "copy.toml").read_text()
    assert 'title = "' in text
    (folder / "copy.toml").write_text(text.replace('title = "', 'title = "Edited: ', 1))
    rows = {r["name"]: r for r in json.loads(_run("scenes", "--json")["out"])}
    assert rows["copy"]["title"].startswith("Edited: ") and not rows["scene_1"]["title"].startswith("Edited")
