"""A first run's kernels compiled on two cores (bench/cli/precompile.py): the list of kernels and
their argument types is current, the helper fills a cold cache, and a warm one starts nothing."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

from bench.cli import precompile

ROOT = Path(__file__).resolve().parents[2]


def test_signatures_round_trip_through_json():
    from numba.core import types

    sig = (types.Array(types.float32, 4, "C"), types.Array(types.int64, 1, "C"), types.Array(types.boolean, 3, "C"),
           types.float64, types.int64, types.boolean)
    assert precompile.decode(precompile.encode(sig)) == sig
    with pytest.raises(TypeError, match="no JSON form"):
        precompile.encode((types.unicode_type,))


def test_the_kernel_list_is_what_each_familys_warm_up_compiles():
    """bench/cli/kernel_signatures.json against a fresh warm-up of every family it lists: a kernel
    whose arguments changed type would otherwise be compiled twice on a first run."""
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "kernel_signatures.py"), "--check"], capture_output=True,
                       text=True, cwd=ROOT, timeout=1200)
    assert p.returncode == 0, p.stdout + p.stderr
    assert set(precompile.signatures("fastslam")) >= {"scoring.scan_match", "scoring.gaussian_proposal",
                                                       "tilemap.integrate_scans"}
    assert precompile.signatures("no-such-estimator") == {}


def test_a_cold_cache_is_filled_by_the_helper_and_a_warm_one_starts_nothing(tmp_path):
    if (os.cpu_count() or 1) < 2:
        pytest.skip("one core: the helper is not started")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    code = ("from bench.cli import precompile as p\n"
            "assert p.cold()\n"
            "h = p.start('fastslam')\n"
            "assert h is not None\n"
            "p.finish(h, 'fastslam')\n"
            "assert h.returncode == 0 and not p.cold()\n")
    r = subprocess.run([sys.executable, "-c", code], env=env, cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    assert any((tmp_path / "numba").rglob("scoring.scan_match-*.nbi"))  # written by the helper process
    assert any((tmp_path / "numba").rglob("tilemap.integrate_scans-*.nbi"))  # and by the caller
    again = ("from bench.cli import precompile as p\n"
             "assert not p.cold() and p.start('fastslam') is None\n")
    r = subprocess.run([sys.executable, "-c", again], env=env, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr


def test_the_two_sides_share_the_kernels_out_and_the_matcher_goes_first(tmp_path):
    """Every listed kernel is compiled by one side: the helper starts with the matcher (it compiles
    the likelihood every scoring kernel calls), and the sampled proposal, last on both sides, goes
    to the side that claims it first."""
    for family in ("fastslam", "fastslam-pso", "fastslam-de", "graph-slam"):
        sigs = precompile.signatures(family)
        helper = [k for k, _ in precompile._share(sigs, True)]
        caller = [k for k, _ in precompile._share(sigs, False)]
        shared = [k for k in precompile.SHARED if k in sigs]
        assert sorted(set(helper + caller)) == sorted(sigs) and set(helper) & set(caller) == set(shared)
        assert helper[0] == precompile.HELPER_FIRST
        assert helper[len(helper) - len(shared):] == caller[len(caller) - len(shared):] == shared
    claims = tmp_path / "claims"
    claims.mkdir()
    key = precompile.SHARED[0]
    assert precompile._claim(str(claims), key) and not precompile._claim(str(claims), key)


def test_the_compile_command_fills_a_cold_cache_for_the_first_run(tmp_path):
    """``fastslam-bench compile -e fastslam`` ahead of the first run: afterwards the cache holds the
    matcher (written by the helper) and both proposals, and a first ``slam`` finds it warm."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"), FASTSLAM_BENCH_CACHE=str(tmp_path / "data"))
    r = subprocess.run([sys.executable, "-m", "bench.cli", "compile", "-e", "fastslam"], env=env, cwd=ROOT,
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    assert "kernels ready in" in r.stderr and str(tmp_path / "numba") in r.stderr
    for kernel in ("scoring.scan_match", "scoring.gaussian_proposal", "scoring.laplace_proposal",
                   "tilemap.integrate_scans"):
        assert any((tmp_path / "numba").rglob(f"{kernel}-*.nbi")), kernel
    r = subprocess.run([sys.executable, "-c", "from bench.cli import precompile as p\nassert not p.cold()"], env=env,
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([sys.executable, "-m", "bench.cli", "compile", "-e", "no-such-estimator"], env=env, cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "unknown estimator 'no-such-estimator'" in r.stderr


def test_a_suite_on_a_cold_cache_compiles_on_two_cores_before_its_workers(tmp_path):
    if (os.cpu_count() or 1) < 2:
        pytest.skip("one core: the helper is not started")
    suite = tmp_path / "tiny.toml"
    suite.write_text('name = "tiny"\nseeds = [0]\n[defaults]\nsensor = "sparse"\nmax_frames = 12\n[[experiment]]\n'
                     'name = "main"\nscenes = ["scene_1"]\nestimators = ["fastslam", "odometry"]\n'
                     'params = { particles = 4 }\n')
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"), FASTSLAM_BENCH_CACHE=str(tmp_path / "data"))
    cmd = [sys.executable, "-m", "bench.cli", "run", str(suite), "-o", str(tmp_path / "res"), "--no-report", "-j", "2"]
    r = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    assert "compiling the numba kernels of fastslam on two cores" in r.stderr
    assert any((tmp_path / "numba").rglob("scoring.scan_match-*.nbi"))
    assert len(list((tmp_path / "res" / "runs").glob("*/record.json"))) == 2
    again = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0 and "on two cores" not in again.stderr  # warm: nothing started


def test_an_abandoned_helper_is_stopped_and_leaves_no_folder(tmp_path):
    if (os.cpu_count() or 1) < 2:
        pytest.skip("one core: the helper is not started")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    code = ("import os\nfrom bench.cli import precompile as p\n"
            "h = p.start('fastslam')\n"
            "assert h is not None and os.path.isdir(h.fsb_claims)\n"
            "p.abandon(h)\n"
            "assert h.wait(timeout=60) != 0 and not os.path.exists(h.fsb_claims)\n")
    r = subprocess.run([sys.executable, "-c", code], env=env, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr


def test_a_kernel_the_run_will_not_call_is_compiled_by_neither_side(tmp_path, monkeypatch):
    """``skip`` takes kernels off the helper's list (it claims each after the matcher before
    compiling it) and ``only`` off the caller's; a shared kernel still goes to one side."""
    compiled = []

    class Fake:
        def __init__(self, key):
            self.key = key

        def compile(self, sig):
            compiled.append(self.key)

    monkeypatch.setattr(precompile, "_dispatcher", Fake)
    sigs = precompile.signatures("fastslam")
    only = set(sigs) - {"scoring.gaussian_proposal", "degeneracy.blind_fuse"}
    claims = tmp_path / "claims"
    claims.mkdir()

    class Helper:
        fsb_claims = str(claims)

    precompile.skip(Helper, set(sigs) - only)
    precompile.compile_group("fastslam", helper_group=True, claims=str(claims))
    helper_side = set(compiled)
    compiled.clear()
    precompile.compile_group("fastslam", helper_group=False, claims=str(claims), only=only)
    caller_side = set(compiled)
    assert helper_side | caller_side == only and not helper_side & caller_side
    assert precompile.HELPER_FIRST in helper_side and "scoring.laplace_proposal" in helper_side  # first to claim it
    compiled.clear()
    assert precompile.prepare("fastslam", only) == len(only) and set(compiled) == only  # the warm-up's, in one process


def test_a_first_slam_compiles_only_what_its_configuration_calls(tmp_path):
    """scene_1's default run (the paper's kind of sensor: the Laplace proposal, no blind fusion) on
    an empty cache: the sampled proposal and the blind fusion are not compiled, and the run's result
    is the one a warm cache gives."""
    import json

    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"), FASTSLAM_BENCH_CACHE=str(tmp_path / "data"))
    cmd = [sys.executable, "-m", "bench.cli", "slam", "scene_1", "-e", "fastslam", "-p", "particles=4",
           "--max-frames", "40", "--json"]
    r = subprocess.run(cmd + ["-o", str(tmp_path / "cold")], env=env, cwd=ROOT, capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 0, r.stderr
    cache = tmp_path / "numba"
    for kernel in ("scoring.scan_match", "scoring.laplace_proposal", "tilemap.integrate_scans"):
        assert any(cache.rglob(f"{kernel}-*.nbi")), kernel
    for kernel in ("scoring.gaussian_proposal", "degeneracy.blind_fuse"):
        assert not any(cache.rglob(f"{kernel}-*.nbi")), kernel
    again = subprocess.run(cmd + ["-o", str(tmp_path / "warm")], env=env, cwd=ROOT, capture_output=True, text=True,
                           timeout=300)
    assert again.returncode == 0, again.stderr
    assert json.loads(again.stdout)["ate_rmse"] == json.loads(r.stdout)["ate_rmse"]


def test_a_first_slam_on_one_core_says_it_compiles(tmp_path):
    """Without a second core nothing is started: the named kernels compile here before the run,
    and the command says so first."""
    code = ("import os, sys\nos.cpu_count = lambda: 1\nfrom bench.cli import cli\n"
            "sys.argv = ['fastslam-bench', 'slam', 'scene_1', '-e', 'fastslam', '-p', 'particles=3', '--max-frames', '8',"
            " '-o', sys.argv[1]]\ncli()\n")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"), FASTSLAM_BENCH_CACHE=str(tmp_path / "data"))
    r = subprocess.run([sys.executable, "-c", code, str(tmp_path / "out")], env=env, cwd=ROOT, capture_output=True,
                       text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    assert "compiling the numba kernels of fastslam: once per install" in r.stderr
    assert "on two cores" not in r.stderr
    assert not any((tmp_path / "numba").rglob("scoring.gaussian_proposal-*.nbi"))  # named kernels only
