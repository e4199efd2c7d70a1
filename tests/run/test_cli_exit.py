"""The command ends without the interpreter's teardown once numba is loaded (bench/cli ``_exit``):
what it printed and wrote is all there, and its exit status is the command's."""
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _cli(*args, cwd):
    env = dict(os.environ, MPLBACKEND="Agg")
    env.pop("PYTHONUNBUFFERED", None)  # a pipe's output buffered, as a user's is: the exit must flush it
    return subprocess.run([sys.executable, "-m", "bench.cli", *args], capture_output=True, text=True, cwd=cwd,
                          env=env, timeout=900)


def test_a_run_ends_with_its_output_whole_and_its_status(tmp_path):
    p = _cli("slam", "scene_1", "-e", "fastslam", "-p", "particles=4", "--max-frames", "15", "--json", "-o",
             str(tmp_path / "out"), cwd=ROOT)
    assert p.returncode == 0, p.stderr
    rec = json.loads(p.stdout)  # the whole JSON document reached the pipe before the process ended
    assert rec["status"] == "ok" and rec["frames"] == 15
    run = next((tmp_path / "out" / "runs").iterdir())
    assert json.loads((run / "record.json").read_text())["ate_rmse"] == rec["ate_rmse"]
    assert (run / "map.png").stat().st_size > 0


def test_an_error_keeps_its_exit_status(tmp_path):
    p = _cli("slam", "scene_1", "-e", "fastslam", "-p", "particles=0", "-o", str(tmp_path / "out"), cwd=ROOT)
    assert p.returncode == 2 and "particles" in p.stderr and p.stderr.strip().count("\n") == 0, p.stderr
    p = _cli("scenes", cwd=ROOT)  # numba not loaded: the ordinary exit
    assert p.returncode == 0 and "scene_1" in p.stdout
