"""scripts/compare_results.py: two results folders compared run by run, matched on what defines a
run rather than on run ids (which carry the code version)."""
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _folder(root: Path, runs: dict) -> Path:
    for rid, rec in runs.items():
        d = root / "runs" / rid
        d.mkdir(parents=True)
        (d / "record.json").write_text(json.dumps(rec))
    return root


def _rec(seed, ate, cpu=1.0):
    return {"experiment": "main", "estimator": "fastslam", "params": "{}", "dataset": "scene_1", "sensor": None,
            "noise": None, "odom_noise": 1.0, "seed": seed, "status": "ok", "ate_rmse": ate, "iou": float("nan"),
            "cpu_s": cpu}


def _compare(a, b):
    return subprocess.run([sys.executable, str(ROOT / "scripts" / "compare_results.py"), str(a), str(b)],
                          capture_output=True, text=True, timeout=60)


def test_equal_results_under_other_run_ids_and_cpu_times_compare_equal(tmp_path):
    a = _folder(tmp_path / "a", {"x1": _rec(0, 0.25), "x2": _rec(1, 0.5)})
    b = _folder(tmp_path / "b", {"y1": _rec(0, 0.25, cpu=2.0), "y2": _rec(1, 0.5, cpu=3.0)})
    r = _compare(a, b)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "2 runs in both" in r.stdout and "0 differences" in r.stdout and "CPU 2 s / 5 s" in r.stdout


def test_a_moved_error_or_a_missing_run_fails(tmp_path):
    a = _folder(tmp_path / "a", {"x1": _rec(0, 0.25), "x2": _rec(1, 0.5)})
    b = _folder(tmp_path / "b", {"y1": _rec(0, 0.25000000000000006)})
    r = _compare(a, b)
    assert r.returncode == 1
    assert "ate_rmse: 0.25 -> 0.25000000000000006" in r.stdout and "1 in one folder only" in r.stdout
    r = _compare(a, tmp_path / "empty")
    assert r.returncode != 0 and "no runs/*/record.json" in r.stderr
