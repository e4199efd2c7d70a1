"""How a suite orders its runs and what its progress bar counts: each run's estimated cost."""
from dataclasses import dataclass

import pytest

from algorithms import ESTIMATORS, Estimator
from bench.run import run_specs
from bench.run.schedule import _cost
from bench.run.specs import DataSpec, RunSpec, load_suite


def spec(estimator, sensor="reference", scene="scene_2", **params):
    return RunSpec("t", "e", estimator, tuple(sorted(params.items())), DataSpec("scene", scene, sensor=sensor), 0)


def test_costs_follow_particles_beams_and_the_pose_optimiser():
    plain = _cost(spec("fastslam", particles=100))
    assert _cost(spec("fastslam", particles=10)) == pytest.approx(plain / 10)
    # the optimiser's ten iterations double a 20-beam update
    assert _cost(spec("fastslam-pso", particles=100)) == pytest.approx(2 * plain)
    assert _cost(spec("fastslam-de", particles=100, **{"optimiser.iterations": 5})) == pytest.approx(1.5 * plain)
    # 360 beams are scored as 90: 4.5 times the paper's 20; the optimiser adds as much as on 20 beams
    wide = _cost(spec("fastslam", sensor="lidar-2d", particles=100))
    assert wide == pytest.approx(4.5 * plain)
    assert _cost(spec("fastslam-pso", sensor="lidar-2d", particles=100)) == pytest.approx(wide + plain)
    # the estimators without particles: a pose graph costs some thirty particles on 20 beams, the
    # odometry one (measured on the paper's suite: docs/reproducibility.md)
    graph = _cost(spec("graph-slam"))
    assert 20 * plain / 100 < graph < 40 * plain / 100
    assert _cost(spec("odometry")) == pytest.approx(plain / 100)
    assert _cost(spec("ekf-slam")) < graph < _cost(spec("graph-slam", sensor="lidar-2d"))
    # frames: a shorter run costs less
    short = RunSpec("t", "e", "fastslam", (("particles", 100),), DataSpec("scene", "scene_2", sensor="reference", max_frames=50), 0)
    assert _cost(short) < plain


def test_a_registry_log_costs_its_scans_and_a_recorded_file_a_typical_log():
    """A registry log counts the scans the registry gives it (no file is opened for this), so the
    bar weighs Intel's 13 631 scans against MIT CSAIL's 1 988; a log file it cannot size counts a
    typical one."""
    from bench.data.registry import get
    from bench.run.schedule import LOG_FRAMES

    def log(ref):
        return RunSpec("t", "e", "fastslam", (), DataSpec("log", ref), 0)

    intel, mit = get("intel").scans, get("mit-csail").scans
    assert intel and mit and intel != mit
    assert _cost(log("intel")) / _cost(log("mit-csail")) == pytest.approx(intel / mit)
    assert _cost(log("/nowhere/some.clf")) / _cost(log("mit-csail")) == pytest.approx(LOG_FRAMES / mit)


@dataclass
class _Cfg:
    particles: int = 7


class _NoHint(Estimator):
    Config = _Cfg


class _BrokenHint(Estimator):
    Config = _Cfg

    @classmethod
    def relative_cost(cls, params, beams):
        raise RuntimeError("no idea")


@pytest.fixture
def user_estimators():
    ESTIMATORS.add("test-no-hint", _NoHint, "a user's estimator without a cost")
    ESTIMATORS.add("test-broken-hint", _BrokenHint, "a user's estimator whose cost fails")
    yield
    ESTIMATORS.remove("test-no-hint")
    ESTIMATORS.remove("test-broken-hint")


def test_an_estimator_without_a_cost_counts_its_particles(user_estimators):
    one = _cost(spec("odometry"))
    assert _cost(spec("test-no-hint")) == pytest.approx(7 * one)  # its Config's default
    assert _cost(spec("test-no-hint", particles=3)) == pytest.approx(3 * one)
    assert _cost(spec("test-broken-hint", particles=3)) == pytest.approx(3 * one)  # a hint that fails is ignored
    assert _cost(spec("not-registered", particles=5)) == pytest.approx(5 * one)


SUITE = """name = "eta"
seeds = [0]
[defaults]
sensor = "sparse"
max_frames = 12
[[experiment]]
name = "main"
scenes = ["scene_1"]
estimators = ["fastslam", "odometry"]
params = { particles = [3] }
"""


def test_the_progress_bar_counts_runs_and_their_cost(tmp_path, capsys):
    p = tmp_path / "eta.toml"
    p.write_text(SUITE)
    s = load_suite(p)
    summary = run_specs(s.runs, tmp_path / "res", jobs=1, progress=True)
    assert summary["ok"] == 2
    err = capsys.readouterr().err
    last = [line for line in err.replace("\r", "\n").splitlines() if "runs" in line][-1]
    assert "2/2 runs, ok=2, failed=0" in last and last.lstrip().startswith("100%"), last


def test_the_run_command_says_how_long_it_took(tmp_path, capsys):
    import re

    from bench.cli.runs import _duration
    from conftest import run_cli

    assert [_duration(s) for s in (0.04, 48.25, 403, 3720)] == ["0.0 s", "48.2 s", "6 min 43 s", "1 h 02 min"]
    p = tmp_path / "eta.toml"
    p.write_text(SUITE)
    rc, _, err = run_cli(capsys, "run", p, "-o", tmp_path / "res", "--no-report", "-q")
    assert rc == 0
    assert re.search(r"^done in \d+\.\d s: 2 ok, 0 failed, 0 timed out, 0 skipped, 0 already done$", err, re.M), err


def test_a_suite_runs_the_runs_a_report_pairs_one_after_the_other_longest_first():
    # ordered by cost alone (PSO and DE cost alike), every PSO run of a particle count would go
    # before every DE run of it, and a drifting machine's speed would enter each CPU pair
    from bench.run.schedule import order_runs

    def run(e, seed, n):
        return f"{e}/{seed}/{n}", RunSpec("t", "e", e, (("particles", n),), DataSpec("scene", "scene_2", sensor="reference"), seed)

    todo = [run(e, s, n) for e in ("fastslam-pso", "fastslam-de", "fastslam") for s in range(3) for n in (10, 100)]
    names = [rid for rid, _ in order_runs(todo)]
    assert sorted(names) == sorted(rid for rid, _ in todo)
    for k in range(0, len(names), 3):  # each pair key's three runs together, the dearest first
        assert len({r.split("/", 1)[1] for r in names[k:k + 3]}) == 1, names[k:k + 3]
        assert [r.split("/")[0] for r in names[k:k + 3]][2] == "fastslam"  # the cheapest (PSO and DE cost alike)
    assert all(r.endswith("/100") for r in names[:9]) and all(r.endswith("/10") for r in names[9:])
