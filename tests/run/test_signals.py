"""Signals to a running ``fastslam-bench run`` (its main process only, as a scheduler or ``kill``
sends them) and a worker killed by SIGKILL: nothing left running, the store intact, a rerun resumes.

The waits below are bounded guards against a hang of the test, not timing assertions."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

SUITE = """
name = "tiny"
description = "a few frames of scene_1, few particles: runs of a few seconds, for the signal tests"
seeds = [0, 1, 2, 3, 4]

[defaults]
sensor = "sparse"
max_frames = 40

[[experiment]]
name = "main"
scenes = ["scene_1"]
estimators = ["fastslam"]
params = { particles = 30 }
"""
GUARD_S = 300  # the longest any wait here may take before the test gives up (a loaded CI machine)


def _session(sid: int) -> list[tuple[int, str]]:
    """Live (non-zombie) processes of session ``sid``: the main process and every descendant."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()
        if fields[0] != "Z" and int(fields[3]) == sid:
            out.append((int(d.name), cmd))
    return out


def _start(tmp_path, *extra):
    (tmp_path / "tiny.toml").write_text(SUITE)
    err = open(tmp_path / f"stderr-{time.monotonic_ns()}.txt", "w+")
    p = subprocess.Popen([sys.executable, "-m", "bench.cli", "run", "tiny.toml", "-o", "out", "-j", "2", "--no-report", "-q",
                          *extra], cwd=tmp_path, start_new_session=True, stdout=subprocess.DEVNULL, stderr=err)
    return p, err


def _records(tmp_path) -> dict[str, str]:
    runs = tmp_path / "out" / "runs"
    return {p.parent.name: p.read_text() for p in runs.glob("*/record.json")} if runs.exists() else {}


def _wait_for(cond, what):
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > GUARD_S:
            pytest.fail(f"gave up waiting for {what}")
        time.sleep(0.1)


def _finish(p, err) -> tuple[int, str]:
    rc = p.wait(GUARD_S)
    err.seek(0)
    return rc, err.read()


def _no_survivors(sid):
    _wait_for(lambda: not _session(sid), f"the processes of session {sid} to end: {_session(sid)}")


def _workers(sid):
    return [pid for pid, cmd in _session(sid) if "spawn_main" in cmd]


def _store_intact(tmp_path):
    runs = tmp_path / "out" / "runs"
    left = [p.name for p in runs.iterdir() if p.name.startswith(".")] if runs.exists() else []
    assert not left, f"temporary folders left behind: {left}"
    for rid, text in _records(tmp_path).items():
        rec = json.loads(text)
        assert rec["run_id"] == rid and rec["status"] == "ok"
        assert (runs / rid / "trajectory.tum").exists()


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_to_main_process_stops_workers_keeps_finished_runs_and_resumes(tmp_path, sig, code):
    p, err = _start(tmp_path)
    _wait_for(lambda: _records(tmp_path) and len(_workers(p.pid)) == 2, "the first finished run")
    os.kill(p.pid, sig)  # the main process only: its workers get nothing from us
    rc, text = _finish(p, err)
    assert rc == code, text
    _no_survivors(p.pid)
    assert "interrupted" in text and "Traceback" not in text
    kept = _records(tmp_path)
    assert 1 <= len(kept) < 5, "the signal came while runs were left to do"
    _store_intact(tmp_path)

    p2, err2 = _start(tmp_path)
    rc, text = _finish(p2, err2)
    assert rc == 0, text
    assert f"{len(kept)} already done" in text
    after = _records(tmp_path)
    assert len(after) == 5
    assert all(after[rid] == kept[rid] for rid in kept), "a kept run was run again"
    _store_intact(tmp_path)


def test_killed_worker_fails_its_run_only_and_retry_failed_reruns_it(tmp_path):
    p, err = _start(tmp_path)
    _wait_for(lambda: _records(tmp_path) and len(_workers(p.pid)) == 2, "the first finished run")
    os.kill(_workers(p.pid)[0], signal.SIGKILL)
    rc, text = _finish(p, err)
    assert rc == 0, text
    _no_survivors(p.pid)
    recs = [json.loads(t) for t in _records(tmp_path).values()]
    assert len(recs) == 5
    failed = [r for r in recs if r["status"] != "ok"]
    assert len(failed) == 1 and failed[0]["status"] == "failed", [r["status"] for r in recs]
    assert failed[0]["error"] == "worker died (signal 9)"
    assert "1 failed" in text

    p2, err2 = _start(tmp_path, "--retry-failed")
    rc, text = _finish(p2, err2)
    assert rc == 0, text
    assert "1 retried" in text and "4 already done" in text
    assert all(json.loads(t)["status"] == "ok" for t in _records(tmp_path).values())
    _store_intact(tmp_path)


def test_interrupted_slam_leaves_no_half_written_run(tmp_path):
    err = open(tmp_path / "stderr.txt", "w+")
    p = subprocess.Popen([sys.executable, "-m", "bench.cli", "slam", "scene_1", "-e", "fastslam[particles=30]",
                          "--sensor", "sparse", "--max-frames", "400", "-o", "out"], cwd=tmp_path, start_new_session=True,
                         stdout=subprocess.DEVNULL, stderr=err)
    _wait_for(lambda: "running" in (tmp_path / "stderr.txt").read_text() or p.poll() is not None, "the run to start")
    time.sleep(1.0)
    os.kill(p.pid, signal.SIGINT)
    rc, text = _finish(p, err)
    _no_survivors(p.pid)
    runs = tmp_path / "out" / "runs"
    if rc == 130:
        assert "interrupted" in text and "Traceback" not in text
    else:  # the run finished first: then it is whole
        assert rc == 0, text
    for d in runs.iterdir() if runs.exists() else ():
        assert not d.name.startswith("."), f"half-written run folder {d.name}"
        assert (d / "record.json").exists() and (d / "map.png").exists()
        assert not list(d.glob(".*")), "a half-written file in the run folder"
